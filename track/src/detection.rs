//! The tracker's input, and what it derives from it (boxes, canonical order, similarity).

use crate::config::TrackerConfig;
use potr3d_core::skeleton::Keypoint2;
use std::cmp::Ordering;

/// One person found in one frame by a 2D pose detector, without identity.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Keypoints in pixels, any count K (17 COCO, 15 body15, ...), the same K for every
    /// detection given to one tracker. May be empty when `bbox` is given.
    pub keypoints: Vec<Keypoint2>,
    /// Detection score (typically in [0, 1]); compared with `high_score` / `low_score`.
    pub score: f32,
    /// Box `[x, y, w, h]` in pixels (top-left corner and size). When `None` it is derived from
    /// the confident keypoints with a margin (see `TrackerConfig::bbox_margin`).
    pub bbox: Option<[f32; 4]>,
    /// Appearance embedding (any length, the same for every detection that has one). Compared
    /// by cosine similarity; an all-zero vector counts as no embedding.
    pub embedding: Option<Vec<f32>>,
}

impl Detection {
    /// The box the tracker uses: `bbox`, or the box of the keypoints whose score reaches
    /// `cfg.keypoint_threshold` (all keypoints when none does), grown on every side by
    /// `cfg.bbox_margin` times its larger side. `None` only without box and keypoints.
    pub fn effective_bbox(&self, cfg: &TrackerConfig) -> Option<[f32; 4]> {
        if let Some(b) = self.bbox {
            return Some(b);
        }
        if self.keypoints.is_empty() {
            return None;
        }
        let confident: Vec<&Keypoint2> = self.keypoints.iter().filter(|k| k.score >= cfg.keypoint_threshold).collect();
        let pts: Vec<&Keypoint2> = if confident.is_empty() { self.keypoints.iter().collect() } else { confident };
        let (mut x0, mut y0, mut x1, mut y1) = (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        for k in pts {
            x0 = x0.min(k.x);
            y0 = y0.min(k.y);
            x1 = x1.max(k.x);
            y1 = y1.max(k.y);
        }
        let pad = cfg.bbox_margin * (x1 - x0).max(y1 - y0);
        Some([x0 - pad, y0 - pad, x1 - x0 + 2.0 * pad, y1 - y0 + 2.0 * pad])
    }

    /// Problems that make the detection unusable, in words.
    pub(crate) fn problem(&self) -> Option<String> {
        if !self.score.is_finite() {
            return Some(format!("score must be finite, found {}", self.score));
        }
        if let Some((i, k)) = self.keypoints.iter().enumerate().find(|(_, k)| !(k.x.is_finite() && k.y.is_finite() && k.score.is_finite()))
        {
            return Some(format!("keypoint {i} is not finite: ({}, {}, {})", k.x, k.y, k.score));
        }
        match self.bbox {
            Some(b) if !(b.iter().all(|v| v.is_finite()) && b[2] >= 0.0 && b[3] >= 0.0) => {
                return Some(format!("bbox must be finite with w, h >= 0, found {b:?}"));
            }
            None if self.keypoints.is_empty() => return Some("no keypoints and no bbox".into()),
            _ => {}
        }
        if let Some(e) = &self.embedding {
            if e.is_empty() || !e.iter().all(|v| v.is_finite()) {
                return Some("embedding must be a non-empty vector of finite numbers".into());
            }
        }
        None
    }
}

/// A detection made ready for matching.
pub(crate) struct Prepared<'a> {
    pub index: usize,
    pub score: f32,
    pub bbox: [f32; 4],
    pub keypoints: &'a [Keypoint2],
    /// Unit-norm embedding.
    pub embedding: Option<Vec<f32>>,
}

pub(crate) fn unit(v: &[f32]) -> Option<Vec<f32>> {
    let n = v.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>().sqrt();
    if n > 0.0 && n.is_finite() {
        Some(v.iter().map(|x| (*x as f64 / n) as f32).collect())
    } else {
        None
    }
}

/// The canonical order of detections within a frame, so that results never depend on the
/// order the caller gives them in: score descending, then box, then keypoints, then embedding
/// (each compared lexicographically with `f32::total_cmp`), then presence of an embedding.
pub(crate) fn canonical_cmp(a: &Prepared, b: &Prepared) -> Ordering {
    let lex = |x: &[f32], y: &[f32]| {
        for (p, q) in x.iter().zip(y) {
            let o = p.total_cmp(q);
            if o != Ordering::Equal {
                return o;
            }
        }
        x.len().cmp(&y.len())
    };
    b.score
        .total_cmp(&a.score)
        .then_with(|| lex(&a.bbox, &b.bbox))
        .then_with(|| {
            let fa: Vec<f32> = a.keypoints.iter().flat_map(|k| [k.x, k.y, k.score]).collect();
            let fb: Vec<f32> = b.keypoints.iter().flat_map(|k| [k.x, k.y, k.score]).collect();
            lex(&fa, &fb)
        })
        .then_with(|| match (&a.embedding, &b.embedding) {
            (Some(x), Some(y)) => lex(x, y),
            (x, y) => x.is_some().cmp(&y.is_some()),
        })
}

/// Intersection over union of two `[x, y, w, h]` boxes; 0 when the union is empty.
pub(crate) fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let ix = ((a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0])).max(0.0);
    let iy = ((a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let union = a[2] * a[3] + b[2] * b[3] - inter;
    if union > 0.0 {
        (inter / union).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// COCO's object keypoint similarity over the keypoints confident in both poses:
/// `mean_i exp(-d_i^2 / (2 s^2 (2 sigma_i)^2))`, with `s^2` the mean of the two box areas
/// (at least 1 pixel). `None` when no keypoint is confident in both.
pub(crate) fn oks(a: &[Keypoint2], b: &[Keypoint2], area_a: f32, area_b: f32, sigmas: &[f32], threshold: f32) -> Option<f32> {
    let area = (0.5 * (area_a + area_b)).max(1.0);
    let mut sum = 0.0f32;
    let mut n = 0usize;
    for ((p, q), s) in a.iter().zip(b).zip(sigmas) {
        if p.score >= threshold && q.score >= threshold {
            let d2 = (p.x - q.x).powi(2) + (p.y - q.y).powi(2);
            let var = (2.0 * s).powi(2);
            sum += (-d2 / (2.0 * area * var)).exp();
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f32)
}

/// Cosine similarity of two unit vectors, clamped at 0.
pub(crate) fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>().clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_and_oks_basics() {
        assert_eq!(iou(&[0.0, 0.0, 10.0, 10.0], &[0.0, 0.0, 10.0, 10.0]), 1.0);
        assert!((iou(&[0.0, 0.0, 10.0, 10.0], &[5.0, 0.0, 10.0, 10.0]) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(iou(&[0.0, 0.0, 10.0, 10.0], &[20.0, 0.0, 10.0, 10.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 0.0]), 0.0);
        let k = |x: f32, s: f32| Keypoint2 { x, y: 0.0, score: s };
        let a = [k(0.0, 0.9), k(10.0, 0.9)];
        assert_eq!(oks(&a, &a, 100.0, 100.0, &[0.07, 0.07], 0.3), Some(1.0));
        let b = [k(5.0, 0.9), k(10.0, 0.1)];
        let o = oks(&a, &b, 100.0, 100.0, &[0.07, 0.07], 0.3).unwrap();
        assert!((o - (-25.0f32 / (2.0 * 100.0 * 0.14 * 0.14)).exp()).abs() < 1e-6);
        let c = [k(5.0, 0.1), k(10.0, 0.1)];
        assert_eq!(oks(&a, &c, 100.0, 100.0, &[0.07, 0.07], 0.3), None);
    }

    #[test]
    fn derived_box_uses_confident_keypoints_and_margin() {
        let cfg = TrackerConfig::default();
        let d = Detection {
            keypoints: vec![
                Keypoint2 { x: 10.0, y: 20.0, score: 0.9 },
                Keypoint2 { x: 30.0, y: 60.0, score: 0.9 },
                Keypoint2 { x: 1000.0, y: 1000.0, score: 0.05 },
            ],
            score: 0.9,
            bbox: None,
            embedding: None,
        };
        assert_eq!(d.effective_bbox(&cfg), Some([6.0, 16.0, 28.0, 48.0]));
    }
}
