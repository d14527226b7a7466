//! A whole pre-norm transformer block as one candle custom op with a hand-written backward:
//!
//! ```text
//! h1 = LN1(x); q, k, v = h1 Wq^T + bq, ...; a = attention(q, k, v, bias)
//! x1 = x + m1 * (a Wo^T + bo)                      (m1: dropout and drop-path multipliers)
//! h2 = LN2(x1); f1 = h2 W1^T + b1; g = GELU(f1)
//! y  = x1 + m2 * (g W2^T + b2)
//! ```
//!
//! exactly the lifter's `Block::forward` (checked against its composition, gradients included,
//! in `kernels/tests/block.rs`, and on the whole model in `model/tests/`). Per block the per-op
//! path builds 16 graph nodes, and candle's backward zero-fills a gradient buffer for every
//! input of every node and adds into it; the dropout masks, residual adds and their gradients
//! are separate passes over multi-megabyte tensors. Here the whole block is one node:
//! activations are kept in the op (from `pool`, so a step reuses the previous step's memory),
//! masks are applied inside the residual pass ([`passes`]), and the backward is a fixed
//! sequence of kernels over those buffers:
//!
//! ```text
//! dF2 = m2 dy;  db2 = sum dF2;  dW2 = dF2^T g;  dG = dF2 W2
//! dF1 = GELU'(f1) dG;  db1 = sum dF1;  dW1 = dF1^T h2;  dH2 = dF1 W1
//! dX1 = dy + LN2'(x1, dH2)
//! dO = m1 dX1;  dbo = sum dO;  dWo = dO^T a;  dA = dO Wo
//! dq, dk, dv = attention'(dA);  dW* = d*^T h1;  dH1 = dq Wq + dk Wk + dv Wv
//! dx = dX1 + LN1'(x, dH1)
//! ```
//!
//! Attention over another axis than -2 (SJTT over T of [B, T, N, K, D]) runs on a copy permuted
//! to [outer, inner, S, D] inside the op, and the result is permuted back; the graph needs no
//! transposes and candle no gradient copies for them.
//!
//! The parameters arrive as one flat tensor (`flat_params`, a `cat` whose backward splits the
//! gradient back into the 16 parameters), because a custom op takes at most three inputs.
//!
//! Needs AVX2+FMA and widths that are multiples of 8 (`supported`); elsewhere
//! `FastCandleGraph` keeps the per-op path.

mod passes;

use crate::attention::{self, with_bias_rows, CandleBias, Geometry, Packing};
#[cfg(feature = "fault-injection")]
pub use crate::fault::BlockFault;
#[cfg(not(feature = "fault-injection"))]
use crate::fault::BlockFault;
use crate::fault::{fault_is, AttnFault, LnFault};
use crate::par::OutPtr;
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
use crate::{gelu, layer_norm, linear, pool};
use candle_core::{bail, CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use passes::{add_into, elementwise, masked, residual, SeqAxes};
use std::sync::Mutex;

const NAME: &str = "fast-block";

pub use crate::infer::BlockShape;

/// The parameters in the order `flat_params` concatenates them.
#[derive(Debug, Clone, Copy)]
enum P {
    Ln1G,
    Ln1B,
    Wq,
    Bq,
    Wk,
    Bk,
    Wv,
    Bv,
    Wo,
    Bo,
    Ln2G,
    Ln2B,
    W1,
    B1,
    W2,
    B2,
}
use crate::infer::PARTS;

/// The 16 parameters (LN1 gamma, beta; q, k, v, out weight and bias; LN2 gamma, beta; fc1 and
/// fc2 weight and bias, weights stored [out, in]) flattened and concatenated.
pub fn flat_params(parts: &[&Tensor]) -> Result<Tensor> {
    if parts.len() != PARTS {
        bail!("{NAME}: {} parameters given, a block has {PARTS}", parts.len());
    }
    let flat = parts.iter().map(|t| t.flatten_all()).collect::<Result<Vec<_>>>()?;
    Tensor::cat(&flat, 0)
}

/// What the forward keeps for the backward (pool buffers, returned when the op is dropped).
struct Saved {
    h1: Vec<f32>,
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    a: Vec<f32>,
    x1: Vec<f32>,
    h2: Vec<f32>,
    f1: Vec<f32>,
    g: Vec<f32>,
    /// The input in the attention-contiguous layout, when the op permuted it (the backward's
    /// LN1 needs it in that layout).
    x_seq: Option<Vec<f32>>,
}

impl Saved {
    fn give_back(self) {
        for v in [self.h1, self.q, self.k, self.v, self.a, self.x1, self.h2, self.f1, self.g].into_iter().chain(self.x_seq) {
            pool::give(v);
        }
    }
}

struct BlockOp {
    shape: BlockShape,
    geo: Geometry,
    /// The input viewed as [outer, S, inner, D] with attention over S; with inner > 1 the
    /// block runs on a copy permuted to [outer, inner, S, D] (SJTT on [B, T, N, K, D]).
    axes: SeqAxes,
    bias: Option<CandleBias>,
    /// Per element of the attention and the MLP branch: dropout times drop-path multiplier;
    /// `None` is all ones.
    masks: [Option<Vec<f32>>; 2],
    saved: Mutex<Option<Saved>>,
    fault: BlockFault,
}

impl Drop for BlockOp {
    fn drop(&mut self) {
        if let Some(s) = self.saved.get_mut().unwrap_or_else(|e| e.into_inner()).take() {
            s.give_back();
        }
        for m in self.masks.iter_mut() {
            if let Some(m) = m.take() {
                pool::give(m);
            }
        }
    }
}

impl BlockOp {
    fn param<'a>(&self, p: &'a [f32], which: P) -> &'a [f32] {
        &p[self.shape.ranges()[which as usize].clone()]
    }

    fn attend(&self, q: &[f32], k: &[f32], v: &[f32], out: &mut [f32]) -> Result<()> {
        with_bias_rows(self.bias.as_ref(), |rows| attention::forward_all(self.geo, rows, AttnFault::None, false, q, k, v, out))
    }

    fn attend_bwd(&self, s: &Saved, da: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32]) -> Result<()> {
        with_bias_rows(self.bias.as_ref(), |rows| {
            attention::backward_all(self.geo, rows, AttnFault::None, false, (&s.q, &s.k, &s.v), da, dq, dk, dv)
        })
    }

    /// The forward in the attention-contiguous layout.
    fn forward_seq(&self, x: &[f32], p: &[f32]) -> Result<(Vec<f32>, Saved)> {
        let BlockShape { dim: d, hidden: hd, eps, .. } = self.shape;
        let m = x.len() / d;
        let w = |which| self.param(p, which);
        let h1 = {
            let mut h1 = pool::take(m * d);
            layer_norm::forward_par(x, w(P::Ln1G), w(P::Ln1B), eps, &mut h1);
            h1
        };
        let project = |wp: P, bp: P| {
            let mut y = pool::take(m * d);
            linear::times_into(&h1, &linear::transposed(w(wp), d, d), Some(w(bp)), &mut y, d, d, false);
            y
        };
        let (q, k, v) = (project(P::Wq, P::Bq), project(P::Wk, P::Bk), project(P::Wv, P::Bv));
        let mut a = pool::take(m * d);
        self.attend(&q, &k, &v, &mut a)?;
        let mut o = pool::take(m * d);
        linear::times_into(&a, &linear::transposed(w(P::Wo), d, d), Some(w(P::Bo)), &mut o, d, d, false);
        let mut x1 = pool::take(m * d);
        residual(x, &o, self.masks[0].as_deref(), &mut x1);
        let mut h2 = pool::take(m * d);
        layer_norm::forward_par(&x1, w(P::Ln2G), w(P::Ln2B), eps, &mut h2);
        let mut f1 = pool::take(m * hd);
        linear::times_into(&h2, &linear::transposed(w(P::W1), hd, d), Some(w(P::B1)), &mut f1, d, hd, false);
        let mut g = pool::take(m * hd);
        {
            let go = OutPtr::new(&mut g);
            elementwise(m * hd, |r| gelu::fwd(&f1[r.clone()], unsafe { go.range(r) }));
        }
        // o is free again: it takes the MLP's output.
        linear::times_into(&g, &linear::transposed(w(P::W2), d, hd), Some(w(P::B2)), &mut o, hd, d, false);
        let mut y = vec![0f32; m * d];
        residual(&x1, &o, self.masks[1].as_deref(), &mut y);
        pool::give(o);
        Ok((y, Saved { h1, q, k, v, a, x1, h2, f1, g, x_seq: None }))
    }

    /// The backward in the attention-contiguous layout.
    fn backward_seq(&self, x: &[f32], p: &[f32], dy: &[f32], s: &Saved) -> Result<(Vec<f32>, Vec<f32>)> {
        let BlockShape { dim: d, hidden: hd, eps, .. } = self.shape;
        let m = x.len() / d;
        let w = |which| self.param(p, which);
        let ranges = self.shape.ranges();
        let mut dp = vec![0f32; self.shape.param_len()];
        // Disjoint mutable views of the parameter gradient, in `P` order.
        let mut grads: Vec<&mut [f32]> = Vec::with_capacity(PARTS);
        {
            let mut rest: &mut [f32] = &mut dp;
            for r in ranges.iter() {
                let (head, tail) = rest.split_at_mut(r.len());
                grads.push(head);
                rest = tail;
            }
        }
        let [dln1g, dln1b, dwq, dbq, dwk, dbk, dwv, dbv, dwo, dbo, dln2g, dln2b, dw1, db1, dw2, db2]: [&mut [f32]; PARTS] =
            grads.try_into().unwrap_or_else(|_| unreachable!("PARTS views"));
        let mask = |i: usize| if fault_is!(self.fault, BlockFault::IgnoreMasks) { None } else { self.masks[i].as_deref() };

        // MLP branch.
        let mut t_md = pool::take(m * d);
        let df2: &[f32] = match mask(1) {
            Some(mk) => {
                masked(dy, mk, &mut t_md);
                &t_md
            }
            None => dy,
        };
        linear::at_b_into(df2, &s.g, d, hd, dw2, Some(db2));
        let mut t_mh = pool::take(m * hd);
        linear::times_into(df2, w(P::W2), None, &mut t_mh, d, hd, false); // dG
        let mut df1 = pool::take(m * hd);
        {
            let oo = OutPtr::new(&mut df1);
            let dg = &t_mh;
            elementwise(m * hd, |r| gelu::bwd_kernel(&s.f1[r.clone()], &dg[r.clone()], 1.0, unsafe { oo.range(r) }));
        }
        pool::give(t_mh);
        linear::at_b_into(&df1, &s.h2, hd, d, dw1, Some(db1));
        let mut dh2 = pool::take(m * d);
        linear::times_into(&df1, w(P::W1), None, &mut dh2, hd, d, false);
        pool::give(df1);
        let mut dx1 = pool::take(m * d);
        layer_norm::backward_par(&s.x1, &dh2, w(P::Ln2G), eps, LnFault::None, &mut dx1, dln2g, dln2b);
        add_into(&mut dx1, dy);

        // Attention branch (t_md and dh2 are free again).
        let d_o: &[f32] = match mask(0) {
            Some(mk) => {
                masked(&dx1, mk, &mut t_md);
                &t_md
            }
            None => &dx1,
        };
        linear::at_b_into(d_o, &s.a, d, d, dwo, Some(dbo));
        let mut da = dh2;
        linear::times_into(d_o, w(P::Wo), None, &mut da, d, d, false);
        let (mut dq, mut dk, mut dv) = (pool::take(m * d), pool::take(m * d), pool::take(m * d));
        self.attend_bwd(s, &da, &mut dq, &mut dk, &mut dv)?;
        linear::at_b_into(&dq, &s.h1, d, d, dwq, Some(dbq));
        linear::at_b_into(&dk, &s.h1, d, d, dwk, Some(dbk));
        linear::at_b_into(&dv, &s.h1, d, d, dwv, Some(dbv));
        let mut dh1 = da;
        linear::times_into(&dq, w(P::Wq), None, &mut dh1, d, d, false);
        linear::times_into(&dk, w(P::Wk), None, &mut dh1, d, d, true);
        linear::times_into(&dv, w(P::Wv), None, &mut dh1, d, d, true);
        for b in [dq, dk, dv, t_md] {
            pool::give(b);
        }
        let mut dx = vec![0f32; m * d];
        layer_norm::backward_par(x, &dh1, w(P::Ln1G), eps, LnFault::None, &mut dx, dln1g, dln1b);
        if !fault_is!(self.fault, BlockFault::DropSkipGradient) {
            add_into(&mut dx, &dx1);
        }
        pool::give(dh1);
        pool::give(dx1);
        Ok((dx, dp))
    }

    fn forward(&self, x: &[f32], p: &[f32]) -> Result<(Vec<f32>, Saved)> {
        if self.axes.inner == 1 {
            return self.forward_seq(x, p);
        }
        let d = self.shape.dim;
        let xt = self.axes.permute(x, d, false);
        let (yt, mut saved) = self.forward_seq(&xt, p)?;
        saved.x_seq = Some(xt);
        let y = self.axes.permute(&yt, d, true);
        pool::give(yt);
        Ok((y, saved))
    }

    fn backward(&self, x: &[f32], p: &[f32], dy: &[f32], s: &Saved) -> Result<(Vec<f32>, Vec<f32>)> {
        if self.axes.inner == 1 {
            return self.backward_seq(x, p, dy, s);
        }
        let d = self.shape.dim;
        let Some(xt) = s.x_seq.as_deref() else { bail!("{NAME}: the forward kept no permuted input") };
        let dyt = self.axes.permute(dy, d, false);
        let (dxt, dp) = self.backward_seq(xt, p, &dyt, s)?;
        pool::give(dyt);
        let dx = self.axes.permute(&dxt, d, true);
        pool::give(dxt);
        Ok((dx, dp))
    }

    fn check(&self, x_len: usize, p_len: usize) -> Result<()> {
        let d = self.shape.dim;
        if p_len != self.shape.param_len() {
            bail!("{NAME}: {p_len} parameter values, the block needs {}", self.shape.param_len());
        }
        if x_len != self.geo.outer * self.geo.seq * d {
            bail!("{NAME}: input of {x_len} values for {} sequences of {} tokens of width {d}", self.geo.outer, self.geo.seq);
        }
        for m in self.masks.iter().flatten() {
            if m.len() != x_len {
                bail!("{NAME}: a dropout mask of {} values for an input of {x_len}", m.len());
            }
        }
        Ok(())
    }
}

impl CustomOp2 for BlockOp {
    fn name(&self) -> &'static str {
        NAME
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let _timer = crate::prof::timer(crate::prof::Slot::BlockFwd);
        let (x, p) = (cpu_f32(NAME, s1, l1)?, cpu_f32(NAME, s2, l2)?);
        self.check(x.len(), p.len())?;
        let (y, saved) = self.forward(x, p)?;
        if let Some(old) = self.saved.lock().unwrap_or_else(|e| e.into_inner()).replace(saved) {
            old.give_back();
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, p: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let _timer = crate::prof::timer(crate::prof::Slot::BlockBwd);
        let grad = grad.contiguous()?;
        let (xg, pg, dyg) = (F32Guard::new(NAME, x)?, F32Guard::new(NAME, p)?, F32Guard::new(NAME, &grad)?);
        let (xs, ps, dys) = (xg.slice(), pg.slice(), dyg.slice());
        self.check(xs.len(), ps.len())?;
        let mut saved = self.saved.lock().unwrap_or_else(|e| e.into_inner());
        if saved.is_none() {
            // Only if the forward's buffers are gone (they are kept until the op is dropped).
            *saved = Some(self.forward(xs, ps)?.1);
        }
        let (dx, dp) = self.backward(xs, ps, dys, saved.as_ref().expect("set above"))?;
        drop((xg, pg, dyg));
        Ok((Some(tensor(dx, x.dims())?), Some(tensor(dp, p.dims())?)))
    }
}

/// The block over axis `seq_axis` of `x` [..., D] (`params` from [`flat_params`]): attention
/// runs over that axis, everything else per token. `bias` (only with `seq_axis` = rank - 2, the
/// IPST key padding) broadcasts to the scores [..., H, S, S]; `masks` are the two branches'
/// multipliers (dropout times drop path, one value per element of `x`, in the order of `x`
/// permuted to [..., S, D] as the reference's SJTT transposes it; `None` for none).
pub fn block(
    x: &Tensor,
    params: &Tensor,
    shape: BlockShape,
    bias: Option<&Tensor>,
    seq_axis: usize,
    masks: [Option<Vec<f32>>; 2],
) -> Result<Tensor> {
    apply(x, params, shape, bias, seq_axis, masks, BlockFault::None)
}

/// [`block`] with a deliberately wrong backward (tests only).
#[cfg(feature = "fault-injection")]
pub fn block_with_fault(
    x: &Tensor,
    params: &Tensor,
    shape: BlockShape,
    bias: Option<&Tensor>,
    seq_axis: usize,
    masks: [Option<Vec<f32>>; 2],
    fault: BlockFault,
) -> Result<Tensor> {
    apply(x, params, shape, bias, seq_axis, masks, fault)
}

fn apply(
    x: &Tensor,
    params: &Tensor,
    shape: BlockShape,
    bias: Option<&Tensor>,
    seq_axis: usize,
    masks: [Option<Vec<f32>>; 2],
    fault: BlockFault,
) -> Result<Tensor> {
    check_cpu_f32(NAME, x)?;
    check_cpu_f32(NAME, params)?;
    if !shape.supported() {
        bail!("{NAME}: needs AVX2+FMA, widths that are multiples of 8 and a supported head dim ({shape:?})");
    }
    let dims = x.dims();
    let r = dims.len();
    if r < 2 || dims[r - 1] != shape.dim || seq_axis + 1 >= r {
        bail!("{NAME}: x must be [..., S, ..., {}] with S at axis {seq_axis}, got {dims:?}", shape.dim);
    }
    let axes = SeqAxes { outer: dims[..seq_axis].iter().product(), seq: dims[seq_axis], inner: dims[seq_axis + 1..r - 1].iter().product() };
    let geo = Geometry {
        outer: axes.outer * axes.inner,
        heads: shape.heads,
        seq: axes.seq,
        dh: shape.dim / shape.heads,
        packing: Packing::Packed,
    };
    let bias = match bias {
        Some(_) if seq_axis + 2 != r => bail!("{NAME}: a bias needs attention over axis -2"),
        Some(b) => {
            check_cpu_f32(NAME, b)?;
            Some(CandleBias::new(b, &dims[..r - 2], &geo)?)
        }
        None => None,
    };
    let op = BlockOp { shape, geo, axes, bias, masks, saved: Mutex::new(None), fault };
    op.check(x.elem_count(), params.elem_count())?;
    x.contiguous()?.apply_op2(&params.contiguous()?, op)
}
