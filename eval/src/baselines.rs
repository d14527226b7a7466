//! Simple lifters every evaluation reads the model against (body15, one person track at a time).
//!
//! - [`flat_skeleton`]: every keypoint back-projected at one depth, the depth at which the
//!   person's 2D torso is a typical 0.46 m. Knows nothing of depth within the body, so a model
//!   that reads the pose must beat it on every relative measure.
//! - [`MeanPose`]: one root-relative pose, the mean of the training targets, placed at a root
//!   given from elsewhere (the model's own): what a collapsed model outputs.
//! - [`LinearLifter`]: a ridge least-squares map from the person's normalised 2D keypoints to its
//!   root-relative 3D pose, fitted on training clips; the bar a network has to clear.

use potr3d_core::camera::Intrinsics;

/// Joints of body15.
pub const K: usize = 15;
use potr3d_core::skeleton::body15::{L_HIP, L_SHOULDER, PELVIS, R_HIP, R_SHOULDER, THORAX};

/// The typical pelvis-to-thorax length the flat baseline assumes (metres).
pub const TYPICAL_TORSO_M: f32 = 0.46;
/// The typical RMS spread of a person's keypoints seen by the camera (metres; the median over
/// 300 training clips of `potr3d augment --seed 7`), for tracks whose torso is never visible.
pub const TYPICAL_SPREAD_M: f32 = 0.36;

fn spread_px(kp: &[[f32; 2]; K], valid: &[bool; K]) -> Option<f32> {
    let m = mean_of((0..K).filter(|&j| valid[j]).map(|j| kp[j]))?;
    let n = valid.iter().filter(|&&v| v).count() as f32;
    let s = ((0..K).filter(|&j| valid[j]).map(|j| (kp[j][0] - m[0]).powi(2) + (kp[j][1] - m[1]).powi(2)).sum::<f32>() / n).sqrt();
    (s > 1.0).then_some(s)
}

/// One person's 2D track: pixels and a validity flag per frame and joint.
pub struct Track2d<'a> {
    pub keypoints: &'a [[[f32; 2]; K]],
    pub valid: &'a [[bool; K]],
}

fn mean_of(points: impl Iterator<Item = [f32; 2]>) -> Option<[f32; 2]> {
    let (mut s, mut n) = ([0f64; 2], 0usize);
    for p in points {
        s[0] += p[0] as f64;
        s[1] += p[1] as f64;
        n += 1;
    }
    (n > 0).then(|| [(s[0] / n as f64) as f32, (s[1] / n as f64) as f32])
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The pelvis in 2D: itself when valid, else the mean of the valid hips, else of all valid
/// keypoints.
fn root_2d(kp: &[[f32; 2]; K], valid: &[bool; K]) -> Option<[f32; 2]> {
    if valid[PELVIS] {
        return Some(kp[PELVIS]);
    }
    mean_of([R_HIP, L_HIP].into_iter().filter(|&j| valid[j]).map(|j| kp[j]))
        .or_else(|| mean_of((0..K).filter(|&j| valid[j]).map(|j| kp[j])))
}

/// The torso in pixels: pelvis (or mid-hip) to thorax (or mid-shoulder).
fn torso_px(kp: &[[f32; 2]; K], valid: &[bool; K]) -> Option<f32> {
    let bottom = if valid[PELVIS] {
        Some(kp[PELVIS])
    } else {
        mean_of([R_HIP, L_HIP].into_iter().filter(|&j| valid[j]).map(|j| kp[j])).filter(|_| valid[R_HIP] && valid[L_HIP])
    };
    let top = if valid[THORAX] {
        Some(kp[THORAX])
    } else {
        mean_of([L_SHOULDER, R_SHOULDER].into_iter().filter(|&j| valid[j]).map(|j| kp[j]))
            .filter(|_| valid[L_SHOULDER] && valid[R_SHOULDER])
    };
    let d = dist2(bottom?, top?);
    (d > 1.0).then_some(d)
}

fn back_project(p: [f32; 2], z: f32, c: &Intrinsics) -> [f32; 3] {
    [(p[0] - c.cx) * z / c.fx, (p[1] - c.cy) * z / c.fy, z]
}

/// The flat typical-size skeleton of a track: per frame [K] camera-space joints (metres), `None`
/// where the person has no valid keypoint. The depth comes from the frame's torso, or from the
/// median torso of the track where the frame's is hidden; a track whose torso is never seen
/// takes the median depth its keypoints' spread gives (frames with 4 or more valid keypoints
/// first). Depths are kept within 0.5 to 50 m; masked joints sit at the root.
pub fn flat_skeleton(track: &Track2d, cam: &Intrinsics) -> Vec<Option<[[f32; 3]; K]>> {
    let median = |mut v: Vec<f32>| -> Option<f32> {
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let frames = || track.keypoints.iter().zip(track.valid);
    let torso_depth = median(frames().filter_map(|(kp, v)| torso_px(kp, v)).map(|t| cam.fx * TYPICAL_TORSO_M / t).collect());
    let spread_depth = |min_valid: usize| {
        median(
            frames()
                .filter(|(_, v)| v.iter().filter(|&&x| x).count() >= min_valid)
                .filter_map(|(kp, v)| spread_px(kp, v))
                .map(|s| cam.fx * TYPICAL_SPREAD_M / s)
                .collect(),
        )
    };
    let track_depth = torso_depth.or_else(|| spread_depth(4)).or_else(|| spread_depth(1));
    frames()
        .map(|(kp, valid)| {
            let root = root_2d(kp, valid)?;
            let z = torso_px(kp, valid)
                .map(|t| cam.fx * TYPICAL_TORSO_M / t)
                .or(track_depth)
                .unwrap_or(cam.fx * TYPICAL_SPREAD_M)
                .clamp(0.5, 50.0);
            let mut out = [[0f32; 3]; K];
            for j in 0..K {
                out[j] = back_project(if valid[j] { kp[j] } else { root }, z, cam);
            }
            out[PELVIS] = back_project(root, z, cam);
            Some(out)
        })
        .collect()
}

/// A root-relative pose placed at a given root.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanPose {
    /// [K] offsets from the root (metres, camera axes); the root's is zero.
    pub offsets: [[f32; 3]; K],
}

impl MeanPose {
    /// The mean of root-relative `poses` (camera space).
    pub fn fit(poses: &[[[f32; 3]; K]]) -> Option<MeanPose> {
        if poses.is_empty() {
            return None;
        }
        let mut s = [[0f64; 3]; K];
        for p in poses {
            for j in 0..K {
                for c in 0..3 {
                    s[j][c] += (p[j][c] - p[PELVIS][c]) as f64;
                }
            }
        }
        let mut offsets = [[0f32; 3]; K];
        for j in 0..K {
            for c in 0..3 {
                offsets[j][c] = (s[j][c] / poses.len() as f64) as f32;
            }
        }
        Some(MeanPose { offsets })
    }

    pub fn place(&self, root: [f32; 3]) -> [[f32; 3]; K] {
        self.offsets.map(|o| [root[0] + o[0], root[1] + o[1], root[2] + o[2]])
    }
}

/// Inputs of the linear lifter: the valid keypoints relative to their mean, divided by their RMS
/// spread, 0 where masked, then one validity flag per joint and a constant 1.
pub const LINEAR_FEATURES: usize = 3 * K + 1;
const LINEAR_OUTPUTS: usize = 3 * (K - 1);

fn linear_features(kp: &[[f32; 2]; K], valid: &[bool; K]) -> Option<[f64; LINEAR_FEATURES]> {
    let mean = mean_of((0..K).filter(|&j| valid[j]).map(|j| kp[j]))?;
    let n = valid.iter().filter(|&&v| v).count() as f64;
    let var: f64 =
        (0..K).filter(|&j| valid[j]).map(|j| ((kp[j][0] - mean[0]) as f64).powi(2) + ((kp[j][1] - mean[1]) as f64).powi(2)).sum::<f64>()
            / n;
    let size = var.sqrt().max(1e-3);
    let mut f = [0f64; LINEAR_FEATURES];
    for j in 0..K {
        if valid[j] {
            f[2 * j] = (kp[j][0] - mean[0]) as f64 / size;
            f[2 * j + 1] = (kp[j][1] - mean[1]) as f64 / size;
            f[2 * K + j] = 1.0;
        }
    }
    f[3 * K] = 1.0;
    Some(f)
}

/// One training sample of the linear lifter: 2D keypoints (pixels), validity, and the 3D pose
/// (camera space, metres).
pub type LinearSample = ([[f32; 2]; K], [bool; K], [[f32; 3]; K]);

/// Ridge least squares from normalised 2D to root-relative 3D offsets.
#[derive(Debug, Clone)]
pub struct LinearLifter {
    /// [LINEAR_FEATURES][3 (K - 1)]
    weights: Vec<[f64; LINEAR_OUTPUTS]>,
}

impl LinearLifter {
    /// Fits on (2D keypoints, validity, 3D camera-space pose) samples; `ridge` is added to the
    /// normal equations' diagonal per sample. `None` with no usable sample.
    pub fn fit(samples: &[LinearSample], ridge: f64) -> Option<LinearLifter> {
        const F: usize = LINEAR_FEATURES;
        let mut ata = vec![[0f64; F]; F];
        let mut atb = vec![[0f64; LINEAR_OUTPUTS]; F];
        let mut used = 0usize;
        for (kp, valid, pose) in samples {
            let Some(f) = linear_features(kp, valid) else { continue };
            used += 1;
            let mut y = [0f64; LINEAR_OUTPUTS];
            for j in 1..K {
                for c in 0..3 {
                    y[3 * (j - 1) + c] = (pose[j][c] - pose[PELVIS][c]) as f64;
                }
            }
            for a in 0..F {
                if f[a] == 0.0 {
                    continue;
                }
                for b in 0..F {
                    ata[a][b] += f[a] * f[b];
                }
                for o in 0..LINEAR_OUTPUTS {
                    atb[a][o] += f[a] * y[o];
                }
            }
        }
        if used == 0 {
            return None;
        }
        for (a, row) in ata.iter_mut().enumerate() {
            row[a] += ridge * used as f64;
        }
        let weights = solve_spd(ata, atb)?;
        Some(LinearLifter { weights })
    }

    /// The root-relative pose (root offset zero) from one frame's keypoints.
    #[allow(clippy::needless_range_loop)] // joints and axes index the weights' columns together
    pub fn offsets(&self, kp: &[[f32; 2]; K], valid: &[bool; K]) -> Option<[[f32; 3]; K]> {
        let f = linear_features(kp, valid)?;
        let mut out = [[0f32; 3]; K];
        for j in 1..K {
            for c in 0..3 {
                let o = 3 * (j - 1) + c;
                out[j][c] = f.iter().zip(&self.weights).map(|(x, w)| x * w[o]).sum::<f64>() as f32;
            }
        }
        Some(out)
    }
}

/// Solves A X = B for a symmetric positive definite A by Cholesky; `None` if A is not.
#[allow(clippy::needless_range_loop)] // the textbook index form of the factorisation
fn solve_spd<const O: usize>(mut a: Vec<[f64; LINEAR_FEATURES]>, mut b: Vec<[f64; O]>) -> Option<Vec<[f64; O]>> {
    let n = a.len();
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    // L y = b, then L^T x = y.
    for i in 0..n {
        for k in 0..i {
            let l = a[i][k];
            let bk = b[k];
            for (v, w) in b[i].iter_mut().zip(bk) {
                *v -= l * w;
            }
        }
        let d = a[i][i];
        b[i].iter_mut().for_each(|v| *v /= d);
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let l = a[k][i];
            let bk = b[k];
            for (v, w) in b[i].iter_mut().zip(bk) {
                *v -= l * w;
            }
        }
        let d = a[i][i];
        b[i].iter_mut().for_each(|v| *v /= d);
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An upright body15 pose (camera axes, y down) at `z` metres.
    fn pose(z: f32, arm: f32) -> [[f32; 3]; K] {
        let p = |x: f32, y: f32, dz: f32| [x, y, z + dz];
        [
            p(0.0, 0.0, 0.0),
            p(-0.1, 0.0, 0.0),
            p(-0.1, 0.45, 0.05),
            p(-0.1, 0.87, 0.0),
            p(0.1, 0.0, 0.0),
            p(0.1, 0.45, -0.05),
            p(0.1, 0.87, 0.0),
            p(0.0, -0.46, 0.0),
            p(0.0, -0.66, 0.0),
            p(0.18, -0.44, 0.0),
            p(0.18 + arm, -0.16, 0.1),
            p(0.18 + arm, 0.08, 0.2),
            p(-0.18, -0.44, 0.0),
            p(-0.18, -0.16, -0.1),
            p(-0.18, 0.08, -0.2),
        ]
    }

    const CAM: Intrinsics = Intrinsics { fx: 1000.0, fy: 1000.0, cx: 640.0, cy: 360.0 };

    fn project(p: &[[f32; 3]; K]) -> [[f32; 2]; K] {
        p.map(|q| [CAM.fx * q[0] / q[2] + CAM.cx, CAM.fy * q[1] / q[2] + CAM.cy])
    }

    #[test]
    fn the_flat_skeleton_is_flat_at_the_torso_depth() {
        let truth = pose(5.0, 0.0);
        let kp = [project(&truth)];
        let valid = [[true; K]];
        let out = flat_skeleton(&Track2d { keypoints: &kp, valid: &valid }, &CAM);
        let f = out[0].unwrap();
        // The torso is 0.46 m at 5 m: the depth comes back, every joint at it.
        assert!(f.iter().all(|j| (j[2] - 5.0).abs() < 0.02), "{f:?}");
        assert!((f[9][0] - f[12][0] - 0.36).abs() < 0.01);
        // Negative control: a torso twice as tall in 2D puts the person at half the depth.
        let mut kp2 = kp;
        kp2[0][THORAX][1] = kp2[0][PELVIS][1] - 2.0 * (kp[0][PELVIS][1] - kp[0][THORAX][1]);
        let g = flat_skeleton(&Track2d { keypoints: &kp2, valid: &valid }, &CAM)[0].unwrap();
        assert!((g[0][2] - 2.5).abs() < 0.02, "{}", g[0][2]);
        // A hidden torso falls back on the track's median; no valid keypoint gives None.
        let valid3 = [
            [true; K],
            {
                let mut v = [true; K];
                v[THORAX] = false;
                v[L_SHOULDER] = false;
                v
            },
            [false; K],
        ];
        let kp3 = [kp[0]; 3];
        let h = flat_skeleton(&Track2d { keypoints: &kp3, valid: &valid3 }, &CAM);
        assert!((h[1].unwrap()[0][2] - 5.0).abs() < 0.02 && h[2].is_none());
    }

    #[test]
    fn the_mean_pose_and_the_linear_lifter() {
        let poses: Vec<[[f32; 3]; K]> = (0..200).map(|i| pose(4.0 + (i % 7) as f32, 0.3 * ((i as f32) * 0.37).sin())).collect();
        let mean = MeanPose::fit(&poses).unwrap();
        assert_eq!(mean.place([1.0, 2.0, 3.0])[0], [1.0, 2.0, 3.0]);
        // The linear lifter recovers a pose family that is linear in its 2D (the arm swing).
        let samples: Vec<_> = poses.iter().map(|p| (project(p), [true; K], *p)).collect();
        let lin = LinearLifter::fit(&samples, 1e-6).unwrap();
        let test = pose(6.0, 0.2);
        let off = lin.offsets(&project(&test), &[true; K]).unwrap();
        let err = |o: &[[f32; 3]; K]| -> f32 {
            (1..K).map(|j| (0..3).map(|c| (o[j][c] - (test[j][c] - test[0][c])).powi(2)).sum::<f32>().sqrt()).sum::<f32>() / (K - 1) as f32
        };
        let mean_err = err(&mean.offsets);
        let lin_err = err(&off);
        assert!(lin_err < 0.02 && lin_err < mean_err / 3.0, "linear {lin_err} mean {mean_err}");
        // Negative control: a lifter fitted on nothing does not exist.
        assert!(LinearLifter::fit(&[], 1e-6).is_none());
    }
}
