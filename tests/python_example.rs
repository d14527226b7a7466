//! `examples/onnxruntime_lift.py` (the shipped `.onnx` in onnxruntime from Python, pixels to
//! metres, no Rust) gives what `potr3d lift` gives on a one-clip input.

mod common;
use common::{ok, potr3d, scratch};
use std::path::Path;

/// Every joint of every person-frame of two poses files, in order.
fn joints(v: &serde_json::Value) -> Vec<f64> {
    v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| f["people"].as_array().unwrap().iter())
        .flat_map(|p| p["joints"].as_array().unwrap().iter())
        .flat_map(|q| q.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn the_python_onnxruntime_example_matches_potr3d_lift() {
    let python = std::env::var("POTR3D_PYTHON").expect("POTR3D_PYTHON is not set: run the tests through scripts/test.sh");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("models/potr3d.onnx");
    let dir = scratch("python-example");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // One clip: 27 frames (the shipped model's T_max), two people.
    let input = dir.join("clip.json");
    ok(&potr3d(&["sample", "--out", &s(&input), "--frames", "27", "--people", "2"]));
    let rust = dir.join("rust.json");
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&rust)]));
    let py_out = dir.join("python.json");
    let run = std::process::Command::new(&python)
        .arg(root.join("examples/onnxruntime_lift.py"))
        .args([s(&model), s(&input), "--out".into(), s(&py_out)])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let read = |p: &Path| -> serde_json::Value { serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap() };
    let (py, rs) = (joints(&read(&py_out)), joints(&read(&rust)));
    assert_eq!(py.len(), 27 * 2 * 15 * 3);
    let d = max_diff(&py, &rs);
    eprintln!("python onnxruntime against potr3d lift (tract): max difference {:.2e} m", d);
    assert!(d < 1e-4, "{d} m");
    // Negative control: potr3d lift with another camera gives other metres, which the same
    // comparison sees.
    let other = dir.join("other.json");
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&other), "--focal", "700"]));
    assert!(max_diff(&py, &joints(&read(&other))) > 0.05);
}
