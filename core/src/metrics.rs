//! The paper's evaluation metrics, over persons, frames and joints, in millimetres or percent:
//! MPJPE and MPJVE, absolute (camera space) and root-relative (after subtracting the pelvis);
//! PCK_abs and PCK_rel at 150 mm; each over all joints and over the occluded ones.
//!
//! Collapse diagnostics next to them: PA-MPJPE (per-frame similarity Procrustes alignment, no
//! reflection), the mean bone-length error over the 14 body15 bones, and the predicted over true
//! shoulder and hip widths (a pose squashed onto a vertical line has ratios near 0).

use serde::{Deserialize, Deserializer, Serialize};

/// The PCK threshold, metres.
pub const PCK_THRESHOLD_M: f32 = 0.15;

/// The joint count of body15; bone and width diagnostics are computed only for frames of this size.
pub const BODY15_K: usize = 15;

/// The 14 bones of body15 as (joint, parent), from `skeleton::BODY15.parents`.
pub const BODY15_BONES: [(usize, usize); 14] =
    [(1, 0), (2, 1), (3, 2), (4, 0), (5, 4), (6, 5), (7, 0), (8, 7), (9, 7), (10, 9), (11, 10), (12, 7), (13, 12), (14, 13)];

/// (l_shoulder, r_shoulder) and (l_hip, r_hip) in body15.
pub const BODY15_SHOULDERS: (usize, usize) = (crate::skeleton::body15::L_SHOULDER, crate::skeleton::body15::R_SHOULDER);
pub const BODY15_HIPS: (usize, usize) = (crate::skeleton::body15::L_HIP, crate::skeleton::body15::R_HIP);

/// Running sums of every metric.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MetricSums {
    pub joints: u64,
    pub abs_err: f64,
    pub rel_err: f64,
    pub abs_hits: u64,
    pub rel_hits: u64,
    pub vel_joints: u64,
    pub abs_vel_err: f64,
    pub rel_vel_err: f64,
    /// Distances after per-frame Procrustes alignment (metres, summed) and the joints counted.
    #[serde(default)]
    pub pa_err: f64,
    #[serde(default)]
    pub pa_joints: u64,
    /// |predicted - true| bone lengths (metres, summed) and the bones counted.
    #[serde(default)]
    pub bone_err: f64,
    #[serde(default)]
    pub bones: u64,
    /// Summed shoulder and hip widths (metres), predicted and true, and the frames that added
    /// to either of them.
    #[serde(default)]
    pub shoulder_pred: f64,
    #[serde(default)]
    pub shoulder_true: f64,
    #[serde(default)]
    pub hip_pred: f64,
    #[serde(default)]
    pub hip_true: f64,
    #[serde(default)]
    pub width_frames: u64,
    /// The root's depth error relative to its true depth ((predicted - true) / true, summed
    /// signed and absolute), its error across the line of sight at the true depth (metres,
    /// summed) and the frames counted: where the absolute error comes from.
    #[serde(default)]
    pub root_depth_signed: f64,
    #[serde(default)]
    pub root_depth_abs: f64,
    #[serde(default)]
    pub root_lateral: f64,
    #[serde(default)]
    pub root_frames: u64,
}

impl MetricSums {
    pub fn merge(&mut self, o: &MetricSums) {
        self.joints += o.joints;
        self.abs_err += o.abs_err;
        self.rel_err += o.rel_err;
        self.abs_hits += o.abs_hits;
        self.rel_hits += o.rel_hits;
        self.vel_joints += o.vel_joints;
        self.abs_vel_err += o.abs_vel_err;
        self.rel_vel_err += o.rel_vel_err;
        self.pa_err += o.pa_err;
        self.pa_joints += o.pa_joints;
        self.bone_err += o.bone_err;
        self.bones += o.bones;
        self.shoulder_pred += o.shoulder_pred;
        self.shoulder_true += o.shoulder_true;
        self.hip_pred += o.hip_pred;
        self.hip_true += o.hip_true;
        self.width_frames += o.width_frames;
        self.root_depth_signed += o.root_depth_signed;
        self.root_depth_abs += o.root_depth_abs;
        self.root_lateral += o.root_lateral;
        self.root_frames += o.root_frames;
    }

    pub fn summary(&self) -> Metrics {
        let per = |s: f64, n: u64| if n == 0 { f64::NAN } else { s / n as f64 };
        let ratio = |p: f64, t: f64| if t > 0.0 { p / t } else { f64::NAN };
        Metrics {
            joints: self.joints,
            mpjpe_abs_mm: 1000.0 * per(self.abs_err, self.joints),
            mpjpe_rel_mm: 1000.0 * per(self.rel_err, self.joints),
            mpjve_abs_mm: 1000.0 * per(self.abs_vel_err, self.vel_joints),
            mpjve_rel_mm: 1000.0 * per(self.rel_vel_err, self.vel_joints),
            pck_abs: 100.0 * per(self.abs_hits as f64, self.joints),
            pck_rel: 100.0 * per(self.rel_hits as f64, self.joints),
            pa_mpjpe_mm: 1000.0 * per(self.pa_err, self.pa_joints),
            bone_err_mm: 1000.0 * per(self.bone_err, self.bones),
            shoulder_ratio: ratio(self.shoulder_pred, self.shoulder_true),
            hip_ratio: ratio(self.hip_pred, self.hip_true),
            root_depth_bias_pct: 100.0 * per(self.root_depth_signed, self.root_frames),
            root_depth_err_pct: 100.0 * per(self.root_depth_abs, self.root_frames),
            root_lateral_mm: 1000.0 * per(self.root_lateral, self.root_frames),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub joints: u64,
    // serde_json writes NaN (nothing counted) as null: read null back as NaN so that a written
    // Metrics always loads again.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mpjpe_abs_mm: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub mpjpe_rel_mm: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub mpjve_abs_mm: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub mpjve_rel_mm: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub pck_abs: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub pck_rel: f64,
    /// MPJPE after per-frame similarity Procrustes alignment (rotation, uniform scale,
    /// translation; no reflection), over frames with at least 3 selected joints.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub pa_mpjpe_mm: f64,
    /// Mean |predicted - true| bone length over the body15 bones with both ends selected.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub bone_err_mm: f64,
    /// Summed predicted over summed true shoulder (hip) width: 1 is right, near 0 is a collapse.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub shoulder_ratio: f64,
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub hip_ratio: f64,
    /// Mean (predicted - true) / true root depth, percent: below 0 the people come out too near.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub root_depth_bias_pct: f64,
    /// Mean |predicted - true| / true root depth, percent.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub root_depth_err_pct: f64,
    /// Mean root error across the line of sight, millimetres: the predicted root's ray against
    /// the truth at the true depth, so the image-position error alone.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub root_lateral_mm: f64,
}

/// The value of a diagnostic missing from an older file.
fn nan() -> f64 {
    f64::NAN
}

/// serde_json writes NaN as `null`; read it back as NaN.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    (((a[0] - b[0]) as f64).powi(2) + ((a[1] - b[1]) as f64).powi(2) + ((a[2] - b[2]) as f64).powi(2)).sqrt()
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn to64(a: [f32; 3]) -> [f64; 3] {
    [a[0] as f64, a[1] as f64, a[2] as f64]
}

fn dist64(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
    let mut c = [0.0; 3];
    for q in p {
        for i in 0..3 {
            c[i] += q[i];
        }
    }
    c.map(|v| v / p.len().max(1) as f64)
}

/// Eigenvector of the largest eigenvalue of a symmetric 4x4 matrix (cyclic Jacobi), and that
/// eigenvalue.
fn largest_eigen_sym4(mut a: [[f64; 4]; 4]) -> ([f64; 4], f64) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let norm2: f64 = a.iter().flatten().map(|x| x * x).sum();
    for _sweep in 0..64 {
        let off: f64 = (0..4).flat_map(|p| (0..4).filter(move |&q| q != p).map(move |q| (p, q))).map(|(p, q)| a[p][q] * a[p][q]).sum();
        if off <= 1e-30 * norm2 || off == 0.0 {
            break;
        }
        for p in 0..3 {
            for q in p + 1..4 {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let sign = if theta >= 0.0 { 1.0 } else { -1.0 };
                let t = sign / (theta.abs() + theta.hypot(1.0));
                let c = 1.0 / t.hypot(1.0);
                let s = t * c;
                for row in a.iter_mut() {
                    let (kp, kq) = (row[p], row[q]);
                    row[p] = c * kp - s * kq;
                    row[q] = s * kp + c * kq;
                }
                let (lo, hi) = a.split_at_mut(q);
                for (pk, qk) in lo[p].iter_mut().zip(hi[0].iter_mut()) {
                    (*pk, *qk) = (c * *pk - s * *qk, s * *pk + c * *qk);
                }
                for row in v.iter_mut() {
                    let (kp, kq) = (row[p], row[q]);
                    row[p] = c * kp - s * kq;
                    row[q] = s * kp + c * kq;
                }
            }
        }
    }
    let i = (0..4).fold(0, |b, i| if a[i][i] > a[b][b] { i } else { b });
    ([v[0][i], v[1][i], v[2][i], v[3][i]], a[i][i])
}

/// `pred` aligned onto `truth` by the least-squares similarity (Umeyama: rotation, uniform
/// scale, translation), with the rotation from Horn's unit quaternion, which excludes
/// reflections. A degenerate `pred` (all points equal) maps onto the centroid of `truth`.
fn align_similarity(pred: &[[f64; 3]], truth: &[[f64; 3]]) -> Vec<[f64; 3]> {
    assert_eq!(pred.len(), truth.len(), "procrustes: joint counts differ");
    let (mp, mt) = (centroid(pred), centroid(truth));
    // s[a][b] = sum of (pred - mp)_a (truth - mt)_b; var = sum of |pred - mp|^2.
    let mut s = [[0.0f64; 3]; 3];
    let mut var = 0.0;
    for (p, q) in pred.iter().zip(truth) {
        let (p, q) = ([p[0] - mp[0], p[1] - mp[1], p[2] - mp[2]], [q[0] - mt[0], q[1] - mt[1], q[2] - mt[2]]);
        for a in 0..3 {
            var += p[a] * p[a];
            for b in 0..3 {
                s[a][b] += p[a] * q[b];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (qv, lambda) = largest_eigen_sym4(n);
    let qn = qv.iter().map(|x| x * x).sum::<f64>().sqrt();
    let [w, x, y, z] = if qn > 0.0 { qv.map(|c| c / qn) } else { [1.0, 0.0, 0.0, 0.0] };
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    // The largest eigenvalue is the best sum of truth . (R pred) over proper rotations.
    let scale = if var > 0.0 { lambda.max(0.0) / var } else { 0.0 };
    pred.iter()
        .map(|p| {
            let d = [p[0] - mp[0], p[1] - mp[1], p[2] - mp[2]];
            let mut o = mt;
            for (i, oi) in o.iter_mut().enumerate() {
                *oi += scale * (r[i][0] * d[0] + r[i][1] * d[1] + r[i][2] * d[2]);
            }
            o
        })
        .collect()
}

/// `pred` after the similarity Procrustes alignment onto `truth` (rotation, uniform scale and
/// translation minimising the squared distances; reflections excluded), computed in f64. The
/// joints are taken as given: pass only the ones that should drive the alignment. Panics when
/// the lengths differ.
pub fn procrustes_aligned(pred: &[[f32; 3]], truth: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let p: Vec<[f64; 3]> = pred.iter().map(|&a| to64(a)).collect();
    let t: Vec<[f64; 3]> = truth.iter().map(|&a| to64(a)).collect();
    align_similarity(&p, &t).into_iter().map(|a| a.map(|v| v as f32)).collect()
}

/// Accumulates one person track: `pred` and `truth` per frame per joint (root first), `present`
/// per frame, `select(t, k)` picks the joints counted (all, or the occluded ones). Velocities
/// count where the person is present in two consecutive frames and both joints are selected.
/// PA-MPJPE aligns each frame over its selected joints (frames with fewer than 3 are skipped);
/// bone and width diagnostics need body15 frames (15 joints) and both ends selected.
pub fn accumulate(
    sums: &mut MetricSums,
    pred: &[Vec<[f32; 3]>],
    truth: &[Vec<[f32; 3]>],
    present: &[bool],
    select: &dyn Fn(usize, usize) -> bool,
) {
    let t_len = pred.len();
    for t in 0..t_len {
        if !present[t] {
            continue;
        }
        let (pr, tr) = (pred[t][0], truth[t][0]);
        if select(t, 0) && tr[2] > 0.0 {
            let d = ((pr[2] - tr[2]) / tr[2]) as f64;
            sums.root_depth_signed += d;
            sums.root_depth_abs += d.abs();
            // The predicted root's ray met at the true depth: the image-position error alone.
            let at = if pr[2] > 0.0 { tr[2] / pr[2] } else { 1.0 };
            sums.root_lateral += (((pr[0] * at - tr[0]) as f64).powi(2) + ((pr[1] * at - tr[1]) as f64).powi(2)).sqrt();
            sums.root_frames += 1;
        }
        for k in 0..pred[t].len() {
            if !select(t, k) {
                continue;
            }
            let a = dist(pred[t][k], truth[t][k]);
            let r = dist(sub(pred[t][k], pr), sub(truth[t][k], tr));
            sums.joints += 1;
            sums.abs_err += a;
            sums.rel_err += r;
            sums.abs_hits += (a <= PCK_THRESHOLD_M as f64) as u64;
            sums.rel_hits += (r <= PCK_THRESHOLD_M as f64) as u64;
            if t > 0 && present[t - 1] && select(t - 1, k) {
                let vp = sub(pred[t][k], pred[t - 1][k]);
                let vt = sub(truth[t][k], truth[t - 1][k]);
                let vpr = sub(sub(pred[t][k], pr), sub(pred[t - 1][k], pred[t - 1][0]));
                let vtr = sub(sub(truth[t][k], tr), sub(truth[t - 1][k], truth[t - 1][0]));
                sums.vel_joints += 1;
                sums.abs_vel_err += dist(vp, vt);
                sums.rel_vel_err += dist(vpr, vtr);
            }
        }
        let (p, q) = (&pred[t], &truth[t]);
        let sel: Vec<bool> = (0..p.len()).map(|k| select(t, k)).collect();
        let (ps, ts): (Vec<[f64; 3]>, Vec<[f64; 3]>) = (0..p.len()).filter(|&k| sel[k]).map(|k| (to64(p[k]), to64(q[k]))).unzip();
        if ps.len() >= 3 {
            sums.pa_err += align_similarity(&ps, &ts).iter().zip(&ts).map(|(&a, &b)| dist64(a, b)).sum::<f64>();
            sums.pa_joints += ps.len() as u64;
        }
        if p.len() != BODY15_K || q.len() != BODY15_K {
            continue;
        }
        for &(k, j) in &BODY15_BONES {
            if sel[k] && sel[j] {
                sums.bone_err += (dist(p[k], p[j]) - dist(q[k], q[j])).abs();
                sums.bones += 1;
            }
        }
        let mut width = false;
        let (l, r) = BODY15_SHOULDERS;
        if sel[l] && sel[r] {
            sums.shoulder_pred += dist(p[l], p[r]);
            sums.shoulder_true += dist(q[l], q[r]);
            width = true;
        }
        let (l, r) = BODY15_HIPS;
        if sel[l] && sel[r] {
            sums.hip_pred += dist(p[l], p[r]);
            sums.hip_true += dist(q[l], q[r]);
            width = true;
        }
        sums.width_frames += width as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_error_splits_into_depth_and_lateral() {
        let truth: Vec<Vec<[f32; 3]>> = (0..4).map(|t| (0..3).map(|k| [t as f32 * 0.1, k as f32, 5.0]).collect()).collect();
        let far: Vec<Vec<[f32; 3]>> = truth.iter().map(|f| f.iter().map(|q| q.map(|v| v * 1.1)).collect()).collect();
        let mut s = MetricSums::default();
        accumulate(&mut s, &far, &truth, &[true; 4], &|_, _| true);
        let m = s.summary();
        assert!((m.root_depth_bias_pct - 10.0).abs() < 1e-3 && (m.root_depth_err_pct - 10.0).abs() < 1e-3, "{m:?}");
        assert!(m.root_lateral_mm.abs() < 1e-3, "{m:?}");
        // Negative control: a sideways shift is lateral, not depth, and a point on the true ray
        // has no lateral error (above); errors of both signs cancel in the bias only.
        let side: Vec<Vec<[f32; 3]>> = truth
            .iter()
            .enumerate()
            .map(|(t, f)| {
                let s = if t % 2 == 0 { 1.1 } else { 0.9 };
                f.iter().map(|q| [(q[0] + 0.2) * s, q[1] * s, q[2] * s]).collect()
            })
            .collect();
        let mut s = MetricSums::default();
        accumulate(&mut s, &side, &truth, &[true; 4], &|_, _| true);
        let m = s.summary();
        assert!((m.root_lateral_mm - 200.0).abs() < 1e-2 && m.root_depth_bias_pct.abs() < 1e-3, "{m:?}");
        assert!((m.root_depth_err_pct - 10.0).abs() < 1e-3, "{m:?}");
    }

    #[test]
    fn a_constant_offset_is_an_absolute_error_only() {
        let truth: Vec<Vec<[f32; 3]>> = (0..5).map(|t| (0..3).map(|k| [t as f32 * 0.1, k as f32, 5.0]).collect()).collect();
        let pred: Vec<Vec<[f32; 3]>> = truth.iter().map(|f| f.iter().map(|q| [q[0] + 0.2, q[1], q[2]]).collect()).collect();
        let mut s = MetricSums::default();
        accumulate(&mut s, &pred, &truth, &[true; 5], &|_, _| true);
        let m = s.summary();
        assert!((m.mpjpe_abs_mm - 200.0).abs() < 1e-3, "{m:?}");
        assert!(m.mpjpe_rel_mm.abs() < 1e-3 && m.mpjve_abs_mm.abs() < 1e-3);
        assert_eq!((m.pck_abs, m.pck_rel), (0.0, 100.0));
        // Negative control: jitter shows in MPJVE.
        let mut jit = pred.clone();
        jit[2][1][1] += 0.05;
        let mut s = MetricSums::default();
        accumulate(&mut s, &jit, &truth, &[true; 5], &|_, _| true);
        assert!(s.summary().mpjve_rel_mm > 1.0);
    }

    /// A standing body15 pose at 5 m (metres, camera space, y down), with some depth so that it
    /// is not planar: the left knee, both forearms and the head come towards the camera.
    fn pose() -> Vec<[f32; 3]> {
        vec![
            [0.0, 0.0, 5.0],     // pelvis
            [-0.1, 0.0, 5.0],    // r_hip
            [-0.1, 0.45, 4.97],  // r_knee
            [-0.1, 0.87, 5.0],   // r_ankle
            [0.1, 0.0, 5.0],     // l_hip
            [0.11, 0.45, 4.9],   // l_knee
            [0.12, 0.87, 4.98],  // l_ankle
            [0.0, -0.5, 5.0],    // thorax
            [0.0, -0.7, 4.97],   // head
            [0.18, -0.5, 5.0],   // l_shoulder
            [0.2, -0.22, 4.93],  // l_elbow
            [0.22, 0.03, 4.78],  // l_wrist
            [-0.18, -0.5, 5.0],  // r_shoulder
            [-0.2, -0.22, 5.02], // r_elbow
            [-0.15, 0.03, 4.86], // r_wrist
        ]
    }

    /// Rotation by `deg` degrees about `axis` (Rodrigues).
    fn rotation(axis: [f64; 3], deg: f64) -> [[f64; 3]; 3] {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let [x, y, z] = axis.map(|v| v / n);
        let (s, c) = deg.to_radians().sin_cos();
        let k = 1.0 - c;
        [
            [c + x * x * k, x * y * k - z * s, x * z * k + y * s],
            [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
            [z * x * k - y * s, z * y * k + x * s, c + z * z * k],
        ]
    }

    fn similar(p: &[[f32; 3]], r: [[f64; 3]; 3], scale: f64, t: [f64; 3]) -> Vec<[f32; 3]> {
        p.iter()
            .map(|&q| {
                let q = to64(q);
                let mut o = [0.0f32; 3];
                for i in 0..3 {
                    o[i] = (scale * (r[i][0] * q[0] + r[i][1] * q[1] + r[i][2] * q[2]) + t[i]) as f32;
                }
                o
            })
            .collect()
    }

    /// Metrics of one frame (or several) against the truth, all joints selected.
    fn frames(pred: Vec<Vec<[f32; 3]>>, truth: Vec<Vec<[f32; 3]>>) -> (MetricSums, Metrics) {
        let mut s = MetricSums::default();
        accumulate(&mut s, &pred, &truth, &vec![true; pred.len()], &|_, _| true);
        let m = s.summary();
        (s, m)
    }

    #[test]
    fn the_bone_table_is_the_body15_tree() {
        let from_parents: Vec<(usize, usize)> =
            crate::skeleton::BODY15.parents.iter().enumerate().filter(|(_, &p)| p >= 0).map(|(k, &p)| (k, p as usize)).collect();
        assert_eq!(from_parents, BODY15_BONES.to_vec());
        assert_eq!(crate::skeleton::BODY15.len(), BODY15_K);
        let ix = |n: &str| crate::skeleton::BODY15.index_of(n).unwrap();
        assert_eq!(BODY15_SHOULDERS, (ix("l_shoulder"), ix("r_shoulder")));
        assert_eq!(BODY15_HIPS, (ix("l_hip"), ix("r_hip")));
    }

    #[test]
    fn pa_mpjpe_ignores_rotation_scale_and_translation() {
        let truth = pose();
        let r = rotation([0.3, 1.0, -0.4], 40.0);
        let pred = similar(&truth, r, 1.3, [0.25, -0.4, 0.9]);
        let (s, m) = frames(vec![pred.clone()], vec![truth.clone()]);
        assert_eq!(s.pa_joints, 15);
        assert!(m.pa_mpjpe_mm < 1e-3, "{m:?}");
        assert!(m.mpjpe_rel_mm > 100.0, "{m:?}");
        // The public helper gives the same alignment, also for identity, tiny and half turns.
        let al = procrustes_aligned(&pred, &truth);
        assert!(al.iter().zip(&truth).all(|(&a, &b)| dist(a, b) < 2e-6), "{al:?}");
        for axis in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.7, 0.2, 0.9]] {
            for deg in [0.0, 1e-3, 90.0, 179.9, 180.0, -135.0] {
                let p = similar(&truth, rotation(axis, deg), 0.7, [-1.0, 2.0, 3.0]);
                let al = procrustes_aligned(&p, &truth);
                let worst = al.iter().zip(&truth).map(|(&a, &b)| dist(a, b)).fold(0.0, f64::max);
                assert!(worst < 2e-6, "{axis:?} {deg}: {worst}");
            }
        }
        // Negative control: one joint moved 10 cm is not aligned away.
        let mut moved = pred.clone();
        moved[11][2] += 0.1;
        let (_, m) = frames(vec![moved.clone()], vec![truth.clone()]);
        assert!(m.pa_mpjpe_mm > 3.0 && m.pa_mpjpe_mm < 30.0, "{m:?}");
        // It is the least-squares fit: no worse than undoing the known similarity, which leaves
        // the moved joint 10 cm / 1.3 off and the others exact.
        let ss: f64 = procrustes_aligned(&moved, &truth).iter().zip(&truth).map(|(&a, &b)| dist(a, b).powi(2)).sum();
        assert!(ss <= (0.1f64 / 1.3).powi(2) + 1e-9 && ss > 1e-4, "{ss}");
        // Negative control: a mirror image needs a reflection, which is excluded.
        let mirrored: Vec<[f32; 3]> = pred.iter().map(|q| [-q[0], q[1], q[2]]).collect();
        let (_, m) = frames(vec![mirrored.clone()], vec![truth.clone()]);
        assert!(m.pa_mpjpe_mm > 10.0, "{m:?}");
        // ... while mirroring the truth too makes it a pure similarity again.
        let truth_m: Vec<[f32; 3]> = truth.iter().map(|q| [-q[0], q[1], q[2]]).collect();
        let (_, m) = frames(vec![mirrored], vec![truth_m]);
        assert!(m.pa_mpjpe_mm < 1e-3, "{m:?}");
    }

    #[test]
    fn pa_mpjpe_uses_the_selected_joints_of_each_frame() {
        let truth = pose();
        let pred = similar(&truth, rotation([1.0, 0.0, 0.2], -70.0), 0.8, [0.0, 0.1, -0.3]);
        let mut wrong = pred.clone();
        wrong[3][0] += 0.3; // r_ankle, not selected below
        let sel = |_t: usize, k: usize| [0, 1, 4, 7, 8, 9, 12].contains(&k);
        let mut s = MetricSums::default();
        accumulate(&mut s, &[wrong.clone()], std::slice::from_ref(&truth), &[true], &sel);
        assert_eq!((s.pa_joints, s.joints), (7, 7));
        assert!(s.summary().pa_mpjpe_mm < 1e-3, "{s:?}");
        // Negative control: with the ankle selected the error shows.
        let mut s = MetricSums::default();
        accumulate(&mut s, &[wrong.clone()], std::slice::from_ref(&truth), &[true], &|_, _| true);
        assert!(s.summary().pa_mpjpe_mm > 5.0, "{s:?}");
        // Frames with fewer than 3 selected joints (or absent) add nothing.
        let mut s = MetricSums::default();
        accumulate(&mut s, &[wrong.clone(), wrong], &[truth.clone(), truth], &[true, false], &|_, k| k < 2);
        assert_eq!((s.pa_joints, s.joints), (0, 2));
        assert!(s.summary().pa_mpjpe_mm.is_nan());
    }

    #[test]
    fn a_collapsed_pose_has_width_ratios_near_zero() {
        let truth = pose();
        let collapsed: Vec<[f32; 3]> = truth.iter().map(|q| [truth[0][0], q[1], q[2]]).collect();
        let (s, m) = frames(vec![collapsed.clone(); 3], vec![truth.clone(); 3]);
        assert_eq!(s.width_frames, 3);
        assert!(m.shoulder_ratio < 0.05 && m.hip_ratio < 0.05, "{m:?}");
        assert!(m.bone_err_mm > 20.0 && m.pa_mpjpe_mm > 20.0, "{m:?}");
        // Negative control: the truth itself has ratios of 1.
        let (s, m) = frames(vec![truth.clone(); 3], vec![truth.clone(); 3]);
        assert!((m.shoulder_ratio - 1.0).abs() < 1e-12 && (m.hip_ratio - 1.0).abs() < 1e-12, "{m:?}");
        assert!((s.shoulder_true / 3.0 - 0.36).abs() < 1e-6 && (s.hip_true / 3.0 - 0.2).abs() < 1e-6, "{s:?}");
        assert!(m.bone_err_mm.abs() < 1e-9 && m.pa_mpjpe_mm < 1e-3, "{m:?}");
        // A pose twice as wide reads 2 (and PA-MPJPE, which rescales, does not see the width alone).
        let wide: Vec<[f32; 3]> = truth.iter().map(|q| [2.0 * q[0], q[1], q[2]]).collect();
        let (_, m) = frames(vec![wide], vec![truth.clone()]);
        assert!((m.shoulder_ratio - 2.0).abs() < 1e-6 && (m.hip_ratio - 2.0).abs() < 1e-6, "{m:?}");
        // Unselected shoulders leave the shoulder ratio undefined; other joint sets have no widths.
        let mut s = MetricSums::default();
        accumulate(&mut s, std::slice::from_ref(&collapsed), std::slice::from_ref(&truth), &[true], &|_, k| k != 12);
        let m = s.summary();
        assert!(m.shoulder_ratio.is_nan() && m.hip_ratio < 0.05 && s.width_frames == 1, "{m:?}");
        let (s, m) = frames(vec![collapsed[..14].to_vec()], vec![truth[..14].to_vec()]);
        assert!(m.shoulder_ratio.is_nan() && m.hip_ratio.is_nan() && m.bone_err_mm.is_nan(), "{m:?}");
        assert_eq!((s.width_frames, s.bones, s.pa_joints), (0, 0, 14));
    }

    #[test]
    fn one_bone_stretched_by_5_cm_is_a_fourteenth_of_it_per_bone() {
        let truth = pose();
        // The left forearm (wrist is a leaf) 5 cm longer along its own direction.
        let mut pred = truth.clone();
        let (e, w) = (to64(truth[10]), to64(truth[11]));
        let len = dist64(e, w);
        for i in 0..3 {
            pred[11][i] = (w[i] + 0.05 * (w[i] - e[i]) / len) as f32;
        }
        let (s, m) = frames(vec![pred.clone()], vec![truth.clone()]);
        assert_eq!(s.bones, 14);
        assert!((s.bone_err - 0.05).abs() < 1e-5, "{s:?}");
        assert!((m.bone_err_mm - 50.0 / 14.0).abs() < 1e-3, "{m:?}");
        // A non-leaf bone: the left thigh 5 cm longer, the shin carried along unchanged.
        let mut leg = truth.clone();
        let (h, k) = (to64(truth[4]), to64(truth[5]));
        let len = dist64(h, k);
        for j in [5, 6] {
            for i in 0..3 {
                leg[j][i] = (to64(truth[j])[i] + 0.05 * (k[i] - h[i]) / len) as f32;
            }
        }
        let (_, m) = frames(vec![leg], vec![truth.clone()]);
        assert!((m.bone_err_mm - 50.0 / 14.0).abs() < 1e-3, "{m:?}");
        // Only the bones with both ends selected count.
        let mut s = MetricSums::default();
        accumulate(&mut s, &[pred.clone()], std::slice::from_ref(&truth), &[true], &|_, k| k == 10 || k == 11);
        assert_eq!(s.bones, 1);
        assert!((s.summary().bone_err_mm - 50.0).abs() < 1e-2, "{s:?}");
        // Negative control: a rigid motion changes no bone length.
        let rigid = similar(&truth, rotation([0.2, -1.0, 0.5], 33.0), 1.0, [0.4, 0.0, 1.5]);
        let (_, m) = frames(vec![rigid], vec![truth]);
        assert!(m.bone_err_mm < 1e-3 && m.mpjpe_abs_mm > 100.0, "{m:?}");
    }

    #[test]
    fn merge_adds_the_diagnostics_and_old_files_still_load() {
        let truth = pose();
        let mut pred = similar(&truth, rotation([0.0, 1.0, 0.0], 10.0), 1.1, [0.0, 0.0, 0.2]);
        pred[8][1] -= 0.04;
        let (whole, _) = frames(vec![pred.clone(), truth.clone()], vec![truth.clone(), truth.clone()]);
        let (mut a, _) = frames(vec![pred], vec![truth.clone()]);
        let (b, _) = frames(vec![truth.clone()], vec![truth]);
        a.merge(&b);
        // The velocity terms differ (two separate one-frame tracks), the rest adds up.
        assert_eq!((a.joints, a.pa_joints, a.bones, a.width_frames), (whole.joints, whole.pa_joints, whole.bones, whole.width_frames));
        for (x, y) in
            [(a.pa_err, whole.pa_err), (a.bone_err, whole.bone_err), (a.shoulder_pred, whole.shoulder_pred), (a.hip_true, whole.hip_true)]
        {
            assert!((x - y).abs() < 1e-12, "{a:?} {whole:?}");
        }
        let m = a.summary();
        // NaN is written as null and read back as NaN (here MPJVE: two one-frame tracks have
        // no velocities); finite values round-trip.
        assert!(m.mpjve_rel_mm.is_nan() && m.pa_mpjpe_mm > 1.0 && m.shoulder_ratio > 1.0, "{m:?}");
        let text = serde_json::to_string(&m).unwrap();
        let back: Metrics = serde_json::from_str(&text).unwrap();
        assert!(back.mpjve_rel_mm.is_nan());
        assert_eq!(
            (back.pa_mpjpe_mm, back.bone_err_mm, back.shoulder_ratio, back.hip_ratio),
            (m.pa_mpjpe_mm, m.bone_err_mm, m.shoulder_ratio, m.hip_ratio)
        );
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
        let text = serde_json::to_string(&MetricSums::default().summary()).unwrap();
        assert!(text.contains("\"pa_mpjpe_mm\":null") && text.contains("\"hip_ratio\":null"), "{text}");
        let nulls = r#"{"joints":15,"mpjpe_abs_mm":1.0,"mpjpe_rel_mm":2.0,"mpjve_abs_mm":3.0,"mpjve_rel_mm":4.0,"pck_abs":100.0,"pck_rel":100.0,
            "pa_mpjpe_mm":null,"bone_err_mm":null,"shoulder_ratio":null,"hip_ratio":0.5}"#;
        let back: Metrics = serde_json::from_str(nulls).unwrap();
        assert!(back.pa_mpjpe_mm.is_nan() && back.bone_err_mm.is_nan() && back.shoulder_ratio.is_nan() && back.hip_ratio == 0.5);
        // A file written before the diagnostics existed.
        let old =
            r#"{"joints":15,"mpjpe_abs_mm":1.0,"mpjpe_rel_mm":2.0,"mpjve_abs_mm":3.0,"mpjve_rel_mm":4.0,"pck_abs":100.0,"pck_rel":100.0}"#;
        let m: Metrics = serde_json::from_str(old).unwrap();
        assert_eq!((m.joints, m.mpjpe_rel_mm, m.pck_rel), (15, 2.0, 100.0));
        assert!(m.pa_mpjpe_mm.is_nan() && m.bone_err_mm.is_nan() && m.shoulder_ratio.is_nan() && m.hip_ratio.is_nan());
        let old_sums =
            r#"{"joints":1,"abs_err":0.1,"rel_err":0.0,"abs_hits":1,"rel_hits":1,"vel_joints":0,"abs_vel_err":0.0,"rel_vel_err":0.0}"#;
        let s: MetricSums = serde_json::from_str(old_sums).unwrap();
        assert_eq!((s.joints, s.pa_joints, s.bones, s.width_frames), (1, 0, 0, 0));
    }
}
