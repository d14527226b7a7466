//! What a detector's output becomes once read: person detections frame by frame, with the
//! detector's identities when it tracked them. Making tracks of them is the tracker's step
//! (`potr3d_track::track_detections`), so this crate needs no tracker.

use crate::skeleton::{Keypoint2, Layout};

/// Person detections of a whole video, as a detector [`super::Reader`] returns them.
#[derive(Debug, Clone, PartialEq)]
pub struct Detections {
    /// The keypoint layout of every detection.
    pub layout: Layout,
    /// Every frame from the first to the last that has a detection, empty ones included, in
    /// increasing order: the tracker counts time in frames, so none may be missing.
    pub frames: Vec<DetectionFrame>,
    /// What the reader skipped, for the user's information.
    pub skipped: Skipped,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DetectionFrame {
    pub frame: u64,
    pub detections: Vec<PersonDetection>,
}

/// One person found in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonDetection {
    /// `layout.keypoint_count()` keypoints, in pixels.
    pub keypoints: Vec<Keypoint2>,
    pub score: f32,
    /// x, y, width, height in pixels.
    pub bbox: Option<[f32; 4]>,
    /// The detector's identity for the person, when it tracked.
    pub track_id: Option<i64>,
    /// An appearance feature, when the detector gives one.
    pub embedding: Option<Vec<f32>>,
}

/// Detections a reader skipped, for the user's information.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Skipped {
    /// Detections of something other than a person.
    pub other_categories: usize,
    /// Empty detections: placeholders whose keypoints are all zero (x, y and score), and OpenPose
    /// persons with no keypoints at all.
    pub empty: usize,
    /// Keypoint scores above 1 (AlphaPose writes up to about 1.1) read as 1; not skipped, counted
    /// for the warning.
    pub clamped_scores: usize,
}

impl Detections {
    /// The number of person detections in all frames.
    pub fn count(&self) -> usize {
        self.frames.iter().map(|f| f.detections.len()).sum()
    }

    /// True when every detection carries the detector's identity (so no tracking is needed).
    pub fn all_identified(&self) -> bool {
        self.frames.iter().flat_map(|f| &f.detections).all(|d| d.track_id.is_some())
    }
}
