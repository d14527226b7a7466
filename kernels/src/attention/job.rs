//! What the attention kernels share: the call's geometry (layout, sizes, bias strides), the
//! per-outer-block [`Job`] and the per-thread [`Scratch`] buffers. Kept apart from the kernels
//! so that the portable (`scalar`) and the AVX2 (`avx2`) kernels depend on it and not on each
//! other or on the op that dispatches between them.

use crate::fault::AttnFault;
#[cfg(feature = "candle")]
use candle_core::{bail, CpuStorage, Result, Storage, Tensor};

/// The op's name, as candle and the error messages show it.
#[cfg(feature = "candle")]
pub(crate) const NAME: &str = "fast-attention";
/// Keys are padded to a multiple of this (two AVX2 registers).
pub(crate) const W: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Packing {
    /// [..., H, S, dh]
    HeadsFirst,
    /// [..., S, H * dh]
    Packed,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Geometry {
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

/// Where the bias's values for the scores [outer..., H, S, S] are: an offset per outer index and
/// the strides over heads, queries and keys (0 along broadcast axes).
pub(crate) struct BiasSpec {
    pub outer_offsets: Vec<usize>,
    pub sh: usize,
    pub si: usize,
    pub sj: usize,
}

impl BiasSpec {
    /// From the offset of the first value and one stride per axis of [lead..., H, S, S].
    pub(crate) fn from_strides(lead: &[usize], start: usize, strides: &[usize], geo: &Geometry) -> Self {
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
        BiasSpec { outer_offsets, sh: strides[nl], si: strides[nl + 1], sj: strides[nl + 2] }
    }
}

/// A candle bias broadcast to the scores' shape (sharing the bias's storage), and its strides.
#[cfg(feature = "candle")]
pub(crate) struct CandleBias {
    view: Tensor,
    pub spec: BiasSpec,
}

#[cfg(feature = "candle")]
impl CandleBias {
    pub(crate) fn new(bias: &Tensor, lead: &[usize], geo: &Geometry) -> Result<Self> {
        let mut scores: Vec<usize> = lead.to_vec();
        scores.extend([geo.heads, geo.seq, geo.seq]);
        let view = bias.detach().broadcast_as(scores.as_slice())?;
        let (start, strides) = {
            let l = view.layout();
            (l.start_offset(), l.stride().to_vec())
        };
        Ok(CandleBias { spec: BiasSpec::from_strides(lead, start, &strides, geo), view })
    }
}

/// Per-thread buffers for one head (keys padded to `sp`, a multiple of `W`).
pub(crate) struct Scratch {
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
    pub(crate) fn new(geo: &Geometry) -> Self {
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

pub(crate) struct BiasRows<'a> {
    pub data: &'a [f32],
    pub spec: &'a BiasSpec,
}

/// Everything one outer block needs.
pub(crate) struct Job<'a> {
    pub geo: Geometry,
    pub scale: f32,
    pub q: &'a [f32],
    pub k: &'a [f32],
    pub v: &'a [f32],
    pub bias: Option<&'a BiasRows<'a>>,
    pub outer: usize,
    pub fault: AttnFault,
}

/// Runs `f` with the bias's rows (its storage read-locked meanwhile), or with `None`.
#[cfg(feature = "candle")]
pub(crate) fn with_bias_rows<R>(bias: Option<&CandleBias>, f: impl FnOnce(Option<&BiasRows>) -> R) -> Result<R> {
    let guard = bias.map(|b| b.view.storage_and_layout().0);
    let rows = match (bias, bias_data(&guard)?) {
        (Some(b), Some(data)) => Some(BiasRows { data, spec: &b.spec }),
        _ => None,
    };
    Ok(f(rows.as_ref()))
}

#[cfg(feature = "candle")]
fn bias_data<'a>(guard: &'a Option<candle_core::StorageRef<'a>>) -> Result<Option<&'a [f32]>> {
    match guard.as_deref() {
        None => Ok(None),
        Some(Storage::Cpu(CpuStorage::F32(v))) => Ok(Some(v.as_slice())),
        Some(_) => bail!("{NAME}: the bias must be f32 on the CPU"),
    }
}
