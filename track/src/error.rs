//! The one error type of the crate.

/// What can go wrong when tracking or selecting tracks. Every variant names the problem in
/// words; frame and detection indices are positions in the caller's input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// A `TrackerConfig` or `SelectConfig` field is out of range.
    #[error("invalid config: {0}")]
    Config(String),
    /// `Tracker::update` was called with a frame index that does not increase.
    #[error("frame {frame} comes after frame {previous}: frame indices must increase")]
    FrameOrder { frame: u64, previous: u64 },
    /// A detection is malformed (non-finite values, no keypoints and no box, a keypoint or
    /// embedding count that differs from earlier detections).
    #[error("frame {frame} detection {index}: {problem}")]
    Detection { frame: u64, index: usize, problem: String },
    /// Inputs of a whole-sequence function do not line up (frame or detection counts differ,
    /// an id twice in one frame).
    #[error("{0}")]
    Input(String),
}
