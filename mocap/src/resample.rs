//! Resampling joint trajectories to another frame rate.
//!
//! Linear interpolation of positions (not of rotations): at the rates involved (120 fps CMU to
//! 30 fps) the output frames land on or next to source frames, and positions are what the
//! model is trained on, so slerping joint rotations would buy nothing.

/// Source/target rate ratios this close (relative) to an integer or to the inverse of one are
/// snapped to it. `Frame Time` is written with 5 to 7 digits (`.0083333` is 120.0005 fps); without
/// snapping, a 120 -> 30 fps conversion would drift off the source frames and blend neighbours
/// a little more with every second.
const SNAP_TOLERANCE: f64 = 1e-4;

fn snapped_ratio(src_fps: f64, target_fps: f64) -> f64 {
    let ratio = src_fps / target_fps;
    let near = |x: f64| x.round() >= 1.0 && ((x - x.round()) / x).abs() < SNAP_TOLERANCE;
    if near(ratio) {
        ratio.round()
    } else if near(1.0 / ratio) {
        1.0 / (1.0 / ratio).round()
    } else {
        ratio
    }
}

/// Number of output frames and the source position (in source frames) of output frame `k`.
///
/// Output frame `k` is at time `k / target_fps`; the last one is the last that does not run
/// past the last source frame (no extrapolation).
pub fn sample_positions(src_frames: usize, src_fps: f64, target_fps: f64) -> impl Iterator<Item = f64> {
    let ratio = snapped_ratio(src_fps, target_fps);
    let last = src_frames.saturating_sub(1) as f64;
    let count = output_frame_count(src_frames, src_fps, target_fps);
    (0..count).map(move |k| (k as f64 * ratio).min(last))
}

/// How many frames [`resample`] returns (0 for invalid rates). Callers with untrusted rates
/// check it first: upsampling a long clip to a huge rate is a lot of memory.
pub fn output_frame_count(src_frames: usize, src_fps: f64, target_fps: f64) -> usize {
    let valid = |r: f64| r.is_finite() && r > 0.0;
    if src_frames == 0 || !valid(src_fps) || !valid(target_fps) {
        return 0;
    }
    let ratio = snapped_ratio(src_fps, target_fps);
    // `as usize` saturates, so an absurd ratio gives usize::MAX, not a wrapped count.
    ((src_frames - 1) as f64 / ratio + 1e-9).floor() as usize + 1
}

/// Resamples per-frame joint positions from `src_fps` to `target_fps`.
///
/// Both rates must be positive and finite (the callers check; a zero rate here gives an empty
/// result rather than a panic).
pub fn resample<const N: usize>(frames: &[[[f32; 3]; N]], src_fps: f64, target_fps: f64) -> Vec<[[f32; 3]; N]> {
    let valid = |r: f64| r.is_finite() && r > 0.0;
    if !valid(src_fps) || !valid(target_fps) {
        return Vec::new();
    }
    sample_positions(frames.len(), src_fps, target_fps)
        .map(|s| {
            let i = s.floor() as usize;
            let t = (s - i as f64) as f32;
            let a = &frames[i];
            if t <= 1e-6 || i + 1 >= frames.len() {
                return *a;
            }
            let b = &frames[i + 1];
            let mut out = [[0f32; 3]; N];
            for j in 0..N {
                for c in 0..3 {
                    out[j][c] = a[j][c] + t * (b[j][c] - a[j][c]);
                }
            }
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize) -> Vec<[[f32; 3]; 1]> {
        (0..n).map(|i| [[i as f32, 2.0 * i as f32, -(i as f32)]]).collect()
    }

    #[test]
    fn cmu_rate_decimates_onto_source_frames() {
        // 120.0005 fps as written by `.0083333`: every 4th frame exactly, no blending.
        let src = ramp(994);
        let out = resample(&src, 1.0 / 0.0083333, 30.0);
        assert_eq!(out.len(), 249); // frames 0, 4, ..., 992
        for (k, f) in out.iter().enumerate() {
            assert_eq!(f[0], src[4 * k][0]);
        }
    }

    #[test]
    fn non_integer_ratio_interpolates_linearly() {
        // 50 -> 30 fps: output k sits at source 5k/3.
        let src = ramp(11);
        let out = resample(&src, 50.0, 30.0);
        assert_eq!(out.len(), 7); // source positions 0, 1.67, ..., 10
        assert!((out[1][0][0] - 5.0 / 3.0).abs() < 1e-5);
        assert!((out[1][0][1] - 10.0 / 3.0).abs() < 1e-5);
        assert_eq!(out[6][0][0], 10.0);
    }

    #[test]
    fn same_rate_and_upsampling() {
        let src = ramp(5);
        assert_eq!(resample(&src, 30.00003, 30.0), src);
        let up = resample(&src, 30.0, 60.0);
        assert_eq!(up.len(), 9);
        assert_eq!(up[3][0][0], 1.5);
        // Negative control: a ratio that is not near an integer is not snapped.
        assert_eq!(resample(&src, 30.0, 29.0).len(), 4);
    }

    #[test]
    fn degenerate_inputs_give_empty_or_single_frames() {
        assert!(resample::<1>(&[], 120.0, 30.0).is_empty());
        assert_eq!(resample(&ramp(1), 120.0, 30.0).len(), 1);
        assert!(resample(&ramp(3), 0.0, 30.0).is_empty());
        assert!(resample(&ramp(3), 30.0, f64::NAN).is_empty());
    }
}
