//! What the kernel tests share: inputs, the error measure, and the three checks every fused op
//! goes through, with the candle compositions it is held to ([`reference`]) and f64
//! re-implementations for finite differences ([`exact`]).
//!
//! Error measure everywhere: `max |a - b| / max |b|` over the compared tensor (b the reference),
//! so a tolerance is relative to the tensor's scale.
//!
//! Tolerances:
//! - forward, fused vs reference composition (both f32): `FWD_TOL` = 1e-5;
//! - gradients of a random linear functional, fused vs reference path (both f32): `GRAD_TOL`
//!   = 1e-5;
//! - fused f32 gradient vs central differences of the same functional computed in f64 (the op
//!   re-implemented in f64, step `FD_STEP` = 1e-4 times the input's scale, 16 random
//!   coordinates per input): `FD_TOL` = 1e-4 (relative to the largest gradient entry).
//!
//! A negative control (a deliberately wrong backward, feature `fault-injection`) passes when its
//! error exceeds the tolerance by at least 10x.

// Each test file uses its own part of this module.
#![allow(dead_code)]

pub mod exact;
pub mod reference;

use candle_core::{Device, Tensor, Var};
use potr3d_core::rng::Rng;

pub const FWD_TOL: f64 = 1e-5;
pub const GRAD_TOL: f64 = 1e-5;
pub const FD_TOL: f64 = 1e-4;
pub const FD_STEP: f64 = 1e-4;
pub const FD_COORDS: usize = 16;

pub type Res<T> = candle_core::Result<T>;
pub type OpFn<'a> = &'a dyn Fn(&[Tensor]) -> Res<Tensor>;
pub type F64Fn<'a> = &'a dyn Fn(&[Vec<f64>]) -> Vec<f64>;

pub fn dev() -> Device {
    Device::Cpu
}

pub fn randn(rng: &mut Rng, dims: &[usize], mean: f64, std: f64) -> Tensor {
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| (mean + std * rng.normal()) as f32).collect();
    Tensor::from_vec(v, dims, &dev()).unwrap()
}

pub fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

pub fn values64(t: &Tensor) -> Vec<f64> {
    values(t).into_iter().map(f64::from).collect()
}

/// `max |a - b| / max |b|`.
pub fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max);
    let den = b.iter().map(|y| (*y as f64).abs()).fold(0.0, f64::max);
    num / den.max(1e-30)
}

pub fn rel_err_t(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.dims(), b.dims());
    rel_err(&values(a), &values(b))
}

/// Output and the gradients (w.r.t. the first `n_grad` inputs) of `sum(f(inputs) * r)`.
pub fn forward_and_grads(f: OpFn, inputs: &[Tensor], n_grad: usize, r: &Tensor) -> (Tensor, Vec<Tensor>) {
    let vars: Vec<Var> = inputs[..n_grad].iter().map(|t| Var::from_tensor(t).unwrap()).collect();
    let mut args: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    args.extend(inputs[n_grad..].iter().cloned());
    let y = f(&args).unwrap();
    let l = y.mul(r).unwrap().sum_all().unwrap();
    let grads = l.backward().unwrap();
    let g = vars.iter().map(|v| grads.get(v.as_tensor()).expect("a gradient reaches every input").clone()).collect();
    (y, g)
}

/// What one op check measured.
#[derive(Debug)]
pub struct Report {
    pub forward: f64,
    /// Per differentiable input: fused vs reference gradients.
    pub grads: Vec<f64>,
    /// Per differentiable input: fused gradient vs f64 central differences.
    pub fd: Vec<f64>,
}

impl Report {
    pub fn worst_grad(&self) -> f64 {
        self.grads.iter().cloned().fold(0.0, f64::max)
    }
    pub fn worst_fd(&self) -> f64 {
        self.fd.iter().cloned().fold(0.0, f64::max)
    }
    pub fn assert_ok(&self, what: &str) {
        eprintln!("{what}: forward {:.2e}, grads {:?}, fd {:?}", self.forward, fmt(&self.grads), fmt(&self.fd));
        assert!(self.forward <= FWD_TOL, "{what}: forward error {:.3e} > {FWD_TOL:e}", self.forward);
        assert!(self.worst_grad() <= GRAD_TOL, "{what}: gradient error {:.3e} > {GRAD_TOL:e}", self.worst_grad());
        assert!(self.worst_fd() <= FD_TOL, "{what}: finite-difference error {:.3e} > {FD_TOL:e}", self.worst_fd());
    }
    /// A negative control: both gradient checks must flag it, by a margin.
    pub fn assert_caught(&self, what: &str) {
        eprintln!("{what} (negative control): forward {:.2e}, grads {:?}, fd {:?}", self.forward, fmt(&self.grads), fmt(&self.fd));
        assert!(self.forward <= FWD_TOL, "{what}: the fault should only touch the backward");
        assert!(self.worst_grad() > 10.0 * GRAD_TOL, "{what}: the reference-gradient check missed the fault ({:.3e})", self.worst_grad());
        assert!(self.worst_fd() > 10.0 * FD_TOL, "{what}: the finite-difference check missed the fault ({:.3e})", self.worst_fd());
    }
}

fn fmt(v: &[f64]) -> Vec<String> {
    v.iter().map(|x| format!("{x:.2e}")).collect()
}

/// Runs checks (a), (b) and (c) for `fast` against `reference` (f32 candle) and `exact` (f64).
/// `inputs[..n_grad]` are differentiable; `scales[i]` is input i's typical magnitude (for the
/// finite-difference step).
pub fn check_op(fast: OpFn, reference: OpFn, exact: F64Fn, inputs: &[Tensor], n_grad: usize, scales: &[f64], seed: u64) -> Report {
    check_op_with_zero_grads(fast, reference, exact, inputs, n_grad, scales, &[], seed)
}

/// [`check_op`] where the differentiable inputs `zero_grads` have an exactly zero true gradient
/// (the attention key bias: softmax is invariant to a shift of a whole row of scores). Both
/// paths give rounding noise there, so their errors are measured against the largest gradient
/// entry over all inputs instead of their own; the reference's noise must be below 1e-5 of it.
#[allow(clippy::too_many_arguments)]
pub fn check_op_with_zero_grads(
    fast: OpFn,
    reference: OpFn,
    exact: F64Fn,
    inputs: &[Tensor],
    n_grad: usize,
    scales: &[f64],
    zero_grads: &[usize],
    seed: u64,
) -> Report {
    let mut rng = Rng::new(seed);
    let probe = {
        let y = reference(inputs).unwrap();
        randn(&mut rng, y.dims(), 0.0, 1.0)
    };
    let (yf, gf) = forward_and_grads(fast, inputs, n_grad, &probe);
    let (yr, gr) = forward_and_grads(reference, inputs, n_grad, &probe);
    let forward = rel_err_t(&yf, &yr);
    let amax = |t: &Tensor| values(t).iter().map(|v| (*v as f64).abs()).fold(0.0, f64::max);
    let (global_r, global_f) = (gr.iter().map(amax).fold(0.0, f64::max).max(1e-30), gf.iter().map(amax).fold(0.0, f64::max).max(1e-30));
    let grads = gf
        .iter()
        .zip(&gr)
        .enumerate()
        .map(|(i, (a, b))| {
            if !zero_grads.contains(&i) {
                return rel_err_t(a, b);
            }
            assert!(
                amax(b) <= 1e-5 * global_r,
                "input {i}: the reference gradient is not zero ({:.3e} of the largest)",
                amax(b) / global_r
            );
            let d = values(a).iter().zip(values(b)).map(|(x, y)| (*x as f64 - y as f64).abs()).fold(0.0, f64::max);
            d / global_r
        })
        .collect();

    // (c): central differences of L(x) = sum(exact(x) * probe), all in f64.
    let x64: Vec<Vec<f64>> = inputs.iter().map(values64).collect();
    let r64 = values64(&probe);
    let functional = |xs: &[Vec<f64>]| -> f64 { exact(xs).iter().zip(&r64).map(|(y, r)| y * r).sum() };
    // The f64 re-implementation itself must agree with the reference forward.
    let y64 = exact(&x64);
    let yr32 = values(&yr);
    let num = y64.iter().zip(&yr32).map(|(a, b)| (a - *b as f64).abs()).fold(0.0, f64::max);
    let den = yr32.iter().map(|b| (*b as f64).abs()).fold(0.0, f64::max);
    assert!(num / den <= 1e-5, "the f64 re-implementation disagrees with the reference ({:.3e})", num / den);
    let mut fd = vec![];
    for i in 0..n_grad {
        let g = values(&gf[i]);
        let gmax = if zero_grads.contains(&i) { global_f } else { g.iter().map(|v| (*v as f64).abs()).fold(0.0, f64::max).max(1e-30) };
        let h = FD_STEP * scales[i];
        let mut worst = 0f64;
        for _ in 0..FD_COORDS {
            let c = rng.below(g.len());
            let mut xp = x64.clone();
            xp[i][c] += h;
            let lp = functional(&xp);
            xp[i][c] -= 2.0 * h;
            let lm = functional(&xp);
            let d = (lp - lm) / (2.0 * h);
            worst = worst.max((d - g[c] as f64).abs() / gmax);
        }
        fd.push(worst);
    }
    Report { forward, grads, fd }
}
