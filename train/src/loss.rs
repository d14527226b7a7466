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
pub fn pose_loss(
    pred: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    lambda: f64,
    root_weight: f64,
    rel_weight: f64,
) -> Result<(Tensor, Tensor, Tensor)> {
    let p = mpjpe(pred, target, mask, root_weight)?;
    let v = mpjve(pred, target, mask, root_weight)?;
    let mut total = (&p + (&v * lambda)?)?;
    if rel_weight != 0.0 {
        total = (total + (mpjpe_rel(pred, target, mask)? * rel_weight)?)?;
    }
    Ok((total, p, v))
}

/// The root's error relative to its true depth: |root_pred - root_true| / z_true, averaged over
/// the masked persons (dimensionless). A person 10 m away and one 3 m away weigh alike, since
/// the depth of a monocular person is only known up to its size.
pub fn root_error_rel(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let root_p = pred.narrow(3, 0, 1)?; // [B, T, N, 1, 3]
    let root_t = target.narrow(3, 0, 1)?;
    // Empty slots may hold zeros; their depth is floored so the ratio stays finite (masked out).
    let depth = root_t.narrow(4, 2, 1)?.squeeze(4)?.abs()?.maximum(0.1)?; // [B, T, N, 1]
    let d = (distances(&root_p, &root_t)? / depth)?; // [B, T, N, 1]
    let m = mask.unsqueeze(D::Minus1)?;
    d.broadcast_mul(&m)?.sum_all()? / (mask.sum_all()? + 1e-6)?
}

/// The same for the root's frame-to-frame velocity (relative to the true depth).
pub fn root_velocity_error_rel(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let t = pred.dim(1)?;
    if t < 2 {
        return Tensor::new(0f32, pred.device());
    }
    let root = |x: &Tensor| -> Result<Tensor> { x.narrow(3, 0, 1) };
    let (rp, rt) = (root(pred)?, root(target)?);
    let vp = (rp.narrow(1, 1, t - 1)? - rp.narrow(1, 0, t - 1)?)?;
    let vt = (rt.narrow(1, 1, t - 1)? - rt.narrow(1, 0, t - 1)?)?;
    let depth = rt.narrow(1, 1, t - 1)?.narrow(4, 2, 1)?.squeeze(4)?.abs()?.maximum(0.1)?;
    let m = (mask.narrow(1, 1, t - 1)? * mask.narrow(1, 0, t - 1)?)?;
    let d = (distances(&vp, &vt)? / depth)?;
    d.broadcast_mul(&m.unsqueeze(D::Minus1)?)?.sum_all()? / (m.sum_all()? + 1e-6)?
}

/// Root-relative MPJVE: velocities of the root-relative poses.
pub fn mpjve_rel(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let rel = |x: &Tensor| -> Result<Tensor> { x.broadcast_sub(&x.narrow(3, 0, 1)?) };
    mpjve(&rel(pred)?, &rel(target)?, mask, 1.0)
}

/// The decoupled loss: the pose (root-relative MPJPE + lambda * MPJVE) and the root (its error
/// relative to its depth, + lambda * the same for its velocity, times `root_weight`) as separate
/// terms. With the absolute MPJPE, a root 1 m off turns every joint's gradient into the root's
/// error direction and the pose learns nothing (the collapse of the first models).
/// Returns (total, mpjpe, mpjve) with mpjpe and mpjve absolute, in metres, for the log.
pub fn decoupled_loss(pred: &Tensor, target: &Tensor, mask: &Tensor, lambda: f64, root_weight: f64) -> Result<(Tensor, Tensor, Tensor)> {
    let pose = (mpjpe_rel(pred, target, mask)? + (mpjve_rel(pred, target, mask)? * lambda)?)?;
    let root = (root_error_rel(pred, target, mask)? + (root_velocity_error_rel(pred, target, mask)? * lambda)?)?;
    let total = (pose + (root * root_weight)?)?;
    let p = mpjpe(pred, target, mask, 1.0)?.detach();
    let v = mpjve(pred, target, mask, 1.0)?.detach();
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
            let base = (2 * 2 + j) * 3; // t=1, n=0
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

    #[test]
    fn the_decoupled_loss_separates_root_and_pose() {
        let dev = Device::Cpu;
        // B=1, T=2, N=1, K=3: a true pose at 5 m depth.
        let truth: Vec<f32> =
            (0..2).flat_map(|t| (0..3).flat_map(move |j| [0.1 * j as f32, 0.2 * j as f32 + 0.01 * t as f32, 5.0])).collect();
        let target = Tensor::from_vec(truth.clone(), (1, 2, 1, 3, 3), &dev).unwrap();
        let mask = Tensor::ones((1, 2, 1), candle_core::DType::F32, &dev).unwrap();
        // The whole pose shifted 0.5 m along z: no pose error, root error 0.5 / 5 = 0.1.
        let shifted = target.broadcast_add(&Tensor::new(&[0f32, 0.0, 0.5], &dev).unwrap()).unwrap();
        let (total, p, _) = decoupled_loss(&shifted, &target, &mask, 1.0, 1.0).unwrap();
        let total = total.to_scalar::<f32>().unwrap();
        assert!((total - 0.1).abs() < 1e-4, "{total}");
        assert!((p.to_scalar::<f32>().unwrap() - 0.5).abs() < 1e-4);
        // Negative control: a joint moved 0.3 m adds pose error (0.3 m over 3 joints, both frames).
        let mut moved = truth.clone();
        moved[2 * 3] += 0.3;
        moved[(3 + 2) * 3] += 0.3;
        let moved = Tensor::from_vec(moved, (1, 2, 1, 3, 3), &dev).unwrap();
        let (total, _, _) = decoupled_loss(&moved, &target, &mask, 1.0, 1.0).unwrap();
        let total = total.to_scalar::<f32>().unwrap();
        assert!((total - 0.1).abs() < 1e-4, "{total}");
        // The pose terms take no gradient from the root: a root error leaves the offsets'
        // gradient zero (the pose is right), while the absolute MPJPE pulls every joint.
        let var = candle_core::Var::from_tensor(&shifted).unwrap();
        let (total, _, _) = decoupled_loss(var.as_tensor(), &target, &mask, 1.0, 1.0).unwrap();
        let g = total.backward().unwrap();
        let gr: Vec<f32> = g.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let non_root: f32 =
            (0..2).flat_map(|t| (1..3).map(move |j| (t, j))).map(|(t, j)| (0..3).map(|c| gr[(t * 3 + j) * 3 + c].abs()).sum::<f32>()).sum();
        let root: f32 = (0..2).map(|t| gr[t * 9 + 2].abs()).sum();
        assert!(non_root < 1e-5 && root > 1e-3, "{non_root} {root}");
        let abs = mpjpe(var.as_tensor(), &target, &mask, 1.0).unwrap().backward().unwrap();
        let ga: Vec<f32> = abs.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert!(ga[5].abs() > 0.1, "the absolute MPJPE pulls a non-root joint along the root's error: {}", ga[5]);
    }
}
