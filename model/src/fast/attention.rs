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
//! `attention_avx2`; otherwise the portable loops below (same algorithm, same faults; the tests
//! run both).

use super::par::{for_parts, OutPtr};
use super::simd;
use super::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
use candle_core::{bail, CpuStorage, CustomOp3, Layout, Result, Shape, Storage, Tensor};

const NAME: &str = "fast-attention";
const MIN_OUTER: usize = 4;
/// Keys are padded to a multiple of this (two AVX2 registers).
pub(super) const W: usize = 16;

/// A deliberately wrong backward, for negative controls in tests.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttnFault {
    None,
    /// dK from dS instead of dS^T (`dK_i += dS_ij q_j`).
    TransposedDk,
    /// The softmax backward without the `- D_i` term.
    MissingSoftmaxCorrection,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Packing {
    /// [..., H, S, dh]
    HeadsFirst,
    /// [..., S, H * dh]
    Packed,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Geometry {
    pub outer: usize,
    pub heads: usize,
    pub seq: usize,
    pub dh: usize,
    pub packing: Packing,
}

impl Geometry {
    pub fn block(&self) -> usize {
        self.heads * self.seq * self.dh
    }
    /// Offset of (h, s, 0) inside an outer block.
    #[inline(always)]
    pub fn at(&self, h: usize, s: usize) -> usize {
        match self.packing {
            Packing::HeadsFirst => (h * self.seq + s) * self.dh,
            Packing::Packed => s * self.heads * self.dh + h * self.dh,
        }
    }
    pub fn padded(&self) -> usize {
        self.seq.div_ceil(W) * W
    }
}

/// The bias as a strided view over the scores [outer..., H, S, S].
pub(super) struct BiasSpec {
    /// `bias` broadcast to the scores' shape (shares the bias's storage).
    view: Tensor,
    pub outer_offsets: Vec<usize>,
    pub sh: usize,
    pub si: usize,
    pub sj: usize,
}

impl BiasSpec {
    pub(super) fn new(bias: &Tensor, lead: &[usize], geo: &Geometry) -> Result<Self> {
        let mut scores: Vec<usize> = lead.to_vec();
        scores.extend([geo.heads, geo.seq, geo.seq]);
        let view = bias.detach().broadcast_as(scores.as_slice())?;
        let (start, strides) = {
            let l = view.layout();
            (l.start_offset(), l.stride().to_vec())
        };
        let nl = lead.len();
        let mut outer_offsets = Vec::with_capacity(geo.outer);
        for b in 0..geo.outer {
            let (mut rem, mut off) = (b, start);
            for a in (0..nl).rev() {
                off += (rem % lead[a]) * strides[a];
                rem /= lead[a];
            }
            outer_offsets.push(off);
        }
        Ok(BiasSpec { view, outer_offsets, sh: strides[nl], si: strides[nl + 1], sj: strides[nl + 2] })
    }
}

struct AttentionOp {
    geo: Geometry,
    bias: Option<BiasSpec>,
    fault: AttnFault,
    /// Use the portable kernels even where the AVX2 ones apply (tests).
    portable: bool,
}

/// Per-thread buffers for one head (keys padded to `sp`, a multiple of `W`).
pub(super) struct Scratch {
    pub qs: Vec<f32>,
    pub ks: Vec<f32>,
    pub kt: Vec<f32>,
    pub vs: Vec<f32>,
    pub vt: Vec<f32>,
    /// Probabilities [S, sp].
    pub p: Vec<f32>,
    /// dP, then dS [S, sp].
    pub dp: Vec<f32>,
    pub dout: Vec<f32>,
    pub dk: Vec<f32>,
    pub dv: Vec<f32>,
    /// The AVX2 kernels' transposed operands, [dh, sq] with sq the query count rounded up to
    /// 8 (padded columns stay zero): scaled q, dO, and the output or dQ.
    pub qt: Vec<f32>,
    pub dot: Vec<f32>,
    pub ot: Vec<f32>,
}

impl Scratch {
    pub(super) fn new(geo: &Geometry) -> Self {
        let (sp, dh) = (geo.padded(), geo.dh);
        let z = |n: usize| vec![0f32; n];
        Scratch {
            qs: z(sp * dh),
            ks: z(sp * dh),
            kt: z(sp * dh),
            vs: z(sp * dh),
            vt: z(sp * dh),
            p: z(geo.seq * sp),
            dp: z(geo.seq * sp),
            dout: z(sp * dh),
            dk: z(sp * dh),
            dv: z(sp * dh),
            qt: z(dh * sp),
            dot: z(dh * sp),
            ot: z(dh * sp),
        }
    }
}

pub(super) struct BiasRows<'a> {
    pub data: &'a [f32],
    pub spec: &'a BiasSpec,
}

/// Everything one outer block needs.
pub(super) struct Job<'a> {
    pub geo: Geometry,
    pub scale: f32,
    pub q: &'a [f32],
    pub k: &'a [f32],
    pub v: &'a [f32],
    pub bias: Option<&'a BiasRows<'a>>,
    pub outer: usize,
    pub fault: AttnFault,
}

#[inline(always)]
pub(super) fn load_head<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch, with_ks: bool, with_vt: bool) {
    let (geo, sp) = (job.geo, job.geo.padded());
    for s in 0..geo.seq {
        let o = geo.at(h, s);
        let (q, k, v) = (&job.q[o..o + DH], &job.k[o..o + DH], &job.v[o..o + DH]);
        for d in 0..DH {
            sc.qs[s * DH + d] = q[d] * job.scale;
            sc.kt[d * sp + s] = k[d];
        }
        if with_ks {
            sc.ks[s * DH..(s + 1) * DH].copy_from_slice(k);
        }
        sc.vs[s * DH..(s + 1) * DH].copy_from_slice(v);
        if with_vt {
            for d in 0..DH {
                sc.vt[d * sp + s] = v[d];
            }
        }
    }
}

/// `out[i, :] = a[i, :] b` for `a` [S, DH] and `bt` = b^T [DH, sp]: out [S, sp].
#[inline(always)]
fn rows_times_t<const DH: usize>(a: &[f32], bt: &[f32], n: usize, sp: usize, out: &mut [f32]) {
    for i in 0..n {
        let ai: [f32; DH] = a[i * DH..(i + 1) * DH].try_into().unwrap();
        let row = &mut out[i * sp..(i + 1) * sp];
        row.fill(0.0);
        for d in 0..DH {
            let x = ai[d];
            for (r, b) in row.iter_mut().zip(&bt[d * sp..(d + 1) * sp]) {
                *r += x * *b;
            }
        }
    }
}

/// `sum_j c[j] m[j, :]` for `c` [sp] and `m` [sp, DH] (rows past S are zero).
#[inline(always)]
fn combine<const DH: usize>(c: &[f32], m: &[f32], sp: usize) -> [f32; DH] {
    let mut acc = [[0f32; DH]; 4];
    for j in (0..sp).step_by(4) {
        for u in 0..4 {
            let cj = c[j + u];
            let r = &m[(j + u) * DH..(j + u + 1) * DH];
            for d in 0..DH {
                acc[u][d] += cj * r[d];
            }
        }
    }
    let mut out = [0f32; DH];
    for d in 0..DH {
        out[d] = (acc[0][d] + acc[1][d]) + (acc[2][d] + acc[3][d]);
    }
    out
}

/// `m[j, :] += c[j] v` for j < n.
#[inline(always)]
fn rank1<const DH: usize>(c: &[f32], v: &[f32; DH], n: usize, m: &mut [f32]) {
    for j in 0..n {
        let cj = c[j];
        let r = &mut m[j * DH..(j + 1) * DH];
        for d in 0..DH {
            r[d] += cj * v[d];
        }
    }
}

/// The probabilities of head `h` into `sc.p` [S, sp] (padded keys get exactly 0).
#[inline(always)]
fn probabilities<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch) {
    let (geo, sp) = (job.geo, job.geo.padded());
    let n = geo.seq;
    rows_times_t::<DH>(&sc.qs, &sc.kt, n, sp, &mut sc.p);
    for i in 0..n {
        let row = &mut sc.p[i * sp..(i + 1) * sp];
        if let Some(b) = job.bias {
            let base = b.spec.outer_offsets[job.outer] + h * b.spec.sh + i * b.spec.si;
            let sj = b.spec.sj;
            if sj == 1 {
                for (r, x) in row[..n].iter_mut().zip(&b.data[base..base + n]) {
                    *r += *x;
                }
            } else {
                for (j, r) in row[..n].iter_mut().enumerate() {
                    *r += b.data[base + j * sj];
                }
            }
        }
        row[n..].fill(f32::NEG_INFINITY);
        let m = simd::max(row);
        for x in row.iter_mut() {
            *x = simd::exp(*x - m);
        }
        let total = simd::sum(row);
        for x in row.iter_mut() {
            *x /= total;
        }
    }
}

#[inline(always)]
fn fwd_block<const DH: usize>(job: &Job, out: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let sp = geo.padded();
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, false, false);
        probabilities::<DH>(job, h, sc);
        for i in 0..geo.seq {
            let o = combine::<DH>(&sc.p[i * sp..(i + 1) * sp], &sc.vs, sp);
            out[geo.at(h, i)..geo.at(h, i) + DH].copy_from_slice(&o);
        }
    }
}

#[inline(always)]
fn bwd_block<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let (n, sp) = (geo.seq, geo.padded());
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, true, true);
        probabilities::<DH>(job, h, sc);
        for i in 0..n {
            let o = geo.at(h, i);
            sc.dout[i * DH..(i + 1) * DH].copy_from_slice(&dout[o..o + DH]);
        }
        // dP = dO V^T
        rows_times_t::<DH>(&sc.dout, &sc.vt, n, sp, &mut sc.dp);
        sc.dk.fill(0.0);
        sc.dv.fill(0.0);
        for i in 0..n {
            let (p, ds) = (&sc.p[i * sp..(i + 1) * sp], &mut sc.dp[i * sp..(i + 1) * sp]);
            // dS_i = p_i * (dP_i - D_i)
            let di = if job.fault == AttnFault::MissingSoftmaxCorrection { 0.0 } else { simd::dot(p, ds) };
            for (s, &pj) in ds.iter_mut().zip(p) {
                *s = pj * (*s - di);
            }
            // dV += p_i^T dO_i
            let go: [f32; DH] = sc.dout[i * DH..(i + 1) * DH].try_into().unwrap();
            rank1::<DH>(p, &go, n, &mut sc.dv);
            // dQ_i = scale * dS_i K
            let g = combine::<DH>(ds, &sc.ks, sp);
            let o = &mut dq[geo.at(h, i)..geo.at(h, i) + DH];
            for d in 0..DH {
                o[d] = job.scale * g[d];
            }
            if job.fault == AttnFault::TransposedDk {
                // dK_i = sum_j dS_ij (scale q_j): the wrong orientation.
                let g = combine::<DH>(ds, &sc.qs, sp);
                sc.dk[i * DH..(i + 1) * DH].copy_from_slice(&g);
            } else {
                // dK += dS_i^T (scale q_i)
                let qi: [f32; DH] = sc.qs[i * DH..(i + 1) * DH].try_into().unwrap();
                rank1::<DH>(ds, &qi, n, &mut sc.dk);
            }
        }
        for s in 0..n {
            let o = geo.at(h, s);
            dk[o..o + DH].copy_from_slice(&sc.dk[s * DH..(s + 1) * DH]);
            dv[o..o + DH].copy_from_slice(&sc.dv[s * DH..(s + 1) * DH]);
        }
    }
}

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
        return unsafe { super::attention_avx2::fwd_block::<DH>(job, out, sc) };
    }
    let _ = portable;
    fwd_block::<DH>(job, out, sc)
}

fn run_bwd<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch, portable: bool) {
    #[cfg(target_arch = "x86_64")]
    if !portable && DH % 8 == 0 && simd::has_avx2_fma() {
        // SAFETY: as in run_fwd.
        return unsafe { super::attention_avx2::bwd_block::<DH>(job, dout, dq, dk, dv, sc) };
    }
    let _ = portable;
    bwd_block::<DH>(job, dout, dq, dk, dv, sc)
}

/// The forward over every outer block of q, k, v (each `geo.outer` blocks of `geo.block()`
/// values) into `out`, outer blocks split over threads.
#[allow(clippy::too_many_arguments)]
pub(super) fn forward_all(
    geo: Geometry,
    bias: Option<&BiasSpec>,
    fault: AttnFault,
    portable: bool,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let blk = geo.block();
    let scale = 1.0 / (geo.dh as f32).sqrt();
    with_bias_rows(bias, |rows| {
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
    })
}

/// The backward over every outer block: `dq`, `dk`, `dv` from `dout` (same layout as q).
#[allow(clippy::too_many_arguments)]
pub(super) fn backward_all(
    geo: Geometry,
    bias: Option<&BiasSpec>,
    fault: AttnFault,
    portable: bool,
    (q, k, v): (&[f32], &[f32], &[f32]),
    dout: &[f32],
    dq: &mut [f32],
    dk: &mut [f32],
    dv: &mut [f32],
) -> Result<()> {
    let blk = geo.block();
    let scale = 1.0 / (geo.dh as f32).sqrt();
    with_bias_rows(bias, |rows| {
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
    })
}

/// Runs `f` with the bias's rows (its storage read-locked meanwhile), or with `None`.
fn with_bias_rows(bias: Option<&BiasSpec>, f: impl FnOnce(Option<&BiasRows>)) -> Result<()> {
    let guard = bias.map(|b| b.view.storage_and_layout().0);
    let rows = match (bias, bias_data(&guard)?) {
        (Some(spec), Some(data)) => Some(BiasRows { data, spec }),
        _ => None,
    };
    f(rows.as_ref());
    Ok(())
}

/// Head dims the fused kernel is compiled for.
pub fn supported_head_dim(dh: usize) -> bool {
    matches!(dh, 1 | 2 | 4 | 8 | 16 | 32 | 64)
}

fn bias_data<'a>(guard: &'a Option<candle_core::StorageRef<'a>>) -> Result<Option<&'a [f32]>> {
    match guard.as_deref() {
        None => Ok(None),
        Some(Storage::Cpu(CpuStorage::F32(v))) => Ok(Some(v.as_slice())),
        Some(_) => bail!("{NAME}: the bias must be f32 on the CPU"),
    }
}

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
        let _timer = super::prof::timer(super::prof::Slot::AttentionFwd);
        let (q, k, v) = (cpu_f32(NAME, s1, l1)?, cpu_f32(NAME, s2, l2)?, cpu_f32(NAME, s3, l3)?);
        let mut y = vec![0f32; q.len()];
        forward_all(self.geo, self.bias.as_ref(), self.fault, self.portable, q, k, v, &mut y)?;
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
        let _timer = super::prof::timer(super::prof::Slot::AttentionBwd);
        let grad = grad.contiguous()?;
        let (qg, kg, vg, gg) = (F32Guard::new(NAME, q)?, F32Guard::new(NAME, k)?, F32Guard::new(NAME, v)?, F32Guard::new(NAME, &grad)?);
        let n = qg.slice().len();
        let (mut dq, mut dk, mut dv) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        backward_all(
            self.geo,
            self.bias.as_ref(),
            self.fault,
            self.portable,
            (qg.slice(), kg.slice(), vg.slice()),
            gg.slice(),
            &mut dq,
            &mut dk,
            &mut dv,
        )?;
        drop((qg, kg, vg, gg));
        let dims = q.dims();
        Ok((Some(tensor(dq, dims)?), Some(tensor(dk, dims)?), Some(tensor(dv, dims)?)))
    }
}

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
    let bias = bias.map(|b| BiasSpec::new(b, lead, &geo)).transpose()?;
    let (q, k, v) = (q.contiguous()?, k.contiguous()?, v.contiguous()?);
    q.apply_op3(&k, &v, AttentionOp { geo, bias, fault, portable })
}

/// `softmax(q k^T / sqrt(dh) + bias) v` for q, k, v of shape `[..., H, S, dh]`; the bias
/// broadcasts to `[..., H, S, S]` and gets no gradient. f32 on the CPU only.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    apply(q, k, v, bias, None, AttnFault::None, false)
}

/// The same for q, k, v of shape `[..., S, H * dh]` (heads interleaved in the last axis, as a
/// linear layer writes them), returning `[..., S, H * dh]`: exactly the reference's split heads,
/// attend, merge heads, without the copies.
pub fn attention_packed(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>, heads: usize) -> Result<Tensor> {
    apply(q, k, v, bias, Some(heads), AttnFault::None, false)
}

/// [`attention`] (`heads = None`) or [`attention_packed`] with a deliberately wrong backward
/// and/or the portable kernels forced (tests only).
#[doc(hidden)]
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
