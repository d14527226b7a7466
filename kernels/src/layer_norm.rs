//! LayerNorm over the last axis with affine gamma and beta, as one op with its own backward.
//!
//! Forward per row of width C: mean, variance (two passes over the row, which sits in L1),
//! `y = (x - mean) * rstd * gamma + beta` with `rstd = 1 / sqrt(var + eps)` (biased variance, as
//! the reference composition and ONNX LayerNormalization).
//!
//! Backward: mean and rstd are recomputed from x (a pass over a row in cache is cheaper than
//! storing them next to the output, which a single-output custom op cannot do anyway). With
//! `xhat = (x - mean) * rstd` and `g = dy * gamma`:
//!   dx = rstd * (g - mean(g) - xhat * mean(g * xhat)),
//!   dgamma = sum over rows of dy * xhat, dbeta = sum over rows of dy,
//! the row sums accumulated per thread and added at the end.

use crate::fault::fault_is;
#[cfg(feature = "fault-injection")]
pub use crate::fault::LnFault;
#[cfg(not(feature = "fault-injection"))]
use crate::fault::LnFault;
use crate::par::{for_parts, parts_for, OutPtr};
use crate::simd::{self, multiversion};
#[cfg(feature = "candle")]
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
#[cfg(feature = "candle")]
use candle_core::{bail, CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

#[cfg(feature = "candle")]
const NAME: &str = "fast-layer-norm";
/// Rows per thread below which a single thread does the whole op.
const MIN_ROWS: usize = 2048;

#[cfg(feature = "candle")]
struct LayerNormOp {
    eps: f32,
    fault: LnFault,
}

multiversion! {
    pub(crate) fn fwd_rows(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32]) {
        let c = gamma.len();
        let inv_c = 1.0 / c as f32;
        for (xr, yr) in x.chunks_exact(c).zip(y.chunks_exact_mut(c)) {
            let mean = simd::sum(xr) * inv_c;
            for j in 0..c {
                yr[j] = xr[j] - mean;
            }
            let rstd = 1.0 / (simd::dot(yr, yr) * inv_c + eps).sqrt();
            for j in 0..c {
                yr[j] = yr[j] * rstd * gamma[j] + beta[j];
            }
        }
    }
}

multiversion! {
    pub(crate) fn bwd_rows(x: &[f32], dy: &[f32], gamma: &[f32], eps: f32, fault: LnFault, dx: &mut [f32], dgamma: &mut [f32], dbeta: &mut [f32], scratch: &mut [f32]) {
        let c = gamma.len();
        let inv_c = 1.0 / c as f32;
        let (xhat, g) = scratch.split_at_mut(c);
        for ((xr, dyr), dxr) in x.chunks_exact(c).zip(dy.chunks_exact(c)).zip(dx.chunks_exact_mut(c)) {
            // Recomputed exactly as in the forward.
            let mean = simd::sum(xr) * inv_c;
            for j in 0..c {
                xhat[j] = xr[j] - mean;
            }
            let rstd = 1.0 / (simd::dot(xhat, xhat) * inv_c + eps).sqrt();
            if fault_is!(fault, LnFault::GammaUnnormalised) {
                for j in 0..c {
                    dgamma[j] += dyr[j] * xhat[j];
                }
            }
            for j in 0..c {
                xhat[j] *= rstd;
                g[j] = dyr[j] * gamma[j];
            }
            let m1 = simd::sum(g) * inv_c;
            let m2 = simd::dot(g, xhat) * inv_c;
            let m2 = if fault_is!(fault, LnFault::SignOfVarianceTerm) { -m2 } else { m2 };
            for j in 0..c {
                dxr[j] = rstd * (g[j] - m1 - xhat[j] * m2);
            }
            if !fault_is!(fault, LnFault::GammaUnnormalised) {
                for j in 0..c {
                    dgamma[j] += dyr[j] * xhat[j];
                }
            }
            for j in 0..c {
                dbeta[j] += dyr[j];
            }
        }
    }
}

/// `y = LN(x)` over rows of `gamma.len()`, rows split over threads.
pub(crate) fn forward_par(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32, y: &mut [f32]) {
    let c = gamma.len();
    let rows = x.len().checked_div(c).unwrap_or(0);
    let out = OutPtr::new(y);
    for_parts(rows, MIN_ROWS, |_, r| {
        // SAFETY: parts get disjoint row ranges.
        let yr = unsafe { out.range(r.start * c..r.end * c) };
        fwd_rows(&x[r.start * c..r.end * c], gamma, beta, eps, yr);
    });
}

/// `dx = LN'(x, dy)`, `dgamma` and `dbeta` (all written, not accumulated), rows split over
/// threads with per-part partial sums of dgamma and dbeta.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_par(
    x: &[f32],
    dy: &[f32],
    gamma: &[f32],
    eps: f32,
    fault: LnFault,
    dx: &mut [f32],
    dgamma: &mut [f32],
    dbeta: &mut [f32],
) {
    let c = gamma.len();
    let rows = x.len().checked_div(c).unwrap_or(0);
    let parts = parts_for(rows, MIN_ROWS);
    // Per part: dgamma (c), dbeta (c), scratch (2c).
    let mut partial = vec![0f32; parts * 4 * c];
    let out = OutPtr::new(dx);
    let pout = OutPtr::new(&mut partial);
    let used = for_parts(rows, MIN_ROWS, |p, r| {
        // SAFETY: disjoint row ranges of dx, and part p's own slice of `partial`.
        let dxr = unsafe { out.range(r.start * c..r.end * c) };
        let buf = unsafe { pout.range(p * 4 * c..(p + 1) * 4 * c) };
        let (dg, rest) = buf.split_at_mut(c);
        let (db, scratch) = rest.split_at_mut(c);
        bwd_rows(&x[r.start * c..r.end * c], &dy[r.start * c..r.end * c], gamma, eps, fault, dxr, dg, db, scratch);
    });
    debug_assert_eq!(used, parts);
    dgamma.fill(0.0);
    dbeta.fill(0.0);
    for p in 0..parts {
        let b = &partial[p * 4 * c..];
        for j in 0..c {
            dgamma[j] += b[j];
            dbeta[j] += b[c + j];
        }
    }
}

#[cfg(feature = "candle")]
fn check_params(c: usize, gamma: usize, beta: usize) -> Result<()> {
    if gamma != c || beta != c {
        bail!("{NAME}: gamma ({gamma}) and beta ({beta}) must match the last axis ({c})");
    }
    Ok(())
}

#[cfg(feature = "candle")]
impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        NAME
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let _timer = crate::prof::timer(crate::prof::Slot::LayerNormFwd);
        let x = cpu_f32(NAME, s1, l1)?;
        let gamma = cpu_f32(NAME, s2, l2)?;
        let beta = cpu_f32(NAME, s3, l3)?;
        let c = *l1.dims().last().unwrap_or(&0);
        check_params(c, gamma.len(), beta.len())?;
        let mut y = vec![0f32; x.len()];
        forward_par(x, gamma, beta, self.eps, &mut y);
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _timer = crate::prof::timer(crate::prof::Slot::LayerNormBwd);
        let grad = grad.contiguous()?;
        let (xg, gg, dyg) = (F32Guard::new(NAME, x)?, F32Guard::new(NAME, gamma)?, F32Guard::new(NAME, &grad)?);
        let (xs, gs, dys) = (xg.slice(), gg.slice(), dyg.slice());
        let c = gs.len();
        let mut dx = vec![0f32; xs.len()];
        let (mut dgamma, mut dbeta) = (vec![0f32; c], vec![0f32; c]);
        backward_par(xs, dys, gs, self.eps, self.fault, &mut dx, &mut dgamma, &mut dbeta);
        drop((xg, gg, dyg));
        Ok((Some(tensor(dx, x.dims())?), Some(tensor(dgamma, &[c])?), Some(tensor(dbeta, &[c])?)))
    }
}

/// LayerNorm of `x` over its last axis: `(x - mean) / sqrt(var + eps) * gamma + beta`, with
/// gradients for x, gamma and beta. f32 on the CPU only.
#[cfg(feature = "candle")]
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    apply(x, gamma, beta, eps, LnFault::None)
}

/// `layer_norm` with a deliberately wrong backward (tests' negative controls only).
#[cfg(all(feature = "fault-injection", feature = "candle"))]
pub fn layer_norm_with_fault(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64, fault: LnFault) -> Result<Tensor> {
    apply(x, gamma, beta, eps, fault)
}

#[cfg(feature = "candle")]
fn apply(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64, fault: LnFault) -> Result<Tensor> {
    for t in [x, gamma, beta] {
        check_cpu_f32(NAME, t)?;
    }
    let c = x.dim(candle_core::D::Minus1)?;
    check_params(c, gamma.elem_count(), beta.elem_count())?;
    let x = x.contiguous()?;
    let flat = |t: &Tensor| -> Result<Tensor> {
        let t = t.contiguous()?;
        if t.rank() == 1 {
            Ok(t)
        } else {
            t.flatten_all()
        }
    };
    let (gamma, beta) = (flat(gamma)?, flat(beta)?);
    x.apply_op3(&gamma, &beta, LayerNormOp { eps: eps as f32, fault })
}
