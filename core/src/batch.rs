//! The model's input arrays for a batch, framework-free: what candle, tract and onnxruntime are
//! all fed.

use crate::camera::{ImageSize, Intrinsics};
use crate::clip::DenseClip;
use crate::rng::Rng;

/// Inputs of one forward pass, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct InputBatch {
    pub b: usize,
    pub t: usize,
    pub n: usize,
    pub k: usize,
    /// [B, T, N, K, 2] pixels.
    pub keypoints: Vec<f32>,
    /// [B, T, N, K] in [0, 1].
    pub confidence: Vec<f32>,
    /// [B, 4] fx, fy, cx, cy.
    pub intrinsics: Vec<f32>,
    /// [B, 2] width, height.
    pub image_size: Vec<f32>,
}

impl InputBatch {
    /// The same rays seen through a lens `s` times as long: every keypoint scaled by `s` about
    /// its item's principal point, and the focal lengths by `s` (the principal point stays). A
    /// pinhole camera's 3D is unchanged by it, so the output needs nothing undone. `s = 1`
    /// changes nothing, bit for bit.
    pub fn zoomed(mut self, s: f32) -> Self {
        if s == 1.0 {
            return self;
        }
        let per_item = self.t * self.n * self.k;
        for b in 0..self.b {
            let (cx, cy) = (self.intrinsics[b * 4 + 2], self.intrinsics[b * 4 + 3]);
            for p in self.keypoints[b * per_item * 2..(b + 1) * per_item * 2].chunks_mut(2) {
                p[0] = cx + s * (p[0] - cx);
                p[1] = cy + s * (p[1] - cy);
            }
            self.intrinsics[b * 4] *= s;
            self.intrinsics[b * 4 + 1] *= s;
        }
        self
    }

    pub fn keypoints_shape(&self) -> [usize; 5] {
        [self.b, self.t, self.n, self.k, 2]
    }
    pub fn confidence_shape(&self) -> [usize; 4] {
        [self.b, self.t, self.n, self.k]
    }

    /// A batch of one clip.
    pub fn from_clip(clip: &DenseClip, intr: &Intrinsics, image: ImageSize) -> Self {
        InputBatch {
            b: 1,
            t: clip.t,
            n: clip.n,
            k: clip.k,
            keypoints: clip.keypoints.clone(),
            confidence: clip.confidence.clone(),
            intrinsics: vec![intr.fx, intr.fy, intr.cx, intr.cy],
            image_size: vec![image.width, image.height],
        }
    }

    /// Random but plausible inputs for tests and benchmarks: per batch item a random image size
    /// and camera; per person a random image-space centre and scale; keypoints scattered around
    /// it; confidences uniform in [0, 1] (so some fall below any threshold); and person slots that
    /// are empty (all confidences 0) in random frames, or, for the last slot of some items, in
    /// every frame.
    pub fn random(b: usize, t: usize, n: usize, k: usize, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut keypoints = Vec::with_capacity(b * t * n * k * 2);
        let mut confidence = Vec::with_capacity(b * t * n * k);
        let mut intrinsics = Vec::with_capacity(b * 4);
        let mut image_size = Vec::with_capacity(b * 2);
        for bi in 0..b {
            let w = rng.range(480.0, 1920.0) as f32;
            let h = (w as f64 * rng.range(0.5, 1.0)) as f32;
            let f = rng.range(0.6, 1.4) as f32 * w;
            intrinsics.extend([
                f,
                f * rng.range(0.95, 1.05) as f32,
                w / 2.0 + rng.range(-20.0, 20.0) as f32,
                h / 2.0 + rng.range(-20.0, 20.0) as f32,
            ]);
            image_size.extend([w, h]);
            let centres: Vec<(f32, f32, f32)> =
                (0..n).map(|_| (rng.range(0.2, 0.8) as f32 * w, rng.range(0.2, 0.8) as f32 * h, rng.range(0.1, 0.4) as f32 * h)).collect();
            let always_empty = n > 1 && bi % 2 == 1; // the last slot of odd items holds no one
            for _ in 0..t {
                for (ni, &(cx, cy, sz)) in centres.iter().enumerate() {
                    let empty = (always_empty && ni == n - 1) || rng.bernoulli(0.1);
                    for _ in 0..k {
                        keypoints.push(cx + sz * rng.range(-0.5, 0.5) as f32);
                        keypoints.push(cy + sz * rng.range(-1.0, 1.0) as f32);
                        confidence.push(if empty { 0.0 } else { rng.uniform() as f32 });
                    }
                }
            }
        }
        InputBatch { b, t, n, k, keypoints, confidence, intrinsics, image_size }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch() -> InputBatch {
        InputBatch {
            b: 1,
            t: 1,
            n: 1,
            k: 2,
            keypoints: vec![700.0, 300.0, 250.0, 900.0],
            confidence: vec![0.9, 0.9],
            intrinsics: vec![2000.0, 2100.0, 500.0, 400.0],
            image_size: vec![1000.0, 800.0],
        }
    }

    #[test]
    fn a_zoomed_batch_holds_the_same_rays() {
        let a = batch();
        let z = a.clone().zoomed(0.65);
        assert_eq!(&z.intrinsics[2..], &a.intrinsics[2..], "the principal point stays");
        for p in 0..2 {
            // Each keypoint's ray, (u - cx) / fx and (v - cy) / fy, is the same.
            for (c, (f, pp)) in [(0, (0, 2)), (1, (1, 3))] {
                let ray = |b: &InputBatch| (b.keypoints[p * 2 + c] - b.intrinsics[pp]) / b.intrinsics[f];
                assert!((ray(&z) - ray(&a)).abs() < 1e-6, "keypoint {p} axis {c}");
            }
        }
        assert!((z.intrinsics[0] - 1300.0).abs() < 1e-3);
        // A factor of 1 changes nothing, bit for bit; another factor does change the pixels.
        assert_eq!(a.clone().zoomed(1.0), a);
        assert_ne!(z.keypoints, a.keypoints);
    }
}
