//! The step from a detector's output, as `potr3d_core::formats` reads it, to tracks: the
//! detector's own identities when every detection has one, the tracker's otherwise.

use crate::config::TrackerConfig;
use crate::detection::Detection;
use crate::error::TrackError;
use crate::select::to_frames2d;
use crate::tracker::track_sequence;
use potr3d_core::formats::{Detections, Frame2d, Person2d};

/// [`track_detections`]'s result.
#[derive(Debug, Clone)]
pub struct TrackedDetections {
    /// One `potr3d.tracks2d.v1` frame per frame of the detections, in the detections' layout.
    pub frames: Vec<Frame2d>,
    /// False when the detector's ids were used as they are.
    pub by_tracker: bool,
}

impl TrackedDetections {
    /// The number of distinct identities.
    pub fn track_count(&self) -> usize {
        let mut ids: Vec<i64> = self.frames.iter().flat_map(|f| f.people.iter().map(|p| p.id)).collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    }
}

/// Tracks `detections`: when every detection carries a `track_id` those are the identities
/// (trusting the detector's tracker, and keeping every detection); otherwise [`track_sequence`]
/// with `cfg` assigns them, and the detections it leaves unassigned are dropped (see
/// [`to_frames2d`]).
pub fn track_detections(detections: &Detections, cfg: &TrackerConfig) -> Result<TrackedDetections, TrackError> {
    if detections.all_identified() {
        let frames = detections
            .frames
            .iter()
            .map(|f| Frame2d {
                frame: f.frame,
                people: f
                    .detections
                    .iter()
                    .map(|d| Person2d {
                        id: d.track_id.expect("all identified"),
                        keypoints: d.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect(),
                    })
                    .collect(),
            })
            .collect();
        return Ok(TrackedDetections { frames, by_tracker: false });
    }
    let dets: Vec<Vec<Detection>> = detections
        .frames
        .iter()
        .map(|f| {
            f.detections
                .iter()
                .map(|d| Detection { keypoints: d.keypoints.clone(), score: d.score, bbox: d.bbox, embedding: d.embedding.clone() })
                .collect()
        })
        .collect();
    let ids = track_sequence(&dets, cfg)?;
    // `Detections::frames` has no gaps, so the frames are numbered from the first.
    let first = detections.frames.first().map_or(0, |f| f.frame);
    Ok(TrackedDetections { frames: to_frames2d(&dets, &ids, first)?, by_tracker: true })
}

#[cfg(test)]
mod tests {
    use super::*;
    use potr3d_core::formats::{DetectionFrame, PersonDetection, Skipped};
    use potr3d_core::skeleton::{Keypoint2, Layout};

    /// One person walking right for `n` frames from frame 10, with the given id on every
    /// detection.
    fn walker(n: u64, id: Option<i64>) -> Detections {
        let frames = (0..n)
            .map(|t| {
                let keypoints = (0..17)
                    .map(|k| Keypoint2 { x: 100.0 + 4.0 * t as f32 + (k % 3) as f32 * 15.0, y: 50.0 + 12.0 * k as f32, score: 0.9 })
                    .collect();
                DetectionFrame {
                    frame: 10 + t,
                    detections: vec![PersonDetection { keypoints, score: 0.9, bbox: None, track_id: id, embedding: None }],
                }
            })
            .collect();
        Detections { layout: Layout::Coco17, frames, skipped: Skipped::default() }
    }

    #[test]
    fn detector_ids_are_kept_and_others_are_tracked() {
        let given = track_detections(&walker(8, Some(42)), &TrackerConfig::default()).unwrap();
        assert!(!given.by_tracker);
        assert_eq!(given.track_count(), 1);
        assert!(given.frames.iter().all(|f| f.people.len() == 1 && f.people[0].id == 42));
        let tracked = track_detections(&walker(8, None), &TrackerConfig::default()).unwrap();
        assert!(tracked.by_tracker);
        assert_eq!(tracked.track_count(), 1);
        assert_eq!(tracked.frames.iter().map(|f| f.frame).collect::<Vec<_>>(), (10..18).collect::<Vec<_>>());
        // The same keypoints either way.
        for (a, b) in given.frames.iter().zip(&tracked.frames) {
            assert_eq!(a.people[0].keypoints, b.people[0].keypoints);
        }
    }
}
