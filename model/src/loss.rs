//! The training loss, in metric camera space after decoding: MPJPE + lambda * MPJVE.
//!
//! MPJPE is the mean Euclidean distance between predicted and true joints; MPJVE the same for
//! their frame-to-frame velocities, which is what makes the output smooth. Both are averaged
//! over the real persons only: a mask [B, T, N] says which (slot, frame) hold a person.

use candle_core::{Result, Tensor, D};

/// Added under the square root so the gradient stays finite at zero error.
const EPS: f64 = 1e-12;

/// Per-joint Euclidean distances [B, T, N, K] of two [B, T, N, K, 3] tensors.
fn distances(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    ((a - b)?.sqr()?.sum(D::Minus1)? + EPS)?.sqrt()
}

/// Weights per joint [K]: 1 everywhere and `root_weight` on joint 0.
fn joint_weights(k: usize, root_weight: f64, dev: &candle_core::Device) -> Result<Tensor> {
    let mut w = vec![1f32; k];
    w[0] = root_weight as f32;
    Tensor::from_vec(w, k, dev)
}

/// Mean per-joint position error over the masked persons (metres).
/// pred, target: [B, T, N, K, 3]; mask: [B, T, N] of 0/1.
pub fn mpjpe(pred: &Tensor, target: &Tensor, mask: &Tensor, root_weight: f64) -> Result<Tensor> {
    let k = pred.dim(3)?;
    let w = joint_weights(k, root_weight, pred.device())?;
    let d = distances(pred, target)?.broadcast_mul(&w)?; // [B, T, N, K]
    let m = mask.unsqueeze(D::Minus1)?; // [B, T, N, 1]
    let total = d.broadcast_mul(&m)?.sum_all()?;
    let count = (mask.sum_all()? * w.sum_all()?.to_scalar::<f32>()? as f64)?;
    total / (count + 1e-6)?
}

/// Mean per-joint velocity error over consecutive frames where the person is present in both.
pub fn mpjve(pred: &Tensor, target: &Tensor, mask: &Tensor, root_weight: f64) -> Result<Tensor> {
    let t = pred.dim(1)?;
    if t < 2 {
        return Tensor::new(0f32, pred.device());
    }
    let vel = |x: &Tensor| -> Result<Tensor> { x.narrow(1, 1, t - 1)? - x.narrow(1, 0, t - 1)? };
    let m = (mask.narrow(1, 1, t - 1)? * mask.narrow(1, 0, t - 1)?)?;
    mpjpe(&vel(pred)?, &vel(target)?, &m, root_weight)
}

/// Root-relative MPJPE: both poses with their root (joint 0) subtracted.
pub fn mpjpe_rel(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let rel = |x: &Tensor| -> Result<Tensor> { x.broadcast_sub(&x.narrow(3, 0, 1)?) };
    mpjpe(&rel(pred)?, &rel(target)?, mask, 1.0)
}

/// MPJPE + rel_weight * root-relative MPJPE + lambda * MPJVE; returns (total, mpjpe, mpjve).
///
/// The root-relative term keeps the pose learning while the root is still far off: with the
/// absolute term alone, every joint's offset is pulled to make up for the root's error.
pub fn pose_loss(pred: &Tensor, target: &Tensor, mask: &Tensor, lambda: f64, root_weight: f64, rel_weight: f64) -> Result<(Tensor, Tensor, Tensor)> {
    let p = mpjpe(pred, target, mask, root_weight)?;
    let v = mpjve(pred, target, mask, root_weight)?;
    let mut total = (&p + (&v * lambda)?)?;
    if rel_weight != 0.0 {
        total = (total + (mpjpe_rel(pred, target, mask)? * rel_weight)?)?;
    }
    Ok((total, p, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn known_errors_and_masking() {
        let dev = Device::Cpu;
        // B=1, T=2, N=2, K=2: person 0 off by 3-4-5 in frame 1 only; person 1 masked and wildly off.
        let target = Tensor::zeros((1, 2, 2, 2, 3), candle_core::DType::F32, &dev).unwrap();
        let mut p = vec![0f32; 24];
        for j in 0..2 {
            let base = ((1 * 2 + 0) * 2 + j) * 3; // t=1, n=0
            p[base] = 3.0;
            p[base + 1] = 4.0;
        }
        for t in 0..2 {
            for j in 0..2 {
                p[((t * 2 + 1) * 2 + j) * 3] = 100.0;
            }
        }
        let pred = Tensor::from_vec(p, (1, 2, 2, 2, 3), &dev).unwrap();
        let mask = Tensor::from_vec(vec![1f32, 0., 1., 0.], (1, 2, 2), &dev).unwrap();
        let e = mpjpe(&pred, &target, &mask, 1.0).unwrap().to_scalar::<f32>().unwrap();
        assert!((e - 2.5).abs() < 1e-4, "{e}"); // (0 + 5) / 2 frames
        let v = mpjve(&pred, &target, &mask, 1.0).unwrap().to_scalar::<f32>().unwrap();
        assert!((v - 5.0).abs() < 1e-4, "{v}");
        // Negative control: unmasking person 1 changes the loss.
        let all = Tensor::ones((1, 2, 2), candle_core::DType::F32, &dev).unwrap();
        assert!(mpjpe(&pred, &target, &all, 1.0).unwrap().to_scalar::<f32>().unwrap() > 10.0);
        // A pose shifted as a whole has no root-relative error; a moved joint does.
        let shifted = (&target + 2.0).unwrap();
        assert!(mpjpe_rel(&shifted, &target, &all).unwrap().to_scalar::<f32>().unwrap() < 1e-5);
        let mut one = vec![0f32; 24];
        one[3] = 1.0; // t=0, n=0, joint 1, x
        let moved = Tensor::from_vec(one, (1, 2, 2, 2, 3), &dev).unwrap();
        let e = mpjpe_rel(&moved, &target, &mask).unwrap().to_scalar::<f32>().unwrap();
        assert!((e - 0.25).abs() < 1e-4, "{e}"); // 1 m on one of 4 counted joints
    }
}
