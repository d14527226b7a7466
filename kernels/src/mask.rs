//! Dropout keep-masks from a counter-based hash, so that drawing one is a vectorised loop split
//! over threads instead of one generator call per element (22 million values per training step
//! at the shipped config). Both executors (`CandleGraph` and `FastCandleGraph`) draw their masks
//! here, so they still draw identical masks from the same seed.
//!
//! Element `i` of a mask with key `(k0, k1)` is dropped when `h(i) < p * 2^32`, with
//! `h(i) = mix(mix(i ^ k0) ^ k1)` and `mix` the `lowbias32` integer hash (Wellons), a bijection
//! on u32 with good avalanche; `p` is therefore rounded to a multiple of 2^-32. A mask longer
//! than 2^32 elements takes a new key per 2^32 elements.

use crate::par::{for_parts, OutPtr};
use crate::simd::multiversion;

#[inline(always)]
fn mix(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

multiversion! {
    fn fill_segment(out: &mut [f32], start: u32, k0: u32, k1: u32, threshold: u64, scale: f32) {
        for (j, v) in out.iter_mut().enumerate() {
            let h = mix(mix(start.wrapping_add(j as u32) ^ k0) ^ k1);
            *v = if (h as u64) < threshold { 0.0 } else { scale };
        }
    }
}

/// Fills `out` with 0 (probability `p`) or `1 / (1 - p)`, one 64-bit key drawn from `next_key`
/// per 2^32 elements.
pub fn fill_keep_mask(out: &mut [f32], p: f64, mut next_key: impl FnMut() -> u64) {
    let scale = (1.0 / (1.0 - p)) as f32;
    let threshold = (p * 4_294_967_296.0).round() as u64;
    for seg in out.chunks_mut(1 << 32) {
        let key = next_key();
        let (k0, k1) = (key as u32, (key >> 32) as u32);
        let so = OutPtr::new(seg);
        for_parts(seg.len(), 1 << 16, |_, r| {
            // SAFETY: parts get disjoint ranges.
            fill_segment(unsafe { so.range(r.clone()) }, r.start as u32, k0, k1, threshold, scale);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drop_rate(p: f64, key: u64, n: usize) -> f64 {
        let mut v = vec![0f32; n];
        fill_keep_mask(&mut v, p, || key);
        v.iter().filter(|x| **x == 0.0).count() as f64 / n as f64
    }

    #[test]
    fn drop_rate_matches_p_and_keys_give_independent_masks() {
        let n = 1 << 20;
        for (p, key) in [(0.1, 1u64), (0.5, 2), (0.9, 3)] {
            let r = drop_rate(p, key, n);
            // 5 standard deviations of a binomial proportion.
            let tol = 5.0 * (p * (1.0 - p) / n as f64).sqrt();
            assert!((r - p).abs() < tol, "p {p}: drop rate {r}");
        }
        assert_eq!(drop_rate(0.0, 7, 1000), 0.0);
        assert_eq!(drop_rate(1.0, 7, 1000), 1.0);
        let draw = |key: u64| {
            let mut v = vec![0f32; 4096];
            fill_keep_mask(&mut v, 0.5, || key);
            v
        };
        assert_eq!(draw(11), draw(11));
        // Two keys: agreement near 1/2 (independent), not 0 or 1.
        let (a, b) = (draw(11), draw(12));
        let same = a.iter().zip(&b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64;
        assert!((same - 0.5).abs() < 0.05, "agreement {same}");
        // Neighbouring elements are not correlated: runs of equal values as for coin flips.
        let changes = a.windows(2).filter(|w| w[0] != w[1]).count() as f64 / (a.len() - 1) as f64;
        assert!((changes - 0.5).abs() < 0.05, "changes {changes}");
    }

    #[test]
    fn a_constant_hash_fails_the_rate_check() {
        // Negative control for the statistics above: the hash replaced by the identity on the
        // index gives a drop rate of n * p / 2^32, nowhere near p.
        let n = 1 << 20;
        let threshold = (0.1f64 * 4_294_967_296.0).round() as u64;
        let dropped = (0..n as u64).filter(|i| *i < threshold).count() as f64 / n as f64;
        assert!((dropped - 0.1).abs() > 0.5, "the identity passes: {dropped}");
    }
}
