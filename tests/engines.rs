//! The engines behind one trait (`potr3d lift --engine tract|ort|candle`) and the clip
//! workers (`--threads`), through the CLI on the shipped model:
//! - the three engines lift the demo sample to within 1 mm of each other on every joint,
//!   person and frame (negative control: the ort engine on a copy of the model whose joint
//!   bias moved by 5 mm is caught);
//! - the thread count never changes the output, not by a bit, also for a crowd lifted in
//!   groups (negative control: another overlap changes it);
//! - the ort engine without onnxruntime's library, and the candle engine without weights, fail
//!   with errors that say what is missing.

mod common;
use common::{ok, potr3d, scratch};

use potr3d_core::formats::Poses3dFile;
use prost::Message;
use std::path::{Path, PathBuf};
use tract_onnx::pb;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn p(x: &Path) -> &str {
    x.to_str().unwrap()
}

/// Lifts `input` with `model` and the extra arguments; returns the poses and the file's bytes.
fn lift(input: &Path, model: &Path, out: &Path, extra: &[&str]) -> (Poses3dFile, Vec<u8>) {
    let mut args = vec!["lift", p(input), "--model", p(model), "--out", p(out)];
    args.extend_from_slice(extra);
    ok(&potr3d(&args));
    let bytes = std::fs::read(out).unwrap();
    (serde_json::from_slice(&bytes).unwrap(), bytes)
}

/// The largest coordinate difference (m) between two lifts of one input; panics when they do
/// not hold the same frames and persons.
fn max_diff(a: &Poses3dFile, b: &Poses3dFile) -> f32 {
    assert_eq!(a.frames.len(), b.frames.len());
    let mut worst = 0f32;
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        assert_eq!(fa.frame, fb.frame);
        assert_eq!(fa.people.iter().map(|q| q.id).collect::<Vec<_>>(), fb.people.iter().map(|q| q.id).collect::<Vec<_>>());
        for (pa, pb) in fa.people.iter().zip(&fb.people) {
            for (ja, jb) in pa.joints.iter().zip(&pb.joints) {
                for c in 0..3 {
                    worst = worst.max((ja[c] - jb[c]).abs());
                }
            }
        }
    }
    worst
}

#[test]
fn the_three_engines_agree_within_a_millimetre() {
    let dir = scratch("engines-agree");
    let input = root().join("examples/demo.tracks2d.json");
    let model = root().join("models/potr3d.onnx");
    let (tract, _) = lift(&input, &model, &dir.join("tract.json"), &["--engine", "tract", "--threads", "1"]);
    let (ort, _) = lift(&input, &model, &dir.join("ort.json"), &["--engine", "ort", "--threads", "2"]);
    let (candle, _) = lift(&input, &model, &dir.join("candle.json"), &["--engine", "candle"]);
    let people: usize = tract.frames.iter().map(|f| f.people.len()).sum();
    assert_eq!(people, 450, "the demo's 150 frames x 3 persons");
    for (name, other) in [("ort", &ort), ("candle", &candle)] {
        let d = max_diff(&tract, other);
        println!("tract against {name}: largest difference {d:.2e} m over {people} person-frames");
        assert!(d < 1e-3, "{name} differs from tract by {d} m");
    }
    // The output says which model made it, whatever the engine.
    assert_eq!(tract.model.sha256, ort.model.sha256);

    // Negative control: the same comparison catches a model whose joint bias moved by 5 mm.
    let mut proto = pb::ModelProto::decode(std::fs::read(&model).unwrap().as_slice()).unwrap();
    let bias = proto.graph.as_mut().unwrap().initializer.iter_mut().find(|i| i.name == "joint_bias").expect("joint_bias");
    let mut values: Vec<f32> = bias.raw_data.chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    // Joint 1's x (joint 0, the root, is decoded in screen units).
    values[3] += 0.005;
    bias.raw_data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let moved = dir.join("moved.onnx");
    std::fs::write(&moved, proto.encode_to_vec()).unwrap();
    let (ort_moved, _) = lift(&input, &moved, &dir.join("ort-moved.json"), &["--engine", "ort"]);
    let d = max_diff(&tract, &ort_moved);
    assert!(d >= 4e-3, "a 5 mm change went unseen: {d} m");
}

#[test]
fn the_thread_count_never_changes_the_output() {
    let dir = scratch("engines-threads");
    let model = root().join("models/potr3d.onnx");
    let crowd = dir.join("crowd.json");
    ok(&potr3d(&["sample", "--out", p(&crowd), "--frames", "100", "--people", "8", "--seed", "3"]));
    for input in [root().join("examples/demo.tracks2d.json"), crowd] {
        let (_, one) = lift(&input, &model, &dir.join("one.json"), &["--threads", "1"]);
        for t in ["2", "3", "8"] {
            let (_, many) = lift(&input, &model, &dir.join("many.json"), &["--threads", t]);
            assert!(one == many, "{}: --threads {t} changed the output", input.display());
        }
        // The bone fit runs in clip order whatever the thread count (each clip sees the
        // evidence of the clips up to 150 frames after it, and goes through a second pass).
        let (_, fit_one) = lift(&input, &model, &dir.join("fit-one.json"), &["--threads", "1", "--bone-fit", "always"]);
        let (_, fit_many) = lift(&input, &model, &dir.join("fit-many.json"), &["--threads", "3", "--bone-fit", "always"]);
        assert!(fit_one == fit_many, "{}: --threads 3 changed the fitted output", input.display());
        assert!(fit_one != one, "{}: the bone fit changed nothing", input.display());
        // So do one pass (the default is two) and a shorter look-ahead (clips wait for the
        // evidence after them).
        let one_pass = ["--bone-fit", "always", "--bone-passes", "one", "--bone-lookahead", "40"];
        let (_, single) = lift(&input, &model, &dir.join("single-one.json"), &[&["--threads", "1"][..], &one_pass].concat());
        let (_, single_many) = lift(&input, &model, &dir.join("single-many.json"), &[&["--threads", "3"][..], &one_pass].concat());
        assert!(single == single_many, "{}: --threads 3 changed the one-pass output", input.display());
        assert!(single != fit_one, "{}: one pass and a look-ahead of 40 changed nothing", input.display());
        // Negative control: the comparison sees a change (another overlap).
        let (_, other) = lift(&input, &model, &dir.join("other.json"), &["--threads", "3", "--overlap", "3"]);
        assert!(one != other);
    }
}

#[test]
fn a_missing_engine_says_what_is_missing() {
    let dir = scratch("engines-missing");
    let input = root().join("examples/demo.tracks2d.json");
    let model = root().join("models/potr3d.onnx");
    let out = dir.join("poses.json");
    let run = |engine: &str, env: Option<&str>, extra: &[&str]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_potr3d"));
        c.args(["lift", p(&input), "--model", p(&model), "--out", p(&out), "--engine", engine]).args(extra);
        if let Some(v) = env {
            c.env("ORT_DYLIB_PATH", v);
        }
        c.output().unwrap()
    };
    let bad = run("ort", Some("/nonexistent/libonnxruntime.so"), &[]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(err.contains("ORT_DYLIB_PATH is /nonexistent/libonnxruntime.so, which is not a file"), "{err}");
    assert!(!out.exists(), "nothing is written when the engine cannot start");
    let bad = run("candle", None, &["--weights", "/nonexistent.safetensors"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(err.contains("--engine candle with the weights /nonexistent.safetensors") && err.contains("cannot read weights"), "{err}");
    let bad = run("tract", None, &["--weights", "/nonexistent.safetensors"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--weights is for --engine candle"));
    // Negative control: with the library the test set-up installed, the same command succeeds.
    let good = run("ort", None, &[]);
    assert!(good.status.success(), "{}", String::from_utf8_lossy(&good.stderr));
    assert!(out.exists());
}
