//! The `potr3d` command line end to end: export, describe, lift, and its errors.

mod common;
use common::{ok, potr3d};

use potr3d_core::formats::{Poses3dFile, Tracks2dFile, POSES3D_FORMAT};
use potr3d_core::BODY15;
use std::path::Path;
use std::process::Output;

fn fails_with(out: &Output, want: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "expected exit 1, got {:?}: {err}", out.status);
    assert!(err.contains(want), "expected {want:?} in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn export_then_lift_writes_valid_poses() {
    let dir = common::scratch("cli");
    let model = dir.join("m.onnx");
    ok(&potr3d(&["export", "--init", "random", "--seed", "1", "--out", p(&model)]));
    let described = ok(&potr3d(&["describe", p(&model)]));
    assert!(described.contains("\"t_max\": 27") && described.contains("r_wrist"), "{described}");

    // 70 frames (three clips of 27 with the default overlap), two people.
    let tracks_path = dir.join("tracks.json");
    ok(&potr3d(&["sample", "--out", p(&tracks_path), "--frames", "70", "--people", "2"]));
    // Person 2 leaves for frames 30..40 and has only masked keypoints in frames 50..55; frame 60
    // is missing from the file.
    let mut tracks: Tracks2dFile = serde_json::from_slice(&std::fs::read(&tracks_path).unwrap()).unwrap();
    for f in &mut tracks.frames {
        if (30..40).contains(&f.frame) {
            f.people.retain(|p| p.id != 2);
        }
        if (50..55).contains(&f.frame) {
            for person in f.people.iter_mut().filter(|p| p.id == 2) {
                person.keypoints.iter_mut().for_each(|k| k[2] = 0.1);
            }
        }
    }
    tracks.frames.retain(|f| f.frame != 60);
    std::fs::write(&tracks_path, serde_json::to_vec(&tracks).unwrap()).unwrap();

    let out_path = dir.join("poses.json");
    ok(&potr3d(&["lift", p(&tracks_path), "--model", p(&model), "--out", p(&out_path)]));
    let poses = Poses3dFile::read(&out_path).unwrap();
    assert_eq!(poses.format, POSES3D_FORMAT);
    assert_eq!(poses.joints, BODY15.joints);
    assert_eq!(poses.parents, BODY15.parents);
    assert_eq!(poses.units, "m");
    assert_eq!(poses.frames.len(), 69);
    for f in &poses.frames {
        let ids: Vec<i64> = f.people.iter().map(|p| p.id).collect();
        let person2_visible = !(30..40).contains(&f.frame) && !(50..55).contains(&f.frame);
        assert_eq!(ids, if person2_visible { vec![1, 2] } else { vec![1] }, "frame {}", f.frame);
        for person in &f.people {
            assert_eq!(person.joints.len(), 15);
            assert!(person.joints.iter().flatten().all(|v| v.is_finite()));
        }
    }
    assert!(poses.frames.iter().all(|f| f.frame != 60));
    // The output names the exact model file.
    use sha2::Digest;
    let sha: String = sha2::Sha256::digest(std::fs::read(&model).unwrap()).iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(poses.model.sha256, sha);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_inputs_give_clear_errors_and_keep_existing_outputs() {
    let dir = common::scratch("cli-errors");
    let model = dir.join("m.onnx");
    ok(&potr3d(&["export", "--init", "random", "--seed", "2", "--out", p(&model)]));
    let out_path = dir.join("poses.json");
    std::fs::write(&out_path, b"previous result").unwrap();

    fails_with(
        &potr3d(&["lift", p(&dir.join("missing.json")), "--model", p(&model), "--out", p(&out_path)]),
        "missing.json: file: cannot read",
    );
    let broken = dir.join("broken.json");
    std::fs::write(&broken, b"{\"format\": \"potr3d.tracks2d.v1\", \"image\": {").unwrap();
    fails_with(&potr3d(&["lift", p(&broken), "--model", p(&model), "--out", p(&out_path)]), "broken.json: line 1");
    // Four people at once: more than the default model's N_max of 3, refused when asked to be
    // (the default lifts them in groups, `everyone_in_a_crowd_is_lifted_in_groups`).
    let crowd = dir.join("crowd.json");
    ok(&potr3d(&["sample", "--out", p(&crowd), "--frames", "10", "--people", "4"]));
    fails_with(&potr3d(&["lift", p(&crowd), "--model", p(&model), "--out", p(&out_path), "--too-many", "refuse"]), "hold 4 persons");
    // A model file that is not a model.
    fails_with(&potr3d(&["lift", p(&crowd), "--model", p(&broken), "--out", p(&out_path)]), "not a valid ONNX file");
    let truncated = dir.join("truncated.onnx");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    fails_with(&potr3d(&["describe", p(&truncated)]), "truncated.onnx");
    // The training bench refuses a chart it could not write before it times anything (the
    // data folder is never read: the check comes first).
    fails_with(
        &potr3d(&["bench", "train", "--data", p(&dir.join("no-data")), "--plot", p(&dir.join("no-such-folder").join("step.png"))]),
        "--plot: the folder",
    );
    // Nothing above touched the existing output.
    assert_eq!(std::fs::read(&out_path).unwrap(), b"previous result");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_clip_inside_a_long_input_matches_the_short_input() {
    // Frames that only one clip covers give exactly the result of lifting that clip alone.
    let dir = common::scratch("cli-clips");
    let model = dir.join("m.onnx");
    ok(&potr3d(&["export", "--init", "random", "--seed", "3", "--out", p(&model)]));
    let long = dir.join("long.json");
    ok(&potr3d(&["sample", "--out", p(&long), "--frames", "60", "--people", "2"]));
    let mut tracks: Tracks2dFile = serde_json::from_slice(&std::fs::read(&long).unwrap()).unwrap();
    tracks.frames.truncate(27);
    let short = dir.join("short.json");
    std::fs::write(&short, serde_json::to_vec(&tracks).unwrap()).unwrap();
    let (long_out, short_out) = (dir.join("long.poses.json"), dir.join("short.poses.json"));
    ok(&potr3d(&["lift", p(&long), "--model", p(&model), "--out", p(&long_out)]));
    ok(&potr3d(&["lift", p(&short), "--model", p(&model), "--out", p(&short_out)]));
    let (a, b) = (Poses3dFile::read(&long_out).unwrap(), Poses3dFile::read(&short_out).unwrap());
    // With T_max 27 and overlap 9, frames 0..18 belong to the first clip alone.
    for f in 0..18 {
        assert_eq!(a.frames[f], b.frames[f], "frame {f}");
    }
    // Negative control: in the overlap the long input is blended with the next clip.
    assert_ne!(a.frames[24], b.frames[24]);
    std::fs::remove_dir_all(&dir).ok();
}

/// The walkers' ground-truth 2D pelvis per frame (tracks2d sample of the same seed).
fn truth_pelvis(dir: &Path, frames: usize) -> Vec<Vec<(i64, [f32; 2])>> {
    let truth = dir.join("truth.json");
    ok(&potr3d(&["sample", "--out", p(&truth), "--frames", &frames.to_string(), "--people", "2", "--seed", "4"]));
    let t: Tracks2dFile = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    t.frames.iter().map(|f| f.people.iter().map(|q| (q.id, [q.keypoints[0][0], q.keypoints[0][1]])).collect()).collect()
}

#[test]
fn coco_results_without_ids_are_tracked_and_lifted() {
    let dir = common::scratch("cli-coco");
    let model = dir.join("m.onnx");
    ok(&potr3d(&["export", "--init", "random", "--seed", "1", "--out", p(&model)]));
    let coco = dir.join("dets.json");
    ok(&potr3d(&["sample", "--coco", "--out", p(&coco), "--frames", "90", "--people", "2", "--seed", "4"]));
    // The two walkers cross in the image: check the scene really is hard for a tracker.
    let truth = truth_pelvis(&dir, 90);
    let gap = |f: &Vec<(i64, [f32; 2])>| (f[0].1[0] - f[1].1[0]).abs();
    assert!(truth.iter().any(|f| gap(f) < 20.0), "the walkers never cross");

    // Missing frames, other categories and all-zero placeholders, as some tools write them.
    let mut dets: Vec<serde_json::Value> = serde_json::from_slice(&std::fs::read(&coco).unwrap()).unwrap();
    dets.retain(|d| !(30..33).contains(&d["image_id"].as_u64().unwrap()));
    let mut extra = dets[0].clone();
    extra["category_id"] = 3.into();
    let mut zero = dets[0].clone();
    zero["keypoints"] = serde_json::Value::Array(vec![0.into(); 51]);
    dets.push(extra);
    dets.push(zero);
    std::fs::write(&coco, serde_json::to_vec(&dets).unwrap()).unwrap();

    let (out, tracks_out) = (dir.join("poses.json"), dir.join("tracks.json"));
    let text = ok(&potr3d(&[
        "lift",
        p(&coco),
        "--model",
        p(&model),
        "--image-size",
        "1280x720",
        "--focal",
        "1000",
        "--out",
        p(&out),
        "--tracks-out",
        p(&tracks_out),
        "--render",
        p(&dir.join("poses.gif")),
    ]));
    assert!(text.contains("skipped 1 of other categories and 1 empty (all-zero or without keypoints)"), "{text}");
    let poses = Poses3dFile::read(&out).unwrap();
    assert_eq!(poses.frames.len(), 90); // frames 30..33 are present, with nobody in them
    for f in &poses.frames {
        let n = f.people.len();
        assert_eq!(n, if (30..33).contains(&f.frame) { 0 } else { 2 }, "frame {}", f.frame);
    }
    // The tracker kept each walker's identity through the crossing and the 3-frame gap: every id
    // stays on the same ground-truth walker.
    let tracked: Tracks2dFile = serde_json::from_slice(&std::fs::read(&tracks_out).unwrap()).unwrap();
    let mut owner: std::collections::HashMap<i64, i64> = Default::default();
    for f in &tracked.frames {
        for q in &f.people {
            let pelvis = [q.keypoints[0][0], q.keypoints[0][1]];
            let nearest = truth[f.frame as usize]
                .iter()
                .min_by(|a, b| {
                    let d = |t: &[f32; 2]| (t[0] - pelvis[0]).powi(2) + (t[1] - pelvis[1]).powi(2);
                    d(&a.1).total_cmp(&d(&b.1))
                })
                .unwrap()
                .0;
            assert_eq!(*owner.entry(q.id).or_insert(nearest), nearest, "track {} switched walkers at frame {}", q.id, f.frame);
        }
    }
    assert_eq!(owner.len(), 2);
    assert!(dir.join("poses.gif").exists());

    // Re-ordering the detections within frames changes nothing.
    let mut shuffled = dets.clone();
    shuffled.reverse();
    let coco2 = dir.join("dets-reversed.json");
    std::fs::write(&coco2, serde_json::to_vec(&shuffled).unwrap()).unwrap();
    let out2 = dir.join("poses2.json");
    ok(&potr3d(&["lift", p(&coco2), "--model", p(&model), "--image-size", "1280x720", "--focal", "1000", "--out", p(&out2)]));
    assert_eq!(Poses3dFile::read(&out2).unwrap().frames, poses.frames);

    // COCO results without an image size are refused with the fix named.
    fails_with(&potr3d(&["lift", p(&coco), "--model", p(&model), "--out", p(&out2)]), "give --image-size");
    std::fs::remove_dir_all(&dir).ok();
}

/// The largest joint displacement between consecutive output frames, per frame (index t is the
/// step from frame t - 1 to t), over all persons.
fn frame_steps(poses: &Poses3dFile) -> Vec<f32> {
    let mut steps = vec![0f32; poses.frames.len()];
    for t in 1..poses.frames.len() {
        for b in &poses.frames[t].people {
            let Some(a) = poses.frames[t - 1].people.iter().find(|a| a.id == b.id) else { continue };
            for (p, q) in a.joints.iter().zip(&b.joints) {
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                steps[t] = steps[t].max(d);
            }
        }
    }
    steps
}

#[test]
fn the_shipped_model_shows_no_seam_jump_between_clips() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    assert!(model.exists(), "models/potr3d.onnx is the shipped model and must be in the repository");
    let dir = common::scratch("cli-seams");
    let input = dir.join("long.json");
    ok(&potr3d(&["sample", "--out", p(&input), "--frames", "150", "--people", "2", "--seed", "9", "--noise", "0.5"]));
    let out = dir.join("long.poses.json");
    ok(&potr3d(&["lift", p(&input), "--model", p(&model), "--out", p(&out)]));
    let steps = frame_steps(&Poses3dFile::read(&out).unwrap());
    // Seam frames: those that two clips cover (T_max 27, the default overlap of 9).
    let windows = potr3d_core::clip::plan_clips(150, 27, 9);
    let seam = |t: usize| {
        windows.iter().filter(|w| (w.start..w.start + w.len).contains(&t) || (w.start..w.start + w.len).contains(&(t - 1))).count() > 1
    };
    let seam_max = (1..steps.len()).filter(|&t| seam(t)).map(|t| steps[t]).fold(0.0, f32::max);
    let inner_max = (1..steps.len()).filter(|&t| !seam(t)).map(|t| steps[t]).fold(0.0, f32::max);
    eprintln!("largest frame-to-frame joint step: {:.1} mm across seams, {:.1} mm inside clips", seam_max * 1e3, inner_max * 1e3);
    assert!(seam_max <= inner_max, "a seam jumps {seam_max} m, more than the model's own motion inside clips ({inner_max} m)");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn demo_runs_in_any_folder_from_what_the_binary_holds() {
    // A folder with no repository around it: the sample and the model come from the binary.
    let dir = common::scratch("demo-anywhere");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_potr3d")).args(["demo", "--out", "d"]).current_dir(&dir).output().unwrap();
    let text = ok(&out);
    assert!(text.contains("wrote d/demo.poses3d.json (150 frames, 450 person-frames"), "{text}");
    for f in ["demo.tracks2d.json", "potr3d.onnx", "demo.poses3d.json", "demo.gif"] {
        assert!(dir.join("d").join(f).is_file(), "{f} missing");
    }
    // The model it wrote is the shipped one, byte for byte.
    let shipped = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx")).unwrap();
    assert!(std::fs::read(dir.join("d/potr3d.onnx")).unwrap() == shipped);
    // Negative control: a --model that does not exist is refused, not replaced by the built-in.
    let missing = std::process::Command::new(env!("CARGO_BIN_EXE_potr3d"))
        .args(["demo", "--out", "d2", "--model", "nowhere.onnx"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nowhere.onnx: model not found"), "{missing:?}");
}

#[test]
fn a_closed_pipe_ends_describe_quietly() {
    use std::process::{Command, Stdio};
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    // `potr3d describe m.onnx | head -0`: the reader is gone before the first line.
    let mut child = Command::new(env!("CARGO_BIN_EXE_potr3d"))
        .arg("describe")
        .arg(&model)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(out.status.success() || out.status.signal() == Some(libc::SIGPIPE), "{:?} {err}", out.status);
    // Negative control: with the reader there, describe prints the model's name.
    assert!(ok(&potr3d(&["describe", model.to_str().unwrap()])).contains("\"name\""));
}

#[test]
fn everyone_in_a_crowd_is_lifted_in_groups() {
    // Twelve people in every frame against the shipped model's N_max of 3.
    let dir = common::scratch("crowd12");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    let p = |x: &Path| x.to_str().unwrap().to_string();
    for coco in [false, true] {
        let input = dir.join(if coco { "crowd.coco.json" } else { "crowd.json" });
        let mut args =
            vec!["sample".to_string(), "--out".into(), p(&input), "--frames".into(), "60".into(), "--people".into(), "12".into()];
        if coco {
            args.push("--coco".into());
        }
        ok(&potr3d(&args.iter().map(String::as_str).collect::<Vec<_>>()));
        let out = dir.join("poses.json");
        let mut lift = vec!["lift".to_string(), p(&input), "--model".into(), p(&model), "--out".into(), p(&out)];
        if coco {
            lift.extend(["--image-size".into(), "1280x720".into()]);
        }
        let text = ok(&potr3d(&lift.iter().map(String::as_str).collect::<Vec<_>>()));
        assert!(text.contains("person-frames: 720 in the input (with a keypoint above the threshold), 720 lifted"), "{text}");
        let poses: Poses3dFile = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(poses.frames.len(), 60);
        assert!(poses.frames.iter().all(|f| f.people.len() == 12), "coco {coco}");
        // Negative control: keeping the most confident drops nine of the twelve.
        lift.extend(["--too-many".into(), "keep-most-confident".into()]);
        let text = ok(&potr3d(&lift.iter().map(String::as_str).collect::<Vec<_>>()));
        assert!(!text.contains("720 lifted"), "{text}");
    }
}

#[test]
fn poses_are_written_as_csv_and_as_opensim_trc_per_person() {
    let dir = common::scratch("tables");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    let input = dir.join("two.json");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    ok(&potr3d(&["sample", "--out", &s(&input), "--frames", "40", "--people", "2"]));
    let json = dir.join("poses.json");
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&json)]));
    let poses: Poses3dFile = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    // CSV: a header and one row per joint of every person-frame, the JSON's numbers.
    let csv_path = dir.join("poses.csv");
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&csv_path)]));
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    let person_frames: usize = poses.frames.iter().map(|f| f.people.len()).sum();
    assert_eq!(csv.lines().count(), 1 + person_frames * BODY15.joints.len());
    let p0 = &poses.frames[0].people[0];
    let row = csv.lines().nth(1).unwrap();
    assert_eq!(row, format!("0,0.000000,{},pelvis,{:.6},{:.6},{:.6}", p0.id, p0.joints[0][0], p0.joints[0][1], p0.joints[0][2]));
    // TRC: one file per person, Y up (the negated camera y), every frame a row.
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&dir.join("m.trc"))]));
    for id in [1, 2] {
        let trc = std::fs::read_to_string(dir.join(format!("m.person{id}.trc"))).unwrap();
        assert!(trc.starts_with(&format!("PathFileType\t4\t(X/Y/Z)\tm.person{id}.trc")), "{trc}");
        assert_eq!(trc.lines().count(), 5 + poses.frames.len());
        let first = poses.frames[0].people.iter().find(|p| p.id == id).unwrap();
        let cells: Vec<f32> = trc.lines().nth(5).unwrap().split('\t').skip(2).take(3).map(|c| c.parse().unwrap()).collect();
        assert!((cells[1] + first.joints[0][1]).abs() < 1e-5 && (cells[2] + first.joints[0][2]).abs() < 1e-5, "{cells:?}");
    }
    // Negative control: no file for a person who is not there.
    assert!(!dir.join("m.person3.trc").exists());
}

#[test]
fn renders_are_at_least_1280_px_wide() {
    let dir = common::scratch("render-size");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/potr3d.onnx");
    let input = dir.join("walk.json");
    ok(&potr3d(&["sample", "--out", &s(&input), "--frames", "5", "--people", "2"]));
    let (gif, pngs) = (dir.join("r.gif"), dir.join("frames"));
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&dir.join("p.json")), "--render", &s(&gif)]));
    ok(&potr3d(&["lift", &s(&input), "--model", &s(&model), "--out", &s(&dir.join("p.json")), "--render", &s(&pngs)]));
    // GIF: the logical screen size follows the 6-byte signature, little-endian.
    let g = std::fs::read(&gif).unwrap();
    let (gw, gh) = (u16::from_le_bytes([g[6], g[7]]), u16::from_le_bytes([g[8], g[9]]));
    // PNG: IHDR's width and height, big-endian, at bytes 16 to 24.
    let p = std::fs::read(pngs.join("frame_000000.png")).unwrap();
    let (pw, ph) = (u32::from_be_bytes(p[16..20].try_into().unwrap()), u32::from_be_bytes(p[20..24].try_into().unwrap()));
    assert_eq!((gw as u32, gh as u32), (pw, ph), "both renders are the same picture");
    assert!(pw >= 1280 && ph >= 300, "{pw} x {ph}");
    // Negative control: the check reads real sizes (a wrong offset would give 0 or garbage).
    assert!(pw < 4000 && &g[..6] == b"GIF89a" && &p[12..16] == b"IHDR");
}
