//! Tracker settings, with the defaults documented field by field.

use crate::error::TrackError;
use serde::{Deserialize, Serialize};

/// COCO's per-keypoint OKS sigmas, in COCO-17 order (nose, eyes, ears, shoulders, elbows,
/// wrists, hips, knees, ankles). Used by default when detections carry 17 keypoints.
pub const COCO17_SIGMAS: [f32; 17] =
    [0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089];

/// Weights of the three similarity terms. They need not sum to 1: the similarity of a
/// (track, detection) pair is `sum(w_k * s_k) / sum(w_k)` over the terms available for that
/// pair, so a missing term (no embeddings, no keypoint confidently visible in both) is dropped
/// and the remaining weights are renormalised.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Weights {
    /// Box IoU (predicted track box against detection box). Default 0.3.
    pub iou: f32,
    /// Object keypoint similarity (OKS) of the predicted track pose and the detection. Default 0.3.
    pub oks: f32,
    /// Cosine similarity of appearance embeddings (clamped at 0), only when both the track and
    /// the detection have one. Default 0.4.
    pub appearance: f32,
}

impl Default for Weights {
    /// 0.3 / 0.3 / 0.4, the combination the POTR-3D paper's appendix found best. Without
    /// embeddings this renormalises to 0.5 IoU / 0.5 OKS.
    fn default() -> Self {
        Weights { iou: 0.3, oks: 0.3, appearance: 0.4 }
    }
}

/// How a track's position is predicted for the frame being matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// No prediction: a track is compared at its last observed box and pose.
    None,
    /// Constant velocity of the box centre: the box keeps its last size and moves by
    /// `velocity * frames since last seen`; the keypoints are translated with the centre (they
    /// get no velocity of their own). The velocity is the centre displacement per frame between
    /// consecutive matches, smoothed by `velocity_smoothing`.
    ConstantVelocity,
}

/// Settings of [`crate::Tracker`]. Every field has a default (`TrackerConfig::default()`, and
/// missing fields when deserialising).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Detections scoring at least this are "high": matched first, against every live track
    /// (tentative, tracked and lost), and the only ones that can start a track. Default 0.6.
    pub high_score: f32,
    /// Detections scoring at least this but below `high_score` are "low": matched second, only
    /// against confirmed tracks that were matched in the previous update and are still
    /// unmatched. Below `low_score` a detection is ignored. Default 0.1.
    pub low_score: f32,
    /// Similarity weights. Default 0.3 IoU / 0.3 OKS / 0.4 appearance.
    pub weights: Weights,
    /// Smallest similarity for a match in the first (high-score) stage. Default 0.3.
    pub min_similarity_high: f32,
    /// Smallest similarity for a match in the second (low-score) stage. This stage uses IoU and
    /// OKS only (appearance of partly hidden people is unreliable), renormalised. Default 0.4.
    pub min_similarity_low: f32,
    /// A confirmed track that is not matched becomes lost; it can be re-identified (same id) as
    /// long as it has been missing for at most this many frames, and is dropped afterwards.
    /// Default 30.
    pub max_lost_frames: u32,
    /// A new track is tentative until it has been matched in this many frames in a row
    /// (counting its first); a tentative track that misses a frame is dropped. 1 confirms
    /// tracks at birth. Default 3.
    pub min_hits: u32,
    /// Motion prediction. Default `ConstantVelocity`.
    pub motion: Motion,
    /// Weight of the newest velocity measurement in the exponential smoothing of a track's
    /// velocity, in (0, 1]; 1 uses the latest displacement only. Default 0.3.
    pub velocity_smoothing: f32,
    /// Weight of the track's previous embedding when a high-score detection's embedding is
    /// folded in (exponential moving average, renormalised), in [0, 1). Default 0.9.
    pub embedding_momentum: f32,
    /// Per-keypoint OKS sigmas, one per keypoint. `None` (the default) uses [`COCO17_SIGMAS`]
    /// for 17 keypoints and `uniform_sigma` for every keypoint for any other count.
    pub oks_sigmas: Option<Vec<f32>>,
    /// The OKS sigma of every keypoint when `oks_sigmas` is `None` and the count is not 17.
    /// Default 0.07 (about the mean of COCO's sigmas).
    pub uniform_sigma: f32,
    /// Keypoints below this confidence are ignored by OKS and by box derivation. Default 0.3.
    pub keypoint_threshold: f32,
    /// When a detection has no box, it is the box of its confident keypoints (all keypoints if
    /// none is confident) grown on every side by this fraction of its larger side. Default 0.1.
    pub bbox_margin: f32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            high_score: 0.6,
            low_score: 0.1,
            weights: Weights::default(),
            min_similarity_high: 0.3,
            min_similarity_low: 0.4,
            max_lost_frames: 30,
            min_hits: 3,
            motion: Motion::ConstantVelocity,
            velocity_smoothing: 0.3,
            embedding_momentum: 0.9,
            oks_sigmas: None,
            uniform_sigma: 0.07,
            keypoint_threshold: 0.3,
            bbox_margin: 0.1,
        }
    }
}

impl TrackerConfig {
    /// Checks every field; `Tracker::new` calls it.
    pub fn validate(&self) -> Result<(), TrackError> {
        let bad = |m: String| Err(TrackError::Config(m));
        let finite = [
            ("high_score", self.high_score),
            ("low_score", self.low_score),
            ("min_similarity_high", self.min_similarity_high),
            ("min_similarity_low", self.min_similarity_low),
            ("keypoint_threshold", self.keypoint_threshold),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return bad(format!("{name} must be finite, found {v}"));
            }
        }
        if self.low_score > self.high_score {
            return bad(format!("low_score {} is above high_score {}", self.low_score, self.high_score));
        }
        let w = self.weights;
        for (name, v) in [("weights.iou", w.iou), ("weights.oks", w.oks), ("weights.appearance", w.appearance)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a finite number >= 0, found {v}"));
            }
        }
        if w.iou + w.oks + w.appearance <= 0.0 {
            return bad("the similarity weights are all 0".into());
        }
        for (name, v) in [("min_similarity_high", self.min_similarity_high), ("min_similarity_low", self.min_similarity_low)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], found {v}"));
            }
        }
        if self.min_hits == 0 {
            return bad("min_hits must be at least 1".into());
        }
        if !(self.velocity_smoothing > 0.0 && self.velocity_smoothing <= 1.0) {
            return bad(format!("velocity_smoothing must be in (0, 1], found {}", self.velocity_smoothing));
        }
        if !(self.embedding_momentum >= 0.0 && self.embedding_momentum < 1.0) {
            return bad(format!("embedding_momentum must be in [0, 1), found {}", self.embedding_momentum));
        }
        if !(self.uniform_sigma.is_finite() && self.uniform_sigma > 0.0) {
            return bad(format!("uniform_sigma must be a finite number > 0, found {}", self.uniform_sigma));
        }
        if let Some(s) = &self.oks_sigmas {
            if let Some((i, v)) = s.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
                return bad(format!("oks_sigmas[{i}] must be a finite number > 0, found {v}"));
            }
        }
        if !(self.bbox_margin.is_finite() && self.bbox_margin >= 0.0) {
            return bad(format!("bbox_margin must be a finite number >= 0, found {}", self.bbox_margin));
        }
        Ok(())
    }

    /// The OKS sigmas for `k` keypoints (see `oks_sigmas`).
    pub(crate) fn sigmas_for(&self, k: usize) -> Result<Vec<f32>, String> {
        match &self.oks_sigmas {
            Some(s) if s.len() == k => Ok(s.clone()),
            Some(s) => Err(format!("{k} keypoints, but oks_sigmas has {}", s.len())),
            None if k == 17 => Ok(COCO17_SIGMAS.to_vec()),
            None => Ok(vec![self.uniform_sigma; k]),
        }
    }
}
