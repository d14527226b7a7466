//! Reading an OpenPose output folder (`--write_json`): one JSON file per frame,
//! `{"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [x, y, c, ...]}, ...]}`.
//!
//! Rules, documented for users:
//! - the frame of a file is the last run of digits in its name before the extension
//!   (`video_000000000035_keypoints.json` and `Static_cam_01.00035.json` are frame 35); files
//!   whose frame numbers repeat are refused; frames without a file stay gaps;
//! - the layout is BODY_25 (OpenPose's default), BODY_25B (its first 17 points are COCO-17's)
//!   or COCO-18, given or told apart from the content: 18 points are COCO-18; of 25 points,
//!   BODY_25's neck (1) and mid-hip (8) sit halfway between the shoulders (2, 5) and the hips
//!   (9, 12), which BODY_25B's eye (1) and elbow (8) do not;
//! - the 17 COCO body points are read from it; missing points are `0, 0, 0` (score 0);
//! - `person_id` (a number or a list of one) is the track id when it is not -1.

use super::error::{err, FormatError};
use super::{DetectionFrame, Detections, PersonDetection, Skipped, MAX_FRAMES, MAX_PERSONS_PER_FRAME};
use crate::skeleton::{Keypoint2, Layout};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// The body layouts OpenPose writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpenPoseLayout {
    Body25,
    Body25B,
    Coco18,
}

impl OpenPoseLayout {
    pub fn points(self) -> usize {
        match self {
            OpenPoseLayout::Body25 | OpenPoseLayout::Body25B => 25,
            OpenPoseLayout::Coco18 => 18,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OpenPoseLayout::Body25 => "BODY_25",
            OpenPoseLayout::Body25B => "BODY_25B",
            OpenPoseLayout::Coco18 => "COCO-18",
        }
    }

    /// The index in this layout of each COCO-17 point (nose, eyes, ears, shoulders, elbows,
    /// wrists, hips, knees, ankles; left before right).
    fn coco17(self) -> [usize; 17] {
        match self {
            OpenPoseLayout::Body25 => [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11],
            OpenPoseLayout::Body25B => std::array::from_fn(|i| i),
            OpenPoseLayout::Coco18 => [0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10],
        }
    }
}

/// What was read from a folder.
#[derive(Debug, Clone)]
pub struct OpenPoseFolder {
    pub detections: Detections,
    pub layout: OpenPoseLayout,
    /// The layout was told apart from the content (not given).
    pub layout_detected: bool,
    pub files: usize,
}

/// The frame number of an OpenPose file name: the last run of digits in its stem.
fn frame_of_name(name: &str) -> Option<u64> {
    let stem = name.strip_suffix(".json").unwrap_or(name);
    let digits: String = stem.chars().rev().skip_while(|c| !c.is_ascii_digit()).take_while(|c| c.is_ascii_digit()).collect();
    digits.chars().rev().collect::<String>().parse().ok()
}

/// OpenPose writes no person score: the mean score of the 12 body points (shoulders to
/// ankles, COCO-17 indices 5 to 16). The 5 face points are left out: a person seen from the
/// back or the side has them at 0, and with them the mean fell below the tracker's start
/// score (0.6) for a fully visible person.
fn person_score(coco17: &[Keypoint2]) -> f32 {
    let body = &coco17[5..17];
    body.iter().map(|k| k.score).sum::<f32>() / body.len() as f32
}

/// One person's raw points, `points` x (x, y, score).
pub struct RawPerson {
    pub points: Vec<[f32; 3]>,
    pub id: Option<i64>,
}

fn read_file(path: &Path) -> Result<Vec<RawPerson>, FormatError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| err(&name, "file", format!("cannot read: {e}")))?;
    parse_openpose_file(&bytes, &name)
}

/// One OpenPose keypoints file's persons, as written (any of the layouts); `name` names it in
/// errors.
pub fn parse_openpose_file(bytes: &[u8], name: &str) -> Result<Vec<RawPerson>, FormatError> {
    let name = name.to_string();
    let v: Value = serde_json::from_slice(bytes)
        .map_err(|e| err(&name, format!("line {} column {}", e.line(), e.column()), format!("not JSON: {e}")))?;
    let people =
        v.get("people").and_then(Value::as_array).ok_or_else(|| err(&name, "people", "must be a list (an OpenPose keypoints file)"))?;
    if people.len() > MAX_PERSONS_PER_FRAME {
        return Err(err(
            &name,
            "people",
            format!("{} persons, more than the {MAX_PERSONS_PER_FRAME} this tool accepts in one frame", people.len()),
        ));
    }
    let mut out = vec![];
    for (i, p) in people.iter().enumerate() {
        let place = format!("people[{i}]");
        let kps = p
            .get("pose_keypoints_2d")
            .and_then(Value::as_array)
            .ok_or_else(|| err(&name, &place, "pose_keypoints_2d must be a list of numbers"))?;
        // OpenPose writes a person with no keypoints at all now and then (the Pose2Sim
        // two-participant trial holds some): kept with no points, and the folder reader drops it.
        if kps.is_empty() {
            out.push(RawPerson { points: vec![], id: None });
            continue;
        }
        if kps.len() % 3 != 0 || !(kps.len() == 75 || kps.len() == 54) {
            return Err(err(
                &name,
                &place,
                format!("pose_keypoints_2d has {} numbers; BODY_25 and BODY_25B write 75, COCO-18 54", kps.len()),
            ));
        }
        let mut points = Vec::with_capacity(kps.len() / 3);
        for j in 0..kps.len() / 3 {
            let get = |o: usize| {
                kps[3 * j + o]
                    .as_f64()
                    .map(|x| x as f32)
                    .ok_or_else(|| err(&name, format!("{place} pose_keypoints_2d[{}]", 3 * j + o), "must be a number"))
            };
            let (x, y, s) = (get(0)?, get(1)?, get(2)?);
            if !x.is_finite() || !y.is_finite() || !s.is_finite() || s < 0.0 {
                return Err(err(&name, format!("{place} point {j}"), format!("must be finite with a score >= 0, found ({x}, {y}, {s})")));
            }
            points.push([x, y, s]);
        }
        let id = match p.get("person_id") {
            Some(Value::Array(a)) if a.len() == 1 => a[0].as_i64(),
            Some(v) => v.as_i64(),
            None => None,
        }
        .filter(|&id| id >= 0);
        out.push(RawPerson { points, id });
    }
    Ok(out)
}

/// Tells BODY_25 from BODY_25B (both 25 points): the median, over persons with the points
/// confident, of how far point 1 sits from the midpoint of points 2 and 5 and point 8 from the
/// midpoint of 9 and 12 (relative to those points' distance). BODY_25's neck and mid-hip sit on
/// the midpoints (about 0); BODY_25B's eye and elbow do not (0.4 and more). `None` when no
/// person shows the points.
fn looks_like_body25(people: &[&RawPerson]) -> Option<bool> {
    let off = |p: &RawPerson, c: usize, a: usize, b: usize| -> Option<f32> {
        let (pc, pa, pb) = (p.points[c], p.points[a], p.points[b]);
        if pc[2] <= 0.1 || pa[2] <= 0.1 || pb[2] <= 0.1 {
            return None;
        }
        let span = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2)).sqrt();
        let mid = [(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0];
        (span > 1.0).then(|| ((pc[0] - mid[0]).powi(2) + (pc[1] - mid[1]).powi(2)).sqrt() / span)
    };
    let mut r: Vec<f32> = people.iter().flat_map(|p| [off(p, 1, 2, 5), off(p, 8, 9, 12)]).flatten().collect();
    if r.is_empty() {
        return None;
    }
    r.sort_by(f32::total_cmp);
    Some(r[r.len() / 2] < 0.2)
}

/// Reads every `*.json` file of `dir` (not its subfolders) as one frame; `layout` forces one.
pub fn read_openpose_folder(dir: &Path, layout: Option<OpenPoseLayout>) -> Result<OpenPoseFolder, FormatError> {
    let dname = dir.display().to_string();
    let entries = std::fs::read_dir(dir).map_err(|e| err(&dname, "folder", format!("cannot list: {e}")))?;
    let mut files: BTreeMap<u64, std::path::PathBuf> = BTreeMap::new();
    for e in entries {
        let path = e.map_err(|e| err(&dname, "folder", format!("cannot list: {e}")))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()).map(str::to_string) else { continue };
        if !path.is_file() || !name.to_ascii_lowercase().ends_with(".json") {
            continue;
        }
        let frame = frame_of_name(&name).ok_or_else(|| err(&dname, &name, "the file name holds no frame number"))?;
        if let Some(other) = files.insert(frame, path.clone()) {
            return Err(err(&dname, &name, format!("frame {frame} again (also {})", other.display())));
        }
    }
    let (Some(&first), Some(&last)) = (files.keys().next(), files.keys().last()) else {
        return Err(err(&dname, "folder", "no .json files (an OpenPose --write_json folder holds one per frame)"));
    };
    if last - first >= MAX_FRAMES as u64 {
        return Err(err(
            &dname,
            "file names",
            format!("frames {first} to {last} span more than the {MAX_FRAMES} frames this tool accepts"),
        ));
    }
    let mut raw: BTreeMap<u64, Vec<RawPerson>> = BTreeMap::new();
    let mut skipped = Skipped::default();
    for (&frame, path) in &files {
        let mut persons = read_file(path)?;
        // Persons written with no keypoints are detections of nothing: dropped here, once.
        let before = persons.len();
        persons.retain(|p| !p.points.is_empty());
        skipped.empty += before - persons.len();
        raw.insert(frame, persons);
    }
    let counts: std::collections::BTreeSet<usize> = raw.values().flatten().map(|p| p.points.len()).collect();
    if counts.len() > 1 {
        return Err(err(&dname, "pose_keypoints_2d", format!("files mix layouts ({counts:?} points)")));
    }
    let points = counts.into_iter().next().unwrap_or(25);
    let (layout, detected) = match layout {
        Some(l) if l.points() != points => {
            return Err(err(&dname, "pose_keypoints_2d", format!("{} has {} points, the files {points}", l.name(), l.points())));
        }
        Some(l) => (l, false),
        None if points == 18 => (OpenPoseLayout::Coco18, true),
        None => {
            let all: Vec<&RawPerson> = raw.values().flatten().collect();
            // No person showing the points: OpenPose's default model.
            let body25 = looks_like_body25(&all).unwrap_or(true);
            (if body25 { OpenPoseLayout::Body25 } else { OpenPoseLayout::Body25B }, true)
        }
    };
    let map = layout.coco17();
    let frames = (first..=last)
        .map(|frame| DetectionFrame {
            frame,
            detections: raw
                .remove(&frame)
                .unwrap_or_default()
                .into_iter()
                .filter_map(|p| {
                    let keypoints: Vec<Keypoint2> = map
                        .iter()
                        .map(|&i| {
                            let [x, y, s] = p.points[i];
                            if s > 1.0 {
                                skipped.clamped_scores += 1;
                            }
                            Keypoint2 { x, y, score: s.min(1.0) }
                        })
                        .collect();
                    if keypoints.iter().all(|k| k.x == 0.0 && k.y == 0.0 && k.score == 0.0) {
                        skipped.empty += 1;
                        return None;
                    }
                    let score = person_score(&keypoints);
                    Some(PersonDetection { keypoints, score, bbox: None, track_id: p.id, embedding: None })
                })
                .collect(),
        })
        .collect();
    Ok(OpenPoseFolder {
        detections: Detections { layout: Layout::Coco17, frames, skipped },
        layout,
        layout_detected: detected,
        files: files.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A BODY_25 person: shoulders at x 100 and 140, neck between them; hips at 105 and 135,
    /// mid-hip between them; nose at (120, 50).
    fn body25(id: i64) -> String {
        let mut p = [[0f32; 3]; 25];
        p[0] = [120.0, 50.0, 0.9];
        p[1] = [120.0, 80.0, 0.9];
        p[2] = [100.0, 80.0, 0.9];
        p[5] = [140.0, 80.0, 0.9];
        p[8] = [120.0, 160.0, 0.9];
        p[9] = [105.0, 160.0, 0.9];
        p[12] = [135.0, 160.0, 0.9];
        let nums: Vec<String> = p.iter().flatten().map(|v| v.to_string()).collect();
        format!("{{\"person_id\": [{id}], \"pose_keypoints_2d\": [{}]}}", nums.join(", "))
    }

    fn folder(name: &str, files: &[(&str, String)]) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("potr3d-openpose-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (f, people) in files {
            std::fs::write(dir.join(f), format!("{{\"version\": 1.3, \"people\": [{people}]}}")).unwrap();
        }
        dir
    }

    #[test]
    fn frames_come_from_the_names_and_gaps_stay() {
        let dir = folder("gaps", &[("v_000000000003_keypoints.json", body25(4)), ("v_000000000005_keypoints.json", body25(-1))]);
        let r = read_openpose_folder(&dir, None).unwrap();
        assert_eq!((r.layout, r.layout_detected, r.files), (OpenPoseLayout::Body25, true, 2));
        let frames: Vec<(u64, usize)> = r.detections.frames.iter().map(|f| (f.frame, f.detections.len())).collect();
        assert_eq!(frames, [(3, 1), (4, 0), (5, 1)]);
        let p = &r.detections.frames[0].detections[0];
        assert_eq!(p.track_id, Some(4));
        assert_eq!(r.detections.frames[2].detections[0].track_id, None, "person_id -1 is no identity");
        // COCO-17's left shoulder (5) is BODY_25's 5, its right shoulder (6) BODY_25's 2.
        assert_eq!((p.keypoints[5].x, p.keypoints[6].x), (140.0, 100.0));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn body25b_is_told_from_body25_and_can_be_forced() {
        // The same points read as BODY_25B: point 1 is an eye, far from the midpoint of 2 and 5.
        let mut p = [[0f32; 3]; 25];
        p[1] = [110.0, 40.0, 0.9]; // left eye
        p[2] = [100.0, 40.0, 0.9]; // right eye
        p[5] = [140.0, 80.0, 0.9]; // left shoulder
        p[8] = [95.0, 120.0, 0.9]; // right elbow
        p[9] = [150.0, 150.0, 0.9]; // left wrist
        p[12] = [105.0, 160.0, 0.9]; // right hip
        let nums: Vec<String> = p.iter().flatten().map(|v| v.to_string()).collect();
        let person = format!("{{\"person_id\": [-1], \"pose_keypoints_2d\": [{}]}}", nums.join(", "));
        let dir = folder("b", &[("f.00000.json", person)]);
        let r = read_openpose_folder(&dir, None).unwrap();
        assert_eq!(r.layout, OpenPoseLayout::Body25B);
        assert_eq!(r.detections.frames[0].detections[0].keypoints[1].x, 110.0, "BODY_25B's first 17 are COCO-17's");
        // Negative control: forced to BODY_25, the same file reads its points elsewhere.
        let forced = read_openpose_folder(&dir, Some(OpenPoseLayout::Body25)).unwrap();
        assert_eq!((forced.layout, forced.layout_detected), (OpenPoseLayout::Body25, false));
        assert_ne!(forced.detections.frames[0].detections[0].keypoints[1].x, 110.0);
        assert!(read_openpose_folder(&dir, Some(OpenPoseLayout::Coco18))
            .unwrap_err()
            .to_string()
            .contains("COCO-18 has 18 points, the files 25"));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_person_seen_from_the_back_scores_by_the_body() {
        // BODY_25B: the 5 face points missing (0, 0, 0), the 12 body points at 0.8.
        let person = |body: f32| {
            let mut p = [[0f32; 3]; 25];
            for (j, q) in p.iter_mut().enumerate().take(17).skip(5) {
                *q = [100.0 + j as f32, 50.0 + 10.0 * j as f32, body];
            }
            let nums: Vec<String> = p.iter().flatten().map(|v| v.to_string()).collect();
            format!("{{\"person_id\": [-1], \"pose_keypoints_2d\": [{}]}}", nums.join(", "))
        };
        let dir = folder("back", &[("f.00000.json", person(0.8)), ("f.00001.json", person(0.4))]);
        let r = read_openpose_folder(&dir, Some(OpenPoseLayout::Body25B)).unwrap();
        let score = |f: usize| r.detections.frames[f].detections[0].score;
        // Above the tracker's start score (0.6), where the mean over all 17 points was 0.56.
        assert!((score(0) - 0.8).abs() < 1e-6, "{}", score(0));
        // Negative control: a weakly detected body still scores low.
        assert!((score(1) - 0.4).abs() < 1e-6, "{}", score(1));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn bad_folders_name_the_file_and_the_problem() {
        let empty = folder("empty", &[]);
        assert!(read_openpose_folder(&empty, None).unwrap_err().to_string().contains("no .json files"));
        let dup = folder("dup", &[("a_1.json", body25(1)), ("b_001.json", body25(1))]);
        assert!(read_openpose_folder(&dup, None).unwrap_err().to_string().contains("frame 1 again"));
        let short = folder("short", &[("a_1.json", "{\"pose_keypoints_2d\": [1, 2, 3]}".into())]);
        let e = read_openpose_folder(&short, None).unwrap_err().to_string();
        assert!(e.contains("a_1.json: people[0]: pose_keypoints_2d has 3 numbers"), "{e}");
        // A person with no keypoints is skipped, not an error (OpenPose writes them), and counted.
        let none = folder("none", &[("a_1.json", format!("{{\"person_id\": [-1], \"pose_keypoints_2d\": []}}, {}", body25(3)))]);
        let ok = read_openpose_folder(&none, None).unwrap();
        assert_eq!((ok.detections.frames[0].detections.len(), ok.detections.skipped.empty), (1, 1));
        let nan = folder("neg", &[("a_1.json", body25(1).replace("0.9", "-0.9"))]);
        assert!(read_openpose_folder(&nan, None).unwrap_err().to_string().contains("score >= 0"));
        for d in [empty, dup, short, none, nan] {
            std::fs::remove_dir_all(d).ok();
        }
    }
}
