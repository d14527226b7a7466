//! Post-processing of whole-sequence assignments: per-track summaries, keeping at most N tracks,
//! dropping short or unconfident ones, and conversion to the `potr3d.tracks2d.v1` frames.

use crate::detection::Detection;
use crate::error::TrackError;
use potr3d_core::formats::{Frame2d, Person2d};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One track of a whole-sequence assignment.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackSummary {
    pub id: i64,
    /// Index of the first and last frame with a detection of this track.
    pub first_frame: usize,
    pub last_frame: usize,
    /// Number of frames with a detection of this track (gaps not counted).
    pub length: usize,
    /// Sum of the detection scores of the track.
    pub total_score: f64,
    /// `total_score / length`.
    pub mean_score: f64,
}

/// Which tracks [`select_tracks`] keeps. The default keeps everything.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// Keep at most this many tracks (`None`: no limit). Default `None`.
    pub max_tracks: Option<usize>,
    /// Drop tracks with fewer than this many detected frames. Default 0.
    pub min_length: usize,
    /// Drop tracks whose mean detection score is below this. Default 0.
    pub min_mean_score: f64,
}

impl Default for SelectConfig {
    fn default() -> Self {
        SelectConfig { max_tracks: None, min_length: 0, min_mean_score: 0.0 }
    }
}

fn check_shapes(frames: &[Vec<Detection>], assignments: &[Vec<Option<i64>>]) -> Result<(), TrackError> {
    if frames.len() != assignments.len() {
        return Err(TrackError::Input(format!("{} frames of detections but {} of assignments", frames.len(), assignments.len())));
    }
    for (f, (d, a)) in frames.iter().zip(assignments).enumerate() {
        if d.len() != a.len() {
            return Err(TrackError::Input(format!("frame {f}: {} detections but {} assignments", d.len(), a.len())));
        }
        let mut seen: Vec<i64> = a.iter().flatten().copied().collect();
        seen.sort_unstable();
        if let Some(w) = seen.windows(2).find(|w| w[0] == w[1]) {
            return Err(TrackError::Input(format!("frame {f}: id {} is assigned twice", w[0])));
        }
    }
    Ok(())
}

/// Per-track summaries of a whole-sequence assignment (as returned by
/// [`crate::track_sequence`]), in increasing id order.
pub fn summarize_tracks(frames: &[Vec<Detection>], assignments: &[Vec<Option<i64>>]) -> Result<Vec<TrackSummary>, TrackError> {
    check_shapes(frames, assignments)?;
    let mut by_id: BTreeMap<i64, TrackSummary> = BTreeMap::new();
    for (f, (dets, ids)) in frames.iter().zip(assignments).enumerate() {
        for (d, id) in dets.iter().zip(ids) {
            let Some(id) = *id else { continue };
            let s =
                by_id.entry(id).or_insert(TrackSummary { id, first_frame: f, last_frame: f, length: 0, total_score: 0.0, mean_score: 0.0 });
            s.last_frame = f;
            s.length += 1;
            s.total_score += d.score as f64;
        }
    }
    Ok(by_id
        .into_values()
        .map(|mut s| {
            s.mean_score = s.total_score / s.length as f64;
            s
        })
        .collect())
}

/// Keeps the tracks chosen by `cfg` and sets the assignments of every other track to `None`
/// (ids are not renumbered).
///
/// The rule, in this order:
/// 1. drop tracks with fewer than `min_length` detected frames, or a mean detection score
///    below `min_mean_score`;
/// 2. rank the remaining tracks by total detection score (the sum of the scores of their
///    detections, so long and confident tracks come first), ties broken by the earlier first
///    frame, then by the smaller id;
/// 3. keep the first `max_tracks` of that ranking.
pub fn select_tracks(
    frames: &[Vec<Detection>],
    assignments: &[Vec<Option<i64>>],
    cfg: &SelectConfig,
) -> Result<Vec<Vec<Option<i64>>>, TrackError> {
    if !cfg.min_mean_score.is_finite() {
        return Err(TrackError::Config(format!("min_mean_score must be finite, found {}", cfg.min_mean_score)));
    }
    let mut tracks: Vec<TrackSummary> = summarize_tracks(frames, assignments)?
        .into_iter()
        .filter(|s| s.length >= cfg.min_length && s.mean_score >= cfg.min_mean_score)
        .collect();
    tracks.sort_by(|a, b| b.total_score.total_cmp(&a.total_score).then(a.first_frame.cmp(&b.first_frame)).then(a.id.cmp(&b.id)));
    tracks.truncate(cfg.max_tracks.unwrap_or(usize::MAX));
    let keep: std::collections::BTreeSet<i64> = tracks.iter().map(|s| s.id).collect();
    Ok(assignments.iter().map(|ids| ids.iter().map(|id| id.filter(|id| keep.contains(id))).collect()).collect())
}

/// The tracked detections as `potr3d.tracks2d.v1` frames (`frame` = `first_frame + index`),
/// people in increasing id order; detections without an id are left out. The keypoints are
/// written as they are, so the caller picks the file's `layout` to match them.
pub fn to_frames2d(frames: &[Vec<Detection>], assignments: &[Vec<Option<i64>>], first_frame: u64) -> Result<Vec<Frame2d>, TrackError> {
    check_shapes(frames, assignments)?;
    Ok(frames
        .iter()
        .zip(assignments)
        .enumerate()
        .map(|(f, (dets, ids))| {
            let mut people: Vec<Person2d> = dets
                .iter()
                .zip(ids)
                .filter_map(|(d, id)| id.map(|id| Person2d { id, keypoints: d.keypoints.iter().map(|k| [k.x, k.y, k.score]).collect() }))
                .collect();
            people.sort_by_key(|p| p.id);
            Frame2d { frame: first_frame + f as u64, people }
        })
        .collect())
}
