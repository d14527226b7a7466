//! `potr3d view`: the self-contained HTML viewer, loaded in a real browser (Debian's headless
//! chromium, installed by scripts/setup-browser.sh), stepped to other frames, and the skeletons
//! it drew seen to move.

mod common;
use common::{ok, potr3d, scratch};
use std::path::Path;

/// What the page drew at `#frame=N`, read from its `<pre id="state">` after its script ran.
fn drawn(page: &Path, frame: usize) -> serde_json::Value {
    let browser = std::env::var("POTR3D_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    let out = std::process::Command::new(&browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=3000", "--dump-dom"])
        .arg(format!("file://{}#frame={frame}", page.display()))
        .output()
        .unwrap_or_else(|e| panic!("{browser}: {e} (scripts/setup-browser.sh installs Debian's chromium)"));
    let dom = String::from_utf8_lossy(&out.stdout);
    let start = dom.find("<pre id=\"state\">").unwrap_or_else(|| panic!("no state in the page: {dom}")) + "<pre id=\"state\">".len();
    let end = start + dom[start..].find("</pre>").unwrap();
    serde_json::from_str(&dom[start..end].replace("&quot;", "\"")).unwrap_or_else(|e| panic!("{e}: {}", &dom[start..end]))
}

#[test]
fn the_viewer_plays_the_skeletons_in_a_real_browser() {
    let dir = scratch("viewer");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    let input = dir.join("walk.json");
    ok(&potr3d(&["sample", "--out", &s(&input), "--frames", "90", "--people", "2"]));
    let poses = dir.join("poses.json");
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&poses)]));
    let page = dir.join("view.html");
    let text = ok(&potr3d(&["view", &s(&poses), "-o", &s(&page)]));
    assert!(text.contains("90 frames, 180 person-frames"), "{text}");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(!html.contains("http://") && !html.contains("https://") && !html.contains("src="), "the page loads nothing");
    let (a, b) = (drawn(&page, 0), drawn(&page, 60));
    assert_eq!((a["frame"].as_u64(), b["frame"].as_u64()), (Some(0), Some(60)));
    let people = |v: &serde_json::Value| v["people"].as_array().unwrap().clone();
    assert_eq!((people(&a).len(), people(&b).len()), (2, 2));
    for p in people(&a).iter().chain(&people(&b)) {
        let (x, y) = (p["pelvis"][0].as_f64().unwrap(), p["pelvis"][1].as_f64().unwrap());
        assert!((0.0..1280.0).contains(&x) && (0.0..720.0).contains(&y), "drawn off the canvas: {p}");
    }
    // The walkers moved between frames 0 and 60, on the page.
    let moved = people(&a)
        .iter()
        .zip(people(&b))
        .map(|(p, q)| (p["pelvis"][0].as_f64().unwrap() - q["pelvis"][0].as_f64().unwrap()).abs())
        .fold(0.0, f64::max);
    assert!(moved > 5.0, "the skeletons did not move: {a} {b}");
    // Negative control: the same frame twice draws the same thing, which the check above tells
    // apart from a move.
    assert_eq!(drawn(&page, 60), b);
}
