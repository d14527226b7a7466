//! Exact (erf) GELU as one op with its own backward.
//!
//! Forward: `y = 0.5 x (1 + erf(x / sqrt 2))`, with a vectorisable rational erf (see `simd`).
//! Backward: `dx = dy * (Phi(x) + x phi(x))`, `Phi(x) = 0.5 (1 + erf(x / sqrt 2))`,
//! `phi(x) = exp(-x^2 / 2) / sqrt(2 pi)`, recomputed from x (nothing stored).

use crate::fault::fault_is;
#[cfg(feature = "fault-injection")]
pub use crate::fault::GeluFault;
#[cfg(not(feature = "fault-injection"))]
use crate::fault::GeluFault;
use crate::par::{for_parts, OutPtr};
use crate::simd::{self, multiversion};
#[cfg(feature = "candle")]
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
#[cfg(feature = "candle")]
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

#[cfg(feature = "candle")]
const NAME: &str = "fast-gelu-erf";
const MIN_ITEMS: usize = 1 << 16;
const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;

#[cfg(feature = "candle")]
struct GeluOp {
    fault: GeluFault,
}

multiversion! {
    pub(crate) fn fwd(x: &[f32], y: &mut [f32]) {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = 0.5 * v * (1.0 + simd::erf(v * std::f32::consts::FRAC_1_SQRT_2));
        }
    }
}

multiversion! {
    pub(crate) fn bwd_kernel(x: &[f32], dy: &[f32], density: f32, dx: &mut [f32]) {
        for ((o, &v), &g) in dx.iter_mut().zip(x).zip(dy) {
            let cdf = 0.5 * (1.0 + simd::erf(v * std::f32::consts::FRAC_1_SQRT_2));
            let pdf = FRAC_1_SQRT_2PI * simd::exp(-0.5 * v * v);
            *o = g * (cdf + density * v * pdf);
        }
    }
}

#[cfg(feature = "candle")]
impl CustomOp1 for GeluOp {
    fn name(&self) -> &'static str {
        NAME
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let _timer = crate::prof::timer(crate::prof::Slot::GeluFwd);
        let x = cpu_f32(NAME, s, l)?;
        let mut y = vec![0f32; x.len()];
        let out = OutPtr::new(&mut y);
        for_parts(x.len(), MIN_ITEMS, |_, r| {
            // SAFETY: disjoint ranges.
            let yr = unsafe { out.range(r.clone()) };
            fwd(&x[r], yr);
        });
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let _timer = crate::prof::timer(crate::prof::Slot::GeluBwd);
        let grad = grad.contiguous()?;
        let (xg, dyg) = (F32Guard::new(NAME, x)?, F32Guard::new(NAME, &grad)?);
        let (xs, dys) = (xg.slice(), dyg.slice());
        let mut dx = vec![0f32; xs.len()];
        let density = if fault_is!(self.fault, GeluFault::MissingDensityTerm) { 0.0 } else { 1.0 };
        let out = OutPtr::new(&mut dx);
        for_parts(xs.len(), MIN_ITEMS, |_, r| {
            // SAFETY: disjoint ranges.
            let o = unsafe { out.range(r.clone()) };
            bwd_kernel(&xs[r.clone()], &dys[r], density, o);
        });
        drop((xg, dyg));
        Ok(Some(tensor(dx, x.dims())?))
    }
}

/// Exact GELU, `0.5 x (1 + erf(x / sqrt 2))`, with a backward. f32 on the CPU only.
#[cfg(feature = "candle")]
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    apply(x, GeluFault::None)
}

/// `gelu_erf` with a deliberately wrong backward (tests' negative controls only).
#[cfg(all(feature = "fault-injection", feature = "candle"))]
pub fn gelu_erf_with_fault(x: &Tensor, fault: GeluFault) -> Result<Tensor> {
    apply(x, fault)
}

#[cfg(feature = "candle")]
fn apply(x: &Tensor, fault: GeluFault) -> Result<Tensor> {
    check_cpu_f32(NAME, x)?;
    x.contiguous()?.apply_op1(GeluOp { fault })
}
