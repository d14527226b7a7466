//! Multi-person tracking of 2D pose detections that carry no identities, ByteTrack style, so
//! that detector output can become a `potr3d.tracks2d.v1` file.
//!
//! - [`Tracker`] is the online tracker: high-confidence detections are matched first (against
//!   tracked, tentative and lost tracks, which re-identifies a lost track after a gap of up to
//!   `max_lost_frames`), low-confidence ones second (only against tracks matched in the
//!   previous frame), unmatched high-confidence detections start tracks. Matching is an optimal
//!   (Hungarian, [`hungarian`]) assignment on a similarity that combines box IoU, pose
//!   similarity (COCO OKS) and, when the detections carry them, appearance embeddings
//!   (cosine), weighted 0.3 / 0.3 / 0.4 by default as in the POTR-3D paper's appendix.
//!   **When a term is unavailable for a pair (no embeddings, or no keypoint confidently visible
//!   in both) it is left out and the remaining weights are renormalised**: without embeddings
//!   the default is 0.5 IoU / 0.5 OKS. The low-confidence stage never uses appearance.
//!   Motion prediction is a constant velocity of the box centre (keypoints move with it), or
//!   none ([`Motion`]).
//! - [`track_sequence`] tracks a whole clip and keeps confirmed tracks only.
//! - [`select_tracks`] keeps at most N tracks (the N with the largest total detection score,
//!   ties to the earlier start) after dropping short or low-scoring ones; [`to_frames2d`]
//!   writes the result as `potr3d.tracks2d.v1` frames.
//! - [`track_detections`] is the whole step from a detector's output as
//!   `potr3d_core::formats` reads it to tracks: the detector's ids when every detection has
//!   one, [`track_sequence`] otherwise; [`input::read_input`] the whole way from any input
//!   file or folder to tracks.
//!
//! Everything is deterministic, and the result does not depend on the order of the
//! detections within a frame: they are sorted internally by (score descending, box, keypoints,
//! embedding) before matching.
//!
//! ```
//! use potr3d_track::{track_sequence, select_tracks, Detection, Keypoint2, SelectConfig, TrackerConfig};
//!
//! // One person walking right, seen for 10 frames, box derived from the keypoints.
//! let frames: Vec<Vec<Detection>> = (0..10)
//!     .map(|t| {
//!         let keypoints = (0..17)
//!             .map(|k| Keypoint2 { x: 100.0 + 4.0 * t as f32 + (k % 3) as f32 * 15.0, y: 50.0 + 12.0 * k as f32, score: 0.9 })
//!             .collect();
//!         vec![Detection { keypoints, score: 0.9, bbox: None, embedding: None }]
//!     })
//!     .collect();
//! let ids = track_sequence(&frames, &TrackerConfig::default()).unwrap();
//! assert!(ids.iter().all(|f| f == &vec![Some(0)]));
//! let kept = select_tracks(&frames, &ids, &SelectConfig { max_tracks: Some(1), min_length: 5, ..Default::default() }).unwrap();
//! assert_eq!(kept, ids);
//! ```

mod config;
mod detection;
mod error;
mod from_detections;
mod hungarian;
pub mod input;
mod select;
mod tracker;

pub use config::{Motion, TrackerConfig, Weights, COCO17_SIGMAS};
pub use detection::Detection;
pub use error::TrackError;
pub use from_detections::{track_detections, TrackedDetections};
pub use hungarian::hungarian;
pub use potr3d_core::skeleton::Keypoint2;
pub use select::{select_tracks, summarize_tracks, to_frames2d, SelectConfig, TrackSummary};
pub use tracker::{track_sequence, TrackId, Tracker};
