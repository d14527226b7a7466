//! Reading the COCO keypoint results format that 2D pose estimators write (RTMPose, ViTPose,
//! HRNet, YOLO-pose, ...): a JSON list of
//! `{"image_id", "category_id", "keypoints": [x, y, score] x 17, "score", "bbox"?}`.
//!
//! Rules, documented for users:
//! - the frame of a detection is its `frame`, `frame_index` or `frame_id` field when present,
//!   otherwise its `image_id`: an integer, or a string whose last run of digits is the frame
//!   number (`"video_000123.jpg"` is frame 123);
//! - only `category_id` 1 (person) is kept, when the field is present; others are skipped;
//! - a detection whose keypoints are all zero (x, y and score) is skipped: some tools write
//!   such placeholders;
//! - frames with no detection are kept as empty frames between the first and last frame seen;
//! - an optional `track_id` (or `id`) is carried as the identity; `embedding` (a list of numbers)
//!   as the appearance feature.

use super::error::{err, FormatError};
use super::{DetectionFrame, Detections, Head, Input, PersonDetection, Reader, MAX_FRAMES, MAX_PERSONS_PER_FRAME};
use crate::skeleton::{Keypoint2, Layout};
use serde_json::Value;
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub struct CocoDetection {
    pub keypoints: [Keypoint2; 17],
    pub score: f32,
    /// x, y, width, height in pixels.
    pub bbox: Option<[f32; 4]>,
    pub track_id: Option<i64>,
    pub embedding: Option<Vec<f32>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CocoFrame {
    pub frame: u64,
    pub detections: Vec<CocoDetection>,
}

/// What was skipped while reading, for the user's information (the counts every detector
/// reader keeps).
pub use super::Skipped as CocoSkipped;

fn frame_of(v: &Value) -> Option<Result<u64, String>> {
    for key in ["frame", "frame_index", "frame_id"] {
        if let Some(f) = v.get(key) {
            return Some(f.as_u64().ok_or_else(|| format!("{key} must be a non-negative integer, found {f}")));
        }
    }
    let id = v.get("image_id")?;
    Some(match id {
        Value::Number(n) => n.as_u64().ok_or_else(|| format!("image_id must be a non-negative integer, found {n}")),
        Value::String(s) => {
            let digits: String = s
                .chars()
                .rev()
                .skip_while(|c| !c.is_ascii_digit())
                .take_while(|c| c.is_ascii_digit())
                .collect::<String>()
                .chars()
                .rev()
                .collect();
            digits.parse::<u64>().map_err(|_| format!("image_id \"{s}\" holds no frame number"))
        }
        other => Err(format!("image_id must be a number or a string, found {other}")),
    })
}

fn number(v: &Value) -> Option<f32> {
    v.as_f64().map(|x| x as f32)
}

/// Reads a COCO keypoint results file.
pub fn read_coco(path: &Path) -> Result<(Vec<CocoFrame>, CocoSkipped), FormatError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| err(&name, "file", format!("cannot read: {e}")))?;
    coco_from_bytes(&bytes, &name)
}

pub fn coco_from_bytes(bytes: &[u8], name: &str) -> Result<(Vec<CocoFrame>, CocoSkipped), FormatError> {
    detections_from_bytes(bytes, name, &Dialect::COCO)
}

/// What tells one detector's list-of-detections JSON from another's: the keypoint counts it
/// writes (the COCO-17 body points always come first), the keys of its box and identity, and
/// whether keypoint scores slightly above 1 are clamped (AlphaPose writes them).
pub(crate) struct Dialect {
    /// What the files are called in messages.
    pub title: &'static str,
    /// What their detections are called ("a JSON list of COCO keypoint detections").
    pub list_name: &'static str,
    /// Accepted keypoint counts (points, not numbers), the first 17 of which are COCO-17's.
    pub keypoint_counts: &'static [usize],
    pub bbox_key: &'static str,
    pub id_keys: &'static [&'static str],
    pub clamp_scores_above_one: bool,
}

impl Dialect {
    pub const COCO: Dialect = Dialect {
        title: "COCO results",
        list_name: "COCO",
        keypoint_counts: &[17],
        bbox_key: "bbox",
        id_keys: &["track_id", "id"],
        // Detectors write heatmap scores slightly above 1, and COCO ground truth dressed as
        // results writes its visibility flag 2: read as 1 and counted.
        clamp_scores_above_one: true,
    };
}

/// An identity: an integer, or a list holding one integer (AlphaPose writes `"idx": [3]` when it
/// merged tracks).
fn identity(v: &Value) -> Option<i64> {
    match v {
        Value::Array(a) if a.len() == 1 => a[0].as_i64(),
        other => other.as_i64(),
    }
}

pub(crate) fn detections_from_bytes(bytes: &[u8], name: &str, dialect: &Dialect) -> Result<(Vec<CocoFrame>, CocoSkipped), FormatError> {
    let text =
        std::str::from_utf8(bytes).map_err(|e| err(name, format!("byte {}", e.valid_up_to()), "the file is not valid UTF-8 text"))?;
    if text.trim().is_empty() {
        return Err(err(name, "file", "the file is empty"));
    }
    let root: Value =
        serde_json::from_str(text).map_err(|e| err(name, format!("line {} column {}", e.line(), e.column()), format!("not JSON: {e}")))?;
    let list = match &root {
        Value::Array(a) => a,
        Value::Object(o) if o.contains_key("annotations") => {
            o["annotations"].as_array().ok_or_else(|| err(name, "annotations", "must be a list"))?
        }
        _ => return Err(err(name, "file", format!("expected a JSON list of {} keypoint detections", dialect.list_name))),
    };
    let mut skipped = CocoSkipped::default();
    let mut by_frame: std::collections::BTreeMap<u64, Vec<CocoDetection>> = Default::default();
    for (i, v) in list.iter().enumerate() {
        let place = format!("[{i}]");
        if !v.is_object() {
            return Err(err(name, place, "each detection must be an object"));
        }
        if let Some(c) = v.get("category_id") {
            if c.as_i64() != Some(1) {
                skipped.other_categories += 1;
                continue;
            }
        }
        let frame = frame_of(v).ok_or_else(|| err(name, &place, "no image_id or frame field"))?.map_err(|m| err(name, &place, m))?;
        let kps =
            v.get("keypoints").and_then(|k| k.as_array()).ok_or_else(|| err(name, &place, "keypoints must be a list of 51 numbers"))?;
        if !dialect.keypoint_counts.iter().any(|&c| kps.len() == 3 * c) {
            let need: Vec<String> = dialect.keypoint_counts.iter().map(|c| (3 * c).to_string()).collect();
            return Err(err(
                name,
                &place,
                if dialect.keypoint_counts == [17] {
                    format!("keypoints has {} numbers; COCO-17 needs 51 (x, y, score for each)", kps.len())
                } else {
                    format!(
                        "keypoints has {} numbers; {} writes {} (x, y, score for each point)",
                        kps.len(),
                        dialect.title,
                        need.join(", ")
                    )
                },
            ));
        }
        let mut keypoints = [Keypoint2 { x: 0.0, y: 0.0, score: 0.0 }; 17];
        for (j, k) in keypoints.iter_mut().enumerate() {
            let get = |o: usize| {
                number(&kps[3 * j + o]).ok_or_else(|| err(name, format!("{place} keypoints[{}]", 3 * j + o), "must be a number"))
            };
            let (x, y, s) = (get(0)?, get(1)?, get(2)?);
            if !x.is_finite() || !y.is_finite() {
                return Err(err(name, format!("{place} keypoint {j}"), format!("coordinates must be finite, found ({x}, {y})")));
            }
            let s = if dialect.clamp_scores_above_one && s > 1.0 && s.is_finite() {
                skipped.clamped_scores += 1;
                1.0
            } else {
                s
            };
            if !(0.0..=1.0).contains(&s) {
                return Err(err(name, format!("{place} keypoint {j}"), format!("score must be in [0, 1], found {s}")));
            }
            *k = Keypoint2 { x, y, score: s };
        }
        if keypoints.iter().all(|k| k.x == 0.0 && k.y == 0.0 && k.score == 0.0) {
            skipped.empty += 1;
            continue;
        }
        let score = match v.get("score") {
            Some(s) => number(s).filter(|s| s.is_finite()).ok_or_else(|| err(name, &place, "score must be a number"))?,
            None => keypoints.iter().map(|k| k.score).sum::<f32>() / 17.0,
        };
        let bbox = match v.get(dialect.bbox_key) {
            None | Some(Value::Null) => None,
            Some(b) => {
                let a = b
                    .as_array()
                    .filter(|a| a.len() == 4)
                    .ok_or_else(|| err(name, &place, format!("{} must be [x, y, width, height]", dialect.bbox_key)))?;
                let mut out = [0f32; 4];
                for (o, x) in out.iter_mut().zip(a) {
                    *o = number(x)
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(name, &place, format!("{} values must be finite numbers", dialect.bbox_key)))?;
                }
                if out[2] < 0.0 || out[3] < 0.0 {
                    return Err(err(name, &place, format!("{} width and height must not be negative", dialect.bbox_key)));
                }
                Some(out)
            }
        };
        let track_id = dialect.id_keys.iter().find_map(|k| v.get(*k)).and_then(identity);
        let embedding = match v.get("embedding") {
            None | Some(Value::Null) => None,
            Some(e) => Some(
                e.as_array()
                    .ok_or_else(|| err(name, &place, "embedding must be a list of numbers"))?
                    .iter()
                    .map(|x| {
                        number(x).filter(|v| v.is_finite()).ok_or_else(|| err(name, &place, "embedding values must be finite numbers"))
                    })
                    .collect::<Result<Vec<f32>, _>>()?,
            ),
        };
        let in_frame = by_frame.entry(frame).or_default();
        if in_frame.len() >= MAX_PERSONS_PER_FRAME {
            return Err(err(
                name,
                &place,
                format!("frame {frame} has more than the {MAX_PERSONS_PER_FRAME} person detections this tool accepts in one image"),
            ));
        }
        in_frame.push(CocoDetection { keypoints, score, bbox, track_id, embedding });
    }
    let (Some(&first), Some(&last)) = (by_frame.keys().next(), by_frame.keys().last()) else {
        return Ok((vec![], skipped));
    };
    if last - first >= MAX_FRAMES as u64 {
        return Err(err(name, "image_id", format!("frames {first} to {last} span more than the {MAX_FRAMES} frames this tool accepts")));
    }
    let frames = (first..=last).map(|f| CocoFrame { frame: f, detections: by_frame.remove(&f).unwrap_or_default() }).collect();
    Ok((frames, skipped))
}

/// The [`Reader`] of COCO keypoint results.
pub struct CocoReader;

impl Reader for CocoReader {
    fn name(&self) -> &'static str {
        "coco"
    }

    fn title(&self) -> &'static str {
        "COCO results"
    }

    fn sniff(&self, head: &Head) -> bool {
        // A JSON list, or an object with "annotations" that does not name the tracks2d format
        // (that is a tracks file, see `Tracks2dReader::sniff`).
        match head.first {
            Some(b'[') => true,
            Some(b'{') => head.contains("\"annotations\"") && !head.contains(super::TRACKS2D_FORMAT),
            _ => false,
        }
    }

    fn read(&self, bytes: &[u8], source_name: &str, _threshold: f32) -> Result<Input, FormatError> {
        let (frames, skipped) = coco_from_bytes(bytes, source_name)?;
        Ok(as_input(frames, skipped))
    }
}

/// COCO-17 detections as the [`Input`] of a detector reader.
pub(crate) fn as_input(frames: Vec<CocoFrame>, skipped: CocoSkipped) -> Input {
    let frames = frames
        .into_iter()
        .map(|f| DetectionFrame {
            frame: f.frame,
            detections: f
                .detections
                .into_iter()
                .map(|d| PersonDetection {
                    keypoints: d.keypoints.to_vec(),
                    score: d.score,
                    bbox: d.bbox,
                    track_id: d.track_id,
                    embedding: d.embedding,
                })
                .collect(),
        })
        .collect();
    Input::Detections(Detections { layout: Layout::Coco17, frames, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(image_id: &str, cat: i64, kp_value: f32) -> String {
        // kp_value 0 writes the all-zero placeholder some tools emit.
        let kps: Vec<String> = (0..17)
            .map(|j| if kp_value == 0.0 { "0, 0, 0".to_string() } else { format!("{}, {}, 0.9", kp_value + j as f32, kp_value * 2.0) })
            .collect();
        format!("{{\"image_id\": {image_id}, \"category_id\": {cat}, \"keypoints\": [{}], \"score\": 0.8}}", kps.join(", "))
    }

    #[test]
    fn scores_above_one_are_clamped_and_counted() {
        let (frames, skipped) = coco_from_bytes(format!("[{}]", det("1", 1, 5.0).replace("0.9", "1.9")).as_bytes(), "d.json").unwrap();
        assert_eq!(skipped.clamped_scores, 17);
        assert!(frames[0].detections[0].keypoints.iter().all(|k| k.score == 1.0));
    }

    #[test]
    fn the_cocoapi_results_file_is_read_when_present() {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/real-inputs/coco-results-cocoapi/person_keypoints_val2014_fakekeypoints100_results.json");
        if !p.exists() {
            eprintln!("SKIPPED: {} is not there (it is in ../shared, outside the repository)", p.display());
            return;
        }
        // Ground truth dressed as results: visibility flags 2 as scores (clamped), integer image
        // ids as frames.
        let (frames, skipped) = read_coco(&p).unwrap();
        let detections: usize = frames.iter().map(|f| f.detections.len()).sum();
        let images = frames.iter().filter(|f| !f.detections.is_empty()).count();
        assert_eq!((detections + skipped.empty, images), (125, 47), "{skipped:?}");
        assert!(skipped.clamped_scores > 0);
    }

    #[test]
    fn frames_categories_and_placeholders() {
        let text = format!("[{}, {}, {}, {}]", det("\"clip_0005.jpg\"", 1, 10.0), det("3", 1, 20.0), det("4", 2, 30.0), det("4", 1, 0.0));
        let (frames, skipped) = coco_from_bytes(text.as_bytes(), "d.json").unwrap();
        assert_eq!(frames.iter().map(|f| f.frame).collect::<Vec<_>>(), vec![3, 4, 5]);
        assert_eq!(frames[0].detections.len(), 1);
        assert!(frames[1].detections.is_empty()); // frame 4 had only a non-person and a placeholder
        assert_eq!(skipped, CocoSkipped { other_categories: 1, empty: 1, clamped_scores: 0 });
        assert_eq!(frames[2].detections[0].keypoints[2].x, 12.0);
    }

    fn refused(text: &str) -> String {
        let e = coco_from_bytes(text.as_bytes(), "bad.json").unwrap_err().to_string();
        assert!(e.starts_with("bad.json: "), "{e}");
        e
    }

    #[test]
    fn frame_span_overflow_is_refused() {
        // Regression (found by review): frames 0 and u64::MAX overflowed `last - first + 1`.
        let text = format!("[{}, {}]", det("0", 1, 10.0), det("18446744073709551615", 1, 10.0));
        let e = refused(&text);
        assert!(e.contains("image_id: frames 0 to 18446744073709551615 span more than the 1080000 frames"), "{e}");
        // Control: a span just inside the limit is accepted.
        let text = format!("[{}, {}]", det("0", 1, 10.0), det("9", 1, 10.0));
        assert_eq!(coco_from_bytes(text.as_bytes(), "ok.json").unwrap().0.len(), 10);
    }

    #[test]
    fn too_many_detections_in_one_image_are_refused() {
        let dets: Vec<String> = (0..=MAX_PERSONS_PER_FRAME).map(|_| det("4", 1, 10.0)).collect();
        let e = refused(&format!("[{}]", dets.join(",")));
        assert!(e.contains("[512]: frame 4 has more than the 512 person detections"), "{e}");
    }

    #[test]
    fn infinite_coordinates_are_refused() {
        let e = refused(&format!("[{}]", det("1", 1, 5.0).replacen("5, ", "1e39, ", 1)));
        assert!(e.contains("[0] keypoint 0: coordinates must be finite, found (inf, 10)"), "{e}");
    }

    #[test]
    fn nan_literal_is_refused() {
        let e = refused(&format!("[{}]", det("1", 1, 5.0).replacen("5, ", "NaN, ", 1)));
        assert!(e.contains("line 1 column") && e.contains("not JSON"), "{e}");
    }

    #[test]
    fn non_utf8_and_empty_and_truncated() {
        let e = coco_from_bytes(b"[\xff]", "bin.json").unwrap_err().to_string();
        assert!(e.contains("bin.json: byte 1: the file is not valid UTF-8 text"), "{e}");
        assert!(refused("").contains("the file is empty"));
        let text = format!("[{}]", det("1", 1, 5.0));
        assert!(refused(&text[..text.len() - 7]).contains("EOF"));
    }

    #[test]
    fn negative_bbox_and_string_keypoint_are_refused() {
        let with_bbox = format!("[{}]", det("1", 1, 5.0).replace("\"score\": 0.8", "\"score\": 0.8, \"bbox\": [1, 2, -3, 4]"));
        assert!(refused(&with_bbox).contains("[0]: bbox width and height must not be negative"));
        let text = format!("[{}]", det("1", 1, 5.0).replacen("5, ", "\"5\", ", 1));
        assert!(refused(&text).contains("[0] keypoints[0]: must be a number"));
    }

    #[test]
    fn bad_files_name_the_place() {
        for (text, want) in [
            ("{\"a\": 1}".to_string(), "expected a JSON list"),
            ("[{\"image_id\": 1, \"keypoints\": [1, 2]}]".to_string(), "[0]: keypoints has 2 numbers"),
            (det("\"nodigits.jpg\"", 1, 5.0).replace("{", "[{").replacen("}", "}]", 1), "holds no frame number"),
            (format!("[{}]", det("1", 1, 5.0).replace("0.9", "-0.9")), "score must be in [0, 1]"),
        ] {
            let e = coco_from_bytes(text.as_bytes(), "bad.json").unwrap_err().to_string();
            assert!(e.contains(want), "{want:?} not in {e:?}");
        }
    }
}
