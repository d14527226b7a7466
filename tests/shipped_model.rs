//! Guards on the shipped model (`models/potr3d.onnx` and its weights): it reads the pose from
//! its keypoints, in candle, tract and onnxruntime alike, and it beats the simple baselines.
//!
//! - Sensitivity (no ../shared needed): moving one person's left wrist in one frame moves the
//!   predicted left wrist by centimetres and by more than twice any other joint, in all three
//!   engines.
//!   Negative control: the same weights with the embedding zeroed, exported by our exporter,
//!   fail the same check.
//! - Baselines (needs the training data, `POTR3D_DATA`, default ../shared/data; skipped, saying
//!   so, when absent), on 64 clips of the val protocol: the model beats the flat skeleton, the
//!   mean pose and the linear least-squares lifter on MPJPE rel and PA-MPJPE with shoulder and
//!   hip widths within 30 % (the floor) and within 15 % (the target, reached by the step-7,750
//!   model). Negative control: the zero-embedding model fails either bar.

mod common;

use common::{ok, potr3d, scratch, OrtModel};
use potr3d_augment::{AugmentConfig, Generator, Sequence};
use potr3d_core::batch::InputBatch;
use potr3d_core::synthetic::walker_pose;
use potr3d_model::Lifter;
use std::path::{Path, PathBuf};

const K: usize = 15;
const L_WRIST: usize = 11;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A clip of procedural walkers seen by the data engine, at the model's clip shape.
fn walker_batch(t: usize, n: usize) -> InputBatch {
    let motions: Vec<Sequence> = (0..3)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..90).map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 1.0, i as f32).map(|q| [q[0], -q[1], -q[2]])).collect(),
        })
        .collect();
    let aug = AugmentConfig { frames: t, persons_min: n, persons_max: n, ..AugmentConfig::default() };
    let c = Generator::new(aug, motions, 4).unwrap().clips(0, 1, 1).unwrap().remove(0);
    InputBatch {
        b: 1,
        t: c.t,
        n: c.n,
        k: K,
        keypoints: c.keypoints.clone(),
        confidence: c.confidence.iter().map(|_| 0.9).collect(),
        intrinsics: vec![c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy],
        image_size: vec![c.image.width, c.image.height],
    }
}

/// Root-relative motion of each joint of person 0 in frame `t` between two outputs (m).
fn motions(a: &[f32], b: &[f32], batch: &InputBatch, t: usize) -> Vec<f64> {
    let base = (t * batch.n) * K * 3;
    let rel = |p: &[f32], j: usize| -> [f32; 3] { std::array::from_fn(|x| p[base + j * 3 + x] - p[base + x]) };
    (0..K).map(|j| (0..3).map(|x| ((rel(a, j)[x] - rel(b, j)[x]) as f64).powi(2)).sum::<f64>().sqrt()).collect()
}

/// The person's 2D height in pixels in frame t (head to the lower ankle).
fn height_px(b: &InputBatch, t: usize) -> f32 {
    let y = |j: usize| b.keypoints[((t * b.n) * K + j) * 2 + 1];
    y(3).max(y(6)) - y(8)
}

/// Moves person 0's left wrist in frame t by a quarter of the person's 2D height and returns
/// (the wrist's motion, the largest motion of another joint) for `run`.
fn wrist_check(run: &mut dyn FnMut(&InputBatch) -> Vec<f32>, batch: &InputBatch, t: usize) -> (f64, f64) {
    let mut moved = batch.clone();
    let dx = 0.25 * height_px(batch, t);
    moved.keypoints[((t * batch.n) * K + L_WRIST) * 2] += dx;
    let m = motions(&run(batch), &run(&moved), batch, t);
    let other = (1..K).filter(|&j| j != L_WRIST).map(|j| m[j]).fold(0.0, f64::max);
    (m[L_WRIST], other)
}

/// The floor: the moved wrist follows by 5 cm or more and by more than three times any other
/// joint. The collapsed models moved it 0.3 mm; the shipped step-3,000 model moves it 105.6 mm
/// with the others at most 13.3 mm (a quarter-height move is about 0.4 m in the image plane).
fn passes((wrist, other): (f64, f64)) -> bool {
    wrist > 0.05 && wrist > 3.0 * other
}

/// The shipped weights with the embedding zeroed: a model that ignores its keypoints.
fn deaf_model(dir: &Path) -> (PathBuf, PathBuf) {
    let dev = candle_core::Device::Cpu;
    let l = Lifter::load(&repo("models/potr3d.safetensors"), None, &dev).unwrap();
    let mut t = l.tensors();
    let z = t["embed.weight"].zeros_like().unwrap();
    t.insert("embed.weight".into(), z);
    let deaf = Lifter::from_tensors(&l.cfg, t, &dev).unwrap();
    let (w, m) = (dir.join("deaf.safetensors"), dir.join("deaf.onnx"));
    deaf.save(&w).unwrap();
    potr3d_export::export_to_file(&deaf, &m, &Default::default()).unwrap();
    (w, m)
}

#[test]
fn the_shipped_model_follows_a_moved_wrist_in_every_engine() {
    let onnx = repo("models/potr3d.onnx");
    let tract = potr3d_runtime::Model::load(&onnx).unwrap();
    let (t_max, n_max) = (tract.info().t_max, tract.info().n_max);
    let batch = walker_batch(t_max, n_max.min(2));
    let frame = t_max / 2;
    let dev = candle_core::Device::Cpu;
    let candle = Lifter::load(&repo("models/potr3d.safetensors"), None, &dev).unwrap();
    let mut ort = OrtModel::load(&onnx, 1);
    let results = [
        ("tract", wrist_check(&mut |b| tract.run(b).unwrap().joints_cam, &batch, frame)),
        ("onnxruntime", wrist_check(&mut |b| ort.run(b).0, &batch, frame)),
        ("candle", wrist_check(&mut |b| candle.infer(b, &dev).unwrap().0, &batch, frame)),
    ];
    for (engine, (w, o)) in results {
        eprintln!("{engine}: a quarter-height wrist move moves the wrist {:.1} mm, other joints at most {:.1} mm", w * 1e3, o * 1e3);
        assert!(passes((w, o)), "{engine}: the shipped model does not follow its wrist ({w:.4} m, others {o:.4} m)");
    }
    // Negative control: the zero-embedding model, in tract and candle.
    let dir = scratch("deaf-sensitivity");
    let (w, m) = deaf_model(&dir);
    let deaf_tract = potr3d_runtime::Model::load(&m).unwrap();
    let deaf_candle = Lifter::load(&w, None, &dev).unwrap();
    let r1 = wrist_check(&mut |b| deaf_tract.run(b).unwrap().joints_cam, &batch, frame);
    let r2 = wrist_check(&mut |b| deaf_candle.infer(b, &dev).unwrap().0, &batch, frame);
    eprintln!("negative control, zero embedding: wrist {:.2} mm (tract), {:.2} mm (candle)", r1.0 * 1e3, r2.0 * 1e3);
    assert!(!passes(r1) && !passes(r2));
    std::fs::remove_dir_all(dir).ok();
}

fn data_dir() -> Option<PathBuf> {
    let d = std::env::var("POTR3D_DATA").map(PathBuf::from).unwrap_or_else(|_| repo("../shared/data"));
    d.join("train").is_dir().then_some(d)
}

/// Runs `potr3d eval` on the val protocol and returns its JSON report.
fn eval(model: &Path, data: &Path, out: &Path) -> serde_json::Value {
    let text = ok(&potr3d(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.join("train").to_str().unwrap(),
        "--protocol",
        "val",
        "--clips",
        "64",
        "--out",
        out.to_str().unwrap(),
    ]));
    eprintln!("{text}");
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

/// Why a report fails the bar: the model must beat each of `baselines` on MPJPE rel and
/// PA-MPJPE and keep its shoulder and hip width ratios inside `widths`; None when it passes.
fn fails_bar(r: &serde_json::Value, baselines: &[&str], widths: std::ops::RangeInclusive<f64>) -> Option<String> {
    let m = |path: &[&str], key: &str| -> f64 { path.iter().fold(r, |v, p| &v[*p])[key].as_f64().unwrap_or(f64::NAN) };
    let mut why = vec![];
    for key in ["mpjpe_rel_mm", "pa_mpjpe_mm"] {
        let model = m(&["all"], key);
        for b in baselines {
            let base = m(&["baselines", b], key);
            if !(model < base) {
                why.push(format!("{key}: model {model:.1} against {b} {base:.1}"));
            }
        }
    }
    for key in ["shoulder_ratio", "hip_ratio"] {
        let ratio = m(&["all"], key);
        if !widths.contains(&ratio) {
            why.push(format!("{key} {ratio:.2} outside {widths:?}"));
        }
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// The floor every shipped model must hold: past all three baselines on the relative measures,
/// and widths far from the collapsed models' (0.17 shoulder, 0.30 hip). The shipped h5 model
/// reads MPJPE rel 67.1, PA-MPJPE 51.8, widths 0.93 / 0.94 on these 64 clips, against the
/// linear lifter's 162.8 / 86.1.
const FLOOR: (&[&str], std::ops::RangeInclusive<f64>) = (&["flat", "mean_pose", "linear"], 0.7..=1.3);
/// The first target of the quality issue: past the linear lifter too, widths within 15 %.
const TARGET: (&[&str], std::ops::RangeInclusive<f64>) = (&["flat", "mean_pose", "linear"], 0.85..=1.15);

fn check_bar(bar: (&[&str], std::ops::RangeInclusive<f64>), name: &str) {
    let Some(data) = data_dir() else {
        eprintln!("SKIPPED: no training data at POTR3D_DATA or ../shared/data (the baselines are fitted on it)");
        return;
    };
    let dir = scratch(name);
    let report = eval(&repo("models/potr3d.onnx"), &data, &dir.join("shipped.json"));
    if let Some(why) = fails_bar(&report, bar.0, bar.1.clone()) {
        panic!("the shipped model fails the bar: {why}");
    }
    // Negative control: a model that ignores its keypoints fails the same bar.
    let (_, deaf) = deaf_model(&dir);
    let deaf_report = eval(&deaf, &data, &dir.join("deaf.json"));
    let why = fails_bar(&deaf_report, bar.0, bar.1);
    eprintln!("negative control, zero embedding: {why:?}");
    assert!(why.is_some());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn the_shipped_model_beats_the_three_baselines() {
    check_bar(FLOOR, "floor");
}

/// Reached by h4's step-7,750 model and by h5 (h4's step-3,000 one missed it: hip 0.84).
#[test]
fn target_the_shipped_model_beats_the_linear_lifter_with_true_widths() {
    check_bar(TARGET, "target");
}

/// `potr3d eval --lens [DRAWN,]SHOWN` with `--clips 16`: the JSON report.
fn eval_lens(model: &Path, data: &Path, lens: &str, out: &Path) -> serde_json::Value {
    let train = data.join("train");
    let args = ["eval", "--model", model.to_str().unwrap(), "--data", train.to_str().unwrap(), "--protocol", "val"];
    ok(&potr3d(&[&args[..], &["--clips", "16", "--lens", lens, "--out", out.to_str().unwrap()]].concat()));
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

#[test]
fn eval_shows_the_same_cameras_through_another_lens() {
    // `potr3d eval --lens 1.54,S` draws every camera at 1.54 x width and shows the model the
    // same rays through S x: the clips, and so the flat skeleton (which reads the 2D with its
    // own camera), stay; the model's input is another one.
    let Some(data) = data_dir() else {
        eprintln!("SKIPPED: no training data at POTR3D_DATA or ../shared/data (the baselines are fitted on it)");
        return;
    };
    let dir = scratch("eval-lens");
    let model = repo("models/potr3d.onnx");
    let given = eval_lens(&model, &data, "1.54,1.54", &dir.join("given.json"));
    let zoomed = eval_lens(&model, &data, "1.54,0.95", &dir.join("zoomed.json"));
    assert_eq!(given["baselines"]["flat"], zoomed["baselines"]["flat"], "the clips changed with the lens shown");
    assert_eq!(given["lens"], serde_json::json!({"drawn": 1.54, "shown": 1.54}));
    // Negative controls: the model's figures move with the lens shown, and the flat skeleton
    // with the lens drawn.
    assert_ne!(given["all"], zoomed["all"], "the lens shown changed nothing");
    let other = eval_lens(&model, &data, "1.2,1.2", &dir.join("other.json"));
    assert_ne!(given["baselines"]["flat"], other["baselines"]["flat"], "the lens drawn changed nothing");
    std::fs::remove_dir_all(dir).ok();
}
