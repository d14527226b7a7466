//! Synthetic detections for the tracker tests: stick-figure walkers with COCO-17 keypoints,
//! pixel noise, optional boxes and appearance embeddings, all from the seeded `Rng`.
#![allow(dead_code)]

use potr3d_core::rng::Rng;
use potr3d_track::{Detection, Keypoint2};

/// A person walking horizontally at constant speed.
#[derive(Debug, Clone)]
pub struct Walker {
    /// Horizontal centre at frame 0, pixels.
    pub x0: f32,
    /// Pixels per frame (sign gives the facing direction).
    pub vx: f32,
    /// Top of the head, pixels.
    pub top: f32,
    /// Height, pixels.
    pub height: f32,
    pub phase: f32,
    /// Unit appearance embedding.
    pub embedding: Vec<f32>,
    /// From this frame on, walk at this speed instead (for example turn back).
    pub turn: Option<(usize, f32)>,
}

pub const EMBED_DIM: usize = 32;

pub fn random_unit(rng: &mut Rng, dim: usize) -> Vec<f32> {
    let v: Vec<f32> = (0..dim).map(|_| rng.normal() as f32).collect();
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.into_iter().map(|x| x / n).collect()
}

impl Walker {
    pub fn new(rng: &mut Rng, x0: f32, vx: f32, top: f32, height: f32) -> Self {
        // 6.28, not TAU: the tests' scenes were tuned with these draws.
        #[allow(clippy::approx_constant)]
        let phase = rng.range(0.0, 6.28) as f32;
        Walker { x0, vx, top, height, phase, embedding: random_unit(rng, EMBED_DIM), turn: None }
    }

    pub fn x(&self, t: usize) -> f32 {
        match self.turn {
            Some((t0, v2)) if t > t0 => self.x0 + self.vx * t0 as f32 + v2 * (t - t0) as f32,
            _ => self.x0 + self.vx * t as f32,
        }
    }

    /// Speed at frame `t`.
    pub fn v(&self, t: usize) -> f32 {
        match self.turn {
            Some((t0, v2)) if t > t0 => v2,
            _ => self.vx,
        }
    }

    /// Noise-free COCO-17 keypoints at frame `t`, all with score `score`.
    pub fn keypoints(&self, t: usize, score: f32) -> Vec<Keypoint2> {
        let h = self.height;
        let f = if self.v(t) >= 0.0 { 0.04 } else { -0.04 }; // face turned towards the walk
        let sw = (self.phase + 0.2 * t as f32).sin();
        let template: [(f32, f32); 17] = [
            (f, 0.06),
            (0.02 + f, 0.045),
            (-0.02 + f, 0.045),
            (0.045 + 0.5 * f, 0.055),
            (-0.045 + 0.5 * f, 0.055),
            (0.11, 0.19),
            (-0.11, 0.19),
            (0.13 + 0.05 * sw, 0.34),
            (-0.13 - 0.05 * sw, 0.34),
            (0.14 + 0.08 * sw, 0.48),
            (-0.14 - 0.08 * sw, 0.48),
            (0.08, 0.52),
            (-0.08, 0.52),
            (0.08 - 0.06 * sw, 0.73),
            (-0.08 + 0.06 * sw, 0.73),
            (0.08 - 0.1 * sw, 0.95),
            (-0.08 + 0.1 * sw, 0.95),
        ];
        let cx = self.x(t);
        template.iter().map(|&(dx, dy)| Keypoint2 { x: cx + dx * h, y: self.top + dy * h, score }).collect()
    }

    /// The detector's box: the person's extent with a 10% margin.
    pub fn bbox(&self, t: usize) -> [f32; 4] {
        let w = 0.4 * self.height;
        [self.x(t) - 0.5 * w, self.top - 0.05 * self.height, w, 1.1 * self.height]
    }
}

/// Options of one synthetic detection.
#[derive(Debug, Clone, Copy)]
pub struct DetOpts {
    pub score: f32,
    /// Keypoint score (below the tracker's keypoint threshold means "not visible").
    pub keypoint_score: f32,
    pub noise_px: f32,
    pub with_bbox: bool,
    pub with_embedding: bool,
    /// Per-component noise of the embedding.
    pub embedding_noise: f32,
}

impl Default for DetOpts {
    fn default() -> Self {
        DetOpts { score: 0.9, keypoint_score: 0.9, noise_px: 1.5, with_bbox: false, with_embedding: true, embedding_noise: 0.05 }
    }
}

pub fn detect(rng: &mut Rng, w: &Walker, t: usize, o: DetOpts) -> Detection {
    let keypoints = w
        .keypoints(t, o.keypoint_score)
        .into_iter()
        .map(|k| Keypoint2 {
            x: k.x + o.noise_px * rng.normal() as f32,
            y: k.y + o.noise_px * rng.normal() as f32,
            score: (k.score + 0.05 * rng.normal() as f32).clamp(0.0, 1.0),
        })
        .collect();
    let bbox = o.with_bbox.then(|| {
        let b = w.bbox(t);
        [
            b[0] + o.noise_px * rng.normal() as f32,
            b[1] + o.noise_px * rng.normal() as f32,
            b[2] + o.noise_px * rng.normal() as f32,
            b[3] + o.noise_px * rng.normal() as f32,
        ]
    });
    let embedding = o.with_embedding.then(|| w.embedding.iter().map(|e| e + o.embedding_noise * rng.normal() as f32).collect());
    Detection { keypoints, score: o.score, bbox, embedding }
}

/// IoU of two `[x, y, w, h]` boxes (test-side copy, to show how hard a scene is).
pub fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let ix = ((a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0])).max(0.0);
    let iy = ((a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    inter / (a[2] * a[3] + b[2] * b[3] - inter)
}

/// A frame of detections with the ground-truth person of each (`None` for spurious ones).
pub type LabelledFrame = (Vec<Detection>, Vec<Option<usize>>);

/// Splits labelled frames into the tracker input and the labels.
pub fn split(frames: Vec<LabelledFrame>) -> (Vec<Vec<Detection>>, Vec<Vec<Option<usize>>>) {
    frames.into_iter().unzip()
}

/// For each person, the distinct ids its detections got (in frame order, `None` included).
pub fn ids_per_person(labels: &[Vec<Option<usize>>], ids: &[Vec<Option<i64>>], people: usize) -> Vec<Vec<Option<i64>>> {
    let mut out = vec![Vec::new(); people];
    for (l, i) in labels.iter().zip(ids) {
        for (p, id) in l.iter().zip(i) {
            if let Some(p) = p {
                if !out[*p].contains(id) {
                    out[*p].push(*id);
                }
            }
        }
    }
    out
}
