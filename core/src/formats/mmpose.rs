//! Reading the predictions MMPose's demos write (`--save-predictions`, e.g.
//! `topdown_demo_with_mmdet.py`): `{"meta_info": {...}, "instance_info": [{"frame_id": 1,
//! "instances": [{"keypoints": [[x, y], ...], "keypoint_scores": [s, ...], "bbox": [[x1, y1, x2,
//! y2]], "bbox_score": s}, ...]}, ...]}`.
//!
//! Rules, documented for users:
//! - 17 (COCO), 26 (Halpe), 133 (COCO-WholeBody) or 136 points; the first 17 are COCO-17's and
//!   are the points read;
//! - keypoint scores above 1 are read as 1 and counted, negative ones refused; MMPose's
//!   heatmap scores exceed 1 now and then, as AlphaPose's do;
//! - `bbox` ([x1, y1, x2, y2], or a list holding one) becomes the box [x, y, width, height];
//!   `track_id`, when present on an instance, is the identity;
//! - frames come from `frame_id`; frames without predictions stay empty between the first and
//!   the last.

use super::error::{err, FormatError};
use super::{DetectionFrame, Detections, Head, Input, PersonDetection, Reader, Skipped, MAX_FRAMES, MAX_PERSONS_PER_FRAME};
use crate::skeleton::{Keypoint2, Layout};
use serde_json::Value;
use std::collections::BTreeMap;

const COUNTS: [usize; 4] = [17, 26, 133, 136];

fn number(v: &Value) -> Option<f32> {
    v.as_f64().map(|x| x as f32)
}

/// Reads MMPose predictions.
pub fn mmpose_from_bytes(bytes: &[u8], name: &str) -> Result<Detections, FormatError> {
    let root: Value = serde_json::from_slice(bytes)
        .map_err(|e| err(name, format!("line {} column {}", e.line(), e.column()), format!("not JSON: {e}")))?;
    let frames =
        root.get("instance_info").and_then(Value::as_array).ok_or_else(|| err(name, "instance_info", "must be a list of frames"))?;
    let mut skipped = Skipped::default();
    let mut by_frame: BTreeMap<u64, Vec<PersonDetection>> = BTreeMap::new();
    for (i, f) in frames.iter().enumerate() {
        let place = format!("instance_info[{i}]");
        let frame =
            f.get("frame_id").and_then(Value::as_u64).ok_or_else(|| err(name, &place, "frame_id must be a non-negative integer"))?;
        let instances = f.get("instances").and_then(Value::as_array).ok_or_else(|| err(name, &place, "instances must be a list"))?;
        if instances.len() > MAX_PERSONS_PER_FRAME {
            return Err(err(
                name,
                &place,
                format!("{} instances, more than the {MAX_PERSONS_PER_FRAME} this tool accepts in one frame", instances.len()),
            ));
        }
        let in_frame = by_frame.entry(frame).or_default();
        for (j, inst) in instances.iter().enumerate() {
            let place = format!("{place} instances[{j}]");
            let kps =
                inst.get("keypoints").and_then(Value::as_array).ok_or_else(|| err(name, &place, "keypoints must be a list of [x, y]"))?;
            let scores =
                inst.get("keypoint_scores").and_then(Value::as_array).ok_or_else(|| err(name, &place, "keypoint_scores must be a list"))?;
            if !COUNTS.contains(&kps.len()) || scores.len() != kps.len() {
                return Err(err(
                    name,
                    &place,
                    format!("{} keypoints and {} scores; MMPose writes 17, 26, 133 or 136 of each", kps.len(), scores.len()),
                ));
            }
            let mut keypoints = Vec::with_capacity(17);
            for k in 0..17 {
                let xy = kps[k].as_array().filter(|a| a.len() == 2).and_then(|a| Some([number(&a[0])?, number(&a[1])?]));
                let s = number(&scores[k]);
                let (Some([x, y]), Some(s)) = (xy, s) else {
                    return Err(err(name, format!("{place} keypoint {k}"), "must be [x, y] numbers with a number score"));
                };
                if !x.is_finite() || !y.is_finite() || !s.is_finite() || s < 0.0 {
                    return Err(err(
                        name,
                        format!("{place} keypoint {k}"),
                        format!("must be finite with a score >= 0, found ({x}, {y}, {s})"),
                    ));
                }
                if s > 1.0 {
                    skipped.clamped_scores += 1;
                }
                keypoints.push(Keypoint2 { x, y, score: s.min(1.0) });
            }
            let bbox = match inst.get("bbox") {
                None | Some(Value::Null) => None,
                Some(b) => {
                    let b = match b.as_array() {
                        Some(a) if a.len() == 1 && a[0].is_array() => &a[0],
                        _ => b,
                    };
                    let v: Option<Vec<f32>> = b.as_array().filter(|a| a.len() == 4).map(|a| a.iter().filter_map(number).collect());
                    match v.filter(|v| v.len() == 4 && v.iter().all(|x| x.is_finite())) {
                        Some(v) if v[2] >= v[0] && v[3] >= v[1] => Some([v[0], v[1], v[2] - v[0], v[3] - v[1]]),
                        _ => return Err(err(name, &place, "bbox must be [x1, y1, x2, y2] with x2 >= x1 and y2 >= y1")),
                    }
                }
            };
            let score = match inst.get("bbox_score") {
                Some(s) => number(s).filter(|s| s.is_finite()).ok_or_else(|| err(name, &place, "bbox_score must be a number"))?,
                None => keypoints.iter().map(|k| k.score).sum::<f32>() / 17.0,
            };
            let track_id = inst.get("track_id").and_then(Value::as_i64);
            if in_frame.len() >= MAX_PERSONS_PER_FRAME {
                return Err(err(
                    name,
                    &place,
                    format!("frame {frame} has more than the {MAX_PERSONS_PER_FRAME} instances this tool accepts"),
                ));
            }
            in_frame.push(PersonDetection { keypoints, score, bbox, track_id, embedding: None });
        }
    }
    let (Some(&first), Some(&last)) = (by_frame.keys().next(), by_frame.keys().last()) else {
        return Ok(Detections { layout: Layout::Coco17, frames: vec![], skipped });
    };
    if last - first >= MAX_FRAMES as u64 {
        return Err(err(name, "frame_id", format!("frames {first} to {last} span more than the {MAX_FRAMES} frames this tool accepts")));
    }
    let frames = (first..=last).map(|f| DetectionFrame { frame: f, detections: by_frame.remove(&f).unwrap_or_default() }).collect();
    Ok(Detections { layout: Layout::Coco17, frames, skipped })
}

/// The [`Reader`] of MMPose predictions.
pub struct MmPoseReader;

impl Reader for MmPoseReader {
    fn name(&self) -> &'static str {
        "mmpose"
    }

    fn title(&self) -> &'static str {
        "MMPose predictions"
    }

    fn sniff(&self, head: &Head) -> bool {
        head.first == Some(b'{') && head.contains("\"instance_info\"")
    }

    fn read(&self, bytes: &[u8], source_name: &str, _threshold: f32) -> Result<Input, FormatError> {
        Ok(Input::Detections(mmpose_from_bytes(bytes, source_name)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::detect;

    fn instance(points: usize, score: f32, x0: f32) -> String {
        let kps: Vec<String> = (0..points).map(|j| format!("[{}, {}]", x0 + j as f32, 20 + j)).collect();
        let scores: Vec<String> = (0..points).map(|_| score.to_string()).collect();
        format!(
            "{{\"keypoints\": [{}], \"keypoint_scores\": [{}], \"bbox\": [[10, 20, 40, 100]], \"bbox_score\": 0.97}}",
            kps.join(", "),
            scores.join(", ")
        )
    }

    fn file(frames: &[(u64, Vec<String>)]) -> String {
        let f: Vec<String> =
            frames.iter().map(|(id, inst)| format!("{{\"frame_id\": {id}, \"instances\": [{}]}}", inst.join(", "))).collect();
        format!("{{\"meta_info\": {{\"dataset_name\": \"coco\"}}, \"instance_info\": [{}]}}", f.join(", "))
    }

    #[test]
    fn frames_instances_and_boxes_are_read() {
        let text = file(&[(1, vec![instance(17, 0.9, 100.0), instance(133, 1.02, 300.0)]), (3, vec![instance(26, 0.5, 100.0)])]);
        assert_eq!(detect(&Head::of(text.as_bytes())).name(), "mmpose");
        let d = mmpose_from_bytes(text.as_bytes(), "p.json").unwrap();
        let frames: Vec<(u64, usize)> = d.frames.iter().map(|f| (f.frame, f.detections.len())).collect();
        assert_eq!(frames, [(1, 2), (2, 0), (3, 1)]);
        let p = &d.frames[0].detections[1];
        assert_eq!((p.keypoints.len(), p.keypoints[16].x), (17, 316.0), "the first 17 of 133 points");
        assert_eq!(p.bbox, Some([10.0, 20.0, 30.0, 80.0]), "x1 y1 x2 y2 -> x y w h");
        assert_eq!((p.score, d.skipped.clamped_scores), (0.97, 17));
    }

    #[test]
    fn bad_predictions_name_the_place() {
        let cases = [
            (file(&[(1, vec![instance(18, 0.9, 0.0)])]), "instance_info[0] instances[0]: 18 keypoints and 18 scores"),
            (file(&[(1, vec![instance(17, -0.5, 0.0)])]), "instance_info[0] instances[0] keypoint 0: must be finite with a score >= 0"),
            ("{\"instance_info\": 3}".into(), "instance_info: must be a list of frames"),
            (
                file(&[(1, vec![instance(17, 0.9, 0.0).replace("[[10, 20, 40, 100]]", "[40, 20, 10, 100]")])]),
                "bbox must be [x1, y1, x2, y2]",
            ),
        ];
        for (text, want) in cases {
            let e = mmpose_from_bytes(text.as_bytes(), "p.json").unwrap_err().to_string();
            assert!(e.starts_with("p.json: ") && e.contains(want), "{e}\nwanted: {want}");
        }
    }
}
