//! Files written by real 2D pose estimators, lifted as they come: the committed fixtures cut
//! from them (`tests/data/`, licences beside them) always, the whole files of
//! `../shared/data/real-inputs/` when they are there (skipped, and said so, when not).

mod common;
use common::{ok, potr3d, scratch};
use std::path::{Path, PathBuf};

const ALPHAPOSE_FIXTURE: &str = "tests/data/alphapose-halpe26/alphapose-results.json";
const ALPHAPOSE_REAL: &str = "../shared/data/real-inputs/alphapose-halpe26-motionbert-boxing/alphapose-results.json";

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Lifts an AlphaPose file (854 x 480 video) and returns (output text, frames, person-frames).
fn lift_alphapose(input: &Path, name: &str) -> (String, usize, usize) {
    let out = scratch(name).join("poses.json");
    let text = ok(&potr3d(&[
        "lift",
        input.to_str().unwrap(),
        "--model",
        repo("models/potr3d.onnx").to_str().unwrap(),
        "--image-size",
        "854x480",
        "--focal",
        "600",
        "--out",
        out.to_str().unwrap(),
    ]));
    let poses: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let frames = poses["frames"].as_array().unwrap();
    let people = frames.iter().map(|f| f["people"].as_array().unwrap().len()).sum();
    (text, frames.len(), people)
}

#[test]
fn alphapose_halpe26_fixture_lifts_with_its_scores_clamped() {
    let (text, frames, people) = lift_alphapose(&repo(ALPHAPOSE_FIXTURE), "alphapose-fixture");
    assert!(text.contains("AlphaPose results: 45 person detections with track ids, 1 tracks"), "{text}");
    // The fixture's 45 detections hold 16 body keypoint scores above 1 (up to 1.13).
    assert!(text.contains("warning: 16 keypoint scores above 1 were read as 1"), "{text}");
    assert_eq!((frames, people), (45, 45));
}

#[test]
fn alphapose_with_a_negative_score_is_refused_naming_the_place() {
    // Negative control: clamping is for scores above 1 only; the fixture with one score made
    // negative is refused, naming the file, the detection and the keypoint.
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(repo(ALPHAPOSE_FIXTURE)).unwrap()).unwrap();
    v[3]["keypoints"][5] = serde_json::json!(-0.5);
    let bad = scratch("alphapose-negative").join("bad.json");
    std::fs::write(&bad, serde_json::to_vec(&v).unwrap()).unwrap();
    let out =
        potr3d(&["lift", bad.to_str().unwrap(), "--image-size", "854x480", "--out", bad.with_extension("out.json").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("bad.json: [3] keypoint 1: score must be in [0, 1], found -0.5"), "{err}");
    assert!(!bad.with_extension("out.json").exists(), "nothing is written on a refused input");
}

#[test]
fn alphapose_real_file_lifts_every_frame() {
    let real = repo(ALPHAPOSE_REAL);
    if !real.exists() {
        eprintln!("SKIPPED: {} is not there (it is in ../shared, outside the repository)", real.display());
        return;
    }
    let (text, frames, people) = lift_alphapose(&real, "alphapose-real");
    assert!(text.contains("AlphaPose results: 301 person detections with track ids, 1 tracks"), "{text}");
    assert!(text.contains("keypoint scores above 1 were read as 1"), "{text}");
    assert_eq!((frames, people), (301, 301));
}
