//! The fused ops of `potr3d_model::fast` against the reference candle compositions, against
//! central finite differences in f64, with negative controls (deliberately wrong backward passes
//! that the same checks must catch), and the whole model on both executors.
//!
//! Error measure everywhere: `max |a - b| / max |b|` over the compared tensor (b the reference),
//! so a tolerance is relative to the tensor's scale.
//!
//! Tolerances:
//! - forward, fused vs reference composition (both f32): `FWD_TOL` = 1e-5;
//! - gradients of a random linear functional, fused vs reference path (both f32): `GRAD_TOL`
//!   = 1e-5;
//! - fused f32 gradient vs central differences of the same functional computed in f64 (the op
//!   re-implemented in f64 in this file, step `FD_STEP` = 1e-4 times the input's scale, 16
//!   random coordinates per input): `FD_TOL` = 1e-4 (relative to the largest gradient entry);
//! - the whole model: outputs `MODEL_FWD_TOL` = 1e-5, every parameter's gradient after one
//!   training step's forward `MODEL_GRAD_TOL` = 1e-5.
//!
//! A negative control passes when its error exceeds the tolerance by at least 10x.
//!
//! The fused transformer block (`fast::block`, one op for LN, attention, MLP, residuals and
//! branch masks) is checked the same way against `lifter::Block`'s composition on `CandleGraph`
//! (masks as explicit tensors) and an f64 re-implementation, gradients w.r.t. x and all 16
//! parameters, over axis -2 and in place over axis 1 (SJTT), with and without key padding and
//! masks; the key bias's true gradient is zero, so its error is relative to the largest gradient.

use candle_core::{DType, Device, Tensor, Var, D};
use potr3d_core::rng::Rng;
use potr3d_model::fast::attention::{attention_with_fault, AttnFault};
use potr3d_model::fast::block::{block_with_fault, flat_params, BlockFault, BlockShape};
use potr3d_model::fast::gelu::{gelu_erf_with_fault, GeluFault};
use potr3d_model::fast::layer_norm::{layer_norm_with_fault, LnFault};
use potr3d_model::fast::linear::{linear_with_fault, LinearFault};
use potr3d_model::fast::{self, FastCandleGraph};
use potr3d_model::graph::{scaled_dot_product_attention, LayerNormParams, LinearParams, Param};
use potr3d_model::{CandleGraph, Graph};

const FWD_TOL: f64 = 1e-5;
const GRAD_TOL: f64 = 1e-5;
const FD_TOL: f64 = 1e-4;
const FD_STEP: f64 = 1e-4;
const FD_COORDS: usize = 16;
const MODEL_FWD_TOL: f64 = 1e-5;
const MODEL_GRAD_TOL: f64 = 1e-5;

type Res<T> = candle_core::Result<T>;
type OpFn<'a> = &'a dyn Fn(&[Tensor]) -> Res<Tensor>;
type F64Fn<'a> = &'a dyn Fn(&[Vec<f64>]) -> Vec<f64>;

fn dev() -> Device {
    Device::Cpu
}

fn randn(rng: &mut Rng, dims: &[usize], mean: f64, std: f64) -> Tensor {
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| (mean + std * rng.normal()) as f32).collect();
    Tensor::from_vec(v, dims, &dev()).unwrap()
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn values64(t: &Tensor) -> Vec<f64> {
    values(t).into_iter().map(f64::from).collect()
}

/// `max |a - b| / max |b|`.
fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max);
    let den = b.iter().map(|y| (*y as f64).abs()).fold(0.0, f64::max);
    num / den.max(1e-30)
}

fn rel_err_t(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.dims(), b.dims());
    rel_err(&values(a), &values(b))
}

/// Output and the gradients (w.r.t. the first `n_grad` inputs) of `sum(f(inputs) * r)`.
fn forward_and_grads(f: OpFn, inputs: &[Tensor], n_grad: usize, r: &Tensor) -> (Tensor, Vec<Tensor>) {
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
struct Report {
    forward: f64,
    /// Per differentiable input: fused vs reference gradients.
    grads: Vec<f64>,
    /// Per differentiable input: fused gradient vs f64 central differences.
    fd: Vec<f64>,
}

impl Report {
    fn worst_grad(&self) -> f64 {
        self.grads.iter().cloned().fold(0.0, f64::max)
    }
    fn worst_fd(&self) -> f64 {
        self.fd.iter().cloned().fold(0.0, f64::max)
    }
    fn assert_ok(&self, what: &str) {
        eprintln!("{what}: forward {:.2e}, grads {:?}, fd {:?}", self.forward, fmt(&self.grads), fmt(&self.fd));
        assert!(self.forward <= FWD_TOL, "{what}: forward error {:.3e} > {FWD_TOL:e}", self.forward);
        assert!(self.worst_grad() <= GRAD_TOL, "{what}: gradient error {:.3e} > {GRAD_TOL:e}", self.worst_grad());
        assert!(self.worst_fd() <= FD_TOL, "{what}: finite-difference error {:.3e} > {FD_TOL:e}", self.worst_fd());
    }
    /// A negative control: both gradient checks must flag it, by a margin.
    fn assert_caught(&self, what: &str) {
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
fn check_op(fast: OpFn, reference: OpFn, exact: F64Fn, inputs: &[Tensor], n_grad: usize, scales: &[f64], seed: u64) -> Report {
    check_op_with_zero_grads(fast, reference, exact, inputs, n_grad, scales, &[], seed)
}

/// [`check_op`] where the differentiable inputs `zero_grads` have an exactly zero true gradient
/// (the attention key bias: softmax is invariant to a shift of a whole row of scores). Both
/// paths give rounding noise there, so their errors are measured against the largest gradient
/// entry over all inputs instead of their own; the reference's noise must be below 1e-5 of it.
#[allow(clippy::too_many_arguments)]
fn check_op_with_zero_grads(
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

// ---------------------------------------------------------------------------------------------
// f64 re-implementations

fn ln64(x: &[f64], g: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
    let c = g.len();
    let mut y = vec![0.0; x.len()];
    for (xr, yr) in x.chunks(c).zip(y.chunks_mut(c)) {
        let mean = xr.iter().sum::<f64>() / c as f64;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / c as f64;
        for j in 0..c {
            yr[j] = (xr[j] - mean) / (var + eps).sqrt() * g[j] + b[j];
        }
    }
    y
}

fn gelu64(x: &[f64]) -> Vec<f64> {
    x.iter().map(|&v| 0.5 * v * (1.0 + candle_core::cpu::erf::erf_f64(v / std::f64::consts::SQRT_2))).collect()
}

/// Attention on [outer, H, S, dh] (heads first) or [outer, S, H * dh] (packed); `bias` is the
/// full [outer, H, S, S] bias or empty.
fn attn64(q: &[f64], k: &[f64], v: &[f64], bias: &[f64], outer: usize, heads: usize, s: usize, dh: usize, packed: bool) -> Vec<f64> {
    let at = |b: usize, h: usize, i: usize, d: usize| {
        if packed {
            ((b * s + i) * heads + h) * dh + d
        } else {
            ((b * heads + h) * s + i) * dh + d
        }
    };
    let scale = 1.0 / (dh as f64).sqrt();
    let mut out = vec![0.0; q.len()];
    for b in 0..outer {
        for h in 0..heads {
            for i in 0..s {
                let mut sc: Vec<f64> = (0..s)
                    .map(|j| {
                        let dot: f64 = (0..dh).map(|d| q[at(b, h, i, d)] * k[at(b, h, j, d)]).sum();
                        dot * scale + if bias.is_empty() { 0.0 } else { bias[((b * heads + h) * s + i) * s + j] }
                    })
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                sc.iter_mut().for_each(|x| *x = (*x - m).exp());
                let z: f64 = sc.iter().sum();
                for d in 0..dh {
                    out[at(b, h, i, d)] = (0..s).map(|j| sc[j] / z * v[at(b, h, j, d)]).sum();
                }
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// LayerNorm

fn ln_params(gamma: &Tensor, beta: &Tensor) -> LayerNormParams {
    LayerNormParams {
        gamma: Param { name: "g".into(), value: gamma.clone() },
        beta: Param { name: "b".into(), value: beta.clone() },
        eps: 1e-5,
    }
}

fn ln_reference(xs: &[Tensor]) -> Res<Tensor> {
    CandleGraph::inference(&dev()).layer_norm(&xs[0], &ln_params(&xs[1], &xs[2])).map_err(|e| candle_core::Error::Msg(e.to_string()))
}

fn ln_case(fault: LnFault, rows: &[usize], seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let mut dims = rows.to_vec();
    dims.push(64);
    let inputs = [randn(&mut rng, &dims, 0.5, 2.0), randn(&mut rng, &[64], 1.0, 0.5), randn(&mut rng, &[64], 0.0, 0.5)];
    let fast = move |xs: &[Tensor]| layer_norm_with_fault(&xs[0], &xs[1], &xs[2], 1e-5, fault);
    let exact = |xs: &[Vec<f64>]| ln64(&xs[0], &xs[1], &xs[2], 1e-5);
    check_op(&fast, &ln_reference, &exact, &inputs, 3, &[2.0, 1.0, 1.0], seed + 1)
}

#[test]
fn layer_norm_matches_reference_and_finite_differences() {
    ln_case(LnFault::None, &[3, 5, 15], 1).assert_ok("layer norm [3,5,15,64]");
    // Enough rows for the multi-threaded path.
    ln_case(LnFault::None, &[16, 27, 15], 2).assert_ok("layer norm [16,27,15,64]");
}

#[test]
fn layer_norm_negative_controls_are_caught() {
    ln_case(LnFault::SignOfVarianceTerm, &[3, 5, 15], 3).assert_caught("layer norm, sign of the variance term");
    ln_case(LnFault::GammaUnnormalised, &[3, 5, 15], 4).assert_caught("layer norm, dgamma unnormalised");
}

// ---------------------------------------------------------------------------------------------
// GELU

fn gelu_case(fault: GeluFault, dims: &[usize], seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let inputs = [randn(&mut rng, dims, 0.0, 2.0)];
    let fast = move |xs: &[Tensor]| gelu_erf_with_fault(&xs[0], fault);
    let reference = |xs: &[Tensor]| xs[0].gelu_erf();
    let exact = |xs: &[Vec<f64>]| gelu64(&xs[0]);
    check_op(&fast, &reference, &exact, &inputs, 1, &[1.0], seed + 1)
}

#[test]
fn gelu_matches_reference_and_finite_differences() {
    gelu_case(GeluFault::None, &[7, 15, 128], 5).assert_ok("gelu [7,15,128]");
    gelu_case(GeluFault::None, &[64, 27, 128], 6).assert_ok("gelu [64,27,128]");
    // Extremes: far tails and zero.
    let x = Tensor::new(&[-30f32, -8.0, -5.5, -3.0, -1e-3, 0.0, 1e-3, 0.7, 3.0, 5.5, 8.0, 30.0], &dev()).unwrap();
    let e = rel_err_t(&fast::gelu_erf(&x).unwrap(), &x.gelu_erf().unwrap());
    eprintln!("gelu extremes: {e:.2e}");
    assert!(e <= FWD_TOL);
}

#[test]
fn gelu_negative_control_is_caught() {
    gelu_case(GeluFault::MissingDensityTerm, &[7, 15, 128], 7).assert_caught("gelu, missing x phi(x)");
}

// ---------------------------------------------------------------------------------------------
// Linear

fn linear64(x: &[f64], w: &[f64], b: &[f64]) -> Vec<f64> {
    let out = b.len();
    let inp = w.len() / out;
    let mut y = vec![0.0; x.len() / inp * out];
    for (xr, yr) in x.chunks(inp).zip(y.chunks_mut(out)) {
        for o in 0..out {
            yr[o] = b[o] + (0..inp).map(|i| xr[i] * w[o * inp + i]).sum::<f64>();
        }
    }
    y
}

fn linear_reference(xs: &[Tensor]) -> Res<Tensor> {
    let p =
        LinearParams { weight: Param { name: "w".into(), value: xs[1].clone() }, bias: Param { name: "b".into(), value: xs[2].clone() } };
    CandleGraph::inference(&dev()).linear(&xs[0], &p).map_err(|e| candle_core::Error::Msg(e.to_string()))
}

/// `portable` forces candle's matmul (the AVX2 kernels run otherwise where they apply).
fn linear_case(fault: LinearFault, portable: bool, rows: &[usize], inp: usize, out: usize, seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let mut dims = rows.to_vec();
    dims.push(inp);
    let inputs = [randn(&mut rng, &dims, 0.0, 1.0), randn(&mut rng, &[out, inp], 0.0, 0.2), randn(&mut rng, &[out], 0.0, 0.2)];
    let fast = move |xs: &[Tensor]| linear_with_fault(&xs[0], &xs[1], &xs[2], fault, portable);
    let exact = |xs: &[Vec<f64>]| linear64(&xs[0], &xs[1], &xs[2]);
    check_op(&fast, &linear_reference, &exact, &inputs, 3, &[1.0, 0.2, 0.2], seed + 1)
}

#[test]
fn linear_matches_reference_and_finite_differences() {
    for portable in [false, true] {
        let kernel = if portable { "candle matmul" } else { "default" };
        // The model's linear layers: embed 2 -> 64, q/k/v/out 64 -> 64, fc1 64 -> 128,
        // fc2 128 -> 64, head 64 -> 3; and odd sizes (row and column remainders of the tiles).
        for (i, (inp, out)) in [(2usize, 64usize), (64, 64), (64, 128), (128, 64), (64, 3), (24, 40), (8, 8)].into_iter().enumerate() {
            linear_case(LinearFault::None, portable, &[3, 5, 13], inp, out, 40 + i as u64)
                .assert_ok(&format!("linear ({kernel}) [3,5,13,{inp}] -> {out}"));
        }
        // Enough rows for the multi-threaded paths.
        linear_case(LinearFault::None, portable, &[16, 27, 15], 64, 128, 49).assert_ok(&format!("linear ({kernel}) [16,27,15,64] -> 128"));
    }
}

#[test]
fn linear_negative_control_is_caught() {
    linear_case(LinearFault::TransposedDw, false, &[3, 5, 15], 64, 64, 47).assert_caught("linear (default), transposed dW");
    linear_case(LinearFault::TransposedDw, true, &[3, 5, 15], 64, 64, 48).assert_caught("linear (candle matmul), transposed dW");
}

// ---------------------------------------------------------------------------------------------
// Attention

/// Reference for heads-first inputs: the composition of `scaled_dot_product_attention`.
fn attn_reference_heads_first(xs: &[Tensor]) -> Res<Tensor> {
    let (q, k, v) = (&xs[0], &xs[1], &xs[2]);
    let dh = q.dim(D::Minus1)?;
    // Rank-5 batched matmuls go through CandleGraph::matmul, which flattens the batch axes.
    let mut g = CandleGraph::inference(&dev());
    let mm = |g: &mut CandleGraph, a: &Tensor, b: &Tensor| g.matmul(a, b).map_err(|e| candle_core::Error::Msg(e.to_string()));
    let qs = (q * (1.0 / (dh as f64).sqrt()))?;
    let mut scores = mm(&mut g, &qs, &k.transpose(D::Minus2, D::Minus1)?.contiguous()?)?;
    if let Some(b) = xs.get(3) {
        scores = scores.broadcast_add(b)?;
    }
    let w = candle_nn::ops::softmax(&scores, D::Minus1)?;
    mm(&mut g, &w, v)
}

/// Reference for packed inputs: exactly the model's reference attention.
fn attn_reference_packed(xs: &[Tensor], heads: usize) -> Res<Tensor> {
    let mut g = CandleGraph::inference(&dev());
    let dim = xs[0].dim(D::Minus1)?;
    scaled_dot_product_attention(&mut g, &xs[0], &xs[1], &xs[2], xs.get(3), heads, dim).map_err(|e| candle_core::Error::Msg(e.to_string()))
}

enum BiasKind {
    None,
    /// Model-like key padding: [lead..., 1, 1, S] of 0 / -1e9.
    KeyPadding,
    /// A generic random bias [lead[1..], H, S, S] broadcast over the first lead axis.
    Random,
}

/// q, k, v of [lead, H, S, dh] (heads first) or [lead, S, H * dh] (packed), lead = [2, 5] (10
/// outer indices: enough for the multi-threaded path).
/// `portable` forces the portable kernels (the AVX2 ones run otherwise where the CPU has them).
fn attn_case(fault: AttnFault, portable: bool, heads: usize, s: usize, dh: usize, packed: bool, bias: BiasKind, seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let lead = [2usize, 5];
    let outer = 10;
    let dims: Vec<usize> = if packed { vec![2, 5, s, heads * dh] } else { vec![2, 5, heads, s, dh] };
    // Scale 1.5 gives peaked but not one-hot softmaxes.
    let mut inputs = vec![randn(&mut rng, &dims, 0.0, 1.5), randn(&mut rng, &dims, 0.0, 1.5), randn(&mut rng, &dims, 0.0, 1.0)];
    let scores: Vec<usize> = vec![lead[0], lead[1], heads, s, s];
    match bias {
        BiasKind::None => {}
        BiasKind::KeyPadding => {
            // Key j of item (b, t) masked with probability 0.3, never all of them.
            let mut v = vec![0f32; outer * s];
            for o in 0..outer {
                for j in 1..s {
                    if rng.bernoulli(0.3) {
                        v[o * s + j] = -1e9;
                    }
                }
            }
            inputs.push(Tensor::from_vec(v, (2, 5, 1, 1, s), &dev()).unwrap());
        }
        BiasKind::Random => inputs.push(randn(&mut rng, &[5, heads, s, s], 0.0, 1.0)),
    }
    let full_bias: Vec<f64> = match inputs.get(3) {
        Some(b) => values64(&b.broadcast_as(scores.as_slice()).unwrap().contiguous().unwrap()),
        None => vec![],
    };
    let fast = move |xs: &[Tensor]| {
        attention_with_fault(&xs[0], &xs[1], &xs[2], xs.get(3), if packed { Some(heads) } else { None }, fault, portable)
    };
    let reference = move |xs: &[Tensor]| if packed { attn_reference_packed(xs, heads) } else { attn_reference_heads_first(xs) };
    let exact = move |xs: &[Vec<f64>]| attn64(&xs[0], &xs[1], &xs[2], &full_bias, outer, heads, s, dh, packed);
    check_op(&fast, &reference, &exact, &inputs, 3, &[1.5, 1.5, 1.0], seed + 1)
}

fn attention_cases(portable: bool) {
    let kernel = if portable { "portable" } else { "default" };
    for (i, &s) in [15usize, 27, 45].iter().enumerate() {
        let seed = 10 + 10 * i as u64 + portable as u64 * 1000;
        attn_case(AttnFault::None, portable, 4, s, 8, false, BiasKind::None, seed)
            .assert_ok(&format!("attention ({kernel}) heads-first H=4 S={s}"));
        attn_case(AttnFault::None, portable, 4, s, 8, false, BiasKind::Random, seed + 1)
            .assert_ok(&format!("attention ({kernel}) heads-first H=4 S={s} random bias"));
        attn_case(AttnFault::None, portable, 8, s, 8, true, BiasKind::None, seed + 2)
            .assert_ok(&format!("attention ({kernel}) packed H=8 S={s}"));
        attn_case(AttnFault::None, portable, 8, s, 8, true, BiasKind::KeyPadding, seed + 3)
            .assert_ok(&format!("attention ({kernel}) packed H=8 S={s} key padding"));
    }
    // Other head widths (4 has no AVX2 kernel: always portable).
    attn_case(AttnFault::None, portable, 2, 27, 16, true, BiasKind::Random, 77)
        .assert_ok(&format!("attention ({kernel}) packed H=2 dh=16 S=27 random bias"));
    attn_case(AttnFault::None, portable, 4, 9, 4, true, BiasKind::KeyPadding, 78)
        .assert_ok(&format!("attention ({kernel}) packed H=4 dh=4 S=9 key padding"));
}

#[test]
fn attention_matches_reference_and_finite_differences() {
    attention_cases(false);
}

#[test]
fn portable_attention_matches_reference_and_finite_differences() {
    attention_cases(true);
}

#[test]
fn attention_negative_controls_are_caught() {
    for portable in [false, true] {
        let kernel = if portable { "portable" } else { "default" };
        attn_case(AttnFault::TransposedDk, portable, 4, 15, 8, false, BiasKind::None, 90)
            .assert_caught(&format!("attention ({kernel}), transposed dK"));
        attn_case(AttnFault::TransposedDk, portable, 8, 45, 8, true, BiasKind::KeyPadding, 91)
            .assert_caught(&format!("attention ({kernel}) packed, transposed dK"));
        attn_case(AttnFault::MissingSoftmaxCorrection, portable, 8, 27, 8, true, BiasKind::None, 92)
            .assert_caught(&format!("attention ({kernel}) packed, softmax backward without -D_i"));
    }
}

#[test]
fn key_padding_gives_masked_keys_exactly_zero_weight() {
    // Changing the value (and key) of a masked key changes no output at all.
    let mut rng = Rng::new(5);
    let (s, h, dh) = (45, 8, 8);
    let q = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let k = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let v = randn(&mut rng, &[1, 1, s, h * dh], 0.0, 1.0);
    let mut b = vec![0f32; s];
    b[30..].iter_mut().for_each(|x| *x = -1e9);
    let bias = Tensor::from_vec(b, (1, 1, 1, 1, s), &dev()).unwrap();
    let y0 = values(&fast::attention_packed(&q, &k, &v, Some(&bias), h).unwrap());
    let mut kv = values(&v);
    kv[40 * h * dh..].iter_mut().for_each(|x| *x += 100.0);
    let v2 = Tensor::from_vec(kv, (1, 1, s, h * dh), &dev()).unwrap();
    let y1 = values(&fast::attention_packed(&q, &k, &v2, Some(&bias), h).unwrap());
    assert_eq!(y0, y1);
}

#[test]
fn nan_propagates_like_the_reference() {
    // A NaN in one query must not be hidden (e.g. by a clamp inside exp): it poisons its own
    // outputs in the fused kernels as in the reference, and nothing else.
    let mut rng = Rng::new(9);
    let (s, h, dh) = (27, 8, 8);
    let mut qv = values(&randn(&mut rng, &[2, s, h * dh], 0.0, 1.0));
    qv[3 * h * dh + 5] = f32::NAN; // item 0, query 3, head 0
    let q = Tensor::from_vec(qv, (2, s, h * dh), &dev()).unwrap();
    let k = randn(&mut rng, &[2, s, h * dh], 0.0, 1.0);
    let v = randn(&mut rng, &[2, s, h * dh], 0.0, 1.0);
    let nan_at = |t: &Tensor| values(t).iter().enumerate().filter(|(_, x)| x.is_nan()).map(|(i, _)| i).collect::<Vec<_>>();
    let reference = nan_at(&attn_reference_packed(&[q.clone(), k.clone(), v.clone()], h).unwrap());
    assert!(!reference.is_empty());
    for portable in [false, true] {
        let y = attention_with_fault(&q, &k, &v, None, Some(h), AttnFault::None, portable).unwrap();
        assert_eq!(nan_at(&y), reference, "portable: {portable}");
    }
    let x = Tensor::new(&[[1f32, f32::NAN, 0.5, 2.0]], &dev()).unwrap();
    assert!(values(&fast::gelu_erf(&x).unwrap())[1].is_nan());
    let g = Tensor::ones(4, DType::F32, &dev()).unwrap();
    assert!(values(&fast::layer_norm(&x, &g, &g, 1e-5).unwrap()).iter().all(|v| v.is_nan()));
}

#[test]
fn unsupported_inputs_are_clear_errors() {
    let x = Tensor::zeros((4, 64), DType::F64, &dev()).unwrap();
    let g = Tensor::ones(64, DType::F64, &dev()).unwrap();
    let e = fast::layer_norm(&x, &g, &g, 1e-5).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let e = fast::gelu_erf(&x).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let e = fast::attention_packed(&x, &x, &x, None, 8).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let q = Tensor::zeros((2, 5, 12), DType::F32, &dev()).unwrap();
    let e = fast::attention_packed(&q, &q, &q, None, 4).unwrap_err().to_string();
    assert!(e.contains("head dim 3"), "{e}");
    let g32 = Tensor::ones(32, DType::F32, &dev()).unwrap();
    let x32 = Tensor::zeros((4, 64), DType::F32, &dev()).unwrap();
    assert!(fast::layer_norm(&x32, &g32, &g32, 1e-5).is_err());
}

// ---------------------------------------------------------------------------------------------
// The fused block

/// `[outer, seq, inner, D]` -> `[outer, inner, seq, D]` (`back`: the inverse): the layout the
/// fused block attends in (attention over `seq`).
fn permute_seq64(x: &[f64], outer: usize, seq: usize, inner: usize, d: usize, back: bool) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    for o in 0..outer {
        for s in 0..seq {
            for i in 0..inner {
                let (a, b) = ((((o * seq) + s) * inner + i) * d, ((o * inner + i) * seq + s) * d);
                let (from, to) = if back { (b, a) } else { (a, b) };
                y[to..to + d].copy_from_slice(&x[from..from + d]);
            }
        }
    }
    y
}

/// One fused-block case: the input's dims, the attention axis, the block's sizes, and whether
/// it gets a model-like key-padding bias ([lead..., 1, 1, S] of 0 / -1e9, lead = the axes before
/// the last two; only with attention over axis -2) and branch masks.
struct BlockSpec<'a> {
    dims: &'a [usize],
    seq_axis: usize,
    hidden: usize,
    heads: usize,
    key_padding: bool,
    masked: bool,
}

impl BlockSpec<'_> {
    fn name(&self) -> String {
        let d = self.dims[self.dims.len() - 1];
        format!(
            "block {:?} seq axis {} D={d} H={} heads={} (dh {}){}{}",
            self.dims,
            self.seq_axis,
            self.hidden,
            self.heads,
            d / self.heads,
            if self.key_padding { ", key padding" } else { "" },
            if self.masked { ", masks" } else { ", no masks" }
        )
    }
}

/// Everything the three implementations of one case share.
struct BlockCase {
    shape: BlockShape,
    dims: Vec<usize>,
    seq_axis: usize,
    /// x viewed as [outer, seq, inner, D]; the block attends in [outer, inner, seq, D].
    outer: usize,
    seq: usize,
    inner: usize,
    masks: [Option<Vec<f32>>; 2],
    /// The bias broadcast to the full scores [lead..., H, S, S] (empty: none), for the f64 path.
    full_bias: Vec<f64>,
}

impl BlockCase {
    /// The axis order that moves `seq_axis` to position rank - 2, and its inverse.
    fn orders(&self) -> (Vec<usize>, Vec<usize>) {
        let r = self.dims.len();
        let mut to: Vec<usize> = (0..r - 1).filter(|&a| a != self.seq_axis).collect();
        to.extend([self.seq_axis, r - 1]);
        let mut back = vec![0; r];
        for (i, &a) in to.iter().enumerate() {
            back[a] = i;
        }
        (to, back)
    }

    /// The fused block; `xs` = [x, the 16 parameters, (bias)].
    fn fast(&self, xs: &[Tensor], fault: BlockFault) -> Res<Tensor> {
        let parts: Vec<&Tensor> = xs[1..17].iter().collect();
        let p = flat_params(&parts)?;
        block_with_fault(&xs[0], &p, self.shape, xs.get(17), self.seq_axis, self.masks.clone(), fault)
    }

    /// `lifter::Block::forward`'s composition on `CandleGraph`, the dropout and drop-path
    /// multipliers as explicit mask tensors; over axis `seq_axis` by transposing it to -2 and
    /// back, as the reference SJTT does.
    fn reference(&self, xs: &[Tensor]) -> Res<Tensor> {
        let ge = |e: potr3d_model::graph::GraphError| candle_core::Error::Msg(e.to_string());
        let mut g = CandleGraph::inference(&dev());
        let (to, back) = self.orders();
        let x = xs[0].permute(to)?.contiguous()?;
        let p = &xs[1..17];
        let lin = |i: usize| LinearParams {
            weight: Param { name: "w".into(), value: p[i].clone() },
            bias: Param { name: "b".into(), value: p[i + 1].clone() },
        };
        let mask = |i: usize| self.masks[i].as_ref().map(|m| Tensor::from_vec(m.clone(), x.dims(), &dev()).unwrap());
        let branch = |h: Tensor, i: usize| -> Res<Tensor> {
            match mask(i) {
                Some(m) => h.mul(&m),
                None => Ok(h),
            }
        };
        let (d, heads) = (self.shape.dim, self.shape.heads);
        let h = g.layer_norm(&x, &ln_params(&p[0], &p[1])).map_err(ge)?;
        let q = g.linear(&h, &lin(2)).map_err(ge)?;
        let k = g.linear(&h, &lin(4)).map_err(ge)?;
        let v = g.linear(&h, &lin(6)).map_err(ge)?;
        let a = g.attention(&q, &k, &v, xs.get(17), heads, d).map_err(ge)?;
        let o = branch(g.linear(&a, &lin(8)).map_err(ge)?, 0)?;
        let x1 = g.add(&x, &o).map_err(ge)?;
        let h = g.layer_norm(&x1, &ln_params(&p[10], &p[11])).map_err(ge)?;
        let f = g.linear(&h, &lin(12)).map_err(ge)?;
        let f = g.gelu(&f).map_err(ge)?;
        let o = branch(g.linear(&f, &lin(14)).map_err(ge)?, 1)?;
        let y = g.add(&x1, &o).map_err(ge)?;
        y.permute(back)?.contiguous()
    }

    /// The block in f64: the same steps on the permuted layout, then permuted back.
    fn exact(&self, xs: &[Vec<f64>]) -> Vec<f64> {
        let (d, heads) = (self.shape.dim, self.shape.heads);
        let eps = self.shape.eps as f64;
        let (outer, seq, inner) = (self.outer, self.seq, self.inner);
        let x = permute_seq64(&xs[0], outer, seq, inner, d, false);
        let p = &xs[1..17];
        let masks: Vec<Vec<f64>> = self
            .masks
            .iter()
            .map(|m| m.as_ref().map(|m| m.iter().map(|v| *v as f64).collect()).unwrap_or_else(|| vec![1.0; x.len()]))
            .collect();
        let h1 = ln64(&x, &p[0], &p[1], eps);
        let (q, k, v) = (linear64(&h1, &p[2], &p[3]), linear64(&h1, &p[4], &p[5]), linear64(&h1, &p[6], &p[7]));
        let a = attn64(&q, &k, &v, &self.full_bias, outer * inner, heads, seq, d / heads, true);
        let o = linear64(&a, &p[8], &p[9]);
        let x1: Vec<f64> = x.iter().zip(&o).zip(&masks[0]).map(|((x, o), m)| x + m * o).collect();
        let h2 = ln64(&x1, &p[10], &p[11], eps);
        let f = gelu64(&linear64(&h2, &p[12], &p[13]));
        let o = linear64(&f, &p[14], &p[15]);
        let y: Vec<f64> = x1.iter().zip(&o).zip(&masks[1]).map(|((x, o), m)| x + m * o).collect();
        permute_seq64(&y, outer, seq, inner, d, true)
    }
}

/// A branch's multipliers, one per element of x [batch, ...] (any layout with the batch axis
/// first): dropout (0 with probability 0.1, else 1/0.9) times a per-item drop path (0 or 1/0.9).
/// Item `dropped` (0 or 1) is always dropped, the other of items 0 and 1 always kept (so no
/// branch is switched off as a whole), items from 2 on dropped with probability 0.3.
fn branch_mask(rng: &mut Rng, n: usize, batch: usize, dropped: usize) -> Vec<f32> {
    let keep = (1.0 / 0.9) as f32;
    let items: Vec<f32> = (0..batch).map(|b| if b == dropped || (b >= 2 && rng.bernoulli(0.3)) { 0.0 } else { keep }).collect();
    assert!(items.iter().any(|v| *v != 0.0));
    (0..n).map(|i| if rng.bernoulli(0.1) { 0.0 } else { keep * items[i / (n / batch)] }).collect()
}

/// Index, among the check's inputs [x, LN1 gamma, LN1 beta, Wq, bq, Wk, bk, ...], of the key
/// bias, whose true gradient is exactly zero.
const KEY_BIAS_INPUT: usize = 6;

fn block_case(spec: &BlockSpec, fault: BlockFault, seed: u64) -> Option<Report> {
    let dims = spec.dims;
    let r = dims.len();
    let d = dims[r - 1];
    let shape = BlockShape { dim: d, hidden: spec.hidden, heads: spec.heads, eps: 1e-5 };
    if !shape.supported() {
        eprintln!("{}: the fused block is not supported on this CPU ({shape:?}); skipped", spec.name());
        return None;
    }
    let mut rng = Rng::new(seed);
    let hd = spec.hidden;
    // Weights scaled so every activation is O(1); q and k larger (scores of std ~2: peaked
    // but not one-hot softmaxes).
    let (sd, sh) = (1.0 / (d as f64).sqrt(), 1.0 / (hd as f64).sqrt());
    let param_dims: [(Vec<usize>, f64, f64); 16] = [
        (vec![d], 1.0, 0.2),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, 1.5 * sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, 1.5 * sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, sd),
        (vec![d], 0.0, 0.2),
        (vec![d, d], 0.0, sd),
        (vec![d], 0.0, 0.2),
        (vec![d], 1.0, 0.2),
        (vec![d], 0.0, 0.2),
        (vec![hd, d], 0.0, sd),
        (vec![hd], 0.0, 0.2),
        (vec![d, hd], 0.0, sh),
        (vec![d], 0.0, 0.2),
    ];
    let mut inputs = vec![randn(&mut rng, dims, 0.3, 1.0)];
    let mut scales = vec![1.0];
    for (pd, mean, std) in &param_dims {
        inputs.push(randn(&mut rng, pd, *mean, *std));
        scales.push(if *mean != 0.0 { mean.abs() } else { *std });
    }
    let (outer, seq) = (dims[..spec.seq_axis].iter().product::<usize>(), dims[spec.seq_axis]);
    let inner: usize = dims[spec.seq_axis + 1..r - 1].iter().product();
    let mut full_bias = vec![];
    if spec.key_padding {
        assert_eq!(spec.seq_axis, r - 2);
        // Key j of a sequence masked with probability 0.3, never key 0.
        let lead = &dims[..r - 2];
        let mut v = vec![0f32; outer * seq];
        for o in 0..outer {
            for j in 1..seq {
                if rng.bernoulli(0.3) {
                    v[o * seq + j] = -1e9;
                }
            }
        }
        let mut bdims = lead.to_vec();
        bdims.extend([1, 1, seq]);
        let b = Tensor::from_vec(v, bdims, &dev()).unwrap();
        let mut scores = lead.to_vec();
        scores.extend([spec.heads, seq, seq]);
        full_bias = values64(&b.broadcast_as(scores).unwrap().contiguous().unwrap());
        inputs.push(b);
    }
    let n: usize = dims.iter().product();
    let masks =
        if spec.masked { [Some(branch_mask(&mut rng, n, dims[0], 1)), Some(branch_mask(&mut rng, n, dims[0], 0))] } else { [None, None] };
    let case = BlockCase { shape, dims: dims.to_vec(), seq_axis: spec.seq_axis, outer, seq, inner, masks, full_bias };
    let fast = |xs: &[Tensor]| case.fast(xs, fault);
    let reference = |xs: &[Tensor]| case.reference(xs);
    let exact = |xs: &[Vec<f64>]| case.exact(xs);
    Some(check_op_with_zero_grads(&fast, &reference, &exact, &inputs, 17, &scales, &[KEY_BIAS_INPUT], seed + 1))
}

#[test]
fn block_matches_reference_and_finite_differences() {
    let cases = [
        // SPST-like: attention over axis -2, both head widths of D = 16, masks off and on.
        BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: false, masked: false },
        BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 4, key_padding: false, masked: true },
        BlockSpec { dims: &[2, 3, 5, 32], seq_axis: 2, hidden: 64, heads: 2, key_padding: false, masked: true },
        // SJTT: x [B, T, N, K, D], attention over T (axis 1) in place.
        BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 2, key_padding: false, masked: true },
        BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: false, masked: false },
        // IPST: x [B, T, N*K, D] with the key-padding bias [B, T, 1, 1, N*K]; and [B, 1, 1, S].
        BlockSpec { dims: &[2, 3, 9, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true },
        BlockSpec { dims: &[3, 7, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: true, masked: false },
        // The model's widths: D 64, hidden 128, 8 heads of 8.
        BlockSpec { dims: &[2, 3, 9, 64], seq_axis: 2, hidden: 128, heads: 8, key_padding: true, masked: true },
        // Enough rows (> 2 * 1024) for the multi-threaded phases.
        BlockSpec { dims: &[2, 8, 12, 12, 16], seq_axis: 1, hidden: 32, heads: 2, key_padding: false, masked: true },
        BlockSpec { dims: &[4, 9, 64, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true },
    ];
    for (i, spec) in cases.iter().enumerate() {
        if let Some(rep) = block_case(spec, BlockFault::None, 200 + 10 * i as u64) {
            rep.assert_ok(&spec.name());
        }
    }
}

#[test]
fn block_negative_controls_are_caught() {
    let spst = BlockSpec { dims: &[2, 3, 5, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: false, masked: true };
    let sjtt = BlockSpec { dims: &[2, 4, 3, 2, 16], seq_axis: 1, hidden: 32, heads: 4, key_padding: false, masked: true };
    let ipst = BlockSpec { dims: &[2, 3, 9, 16], seq_axis: 2, hidden: 32, heads: 2, key_padding: true, masked: true };
    for (i, spec) in [spst, sjtt, ipst].iter().enumerate() {
        let seed = 300 + 10 * i as u64;
        for (fault, what) in [
            (BlockFault::DropSkipGradient, "dx without the skip connection"),
            (BlockFault::IgnoreMasks, "branch gradients without the masks"),
        ] {
            if let Some(rep) = block_case(spec, fault, seed) {
                rep.assert_caught(&format!("{}, {what}", spec.name()));
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The whole model

mod model {
    use super::*;
    use potr3d_augment::{AugmentConfig, Generator, Sequence};
    use potr3d_core::batch::InputBatch;
    use potr3d_core::synthetic::walker_pose;
    use potr3d_model::{Config, Lifter, LifterInputs};
    use potr3d_train::step::{TrainBatch, TrainableLifter};

    fn run(model: &Lifter, g: &mut impl Graph<T = Tensor>, inputs: &LifterInputs<Tensor>) -> (Vec<f32>, Vec<f32>) {
        let out = model.forward(g, inputs).unwrap();
        (values(&out.joints_cam), values(&out.raw))
    }

    #[test]
    fn fast_inference_equals_reference_inference() {
        let cfg = Config::default();
        let model = Lifter::random(&cfg, 3, &dev()).unwrap();
        let mut batch = InputBatch::random(3, 27, 3, 15, 4);
        // A frame where every person slot is empty: every IPST key masked.
        for j in 0..3 * 15 {
            batch.confidence[(5 * 3) * 15 + j] = 0.0;
        }
        let inputs = LifterInputs::from_batch(&batch, &dev()).unwrap();
        let (jr, rr) = run(&model, &mut CandleGraph::inference(&dev()), &inputs);
        let (jf, rf) = run(&model, &mut FastCandleGraph::inference(&dev()), &inputs);
        let (ej, er) = (rel_err(&jf, &jr), rel_err(&rf, &rr));
        eprintln!("model forward: joints_cam {ej:.2e}, raw {er:.2e}");
        assert!(ej <= MODEL_FWD_TOL && er <= MODEL_FWD_TOL);
        assert!(jf.iter().all(|v| v.is_finite()));

        // The fused path keeps the reference's exact masking: moving an empty person's
        // keypoints in a frame changes nothing for the other persons in that frame.
        let (t, n, k) = (27, 3, 15);
        let f = (0..t).find(|&f| {
            (0..k).all(|j| batch.confidence[(f * n + 2) * k + j] == 0.0) && (0..k).any(|j| batch.confidence[(f * n) * k + j] > 0.5)
        });
        if let Some(f) = f {
            let mut moved = batch.clone();
            for j in 0..k {
                moved.keypoints[2 * ((f * n + 2) * k + j)] += 400.0;
            }
            let (jm, _) = run(&model, &mut FastCandleGraph::inference(&dev()), &LifterInputs::from_batch(&moved, &dev()).unwrap());
            let p01 = |v: &[f32]| v[(f * n) * k * 3..(f * n + 2) * k * 3].to_vec();
            assert_eq!(p01(&jf), p01(&jm));
        }
    }

    fn train_batch(cfg: &Config, count: usize) -> TrainBatch {
        let motions: Vec<Sequence> = (0..3)
            .map(|i| Sequence {
                name: format!("walk{i}"),
                frames: (0..60)
                    .map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 1.0, i as f32).map(|q| [q[0], -q[1], -q[2]]))
                    .collect(),
            })
            .collect();
        let aug = AugmentConfig { frames: cfg.t_max, persons_max: cfg.n_max, ..AugmentConfig::default() };
        let clips = Generator::new(aug, motions, 3).unwrap().clips(0, count, 1).unwrap();
        TrainBatch::from_clips(&clips, cfg.mask_threshold, &dev()).unwrap()
    }

    #[test]
    fn fast_training_gradients_equal_reference_gradients() {
        // The shipped config, dropout and drop path on: both executors draw the same masks.
        let cfg = Config::default();
        let model = TrainableLifter::new(&Lifter::random(&cfg, 8, &dev()).unwrap(), &dev()).unwrap();
        let b = train_batch(&cfg, 3);
        // Both losses at once: the absolute one and the decoupled one the trainer uses.
        let grads = |g: &mut dyn FnMut(&LifterInputs<Tensor>) -> potr3d_model::LifterOutputs<Tensor>| {
            let out = g(&b.inputs);
            let (absolute, _, _) = potr3d_train::loss::pose_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0, 1.0).unwrap();
            let (decoupled, _, _) = potr3d_train::loss::decoupled_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0).unwrap();
            let loss = (absolute + decoupled).unwrap();
            (loss.to_scalar::<f32>().unwrap(), loss.backward().unwrap())
        };
        // Both fast paths: whole-block fusion (what the trainer runs) and the per-op fused layers
        // (its fallback where the block does not apply).
        for blocks in [true, false] {
            let path = if blocks { "fused blocks" } else { "fused ops" };
            let mut reference = CandleGraph::training(&dev(), Rng::new(21));
            let (lr, gr) = grads(&mut |i| model.lifter.forward(&mut reference, i).unwrap());
            let mut fused = FastCandleGraph::training(&dev(), Rng::new(21)).with_fused_blocks(blocks);
            let (lf, gf) = grads(&mut |i| model.lifter.forward(&mut fused, i).unwrap());
            assert_eq!(reference.rng().state(), fused.rng().state(), "both executors drew the same number of masks");
            let el = ((lf - lr) / lr).abs() as f64;
            let pairs: Vec<(String, Vec<f32>, Vec<f32>)> = model
                .vars
                .iter()
                .map(|(name, var)| {
                    let a = gf.get(var.as_tensor()).unwrap_or_else(|| panic!("fast path: no gradient for {name}"));
                    let r = gr.get(var.as_tensor()).unwrap_or_else(|| panic!("reference: no gradient for {name}"));
                    (name.clone(), values(a), values(r))
                })
                .collect();
            let amax = |v: &[f32]| v.iter().map(|x| (*x as f64).abs()).fold(0.0, f64::max);
            let global = pairs.iter().map(|p| amax(&p.2)).fold(0.0, f64::max);
            // The attention key biases have an exactly zero true gradient (softmax is invariant to a
            // shift of all scores of a row): both paths give rounding noise there, which is
            // compared against the global gradient scale instead of its own.
            let (mut worst, mut zero) = ((0f64, String::new()), vec![]);
            for (name, a, r) in &pairs {
                let e = if amax(r) < 1e-4 * global {
                    zero.push(name.clone());
                    let d = a.iter().zip(r).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max);
                    d / global
                } else {
                    rel_err(a, r)
                };
                if e > worst.0 {
                    worst = (e, name.clone());
                }
            }
            eprintln!(
                "training step ({path}): loss {lr:.6} vs {lf:.6} (rel {el:.2e}); worst parameter gradient {:.2e} ({}) over {} parameters; {} with a zero true gradient: {:?}",
                worst.0,
                worst.1,
                model.vars.len(),
                zero.len(),
                zero
            );
            // The SJTT query biases come close too: at initialisation the frames of one joint
            // carry nearly the same key, so shifting every query moves the scores very little.
            assert!(
                zero.iter().all(|n| n.ends_with("attn.k.bias") || n.ends_with("sjtt.attn.q.bias")),
                "unexpected zero gradients: {zero:?}"
            );
            assert!(el <= MODEL_FWD_TOL);
            assert!(worst.0 <= MODEL_GRAD_TOL, "{path}: gradient of {} differs by {:.3e}", worst.1, worst.0);
        }
    }

    fn median(v: &mut [f64]) -> f64 {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    }

    /// Timing only (nothing asserted): one training step at the shipped config, batch 16,
    /// T = 27, N = 3, with both executors. `cargo test --release -p potr3d-model --test fast_ops
    /// -- --ignored --nocapture time_training_step`; `POTR3D_BENCH_STEPS` (default 5) steps after
    /// one warm-up, `POTR3D_BENCH_PATHS` = `both` (default), `fast` or `reference`.
    #[test]
    #[ignore]
    fn time_training_step() {
        use potr3d_train::step::{train_step_with, AdamW, StepOptions};
        let steps: usize = std::env::var("POTR3D_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
        let paths = std::env::var("POTR3D_BENCH_PATHS").unwrap_or_else(|_| "both".into());
        let cfg = Config::default();
        let batches: Vec<TrainBatch> = (0..2).map(|_| train_batch(&cfg, 16)).collect();
        let o = StepOptions::default();
        for path in ["reference", "fast"] {
            if paths != "both" && paths != path {
                continue;
            }
            let model = TrainableLifter::new(&Lifter::random(&cfg, 1, &dev()).unwrap(), &dev()).unwrap();
            let mut opt = AdamW::new(model.vars.clone(), Default::default()).unwrap();
            let (mut f, mut b, mut u, mut t) = (vec![], vec![], vec![], vec![]);
            let mut before = fast::prof::snapshot();
            for s in 0..steps + 1 {
                if s == 1 {
                    before = fast::prof::snapshot();
                }
                let batch = &batches[s % 2];
                let t0 = std::time::Instant::now();
                let st = if path == "fast" {
                    train_step_with(&model, &mut opt, batch, &mut FastCandleGraph::training(&dev(), Rng::new(s as u64)), o).unwrap()
                } else {
                    train_step_with(&model, &mut opt, batch, &mut CandleGraph::training(&dev(), Rng::new(s as u64)), o).unwrap()
                };
                let dt = t0.elapsed().as_secs_f64();
                if s > 0 {
                    f.push(st.forward_s);
                    b.push(st.backward_s);
                    u.push(st.update_s);
                    t.push(dt);
                }
            }
            eprintln!(
                "{path:>9}: forward {:.3} s, backward {:.3} s, update {:.3} s, step {:.3} s (medians of {steps}; threads {})",
                median(&mut f),
                median(&mut b),
                median(&mut u),
                median(&mut t),
                fast::par::threads()
            );
            if path == "fast" {
                for ((slot, t1, c1), (_, t0, c0)) in fast::prof::snapshot().into_iter().zip(before) {
                    eprintln!("    {slot:?}: {:.1} ms per step ({} calls)", (t1 - t0) * 1e3 / steps as f64, (c1 - c0) / steps as u64);
                }
            }
        }
    }
}

/// Timing only (nothing asserted): the fused attention alone at the model's three shapes.
/// `cargo test --release -p potr3d-model --test fast_ops -- --ignored --nocapture time_attention`
#[test]
#[ignore]
fn time_attention() {
    let mut rng = Rng::new(1);
    for (name, dims) in [("SPST", vec![16usize, 27, 3, 15, 64]), ("IPST", vec![16, 27, 45, 64]), ("SJTT", vec![16, 3, 15, 27, 64])] {
        let q = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let k = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let v = Var::from_tensor(&randn(&mut rng, &dims, 0.0, 1.0)).unwrap();
        let r = randn(&mut rng, &dims, 0.0, 1.0);
        let (mut tf, mut tb) = (vec![], vec![]);
        let slot = |v: Vec<(fast::prof::Slot, f64, u64)>| v.iter().find(|x| x.0 == fast::prof::Slot::AttentionBwd).unwrap().1;
        for _ in 0..15 {
            let t0 = std::time::Instant::now();
            let y = fast::attention_packed(q.as_tensor(), k.as_tensor(), v.as_tensor(), None, 8).unwrap();
            let t1 = std::time::Instant::now();
            let l = (y * &r).unwrap().sum_all().unwrap();
            let b0 = slot(fast::prof::snapshot());
            let _g = l.backward().unwrap();
            tf.push((t1 - t0).as_secs_f64());
            tb.push(slot(fast::prof::snapshot()) - b0);
        }
        tf.sort_by(|a, b| a.partial_cmp(b).unwrap());
        tb.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let (tf, tb) = (&tf[5..], &tb[5..]);
        let s = dims[dims.len() - 2];
        let heads_total = dims.iter().product::<usize>() / (s * 8);
        let flops = 4.0 * (heads_total * s * s * 8) as f64;
        eprintln!(
            "{name}: forward {:.2} ms ({:.1} GFLOP/s), backward op {:.2} ms (threads {})",
            tf[2] * 1e3,
            flops / tf[2] * 1e-9,
            tb[2] * 1e3,
            fast::par::threads()
        );
    }
}

/// Timing only: does a large gemm scale over the machine's threads?
#[test]
#[ignore]
fn time_big_gemm() {
    let mut rng = Rng::new(1);
    let a = randn(&mut rng, &[1024, 1024], 0.0, 1.0);
    let b = randn(&mut rng, &[1024, 1024], 0.0, 1.0);
    let _ = a.matmul(&b).unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..10 {
        let _ = a.matmul(&b).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 10.0;
    eprintln!("gemm 1024^3: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 1024f64.powi(3) / dt * 1e-9);
    let x = randn(&mut rng, &[19440, 64], 0.0, 1.0);
    let w = randn(&mut rng, &[64, 64], 0.0, 1.0);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = x.matmul(&w.t().unwrap()).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm 19440x64x64: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
    let g = randn(&mut rng, &[19440, 64], 0.0, 1.0);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = g.t().unwrap().matmul(&x).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm dW = g^T x (64x19440 @ 19440x64): {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = g.matmul(&w).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm dx = g W: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
}
