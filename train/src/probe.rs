//! The input-sensitivity probe of each validation: does moving one keypoint move its joint?

use crate::step::TrainBatch;
use crate::Result;
use candle_core::{Device, Tensor};
use potr3d_model::{CandleGraph, Lifter, LifterInputs};
use serde::{Deserialize, Serialize};

/// The input-sensitivity probe logged at each validation: on the first validation clips, every
/// visible left wrist (joint 11) in the middle frame moved right by a quarter of its person's
/// 2D height (about 0.4 m). A model that reads the pose moves the predicted wrist by about
/// that much and the other joints far less; the collapsed models moved it 1 to 2 mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Probe {
    /// Mean root-relative motion of the moved wrist (mm).
    pub wrist_mm: f64,
    /// Mean over the other joints of their root-relative motion (mm).
    pub others_mm: f64,
    /// Persons probed.
    pub persons: usize,
}

/// Runs the [`Probe`] on `clips` (one batch).
pub fn sensitivity_probe(lifter: &Lifter, clips: &[potr3d_augment::Clip], device: &Device) -> Result<Probe> {
    const WRIST: usize = 11;
    let k = potr3d_augment::K;
    let b = TrainBatch::from_clips(clips, lifter.cfg.mask_threshold, device)?;
    let mut kp: Vec<f32> = b.inputs.keypoints.flatten_all()?.to_vec1()?;
    let mut probed = vec![];
    for (ci, c) in clips.iter().enumerate() {
        let t = c.t / 2;
        for n in 0..c.persons {
            let y = |j: usize| c.keypoint(t, n, j)[1];
            let height = y(3).max(y(6)) - y(8);
            if c.confidence[c.index_of(t, n, WRIST)] < lifter.cfg.mask_threshold || !(height > 0.0) {
                continue;
            }
            kp[(((ci * c.t + t) * c.n + n) * k + WRIST) * 2] += 0.25 * height;
            probed.push((ci, t, n, c.t, c.n));
        }
    }
    let moved = LifterInputs { keypoints: Tensor::from_vec(kp, b.inputs.keypoints.dims(), device)?, ..b.inputs.clone() };
    let run = |i: &LifterInputs<Tensor>| -> Result<Vec<f32>> {
        Ok(lifter.forward(&mut CandleGraph::inference(device), i)?.joints_cam.flatten_all()?.to_vec1()?)
    };
    let (a, m) = (run(&b.inputs)?, run(&moved)?);
    let (mut wrist, mut others) = (0f64, 0f64);
    for &(ci, t, n, ct, cn) in &probed {
        let base = ((ci * ct + t) * cn + n) * k * 3;
        let d = |j: usize| -> f64 {
            (0..3).map(|x| (((a[base + j * 3 + x] - a[base + x]) - (m[base + j * 3 + x] - m[base + x])) as f64).powi(2)).sum::<f64>().sqrt()
        };
        wrist += d(WRIST);
        others += (1..k).filter(|&j| j != WRIST).map(d).sum::<f64>() / (k - 2) as f64;
    }
    let n = probed.len().max(1) as f64;
    Ok(Probe { wrist_mm: 1e3 * wrist / n, others_mm: 1e3 * others / n, persons: probed.len() })
}
