//! Training pieces: batches from augmented clips, AdamW with saveable state, and one step.

use crate::loss::{decoupled_loss, pose_loss};
use crate::Result;
use candle_core::{DType, Device, Tensor, Var};
use potr3d_augment::Clip;
use potr3d_core::rng::Rng;
use potr3d_model::{CandleGraph, Config, Lifter, LifterInputs};
use std::collections::HashMap;

/// A training batch: model inputs, targets [B, T, N, K, 3] and the person mask [B, T, N].
pub struct TrainBatch {
    pub inputs: LifterInputs<Tensor>,
    pub target: Tensor,
    pub mask: Tensor,
    pub clips: usize,
}

impl TrainBatch {
    /// Stacks clips of equal T and N. A (slot, frame) counts in the loss when the slot holds a
    /// person with at least one keypoint at or above `threshold` (as in the runtime's output).
    pub fn from_clips(clips: &[Clip], threshold: f32, dev: &Device) -> Result<Self> {
        let (t, n) = (clips[0].t, clips[0].n);
        let k = potr3d_augment::K;
        let b = clips.len();
        let mut kp = Vec::with_capacity(b * t * n * k * 2);
        let mut conf = Vec::with_capacity(b * t * n * k);
        let mut tgt = Vec::with_capacity(b * t * n * k * 3);
        let mut mask = Vec::with_capacity(b * t * n);
        let mut intr = Vec::with_capacity(b * 4);
        let mut img = Vec::with_capacity(b * 2);
        for c in clips {
            assert!(c.t == t && c.n == n, "clips of one batch share T and N");
            kp.extend_from_slice(&c.keypoints);
            conf.extend_from_slice(&c.confidence);
            tgt.extend_from_slice(&c.joints_cam);
            for ti in 0..t {
                for ni in 0..n {
                    let present = ni < c.persons && (0..k).any(|j| c.confidence[c.index_of(ti, ni, j)] >= threshold);
                    mask.push(if present { 1f32 } else { 0.0 });
                }
            }
            intr.extend([c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy]);
            img.extend([c.image.width, c.image.height]);
        }
        Ok(TrainBatch {
            inputs: LifterInputs {
                keypoints: Tensor::from_vec(kp, (b, t, n, k, 2), dev)?,
                confidence: Tensor::from_vec(conf, (b, t, n, k), dev)?,
                intrinsics: Tensor::from_vec(intr, (b, 4), dev)?,
                image_size: Tensor::from_vec(img, (b, 2), dev)?,
            },
            target: Tensor::from_vec(tgt, (b, t, n, k, 3), dev)?,
            mask: Tensor::from_vec(mask, (b, t, n), dev)?,
            clips: b,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        AdamWConfig { lr: 1e-4, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.1 }
    }
}

/// AdamW (decoupled weight decay) whose moments can be saved and restored.
pub struct AdamW {
    pub cfg: AdamWConfig,
    pub step: u64,
    /// (name, variable, first moment, second moment)
    pub state: Vec<(String, Var, Tensor, Tensor)>,
}

impl AdamW {
    pub fn new(vars: Vec<(String, Var)>, cfg: AdamWConfig) -> Result<Self> {
        let state = vars
            .into_iter()
            .map(|(n, v)| {
                let z = v.as_tensor().zeros_like()?;
                Ok((n, v, z.clone(), z))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamW { cfg, step: 0, state })
    }

    /// One update with learning rate `lr`, every gradient multiplied by `grad_scale` first (for
    /// norm clipping); parameters without a gradient are left alone.
    pub fn apply(&mut self, grads: &candle_core::backprop::GradStore, lr: f64, grad_scale: f64) -> Result<()> {
        self.step += 1;
        let c = self.cfg;
        let bc1 = 1.0 - c.beta1.powi(self.step as i32);
        let bc2 = 1.0 - c.beta2.powi(self.step as i32);
        for (_, var, m, v) in self.state.iter_mut() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            let g = &(g * grad_scale)?;
            *m = ((&*m * c.beta1)? + (g * (1.0 - c.beta1))?)?;
            *v = ((&*v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let update = ((&*m / bc1)? / ((&*v / bc2)?.sqrt()? + c.eps)?)?;
            let p = var.as_tensor();
            let next = ((p * (1.0 - lr * c.weight_decay))? - (update * lr)?)?;
            var.set(&next)?;
        }
        Ok(())
    }
}

/// The global L2 norm of the gradients of `vars`.
pub fn grad_norm(grads: &candle_core::backprop::GradStore, vars: &[(String, Var)]) -> Result<f64> {
    let mut total = 0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            total += g.sqr()?.sum_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?;
        }
    }
    Ok(total.sqrt())
}

/// A lifter whose parameters are trainable variables.
pub struct TrainableLifter {
    pub lifter: Lifter,
    pub vars: Vec<(String, Var)>,
}

impl TrainableLifter {
    /// Wraps `initial`'s weights as variables (copies).
    pub fn new(initial: &Lifter, dev: &Device) -> Result<Self> {
        let mut vars = vec![];
        let mut tensors = HashMap::new();
        for p in initial.params() {
            let v = Var::from_tensor(&p.value)?;
            tensors.insert(p.name.clone(), v.as_tensor().clone());
            vars.push((p.name.clone(), v));
        }
        let lifter = Lifter::from_tensors(&initial.cfg, tensors, dev)?;
        Ok(TrainableLifter { lifter, vars })
    }

    pub fn config(&self) -> &Config {
        &self.lifter.cfg
    }
}

/// What one step measured.
#[derive(Debug, Clone, Copy)]
pub struct StepStats {
    pub loss: f64,
    pub mpjpe_m: f64,
    pub mpjve_m: f64,
    pub grad_norm: f64,
    pub forward_s: f64,
    pub backward_s: f64,
    pub update_s: f64,
}

/// The hyper-parameters of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepOptions {
    pub lr: f64,
    /// Weight of MPJVE.
    pub lambda: f64,
    /// Extra weight of the root joint in both terms.
    pub root_weight: f64,
    /// Clip the global gradient norm to this (0: no clipping).
    pub clip: f64,
    /// Weight of the root-relative MPJPE term (absolute loss).
    pub rel_weight: f64,
    pub loss: crate::config::LossKind,
}

impl Default for StepOptions {
    /// The absolute loss at lr 1e-4 with a gradient clip of 1.0 (the training benchmarks' step).
    fn default() -> Self {
        StepOptions { lr: 1e-4, lambda: 1.0, root_weight: 1.0, clip: 1.0, rel_weight: 1.0, loss: crate::config::LossKind::Absolute }
    }
}

/// One training step with the reference candle executor (dropout masks from `rng`).
pub fn train_step(model: &TrainableLifter, opt: &mut AdamW, batch: &TrainBatch, rng: &mut Rng, o: StepOptions) -> Result<StepStats> {
    let mut g = CandleGraph::training(batch.target.device(), Rng::new(rng.next_u64()));
    train_step_with(model, opt, batch, &mut g, o)
}

/// One training step on any candle-backed executor `g` (the reference one or a fused one):
/// forward, loss, backward, gradient-norm clipping, AdamW update.
pub fn train_step_with<G: potr3d_model::Graph<T = Tensor>>(
    model: &TrainableLifter,
    opt: &mut AdamW,
    batch: &TrainBatch,
    g: &mut G,
    o: StepOptions,
) -> Result<StepStats> {
    let StepOptions { lr, lambda, root_weight, clip, rel_weight, loss } = o;
    let t0 = std::time::Instant::now();
    let out = model.lifter.forward(g, &batch.inputs)?;
    let (loss, p, v) = match loss {
        crate::config::LossKind::Absolute => pose_loss(&out.joints_cam, &batch.target, &batch.mask, lambda, root_weight, rel_weight)?,
        crate::config::LossKind::Decoupled => decoupled_loss(&out.joints_cam, &batch.target, &batch.mask, lambda, root_weight)?,
    };
    let t1 = std::time::Instant::now();
    let grads = loss.backward()?;
    let t2 = std::time::Instant::now();
    let norm = grad_norm(&grads, &model.vars)?;
    let scale = if clip > 0.0 && norm > clip { clip / norm } else { 1.0 };
    opt.apply(&grads, lr, scale)?;
    let t3 = std::time::Instant::now();
    Ok(StepStats {
        loss: loss.to_scalar::<f32>()? as f64,
        mpjpe_m: p.to_scalar::<f32>()? as f64,
        mpjve_m: v.to_scalar::<f32>()? as f64,
        grad_norm: norm,
        forward_s: (t1 - t0).as_secs_f64(),
        backward_s: (t2 - t1).as_secs_f64(),
        update_s: (t3 - t2).as_secs_f64(),
    })
}
