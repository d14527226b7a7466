//! The paper's evaluation metrics, over persons, frames and joints, in millimetres or percent:
//! MPJPE and MPJVE, absolute (camera space) and root-relative (after subtracting the pelvis);
//! PCK_abs and PCK_rel at 150 mm; each over all joints and over the occluded ones.

use serde::{Deserialize, Serialize};

/// The PCK threshold, metres.
pub const PCK_THRESHOLD_M: f32 = 0.15;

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
    }

    pub fn summary(&self) -> Metrics {
        let per = |s: f64, n: u64| if n == 0 { f64::NAN } else { s / n as f64 };
        Metrics {
            joints: self.joints,
            mpjpe_abs_mm: 1000.0 * per(self.abs_err, self.joints),
            mpjpe_rel_mm: 1000.0 * per(self.rel_err, self.joints),
            mpjve_abs_mm: 1000.0 * per(self.abs_vel_err, self.vel_joints),
            mpjve_rel_mm: 1000.0 * per(self.rel_vel_err, self.vel_joints),
            pck_abs: 100.0 * per(self.abs_hits as f64, self.joints),
            pck_rel: 100.0 * per(self.rel_hits as f64, self.joints),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub joints: u64,
    pub mpjpe_abs_mm: f64,
    pub mpjpe_rel_mm: f64,
    pub mpjve_abs_mm: f64,
    pub mpjve_rel_mm: f64,
    pub pck_abs: f64,
    pub pck_rel: f64,
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    (((a[0] - b[0]) as f64).powi(2) + ((a[1] - b[1]) as f64).powi(2) + ((a[2] - b[2]) as f64).powi(2)).sqrt()
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Accumulates one person track: `pred` and `truth` per frame per joint (root first), `present`
/// per frame, `select(t, k)` picks the joints counted (all, or the occluded ones). Velocities
/// count where the person is present in two consecutive frames and both joints are selected.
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
