//! Reading AlphaPose's results file (`alphapose-results.json`): a JSON list of
//! `{"image_id": "35.jpg", "category_id": 1, "keypoints": [x, y, score] x P, "score", "box"?, "idx"?}`,
//! the COCO results format in AlphaPose's dialect:
//! - P is 17 (COCO-17), 26 (Halpe-26), 133 (COCO-WholeBody) or 136 (Halpe-136); each starts with
//!   the 17 COCO body points in COCO order, which are the points read (the others are face,
//!   hands, feet and extra centre points the lifter does not take);
//! - keypoint scores slightly above 1 (AlphaPose's heatmap scores, seen up to 1.13) are read
//!   as 1 and counted ([`super::Skipped::clamped_scores`]); negative or non-finite scores stay
//!   errors; the person `score` is any finite number (AlphaPose's run to 3.3);
//! - `box` ([x, y, width, height]) is the box and `idx` (with `--pose_track`, an integer or a
//!   list of one) the track identity;
//! - frames come from `image_id` as in COCO results (`"35.jpg"` is frame 35), gaps stay gaps.

use super::coco::{as_input, detections_from_bytes, Dialect};
use super::{FormatError, Head, Input, Reader};

const ALPHAPOSE: Dialect = Dialect {
    title: "AlphaPose results",
    list_name: "AlphaPose",
    keypoint_counts: &[17, 26, 133, 136],
    bbox_key: "box",
    id_keys: &["idx", "track_id"],
    clamp_scores_above_one: true,
};

/// The [`Reader`] of AlphaPose results.
pub struct AlphaPoseReader;

impl Reader for AlphaPoseReader {
    fn name(&self) -> &'static str {
        "alphapose"
    }

    fn title(&self) -> &'static str {
        ALPHAPOSE.title
    }

    fn sniff(&self, head: &Head) -> bool {
        // A JSON list whose detections carry AlphaPose's own keys ("box", "idx"; COCO results
        // write "bbox" and no "idx").
        head.first == Some(b'[') && (head.contains("\"idx\"") || head.contains("\"box\""))
    }

    fn read(&self, bytes: &[u8], source_name: &str, _threshold: f32) -> Result<Input, FormatError> {
        let (frames, skipped) = detections_from_bytes(bytes, source_name, &ALPHAPOSE)?;
        Ok(as_input(frames, skipped))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::{detect, Detections};

    /// One AlphaPose detection of `points` keypoints, each at (10 + j, 20 + j) with `score`.
    fn det(image_id: &str, points: usize, score: f32, idx: &str) -> String {
        let kps: Vec<String> = (0..points).map(|j| format!("{}, {}, {score}", 10 + j, 20 + j)).collect();
        format!(
            "{{\"image_id\": \"{image_id}\", \"category_id\": 1, \"keypoints\": [{}], \"score\": 2.7, \"box\": [1, 2, 30, 40]{idx}}}",
            kps.join(", ")
        )
    }

    fn read(text: &str) -> Result<Detections, FormatError> {
        match AlphaPoseReader.read(text.as_bytes(), "ap.json", 0.3)? {
            Input::Detections(d) => Ok(d),
            Input::Tracked(_) => unreachable!("a detector reader"),
        }
    }

    #[test]
    fn every_layout_gives_its_coco17_body_points() {
        for points in [17, 26, 133, 136] {
            let d = read(&format!("[{}]", det("5.jpg", points, 0.9, ""))).unwrap();
            assert_eq!(d.frames.len(), 1, "{points}");
            let p = &d.frames[0].detections[0];
            assert_eq!(p.keypoints.len(), 17);
            assert_eq!((p.keypoints[16].x, p.keypoints[16].y), (26.0, 36.0), "{points}: the 17th point is COCO's right ankle");
            assert_eq!(p.bbox, Some([1.0, 2.0, 30.0, 40.0]));
            assert_eq!(p.score, 2.7);
        }
        // Negative control: a count no AlphaPose layout has.
        let e = read(&format!("[{}]", det("5.jpg", 18, 0.9, ""))).unwrap_err().to_string();
        assert!(e.contains("[0]: keypoints has 54 numbers; AlphaPose results writes 51, 78, 399, 408"), "{e}");
    }

    #[test]
    fn scores_above_one_are_clamped_and_counted_negative_ones_refused() {
        let d = read(&format!("[{}, {}]", det("0.jpg", 26, 1.05, ""), det("1.jpg", 26, 0.5, ""))).unwrap();
        assert_eq!(d.skipped.clamped_scores, 17, "the 17 body points of the first detection");
        assert!(d.frames[0].detections[0].keypoints.iter().all(|k| k.score == 1.0));
        assert!(d.frames[1].detections[0].keypoints.iter().all(|k| k.score == 0.5));
        let e = read(&format!("[{}]", det("0.jpg", 26, -0.2, ""))).unwrap_err().to_string();
        assert!(e.contains("score must be in [0, 1], found -0.2"), "{e}");
    }

    #[test]
    fn idx_is_the_identity_and_gaps_stay_gaps() {
        let d = read(&format!("[{}, {}]", det("3.jpg", 17, 0.9, ", \"idx\": 4"), det("6.jpg", 17, 0.9, ", \"idx\": [7]"))).unwrap();
        let frames: Vec<u64> = d.frames.iter().map(|f| f.frame).collect();
        assert_eq!(frames, [3, 4, 5, 6]);
        assert!(d.frames[1].detections.is_empty() && d.frames[2].detections.is_empty());
        assert_eq!(d.frames[0].detections[0].track_id, Some(4));
        assert_eq!(d.frames[3].detections[0].track_id, Some(7));
    }

    #[test]
    fn detected_from_its_own_keys_not_from_coco_results() {
        let ap = format!("[{}]", det("0.jpg", 26, 0.9, ", \"idx\": 1"));
        assert_eq!(detect(&Head::of(ap.as_bytes())).name(), "alphapose");
        // Negative control: COCO results (a "bbox", no "idx") stay COCO's.
        let coco = "[{\"image_id\": 1, \"category_id\": 1, \"keypoints\": [], \"score\": 1, \"bbox\": [0, 0, 1, 1]}]";
        assert_eq!(detect(&Head::of(coco.as_bytes())).name(), "coco");
    }
}
