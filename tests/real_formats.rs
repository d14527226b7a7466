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

/// Whether the real file `real` (in ../shared, outside the repository) is absent; says so.
fn skipped(real: &Path) -> bool {
    let absent = !real.exists();
    if absent {
        eprintln!("SKIPPED: {} is not there (it is in ../shared, outside the repository)", real.display());
    }
    absent
}

#[test]
fn alphapose_real_file_lifts_every_frame() {
    let real = repo(ALPHAPOSE_REAL);
    if skipped(&real) {
        return;
    }
    let (text, frames, people) = lift_alphapose(&real, "alphapose-real");
    assert!(text.contains("AlphaPose results: 301 person detections with track ids, 1 tracks"), "{text}");
    assert!(text.contains("keypoint scores above 1 were read as 1"), "{text}");
    assert_eq!((frames, people), (301, 301));
}

/// Lifts the AlphaPose fixture with `camera_flags` and returns (output text, the camera the
/// output file records).
fn lift_with_camera(camera_flags: &[&str], name: &str) -> (String, serde_json::Value) {
    let out = scratch(name).join("poses.json");
    let mut args: Vec<String> =
        vec!["lift".into(), repo(ALPHAPOSE_FIXTURE).to_str().unwrap().into(), "--image-size".into(), "854x480".into()];
    args.extend(camera_flags.iter().map(|s| s.to_string()));
    args.extend(["--out".into(), out.to_str().unwrap().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let text = ok(&potr3d(&args));
    let poses: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    (text, poses["camera"].clone())
}

#[test]
fn a_calibrated_camera_or_a_field_of_view_can_be_given_and_is_reported() {
    let (text, cam) = lift_with_camera(&["--camera", "610,620,420,250"], "camera-flag");
    assert!(text.contains("camera: fx 610.0, fy 620.0, cx 420.0, cy 250.0 px (from --camera)"), "{text}");
    assert_eq!(
        (cam["fx"].as_f64(), cam["fy"].as_f64(), cam["cx"].as_f64(), cam["cy"].as_f64()),
        (Some(610.0), Some(620.0), Some(420.0), Some(250.0))
    );
    // 90 degrees across 854 px: f = 427 / tan(45 deg) = 427 px, principal point at the centre.
    let (text, cam) = lift_with_camera(&["--fov", "90"], "fov-flag");
    assert!(text.contains("camera: fx 427.0, fy 427.0, cx 427.0, cy 240.0 px (from --fov)"), "{text}");
    assert!((cam["fx"].as_f64().unwrap() - 427.0).abs() < 1e-3, "{cam}");
    let (text, _) = lift_with_camera(&[], "no-camera-flag");
    assert!(text.contains("note: the input has no camera; assumed focal 1500 px") && text.contains("camera: fx 1500.0"), "{text}");
    // Negative controls: two camera flags at once, and a field of view of 0, are refused.
    let both = potr3d(&["lift", "x.json", "--fov", "60", "--focal", "900", "--out", "y.json"]);
    assert_eq!(both.status.code(), Some(2), "{}", String::from_utf8_lossy(&both.stderr));
    let zero = potr3d(&["lift", repo(ALPHAPOSE_FIXTURE).to_str().unwrap(), "--image-size", "854x480", "--fov", "0", "--out", "y.json"]);
    assert_eq!(zero.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--fov must be a horizontal field of view in degrees"), "{zero:?}");
}

const OPENPOSE_FIXTURE: &str = "tests/data/openpose-body25b/cam01_json";
const OPENPOSE_REAL: &str = "../shared/data/real-inputs/openpose-body25b-pose2sim-static/cam01_json";

/// Lifts an OpenPose folder (1088 x 1920 video) with `extra` flags; returns (text, poses).
fn lift_openpose(dir: &Path, extra: &[&str], name: &str) -> (String, serde_json::Value) {
    let out = scratch(name).join("poses.json");
    let mut args = vec!["lift", dir.to_str().unwrap(), "--image-size", "1088x1920", "--out", out.to_str().unwrap()];
    args.extend(extra);
    let text = ok(&potr3d(&args));
    (text, serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap())
}

#[test]
fn openpose_body25b_folder_is_read_with_its_layout_told_from_the_content() {
    let (text, poses) = lift_openpose(&repo(OPENPOSE_FIXTURE), &[], "openpose-fixture");
    assert!(text.contains("OpenPose folder: 6 files, layout BODY_25B (told from the content"), "{text}");
    assert!(text.contains("person-frames: 6 in the input (with a keypoint above the threshold), 6 lifted"), "{text}");
    let frames: Vec<u64> = poses["frames"].as_array().unwrap().iter().map(|f| f["frame"].as_u64().unwrap()).collect();
    assert_eq!(frames, [0, 1, 2, 3, 4, 5], "frame numbers from the file names");
    // Negative control: forced to BODY_25, the same files are read as other points, and the
    // lift differs.
    let (text, forced) = lift_openpose(&repo(OPENPOSE_FIXTURE), &["--format", "openpose-body25"], "openpose-forced");
    assert!(text.contains("layout BODY_25 (given)"), "{text}");
    assert_ne!(poses["frames"], forced["frames"]);
    // A file is not a folder: the OpenPose format on a file is refused with a clear error.
    let out = potr3d(&["lift", repo(ALPHAPOSE_FIXTURE).to_str().unwrap(), "--format", "openpose-body25b", "--out", "x.json"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("OpenPose writes a folder of JSON files"), "{out:?}");
}

#[test]
fn openpose_person_seen_from_behind_is_tracked_and_lifted() {
    // The Pose2Sim balancing trial's cam04 sees the participant from behind: the face points are
    // missing, and when the person score was the mean over all 17 points (0.49 to 0.55) no track
    // ever started (0.6): "no person in any of the 100 frames".
    let (text, poses) =
        lift_openpose(&repo("tests/data/pose2sim-balancing/cam04_json"), &["--format", "openpose-body25b"], "openpose-behind");
    assert!(text.contains("OpenPose folder: 100 files, layout BODY_25B (given)"), "{text}");
    let lifted = poses["frames"].as_array().unwrap().iter().filter(|f| !f["people"].as_array().unwrap().is_empty()).count();
    assert!(lifted >= 95, "{lifted} of 100 frames lifted\n{text}");
}

#[test]
fn openpose_persons_with_no_keypoints_are_skipped_and_both_participants_lifted() {
    // The Pose2Sim two-participant trial's cam01 holds persons written with an empty
    // pose_keypoints_2d (frame 1 first). The reader refused the whole folder ("has 0 numbers"),
    // and telling the layout from the content then indexed the empty person.
    let dir = repo("tests/data/pose2sim-participants/cam01_json");
    let empty = std::fs::read_to_string(dir.join("cam01.0001.json")).unwrap();
    assert!(empty.contains("\"pose_keypoints_2d\": []"), "the fixture no longer holds an empty person");
    // The layout told from the content: that path panicked on the empty person once fixed above.
    let (text, poses) = lift_openpose(&dir, &[], "openpose-empty-person");
    assert!(text.contains("layout BODY_25B (told from the content"), "{text}");
    let frames = poses["frames"].as_array().unwrap();
    let two = frames.iter().filter(|f| f["people"].as_array().unwrap().len() >= 2).count();
    assert!(two >= 90, "{two} of {} frames with both participants\n{text}", frames.len());
}

#[test]
fn a_detectors_hips_and_shoulders_are_moved_to_the_rigs_joints_unless_kept() {
    // The reader maps COCO-17 hips and shoulders to the motion capture's joints
    // (core::skeleton::DETECTOR_TO_RIG: hips 0.586 x as far from the mid-hip); the flag keeps them.
    let dir = repo("tests/data/pose2sim-balancing/cam02_json");
    let tracks = |extra: &[&str], name: &str| {
        let t = scratch(name).join("tracks.json");
        let mut flags = vec!["--format", "openpose-body25b", "--tracks-out", t.to_str().unwrap()];
        flags.extend(extra);
        let (_, poses) = lift_openpose(&dir, &flags, name);
        (serde_json::from_slice::<serde_json::Value>(&std::fs::read(&t).unwrap()).unwrap(), poses)
    };
    let (mapped, mapped_poses) = tracks(&[], "detector-joints-mapped");
    let (kept, kept_poses) = tracks(&["--keep-detector-joints"], "detector-joints-kept");
    let kp = |t: &serde_json::Value, f: usize, j: usize| {
        let k = &t["frames"][f]["people"][0]["keypoints"][j];
        [k[0].as_f64().unwrap(), k[1].as_f64().unwrap()]
    };
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let mut checked = 0;
    for f in 0..mapped["frames"].as_array().unwrap().len() {
        if mapped["frames"][f]["people"].as_array().unwrap().is_empty() {
            continue;
        }
        let ratio = dist(kp(&mapped, f, 1), kp(&mapped, f, 4)) / dist(kp(&kept, f, 1), kp(&kept, f, 4));
        assert!((ratio - 0.586).abs() < 1e-3, "frame {f}: hip width ratio {ratio}");
        // The pelvis, the knees and the ankles as detected; the shoulders lower.
        for j in [0, 2, 3, 5, 6] {
            assert!(dist(kp(&mapped, f, j), kp(&kept, f, j)) < 1e-3, "frame {f} joint {j}");
        }
        assert!(kp(&mapped, f, 9)[1] > kp(&kept, f, 9)[1] + 1.0, "frame {f}: the left shoulder did not move down");
        checked += 1;
    }
    assert!(checked >= 90, "{checked} frames checked");
    assert_ne!(mapped_poses["frames"], kept_poses["frames"], "the map changed nothing in 3D");
}

#[test]
fn the_bone_fit_gives_the_3d_the_detectors_hip_width_unless_turned_off() {
    // With the bone fit (the default, core::bones) each bone takes the length the 2D shows, read
    // on the detector's own joints (the reader's map undone), so the 3D hips come out about as
    // far apart as the detector put them; --bone-fit off keeps the lifter's rig-width hips.
    let dir = repo("tests/data/pose2sim-balancing/cam02_json");
    let cam = ["--format", "openpose-body25b", "--camera", "1673.730,1673.797,534.495,963.226"];
    let (_, fitted) = lift_openpose(&dir, &cam, "bone-fit-on");
    let (_, own) = lift_openpose(&dir, &[&cam[..], &["--bone-fit", "off"]].concat(), "bone-fit-off");
    let joint = |p: &serde_json::Value, f: usize, j: usize| -> [f64; 3] {
        let v = &p["frames"][f]["people"][0]["joints"][j];
        [v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap()]
    };
    let dist = |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    let mut ratios = vec![];
    for f in 0..fitted["frames"].as_array().unwrap().len() {
        if fitted["frames"][f]["people"].as_array().unwrap().is_empty() {
            continue;
        }
        // The root is the lifter's either way.
        assert!(dist(joint(&fitted, f, 0), joint(&own, f, 0)) < 1e-5, "frame {f}: the fit moved the root");
        ratios.push(dist(joint(&fitted, f, 1), joint(&fitted, f, 4)) / dist(joint(&own, f, 1), joint(&own, f, 4)));
    }
    assert!(ratios.len() >= 90, "{} frames", ratios.len());
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    // The detector's hips are 1.7 x the rigs' apart (DETECTOR_TO_RIG); the lifter's output
    // without the fit is the control, at a ratio of 1 by construction.
    assert!(median > 1.4 && median < 2.5, "hip width with the fit over without: median {median}");
}

#[test]
fn a_coco17_tracks2d_file_gets_the_bone_fit_and_a_body15_one_does_not() {
    // The bone fit's default (`--bone-fit detector`) fits where the reader mapped a detector's
    // joints: a coco17 tracks2d file (here the Pose2Sim camera 2 detections: BODY_25B's first 17
    // points are COCO-17's, each person numbered by its place in the file) is fitted; the body15
    // tracks it becomes (`--tracks-out`) are not, unless `--bone-fit always`.
    let dir = repo("tests/data/pose2sim-balancing/cam02_json");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let frames: Vec<serde_json::Value> = files
        .iter()
        .enumerate()
        .map(|(f, path)| {
            let op: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
            let people: Vec<serde_json::Value> = op["people"]
                .as_array()
                .unwrap()
                .iter()
                .enumerate()
                .map(|(id, p)| {
                    let k: Vec<f64> = p["pose_keypoints_2d"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
                    serde_json::json!({"id": id, "keypoints": k[..51].chunks(3).collect::<Vec<_>>()})
                })
                .collect();
            serde_json::json!({"frame": f, "people": people})
        })
        .collect();
    let d = scratch("bone-fit-layouts");
    let coco = d.join("coco17.tracks2d.json");
    let file = serde_json::json!({"format": "potr3d.tracks2d.v1", "image": {"width": 1088.0, "height": 1920.0},
        "camera": {"fx": 1673.73, "fy": 1673.797, "cx": 534.495, "cy": 963.226}, "layout": "coco17", "frames": frames});
    std::fs::write(&coco, serde_json::to_vec(&file).unwrap()).unwrap();
    let lift = |input: &Path, name: &str, extra: &[&str]| -> serde_json::Value {
        let out = d.join(format!("{name}.json"));
        let mut args = vec!["lift", input.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend(extra);
        ok(&potr3d(&args));
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(&out).unwrap()).unwrap()["frames"].clone()
    };
    let body15 = d.join("body15.tracks2d.json");
    let fitted = lift(&coco, "coco-default", &["--tracks-out", body15.to_str().unwrap()]);
    assert_ne!(fitted, lift(&coco, "coco-off", &["--bone-fit", "off"]), "a coco17 file was not fitted by default");
    let plain = lift(&body15, "body15-default", &[]);
    assert_eq!(plain, lift(&body15, "body15-off", &["--bone-fit", "off"]), "a body15 file was fitted by default");
    assert_ne!(plain, lift(&body15, "body15-always", &["--bone-fit", "always"]), "--bone-fit always did not fit a body15 file");
}

#[test]
fn a_long_lens_is_shown_to_the_model_as_the_same_rays_through_the_middle_of_its_training_range() {
    // The shipped model was trained on focal lengths of 0.6 to 1.3 x the width (its metadata).
    // The demo's 2D seen through a 2.0 x width lens is lifted as the same rays through a 0.95 x
    // width one: the same as lifting, as given, that view's 2D (zoomed about the principal
    // point) with that camera. Its control: the long lens as given lifts differently.
    let d = scratch("lens");
    let demo: serde_json::Value = serde_json::from_slice(&std::fs::read(repo("examples/demo.tracks2d.json")).unwrap()).unwrap();
    let (w, h) = (demo["image"]["width"].as_f64().unwrap(), demo["image"]["height"].as_f64().unwrap());
    let (cx, cy) = (w / 2.0, h / 2.0);
    let (long, trained) = (2.0 * w, 0.95 * w);
    let mut zoomed = demo.clone();
    let s = trained / long;
    for f in zoomed["frames"].as_array_mut().unwrap() {
        for p in f["people"].as_array_mut().unwrap() {
            for k in p["keypoints"].as_array_mut().unwrap() {
                let (x, y) = (k[0].as_f64().unwrap(), k[1].as_f64().unwrap());
                (k[0], k[1]) = ((cx + s * (x - cx)).into(), (cy + s * (y - cy)).into());
            }
        }
    }
    let zoomed_path = d.join("zoomed.tracks2d.json");
    std::fs::write(&zoomed_path, serde_json::to_vec(&zoomed).unwrap()).unwrap();
    let lift = |input: &Path, name: &str, f: f64, extra: &[&str]| -> Vec<f64> {
        let out = d.join(format!("{name}.json"));
        let camera = format!("{f},{f},{cx},{cy}");
        let mut args = vec!["lift", input.to_str().unwrap(), "--camera", &camera, "--out", out.to_str().unwrap()];
        args.extend(extra);
        ok(&potr3d(&args));
        let poses: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let mut v = vec![];
        for f in poses["frames"].as_array().unwrap() {
            for p in f["people"].as_array().unwrap() {
                v.extend(p["joints"].as_array().unwrap().iter().flat_map(|j| j.as_array().unwrap().iter().map(|c| c.as_f64().unwrap())));
            }
        }
        v
    };
    let demo_path = repo("examples/demo.tracks2d.json");
    let clamped = lift(&demo_path, "long-lens", long, &[]);
    let through_trained = lift(&zoomed_path, "trained-lens", trained, &["--lens", "as-given"]);
    let as_given = lift(&demo_path, "long-lens-as-given", long, &["--lens", "as-given"]);
    let max_diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert_eq!(clamped.len(), through_trained.len());
    assert!(max_diff(&clamped, &through_trained) < 1e-4, "{} m", max_diff(&clamped, &through_trained));
    assert!(max_diff(&clamped, &as_given) > 1e-3, "the lens changed nothing: {} m", max_diff(&clamped, &as_given));
}

#[test]
fn openpose_real_folder_lifts_every_frame() {
    let real = repo(OPENPOSE_REAL);
    if skipped(&real) {
        return;
    }
    let (text, poses) = lift_openpose(&real, &[], "openpose-real");
    assert!(text.contains("OpenPose folder: 12 files, layout BODY_25B"), "{text}");
    assert_eq!(poses["frames"].as_array().unwrap().len(), 12);
}

#[test]
fn mmpose_predictions_of_the_same_detections_lift_to_the_same_poses() {
    // No MMPose file is in ../shared: the AlphaPose fixture's detections are written as MMPose
    // predictions (frame_id, instances, keypoints [[x, y]], keypoint_scores, bbox x1 y1 x2 y2,
    // track_id) and must lift exactly as the AlphaPose file does.
    let ap: serde_json::Value = serde_json::from_slice(&std::fs::read(repo(ALPHAPOSE_FIXTURE)).unwrap()).unwrap();
    let frames: Vec<serde_json::Value> = ap
        .as_array()
        .unwrap()
        .iter()
        .map(|d| {
            let k: Vec<f64> = d["keypoints"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let b: Vec<f64> = d["box"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let frame: u64 = d["image_id"].as_str().unwrap().trim_end_matches(".jpg").parse().unwrap();
            serde_json::json!({"frame_id": frame, "instances": [{
                "keypoints": k.chunks(3).map(|c| [c[0], c[1]]).collect::<Vec<_>>(),
                "keypoint_scores": k.chunks(3).map(|c| c[2]).collect::<Vec<_>>(),
                "bbox": [[b[0], b[1], b[0] + b[2], b[1] + b[3]]],
                "bbox_score": d["score"],
                "track_id": d["idx"],
            }]})
        })
        .collect();
    let mm = scratch("mmpose").join("predictions.json");
    std::fs::write(
        &mm,
        serde_json::to_vec(&serde_json::json!({"meta_info": {"dataset_name": "halpe26"}, "instance_info": frames})).unwrap(),
    )
    .unwrap();
    let (text, mm_frames, _) = lift_alphapose(&mm, "mmpose-lift");
    assert!(text.contains("MMPose predictions: 45 person detections with track ids"), "{text}");
    assert!(text.contains("warning: 16 keypoint scores above 1 were read as 1"), "{text}");
    assert_eq!(mm_frames, 45);
    let read = |name: &str| std::fs::read(scratch(name).join("poses.json")).unwrap();
    lift_alphapose(&repo(ALPHAPOSE_FIXTURE), "alphapose-for-mmpose");
    assert!(read("mmpose-lift") == read("alphapose-for-mmpose"), "the same detections give the same poses");
    // Negative control: one keypoint moved in the MMPose file changes the poses.
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&mm).unwrap()).unwrap();
    v["instance_info"][10]["instances"][0]["keypoints"][9][0] = serde_json::json!(10.0);
    std::fs::write(&mm, serde_json::to_vec(&v).unwrap()).unwrap();
    lift_alphapose(&mm, "mmpose-moved");
    assert!(read("mmpose-moved") != read("alphapose-for-mmpose"));
}
