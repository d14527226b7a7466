//! Scaled dot-product attention for short sequences as one op with its own backward:
//! `softmax(q k^T * scale + bias) v` per (batch, head), `scale = 1 / sqrt(dh)`.
//!
//! Two layouts of q, k, v (all three the same shape, contiguous):
//! - heads first, `[..., H, S, dh]` ([`attention`]), and
//! - packed, `[..., S, H * dh]` ([`attention_packed`]): the layout a linear layer produces, so
//!   the head split and merge (two permute + contiguous copies per tensor and their backward
//!   copies in the reference) disappear; the output is `[..., S, H * dh]` as well.
//!
//! In both, every outer index owns one contiguous block of `H * S * dh` values of q, k, v and
//! the output; threads take whole outer indices.
//!
//! The optional additive bias broadcasts to the scores `[..., H, S, S]` (read through its
//! broadcast strides, never materialised) and gets no gradient.
//!
//! Forward per (outer, head): q (scaled, as the reference scales q before the product), k and v
//! are copied into small per-thread buffers padded to a multiple of 16 keys (padded keys get a
//! score of -inf, hence a weight of exactly 0), then for the head's whole [S, S] score matrix:
//! scores, `+ bias`, a max-subtracted softmax per row (`e / sum e`, as the reference), and `p v`.
//!
//! Backward: the probabilities are recomputed per head from q, k and the bias by the same code
//! (bit-identical to the forward's; nothing is stored: at the shipped config they would be about
//! 60 MB per layer). With `dO` the output gradient:
//!   dV = p^T dO, dP = dO V^T, D_i = sum_j p_ij dP_ij, dS = p * (dP - D_i),
//!   dQ = scale * dS K, dK = dS^T (scale * q).
//!
//! Kernels: for head dims that are a multiple of 8 on a CPU with AVX2+FMA, the intrinsics in
//! [`avx2`]; otherwise the portable loops in [`scalar`] (same algorithm, same faults; the tests
//! run both). This module is the op and the dispatch between them; what both share (geometry,
//! job, scratch) is in [`job`].

#[cfg(target_arch = "x86_64")]
mod avx2;
mod job;
mod scalar;

#[cfg(feature = "candle")]
use job::NAME;
#[cfg(feature = "candle")]
pub(crate) use job::{with_bias_rows, CandleBias};
pub(crate) use job::{BiasRows, BiasSpec, Geometry, Packing};
use job::{Job, Scratch};

#[cfg(feature = "fault-injection")]
pub use crate::fault::AttnFault;
#[cfg(not(feature = "fault-injection"))]
use crate::fault::AttnFault;
use crate::par::{for_parts, OutPtr};
use crate::simd;
#[cfg(feature = "candle")]
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
#[cfg(feature = "candle")]
use candle_core::{bail, CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

/// Outer blocks per thread below which one thread does the whole op.
const MIN_OUTER: usize = 4;

#[cfg(feature = "candle")]
struct AttentionOp {
    geo: Geometry,
    bias: Option<CandleBias>,
    fault: AttnFault,
    /// Use the portable kernels even where the AVX2 ones apply (tests).
    portable: bool,
}

/// `$f::<DH>(args)` for the run-time head dim: the kernels are compiled once per supported head
/// dim, so that their inner loops have constant bounds.
macro_rules! dispatch_dh {
    ($dh:expr, $f:ident, $($arg:expr),*) => {
        match $dh {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            4 => $f::<4>($($arg),*),
            8 => $f::<8>($($arg),*),
            16 => $f::<16>($($arg),*),
            32 => $f::<32>($($arg),*),
            64 => $f::<64>($($arg),*),
            _ => unreachable!("checked by supported_head_dim"),
        }
    };
}

fn run_fwd<const DH: usize>(job: &Job, out: &mut [f32], sc: &mut Scratch, portable: bool) {
    #[cfg(target_arch = "x86_64")]
    if !portable && DH % 8 == 0 && simd::has_avx2_fma() {
        // SAFETY: the CPU has the features, DH is a multiple of 8, `out` is the job's block.
        return unsafe { avx2::fwd_block::<DH>(job, out, sc) };
    }
    let _ = portable;
    scalar::fwd_block::<DH>(job, out, sc)
}

fn run_bwd<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch, portable: bool) {
    #[cfg(target_arch = "x86_64")]
    if !portable && DH % 8 == 0 && simd::has_avx2_fma() {
        // SAFETY: as in run_fwd.
        return unsafe { avx2::bwd_block::<DH>(job, dout, dq, dk, dv, sc) };
    }
    let _ = portable;
    scalar::bwd_block::<DH>(job, dout, dq, dk, dv, sc)
}

/// The forward over every outer block of q, k, v (each `geo.outer` blocks of `geo.block()`
/// values) into `out`, outer blocks split over threads.
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_all(
    geo: Geometry,
    rows: Option<&BiasRows>,
    fault: AttnFault,
    portable: bool,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
) {
    let blk = geo.block();
    let scale = 1.0 / (geo.dh as f32).sqrt();
    {
        let oo = OutPtr::new(out);
        for_parts(geo.outer, MIN_OUTER, |_, r| {
            let mut sc = Scratch::new(&geo);
            for b in r {
                let s = b * blk..(b + 1) * blk;
                let job = Job { geo, scale, q: &q[s.clone()], k: &k[s.clone()], v: &v[s.clone()], bias: rows, outer: b, fault };
                // SAFETY: each outer index owns its block.
                let o = unsafe { oo.range(s) };
                dispatch_dh!(geo.dh, run_fwd, &job, o, &mut sc, portable);
            }
        });
    }
}

/// The backward over every outer block: `dq`, `dk`, `dv` from `dout` (same layout as q).
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_all(
    geo: Geometry,
    rows: Option<&BiasRows>,
    fault: AttnFault,
    portable: bool,
    (q, k, v): (&[f32], &[f32], &[f32]),
    dout: &[f32],
    dq: &mut [f32],
    dk: &mut [f32],
    dv: &mut [f32],
) {
    let blk = geo.block();
    let scale = 1.0 / (geo.dh as f32).sqrt();
    {
        let (oq, ok, ov) = (OutPtr::new(dq), OutPtr::new(dk), OutPtr::new(dv));
        for_parts(geo.outer, MIN_OUTER, |_, r| {
            let mut sc = Scratch::new(&geo);
            for b in r {
                let s = b * blk..(b + 1) * blk;
                let job = Job { geo, scale, q: &q[s.clone()], k: &k[s.clone()], v: &v[s.clone()], bias: rows, outer: b, fault };
                // SAFETY: each outer index owns its block of every gradient.
                let (a, bb, c) = unsafe { (oq.range(s.clone()), ok.range(s.clone()), ov.range(s.clone())) };
                dispatch_dh!(geo.dh, run_bwd, &job, &dout[s.clone()], a, bb, c, &mut sc, portable);
            }
        });
    }
}

/// Head dims the fused kernel is compiled for.
pub fn supported_head_dim(dh: usize) -> bool {
    matches!(dh, 1 | 2 | 4 | 8 | 16 | 32 | 64)
}

#[cfg(feature = "candle")]
impl CustomOp3 for AttentionOp {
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
        let _timer = crate::prof::timer(crate::prof::Slot::AttentionFwd);
        let (q, k, v) = (cpu_f32(NAME, s1, l1)?, cpu_f32(NAME, s2, l2)?, cpu_f32(NAME, s3, l3)?);
        let mut y = vec![0f32; q.len()];
        with_bias_rows(self.bias.as_ref(), |rows| forward_all(self.geo, rows, self.fault, self.portable, q, k, v, &mut y))?;
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _timer = crate::prof::timer(crate::prof::Slot::AttentionBwd);
        let grad = grad.contiguous()?;
        let (qg, kg, vg, gg) = (F32Guard::new(NAME, q)?, F32Guard::new(NAME, k)?, F32Guard::new(NAME, v)?, F32Guard::new(NAME, &grad)?);
        let n = qg.slice().len();
        let (mut dq, mut dk, mut dv) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        with_bias_rows(self.bias.as_ref(), |rows| {
            backward_all(
                self.geo,
                rows,
                self.fault,
                self.portable,
                (qg.slice(), kg.slice(), vg.slice()),
                gg.slice(),
                &mut dq,
                &mut dk,
                &mut dv,
            )
        })?;
        drop((qg, kg, vg, gg));
        let dims = q.dims();
        Ok((Some(tensor(dq, dims)?), Some(tensor(dk, dims)?), Some(tensor(dv, dims)?)))
    }
}

#[cfg(feature = "candle")]
fn apply(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    bias: Option<&Tensor>,
    heads: Option<usize>,
    fault: AttnFault,
    portable: bool,
) -> Result<Tensor> {
    for t in [q, k, v] {
        check_cpu_f32(NAME, t)?;
    }
    if let Some(b) = bias {
        check_cpu_f32(NAME, b)?;
    }
    if q.dims() != k.dims() || q.dims() != v.dims() {
        bail!("{NAME}: q {:?}, k {:?} and v {:?} must have the same shape", q.dims(), k.dims(), v.dims());
    }
    let dims = q.dims();
    let r = dims.len();
    let (lead, geo) = match heads {
        None => {
            if r < 3 {
                bail!("{NAME}: q must be [..., H, S, dh], got {dims:?}");
            }
            let lead = &dims[..r - 3];
            (
                lead,
                Geometry {
                    outer: lead.iter().product(),
                    heads: dims[r - 3],
                    seq: dims[r - 2],
                    dh: dims[r - 1],
                    packing: Packing::HeadsFirst,
                },
            )
        }
        Some(h) => {
            if r < 2 || h == 0 || dims[r - 1] % h != 0 {
                bail!("{NAME}: q must be [..., S, H * dh] with {h} heads, got {dims:?}");
            }
            let lead = &dims[..r - 2];
            (lead, Geometry { outer: lead.iter().product(), heads: h, seq: dims[r - 2], dh: dims[r - 1] / h, packing: Packing::Packed })
        }
    };
    if !supported_head_dim(geo.dh) {
        bail!("{NAME}: head dim {} is not one of 1, 2, 4, 8, 16, 32, 64", geo.dh);
    }
    let bias = bias.map(|b| CandleBias::new(b, lead, &geo)).transpose()?;
    let (q, k, v) = (q.contiguous()?, k.contiguous()?, v.contiguous()?);
    q.apply_op3(&k, &v, AttentionOp { geo, bias, fault, portable })
}

#[cfg(feature = "candle")]
/// `softmax(q k^T / sqrt(dh) + bias) v` for q, k, v of shape `[..., H, S, dh]`; the bias
/// broadcasts to `[..., H, S, S]` and gets no gradient. f32 on the CPU only.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    apply(q, k, v, bias, None, AttnFault::None, false)
}

#[cfg(feature = "candle")]
/// The same for q, k, v of shape `[..., S, H * dh]` (heads interleaved in the last axis, as a
/// linear layer writes them), returning `[..., S, H * dh]`: exactly the reference's split heads,
/// attend, merge heads, without the copies.
pub fn attention_packed(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>, heads: usize) -> Result<Tensor> {
    apply(q, k, v, bias, Some(heads), AttnFault::None, false)
}

/// [`attention`] (`heads = None`) or [`attention_packed`] with a deliberately wrong backward
/// and/or the portable kernels forced (tests only).
#[cfg(all(feature = "fault-injection", feature = "candle"))]
pub fn attention_with_fault(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    bias: Option<&Tensor>,
    heads: Option<usize>,
    fault: AttnFault,
    portable: bool,
) -> Result<Tensor> {
    apply(q, k, v, bias, heads, fault, portable)
}
