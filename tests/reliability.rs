//! Hostile and broken inputs at the command line and at the model-loading API: every case gets
//! an error that names the file, the place and the problem, a non-zero exit code, no panic, and
//! leaves an existing output untouched. docs/reliability.md lists the cases and these tests.
//!
//! Everything is made here (a tiny random model, `potr3d sample`): nothing needs ../shared.

#[path = "support/bvh.rs"]
mod bvh;

use potr3d_core::contract::{KEY_FORMAT_VERSION, KEY_JOINTS, KEY_JOINT_SET, OPSET};
use potr3d_runtime::Model;
use prost::Message;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;
use tract_onnx::pb;

mod common;
use common::{ok, potr3d};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("potr3d-reliability-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A failed run: exit code `code`, `want` in stderr, no panic.
fn fails(out: &Output, code: i32, want: &str) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(code), "expected exit {code}, got {:?}: {err}", out.status);
    assert!(err.contains(want), "expected {want:?} in: {err}");
    assert!(!err.contains("panicked"), "{err}");
    eprintln!("[exit {code}] {}", err.trim_end());
    err
}

const TINY: &str = r#"{"name":"tiny","joint_set":"body15","t_max":5,"n_max":2,"dim":8,"layers":1,"heads":2,"mlp_ratio":1.0,"dropout":0.1,"drop_path":0.1,"mask_threshold":0.3,"layer_norm_eps":1e-5,"root_depth_prior":4.0,"ipst":true,"sjtt":true}"#;

/// A tiny random model (T_max 5, N_max 2), exported once for all tests, with its weights.
fn model() -> &'static (PathBuf, PathBuf) {
    static M: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    M.get_or_init(|| {
        let dir = scratch("model");
        let (cfg, onnx, weights) = (dir.join("tiny.json"), dir.join("tiny.onnx"), dir.join("tiny.safetensors"));
        std::fs::write(&cfg, TINY).unwrap();
        ok(&potr3d(&["export", "--config", s(&cfg), "--init", "random", "--seed", "4", "--out", s(&onnx), "--save-weights", s(&weights)]));
        (onnx, weights)
    })
}

fn model_bytes() -> Vec<u8> {
    std::fs::read(&model().0).unwrap()
}

/// A valid tracks file (2 people, 8 frames) as JSON text.
fn valid_tracks() -> &'static str {
    static T: OnceLock<String> = OnceLock::new();
    T.get_or_init(|| {
        let p = scratch("valid").join("walkers.json");
        ok(&potr3d(&["sample", "--out", s(&p), "--frames", "8", "--people", "2"]));
        std::fs::read_to_string(&p).unwrap()
    })
}

fn tracks_value() -> serde_json::Value {
    serde_json::from_str(valid_tracks()).unwrap()
}

/// Runs `potr3d lift` on `input` (written to a file named `file_name`) with `extra` flags over an
/// existing output, expects exit code `code` with `want` in the error and the file name in it
/// (exit 1), and checks the existing output was left as it was.
fn lift_refuses(case: &str, file_name: &str, input: &[u8], extra: &[&str], code: i32, want: &str) -> String {
    let dir = scratch(case);
    let (input_path, out) = (dir.join(file_name), dir.join("poses.json"));
    std::fs::write(&input_path, input).unwrap();
    std::fs::write(&out, b"previous result").unwrap();
    let mut args = vec!["lift", s(&input_path), "--model", s(&model().0), "--out", s(&out)];
    args.extend_from_slice(extra);
    let err = fails(&potr3d(&args), code, want);
    if code == 1 {
        assert!(err.contains(file_name) || err.contains("--"), "the error does not name {file_name}: {err}");
    }
    assert_eq!(std::fs::read(&out).unwrap(), b"previous result", "{case}: the existing output was touched");
    let leftovers: Vec<_> =
        std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).collect();
    assert!(leftovers.is_empty(), "{case}: temporary files left: {leftovers:?}");
    std::fs::remove_dir_all(&dir).ok();
    err
}

fn lift_refuses_json(case: &str, v: &serde_json::Value, want: &str) -> String {
    lift_refuses(case, &format!("{case}.json"), &serde_json::to_vec(v).unwrap(), &[], 1, want)
}

// ---------------------------------------------------------------------------------------------
// Negative control: the valid input lifts, and the output is replaced.

#[test]
fn valid_input_lifts_and_replaces_the_output() {
    let dir = scratch("control");
    let (input, out) = (dir.join("ok.json"), dir.join("poses.json"));
    std::fs::write(&input, valid_tracks()).unwrap();
    std::fs::write(&out, b"previous result").unwrap();
    ok(&potr3d(&["lift", s(&input), "--model", s(&model().0), "--out", s(&out)]));
    let poses: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(poses["frames"].as_array().unwrap().len(), 8);
    std::fs::remove_dir_all(&dir).ok();
}

// ---------------------------------------------------------------------------------------------
// tracks2d input

#[test]
fn lift_nan_coordinate() {
    // JSON has no NaN: a writer that prints one makes a file that is not JSON.
    let text = valid_tracks().replacen("\"keypoints\":[[", "\"keypoints\":[[NaN,0,0.5],[", 1);
    assert!(text.contains("NaN"));
    lift_refuses("nan", "nan.json", text.as_bytes(), &[], 1, "nan.json: line 1 column");
}

#[test]
fn lift_infinite_coordinate() {
    let mut v = tracks_value();
    v["frames"][2]["people"][1]["keypoints"][4][0] = serde_json::json!(1e39);
    lift_refuses_json("inf", &v, "frames[2] (frame 2) people[1] (id 2) keypoints[4]: coordinates must be finite, found (inf,");
}

#[test]
fn lift_score_above_one() {
    let mut v = tracks_value();
    v["frames"][0]["people"][0]["keypoints"][3][2] = serde_json::json!(1.5);
    lift_refuses_json("score", &v, "people[0] (id 1) keypoints[3]: score must be in [0, 1], found 1.5");
}

#[test]
fn lift_wrong_keypoint_count() {
    let mut v = tracks_value();
    v["frames"][1]["people"][0]["keypoints"].as_array_mut().unwrap().pop();
    lift_refuses_json("count", &v, "frames[1] (frame 1) people[0] (id 1): 14 keypoints, but layout Body15 has 15");
}

#[test]
fn lift_unknown_layout() {
    let mut v = tracks_value();
    v["layout"] = serde_json::json!("halpe26");
    lift_refuses_json("layout", &v, "unknown variant `halpe26`, expected `body15` or `coco17`");
}

#[test]
fn lift_frames_out_of_order() {
    let mut v = tracks_value();
    v["frames"].as_array_mut().unwrap().swap(3, 4);
    lift_refuses_json("order", &v, "frames[4]: frame 3 comes after frame 4: frames must be in increasing order");
}

#[test]
fn lift_repeated_frame() {
    let mut v = tracks_value();
    v["frames"][5]["frame"] = serde_json::json!(4);
    lift_refuses_json("repeat", &v, "frames[5]: frame 4 appears twice");
}

#[test]
fn lift_repeated_id_in_a_frame() {
    let mut v = tracks_value();
    v["frames"][0]["people"][1]["id"] = serde_json::json!(1);
    lift_refuses_json("dupid", &v, "people[1] (id 1): id 1 appears twice in this frame");
}

#[test]
fn lift_empty_file() {
    lift_refuses("empty", "empty.json", b"", &[], 1, "empty.json: file: the file is empty");
}

#[test]
fn lift_no_frames() {
    let mut v = tracks_value();
    v["frames"] = serde_json::json!([]);
    lift_refuses_json("noframes", &v, "frames: the file has no frames");
}

#[test]
fn lift_zero_persons() {
    let mut v = tracks_value();
    for f in v["frames"].as_array_mut().unwrap() {
        f["people"] = serde_json::json!([]);
    }
    lift_refuses_json("nobody", &v, "frames: no person in any of the 8 frames: nothing to lift");
}

#[test]
fn lift_more_persons_than_n_max() {
    let dir = scratch("crowd-src");
    let p = dir.join("crowd.json");
    ok(&potr3d(&["sample", "--out", s(&p), "--frames", "6", "--people", "3"]));
    let crowd = std::fs::read(&p).unwrap();
    let e = lift_refuses(
        "crowd",
        "crowd.json",
        &crowd,
        &["--too-many", "refuse"],
        1,
        "frames 0 to 4 hold 3 persons (ids [1, 2, 3]); the model takes at most 2",
    );
    assert!(!e.contains("panicked"));
    // Controls: keeping the most confident lifts it, and so does the default (groups).
    let out = dir.join("poses.json");
    ok(&potr3d(&["lift", s(&p), "--model", s(&model().0), "--out", s(&out), "--too-many", "keep-most-confident"]));
    ok(&potr3d(&["lift", s(&p), "--model", s(&model().0), "--out", s(&out)]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lift_too_many_persons_in_a_frame_is_refused_before_allocation() {
    let mut v = tracks_value();
    let person = v["frames"][0]["people"][0].clone();
    let crowd: Vec<serde_json::Value> = (0..600)
        .map(|i| {
            let mut p = person.clone();
            p["id"] = serde_json::json!(i);
            p
        })
        .collect();
    v["frames"][0]["people"] = serde_json::Value::Array(crowd);
    lift_refuses_json("crowd600", &v, "frames[0] (frame 0): 600 persons, more than the 512 this tool accepts in one frame");
}

#[test]
fn lift_zero_image_size() {
    let mut v = tracks_value();
    v["image"]["width"] = serde_json::json!(0);
    lift_refuses_json("width0", &v, "image.width: must be a size in pixels between 1 and 100000, found 0");
}

#[test]
fn lift_absurd_frame_span_is_refused_before_allocation() {
    let mut v = tracks_value();
    v["frames"][7]["frame"] = serde_json::json!(u64::MAX);
    lift_refuses_json("span", &v, "frames: frames 0 to 18446744073709551615 span more than the 1080000 frames");
}

#[test]
fn lift_non_utf8() {
    let mut bytes = valid_tracks().as_bytes().to_vec();
    bytes[40] = 0xff;
    lift_refuses("utf8", "latin.json", &bytes, &[], 1, "latin.json: byte 40: the file is not valid UTF-8 text");
}

#[test]
fn lift_truncated_json() {
    let text = valid_tracks();
    lift_refuses("truncated", "cut.json", &text.as_bytes()[..text.len() / 2], &[], 1, "cut.json: line 1 column");
}

#[test]
fn lift_missing_input() {
    let dir = scratch("missing");
    let out = dir.join("poses.json");
    std::fs::write(&out, b"previous result").unwrap();
    fails(&potr3d(&["lift", s(&dir.join("nope.json")), "--model", s(&model().0), "--out", s(&out)]), 1, "nope.json: file: cannot read");
    assert_eq!(std::fs::read(&out).unwrap(), b"previous result");
}

#[test]
fn lift_bad_focal_flag() {
    lift_refuses(
        "focal",
        "ok.json",
        valid_tracks().as_bytes(),
        &["--focal=-5"],
        1,
        "--focal must be a positive number of pixels, found -5",
    );
}

// ---------------------------------------------------------------------------------------------
// COCO results input

fn coco_sample() -> Vec<u8> {
    static C: OnceLock<Vec<u8>> = OnceLock::new();
    C.get_or_init(|| {
        let p = scratch("coco").join("dets.json");
        ok(&potr3d(&["sample", "--out", s(&p), "--frames", "8", "--people", "2", "--coco"]));
        std::fs::read(&p).unwrap()
    })
    .clone()
}

#[test]
fn coco_control_lifts() {
    let dir = scratch("coco-control");
    let (input, out) = (dir.join("dets.json"), dir.join("poses.json"));
    std::fs::write(&input, coco_sample()).unwrap();
    ok(&potr3d(&["lift", s(&input), "--image-size", "1280x720", "--model", s(&model().0), "--out", s(&out)]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn coco_without_image_size() {
    lift_refuses(
        "coco-size",
        "dets.json",
        &coco_sample(),
        &[],
        1,
        "dets.json: COCO results carry no image size: give --image-size WIDTHxHEIGHT",
    );
}

#[test]
fn coco_zero_image_size_flag() {
    // Refused by the argument parser (exit code 2), before any file is read.
    lift_refuses("coco-size0", "dets.json", &coco_sample(), &["--image-size", "0x0"], 2, "expected WIDTHxHEIGHT in pixels, found \"0x0\"");
}

#[test]
fn lift_bone_lookahead_past_the_evidence() {
    // The bone fit keeps a person's last EVIDENCE_FRAMES (900) frames: a look-ahead that would
    // push a clip's own frames out of them is refused before anything is lifted. Its control,
    // the largest allowed (900 - T_max 5), lifts.
    let extra = ["--bone-fit", "always", "--bone-lookahead", "896"];
    lift_refuses("lookahead", "ok.json", valid_tracks().as_bytes(), &extra, 1, "a bone-fit look-ahead of 896 frames is more than the 895");
    let dir = scratch("lookahead-control");
    let (input, out) = (dir.join("ok.json"), dir.join("poses.json"));
    std::fs::write(&input, valid_tracks()).unwrap();
    ok(&potr3d(&["lift", s(&input), "--model", s(&model().0), "--out", s(&out), "--bone-fit", "always", "--bone-lookahead", "895"]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_lens_must_be_positive_focal_lengths() {
    // Refused by the argument parser (exit code 2), naming the value.
    for bad in ["0,1", "1,2,3", "x", "-1", "inf"] {
        fails(
            &potr3d(&["eval", &format!("--lens={bad}")]),
            2,
            &format!("expected [DRAWN,]SHOWN, positive focal lengths over the image width, found {bad:?}"),
        );
    }
    // Control: a valid lens passes the parser, which then asks for what is missing.
    for good in ["0.95", "1.54,0.95"] {
        let err = fails(&potr3d(&["eval", "--lens", good]), 2, "required");
        assert!(!err.contains("invalid value"), "{good}: {err}");
    }
}

#[test]
fn coco_no_person_detections() {
    let mut v: serde_json::Value = serde_json::from_slice(&coco_sample()).unwrap();
    for d in v.as_array_mut().unwrap() {
        d["category_id"] = serde_json::json!(2);
    }
    lift_refuses(
        "coco-nobody",
        "cats.json",
        &serde_json::to_vec(&v).unwrap(),
        &["--image-size", "1280x720"],
        1,
        "cats.json: no person detections in the file",
    );
}

#[test]
fn coco_frame_span_overflow() {
    let mut v: serde_json::Value = serde_json::from_slice(&coco_sample()).unwrap();
    let a = v.as_array_mut().unwrap();
    a[0]["image_id"] = serde_json::json!(0);
    a[1]["image_id"] = serde_json::json!(u64::MAX);
    lift_refuses(
        "coco-span",
        "span.json",
        &serde_json::to_vec(&v).unwrap(),
        &["--image-size", "1280x720"],
        1,
        "span.json: image_id: frames 0 to 18446744073709551615 span more than",
    );
}

#[test]
fn coco_score_outside_range() {
    let mut v: serde_json::Value = serde_json::from_slice(&coco_sample()).unwrap();
    v[3]["keypoints"][5] = serde_json::json!(-2.0);
    lift_refuses(
        "coco-score",
        "score.json",
        &serde_json::to_vec(&v).unwrap(),
        &["--image-size", "1280x720"],
        1,
        "score.json: [3] keypoint 1: score must be in [0, 1], found -2",
    );
}

#[test]
fn coco_wrong_keypoint_count() {
    let mut v: serde_json::Value = serde_json::from_slice(&coco_sample()).unwrap();
    v[2]["keypoints"].as_array_mut().unwrap().truncate(45);
    lift_refuses(
        "coco-count",
        "count.json",
        &serde_json::to_vec(&v).unwrap(),
        &["--image-size", "1280x720"],
        1,
        "count.json: [2]: keypoints has 45 numbers; COCO-17 needs 51",
    );
}

#[test]
fn coco_extreme_but_finite_coordinates_do_not_panic_the_tracker() {
    // 3e38 is finite; boxes derived from it overflow to infinity inside the tracker.
    let mut v: serde_json::Value = serde_json::from_slice(&coco_sample()).unwrap();
    v[0]["keypoints"][0] = serde_json::json!(3e38);
    v[0]["keypoints"][3] = serde_json::json!(-3e38);
    let dir = scratch("coco-extreme");
    let (input, out) = (dir.join("far.json"), dir.join("poses.json"));
    std::fs::write(&input, serde_json::to_vec(&v).unwrap()).unwrap();
    let o = potr3d(&["lift", s(&input), "--image-size", "1280x720", "--model", s(&model().0), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.status.code() == Some(0) || o.status.code() == Some(1), "{:?}: {err}", o.status);
    std::fs::remove_dir_all(&dir).ok();
}

// ---------------------------------------------------------------------------------------------
// Model files (.onnx), at the library: `Model::from_bytes` / `Model::load`.

fn decode() -> pb::ModelProto {
    pb::ModelProto::decode(model_bytes().as_slice()).unwrap()
}

fn refused_model(proto: &pb::ModelProto) -> String {
    match Model::from_bytes(&proto.encode_to_vec(), "edited.onnx", None) {
        Ok(_) => panic!("the edited model loaded"),
        Err(e) => {
            let e = e.to_string();
            assert!(e.starts_with("edited.onnx: "), "{e}");
            eprintln!("[api] {e}");
            e
        }
    }
}

#[test]
fn model_control_loads_from_bytes() {
    let m = Model::from_bytes(&model_bytes(), "tiny.onnx", None).unwrap();
    assert_eq!((m.info().t_max, m.info().n_max), (5, 2));
    // Re-encoding the decoded proto is also a valid model (the edits below start from it).
    assert!(Model::from_bytes(&decode().encode_to_vec(), "tiny.onnx", None).is_ok());
}

#[test]
fn model_empty_file() {
    let e = Model::from_bytes(b"", "empty.onnx", None).err().unwrap().to_string();
    assert_eq!(e, "empty.onnx: the file is empty");
}

#[test]
fn model_truncated_at_every_tenth() {
    let bytes = model_bytes();
    for i in 1..10 {
        let cut = bytes.len() * i / 10;
        let e = Model::from_bytes(&bytes[..cut], "cut.onnx", None).err().unwrap_or_else(|| panic!("truncated at {cut} loaded")).to_string();
        assert!(e.starts_with("cut.onnx: "), "{e}");
        assert!(e.contains("truncated or corrupted") || e.contains("metadata key"), "cut at {cut}: {e}");
    }
}

#[test]
fn model_corrupted_bytes() {
    // Overwrite a stretch in the middle (initializer data and graph structure) with garbage.
    let mut bytes = model_bytes();
    let mid = bytes.len() / 2;
    for (i, b) in bytes[mid..mid + 64].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) ^ 0xa5;
    }
    let e = Model::from_bytes(&bytes, "garbled.onnx", None).err().expect("garbled model loaded").to_string();
    assert!(e.starts_with("garbled.onnx: "), "{e}");
}

#[test]
fn model_metadata_missing() {
    let mut m = decode();
    m.metadata_props.retain(|p| p.key != KEY_JOINTS);
    assert!(refused_model(&m).contains(&format!("metadata key {KEY_JOINTS} is missing: this is not a potr3d model")));
    let mut m = decode();
    m.metadata_props.clear();
    assert!(refused_model(&m).contains(&format!("metadata key {KEY_FORMAT_VERSION} is missing")));
}

#[test]
fn model_joint_set_disagrees_with_the_input() {
    let mut m = decode();
    m.metadata_props.iter_mut().filter(|p| p.key == KEY_JOINT_SET).for_each(|p| p.value = "coco17".into());
    assert!(refused_model(&m).contains("unknown joint set coco17"));
    let mut m = decode();
    for p in m.metadata_props.iter_mut().filter(|p| p.key == KEY_JOINTS) {
        p.value = p.value.replace("l_knee", "left_knee");
    }
    assert!(refused_model(&m).contains("the joints in the metadata disagree with the body15 joint set"));
}

#[test]
fn model_unknown_op_is_named() {
    let mut m = decode();
    let node = &mut m.graph.as_mut().unwrap().node[3];
    node.op_type = "Conv".into();
    let name = node.name.clone();
    assert!(refused_model(&m).contains(&format!("node {name} uses op Conv which potr3d does not export")));
    let mut m = decode();
    m.graph.as_mut().unwrap().node[0].domain = "com.microsoft".into();
    assert!(refused_model(&m).contains("uses op com.microsoft::"));
}

#[test]
fn model_unsupported_opset() {
    let mut m = decode();
    m.opset_import.iter_mut().for_each(|o| o.version = 11);
    assert!(refused_model(&m).contains(&format!("opset 11; potr3d exports opset {OPSET}")));
}

#[test]
fn model_external_data_path_traversal() {
    for location in ["../secret.bin", "/etc/passwd", "data/../../secret.bin"] {
        let mut m = decode();
        let init = &mut m.graph.as_mut().unwrap().initializer[0];
        init.raw_data.clear();
        init.data_location = Some(pb::tensor_proto::DataLocation::External as i32);
        init.external_data = vec![pb::StringStringEntryProto { key: "location".into(), value: location.into() }];
        // From a file on disk (the folder is known): refused as a traversal, before tract reads.
        let dir = scratch("traversal");
        let path = dir.join("outside.onnx");
        std::fs::write(&path, m.encode_to_vec()).unwrap();
        let e = Model::load(&path).err().expect("traversal loaded").to_string();
        assert!(e.contains(&format!("points its external data at {location:?}, outside the model's folder")), "{e}");
        // From bytes (no folder): any external data is refused.
        assert!(refused_model(&m).contains("keeps its data outside the file"));
    }
}

#[test]
fn model_initializer_shape_disagrees_with_its_data() {
    let mut m = decode();
    let init = m.graph.as_mut().unwrap().initializer.iter_mut().find(|i| i.raw_data.len() > 8).unwrap();
    init.raw_data.truncate(init.raw_data.len() - 4);
    assert!(refused_model(&m).contains("bytes of data (truncated or corrupted?)"));
    // A claimed size far beyond memory is refused before anything is allocated.
    let mut m = decode();
    m.graph.as_mut().unwrap().initializer[0].dims = vec![1 << 40, 1 << 40];
    assert!(refused_model(&m).contains("more than the 268435456 elements this runtime accepts"));
}

#[test]
fn fuzz_crash_model_loading_c46da26d() {
    // Found by fuzz/model_loading in its first minute: a Reduce node whose `axes` attribute is
    // 2684354559 made tract-hir `unwrap` an error and panic while translating. Now refused before
    // tract sees it, naming the node.
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/fuzz/model_loading-crash-c46da26d.onnx")).unwrap();
    let e = Model::from_bytes(&bytes, "crash.onnx", None).err().expect("the crash input loaded").to_string();
    eprintln!("[api] {e}");
    assert!(e.starts_with("crash.onnx: node ") && e.contains("= 2684354559, outside the ranks potr3d exports"), "{e}");
}

#[test]
fn fuzz_timeout_model_loading_7e9c4719() {
    // Found by fuzz/model_loading (a 10 s timeout): a Transpose with perm [0, 0, 3, 2, 4] kept
    // tract allocating for about a minute (2 GB resident) before it failed. Now refused at once.
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/fuzz/model_loading-timeout-7e9c4719.onnx")).unwrap();
    let started = std::time::Instant::now();
    let e = Model::from_bytes(&bytes, "slow.onnx", None).err().expect("the timeout input loaded").to_string();
    eprintln!("[api] {e}");
    assert!(e.contains("node transpose_84_node (Transpose) has attribute perm = [0, 0, 3, 2, 4], not a permutation"), "{e}");
    assert!(started.elapsed().as_secs_f64() < 2.0);
    // A repeated reduction axis is refused the same way.
    let mut m = decode();
    let node = m.graph.as_mut().unwrap().node.iter_mut().find(|n| n.op_type == "ReduceMax").unwrap();
    node.attribute.iter_mut().filter(|a| a.name == "axes").for_each(|a| a.ints = vec![1, 1]);
    assert!(refused_model(&m).contains("axes = [1, 1], with a repeated axis"));
}

#[test]
fn model_axis_beyond_the_tensor_rank_is_an_error_not_a_panic() {
    // An axis inside the range the pre-check allows but beyond the tensor's rank reaches tract;
    // whatever tract does with it (an error, or a panic caught by the runtime) comes back as an
    // error naming the file.
    let (mut tried, mut refused) = (0, 0);
    for op in ["ReduceSum", "ReduceMax", "Softmax", "Concat", "LayerNormalization", "Transpose"] {
        let mut m = decode();
        let Some(node) = m
            .graph
            .as_mut()
            .unwrap()
            .node
            .iter_mut()
            .find(|n| n.op_type == op && n.attribute.iter().any(|a| matches!(a.name.as_str(), "axis" | "axes" | "perm")))
        else {
            continue;
        };
        for a in node.attribute.iter_mut().filter(|a| matches!(a.name.as_str(), "axis" | "axes" | "perm")) {
            if a.ints.is_empty() {
                a.i = 7;
            } else {
                a.ints.iter_mut().for_each(|v| *v = 7);
            }
        }
        match Model::from_bytes(&m.encode_to_vec(), "edited.onnx", None) {
            Err(e) => {
                let e = e.to_string();
                eprintln!("[api] {op}: {e}");
                assert!(e.starts_with("edited.onnx: "), "{e}");
                refused += 1;
            }
            Ok(model) => {
                // tract accepted the axis: running it must still not panic.
                let clip = potr3d_core::clip::DenseClip {
                    t: 2,
                    n: 1,
                    k: 15,
                    ids: vec![1],
                    keypoints: vec![100.0; 2 * 15 * 2],
                    confidence: vec![0.9; 2 * 15],
                };
                let camera = potr3d_core::Intrinsics { fx: 1000.0, fy: 1000.0, cx: 320.0, cy: 240.0 };
                let batch =
                    potr3d_core::batch::InputBatch::from_clip(&clip, &camera, potr3d_core::ImageSize { width: 640.0, height: 480.0 });
                let r = model.run(&batch);
                eprintln!(
                    "[api] {op}: loaded; run gives {}",
                    match &r {
                        Ok(_) => "values".to_string(),
                        Err(e) => e.to_string(),
                    }
                );
            }
        }
        tried += 1;
    }
    assert!(tried >= 3 && refused >= 1, "{tried} ops tried, {refused} refused");
}

#[test]
fn model_errors_at_the_cli() {
    let dir = scratch("model-cli");
    let input = dir.join("ok.json");
    std::fs::write(&input, valid_tracks()).unwrap();
    let out = dir.join("poses.json");
    std::fs::write(&out, b"previous result").unwrap();
    let cut = dir.join("cut.onnx");
    let bytes = model_bytes();
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    fails(
        &potr3d(&["lift", s(&input), "--model", s(&cut), "--out", s(&out)]),
        1,
        "cut.onnx: not a valid ONNX file (truncated or corrupted?)",
    );
    fails(&potr3d(&["describe", s(&cut)]), 1, "cut.onnx: not a valid ONNX file");
    fails(&potr3d(&["lift", s(&input), "--model", s(&dir.join("none.onnx")), "--out", s(&out)]), 1, "none.onnx: model not found");
    let mut m = decode();
    m.graph.as_mut().unwrap().node[1].op_type = "Loop".into();
    let edited = dir.join("loop.onnx");
    std::fs::write(&edited, m.encode_to_vec()).unwrap();
    fails(&potr3d(&["describe", s(&edited)]), 1, "uses op Loop which potr3d does not export");
    assert_eq!(std::fs::read(&out).unwrap(), b"previous result");
    std::fs::remove_dir_all(&dir).ok();
}

// ---------------------------------------------------------------------------------------------
// Weights and checkpoints (safetensors)

#[test]
fn safetensors_truncated_and_corrupted_are_refused() {
    let dir = scratch("weights");
    let weights = std::fs::read(&model().1).unwrap();
    let out = dir.join("m.onnx");
    std::fs::write(&out, b"previous model").unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &weights[..weights.len() * 2 / 3]).unwrap();
    fails(&potr3d(&["export", "--weights", s(&cut), "--out", s(&out)]), 1, "cut.safetensors: not a safetensors file");
    // A header that claims more bytes than the file has.
    let mut big = weights.clone();
    big[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    let bad = dir.join("header.safetensors");
    std::fs::write(&bad, &big).unwrap();
    fails(&potr3d(&["export", "--weights", s(&bad), "--out", s(&out)]), 1, "header.safetensors: not a safetensors file");
    // Garbage inside the JSON header.
    let mut garbled = weights.clone();
    garbled[12..20].copy_from_slice(b"\xff\xfe{{}}\x00\x01");
    let g = dir.join("garbled.safetensors");
    std::fs::write(&g, &garbled).unwrap();
    fails(&potr3d(&["export", "--weights", s(&g), "--out", s(&out)]), 1, "garbled.safetensors: not a safetensors file");
    // Empty.
    let e = dir.join("empty.safetensors");
    std::fs::write(&e, b"").unwrap();
    fails(&potr3d(&["export", "--weights", s(&e), "--out", s(&out)]), 1, "empty.safetensors: not a safetensors file");
    assert_eq!(std::fs::read(&out).unwrap(), b"previous model");
    // Control: the intact weights export.
    ok(&potr3d(&["export", "--weights", s(&model().1), "--out", s(&out)]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_config_files_are_refused() {
    let dir = scratch("configs");
    let out = dir.join("m.onnx");
    let cfg = dir.join("bad.json");
    std::fs::write(&cfg, b"{\"name\": \"x\", \"dim\": ").unwrap();
    let e = fails(&potr3d(&["export", "--config", s(&cfg), "--init", "random", "--out", s(&out)]), 1, "bad.json");
    assert!(e.contains("EOF"), "{e}");
    std::fs::write(&cfg, TINY.replace("\"heads\":2", "\"heads\":3")).unwrap();
    fails(&potr3d(&["export", "--config", s(&cfg), "--init", "random", "--out", s(&out)]), 1, "heads");
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}

// ---------------------------------------------------------------------------------------------
// Motion capture (BVH) folders at the CLI (the reader's own cases are in mocap/src/bvh/)

fn augment_refuses(case: &str, files: &[(&str, &[u8])], want: &str) {
    let dir = scratch(case);
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    for (name, bytes) in files {
        std::fs::write(data.join(name), bytes).unwrap();
    }
    let preview = dir.join("preview.png");
    std::fs::write(&preview, b"previous preview").unwrap();
    fails(&potr3d(&["augment", "--data", s(&data), "--count", "1", "--preview", s(&preview)]), 1, want);
    assert_eq!(std::fs::read(&preview).unwrap(), b"previous preview");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bvh_control_augments() {
    let dir = scratch("bvh-control");
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    for i in 0..2 {
        std::fs::write(data.join(format!("w{i}.bvh")), bvh::bvh_text(i)).unwrap();
    }
    ok(&potr3d(&["augment", "--data", s(&data), "--count", "1", "--preview", s(&dir.join("p.png"))]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bvh_truncated_file_names_file_and_line() {
    let text = bvh::bvh_text(1);
    let cut = &text.as_bytes()[..text.len() - 300];
    augment_refuses("bvh-cut", &[("a.bvh", bvh::bvh_text(0).as_bytes()), ("cut.bvh", cut)], "cut.bvh:");
}

#[test]
fn bvh_nan_value_names_file_and_line() {
    let text = bvh::bvh_text(1).replacen("17.000", "nan", 3);
    augment_refuses("bvh-nan", &[("nan.bvh", text.as_bytes())], "bad number `nan`");
}

#[test]
fn bvh_unknown_rig_is_refused() {
    let text = bvh::bvh_text(1).replace("LeftUpLeg", "Thigh_L");
    augment_refuses("bvh-rig", &[("rig.bvh", text.as_bytes())], "rig.bvh");
}

#[test]
fn bvh_empty_and_binary_files_are_refused() {
    augment_refuses("bvh-empty", &[("empty.bvh", b"")], "empty.bvh");
    augment_refuses("bvh-binary", &[("bin.bvh", &[0u8, 159, 146, 150, 0xff, 0xfe, 7, 8])], "bin.bvh");
}

#[test]
fn bvh_folder_without_motion_is_refused() {
    augment_refuses("bvh-none", &[("notes.txt", b"no motion here")], "no .bvh files found");
}
