//! The forward of one pre-norm transformer block on plain slices, for inference engines (the
//! tract runtime's fused node): no candle, no gradients, no dropout, weights packed once.
//!
//! ```text
//! x1 = x + (attention(LN1(x) Wq + bq, LN1(x) Wk + bk, LN1(x) Wv + bv, bias) Wo + bo)
//! y  = x1 + (GELU(LN2(x1) W1 + b1) W2 + b2)
//! ```
//!
//! with the weights `W` stored [in, out] (the operand of ONNX's `MatMul(h, W^T)`), attention
//! over axis -2 of x [..., S, D] and the optional additive bias broadcasting to the scores
//! [..., H, S, S]. The same kernels as the training block (LayerNorm rows, the AVX2 gemm, the
//! packed attention, the vectorised erf GELU), always on the calling thread: the engine that
//! calls it decides the threading.

use crate::attention::{self, BiasRows, BiasSpec, Geometry, Packing};
use crate::fault::AttnFault;
use crate::{gelu, layer_norm, linear, pool};
use std::ops::Range;

#[derive(Debug, thiserror::Error)]
pub enum InferError {
    #[error("fused block: {0}")]
    Shape(String),
}

/// Static sizes of a block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockShape {
    pub dim: usize,
    pub hidden: usize,
    pub heads: usize,
    pub eps: f32,
}

/// Parameters of a block, in the order [`BlockWeights::new`] and the training block's
/// `flat_params` take them.
pub const PARAM_ORDER: [&str; PARTS] =
    ["ln1.gamma", "ln1.beta", "wq", "bq", "wk", "bk", "wv", "bv", "wo", "bo", "ln2.gamma", "ln2.beta", "w1", "b1", "w2", "b2"];
pub(crate) const PARTS: usize = 16;

impl BlockShape {
    pub(crate) fn sizes(&self) -> [usize; PARTS] {
        let (d, h) = (self.dim, self.hidden);
        [d, d, d * d, d, d * d, d, d * d, d, d * d, d, d, d, h * d, h, d * h, d]
    }

    pub(crate) fn ranges(&self) -> [Range<usize>; PARTS] {
        let mut start = 0;
        self.sizes().map(|n| {
            start += n;
            start - n..start
        })
    }

    /// Length of the flat parameter vector.
    pub fn param_len(&self) -> usize {
        self.sizes().iter().sum()
    }

    /// Whether the fused block runs on this CPU for these sizes.
    pub fn supported(&self) -> bool {
        cpu_supported()
            && self.dim % 8 == 0
            && self.hidden % 8 == 0
            && self.heads > 0
            && self.dim % self.heads == 0
            && attention::supported_head_dim(self.dim / self.heads)
    }
}

/// Whether this CPU runs the kernels (x86-64 with AVX2 and FMA, detected at run time).
pub fn cpu_supported() -> bool {
    cfg!(target_arch = "x86_64") && crate::simd::has_avx2_fma()
}

/// [`BlockShape::supported`].
pub fn supported(shape: &BlockShape) -> bool {
    shape.supported()
}

/// A block's parameters, flattened once: weights [in, out].
#[derive(Debug, Clone, PartialEq)]
pub struct BlockWeights {
    shape: BlockShape,
    flat: Vec<f32>,
}

impl BlockWeights {
    /// From the 16 parameters in [`PARAM_ORDER`], each checked against `shape`.
    pub fn new(shape: BlockShape, parts: &[&[f32]]) -> Result<Self, InferError> {
        if !shape.supported() {
            return Err(InferError::Shape(format!("{shape:?} does not run on this CPU (needs AVX2+FMA, widths multiples of 8)")));
        }
        if parts.len() != PARTS {
            return Err(InferError::Shape(format!("{} parameters given, a block has {PARTS}", parts.len())));
        }
        let mut flat = Vec::with_capacity(shape.param_len());
        for ((p, n), name) in parts.iter().zip(shape.sizes()).zip(PARAM_ORDER) {
            if p.len() != n {
                return Err(InferError::Shape(format!("parameter {name} has {} values, expected {n}", p.len())));
            }
            flat.extend_from_slice(p);
        }
        Ok(BlockWeights { shape, flat })
    }

    pub fn shape(&self) -> BlockShape {
        self.shape
    }

    fn part(&self, i: usize) -> &[f32] {
        &self.flat[self.shape.ranges()[i].clone()]
    }
}

/// An additive bias over the attention scores: `data` of shape `dims`, broadcasting (numpy
/// rules) to [lead..., H, S, S].
#[derive(Debug, Clone, Copy)]
pub struct ScoreBias<'a> {
    pub data: &'a [f32],
    pub dims: &'a [usize],
}

/// The block on x [lead..., S, D] into `out` (same shape).
pub fn block_forward(w: &BlockWeights, x: &[f32], dims: &[usize], bias: Option<ScoreBias>, out: &mut [f32]) -> Result<(), InferError> {
    let BlockShape { dim: d, hidden: hd, heads, eps } = w.shape;
    let r = dims.len();
    if r < 2 || dims[r - 1] != d || x.len() != dims.iter().product::<usize>() || out.len() != x.len() {
        return Err(InferError::Shape(format!("input {dims:?} ({} values, output {}) is not [..., S, {d}]", x.len(), out.len())));
    }
    let lead = &dims[..r - 2];
    let geo = Geometry { outer: lead.iter().product(), heads, seq: dims[r - 2], dh: d / heads, packing: Packing::Packed };
    let spec = bias.map(|b| broadcast_spec(b.dims, lead, &geo)).transpose()?;
    let rows = match (&spec, bias) {
        (Some(spec), Some(b)) => {
            if b.data.len() != b.dims.iter().product::<usize>() {
                return Err(InferError::Shape(format!("bias of {} values for dims {:?}", b.data.len(), b.dims)));
            }
            Some(BiasRows { data: b.data, spec })
        }
        _ => None,
    };
    let m = x.len() / d;
    if m == 0 {
        return Ok(());
    }
    crate::par::serial(|| {
        let p = |i: usize| w.part(i);
        let mut h = pool::take(m * d);
        layer_norm::fwd_rows(x, p(0), p(1), eps, &mut h);
        let (mut q, mut k, mut v) = (pool::take(m * d), pool::take(m * d), pool::take(m * d));
        linear::times_into(&h, p(2), Some(p(3)), &mut q, d, d, false);
        linear::times_into(&h, p(4), Some(p(5)), &mut k, d, d, false);
        linear::times_into(&h, p(6), Some(p(7)), &mut v, d, d, false);
        // h takes the attention's output, q the projection's.
        attention::forward_all(geo, rows.as_ref(), AttnFault::None, false, &q, &k, &v, &mut h);
        linear::times_into(&h, p(8), Some(p(9)), &mut q, d, d, false);
        add(x, &q, out);
        layer_norm::fwd_rows(out, p(10), p(11), eps, &mut h);
        let (mut f, mut g) = (pool::take(m * hd), pool::take(m * hd));
        linear::times_into(&h, p(12), Some(p(13)), &mut f, d, hd, false);
        gelu::fwd(&f, &mut g);
        linear::times_into(&g, p(14), Some(p(15)), &mut q, hd, d, false);
        add_into(out, &q);
        for b in [h, q, k, v, f, g] {
            pool::give(b);
        }
    });
    Ok(())
}

fn add(a: &[f32], b: &[f32], out: &mut [f32]) {
    for ((o, a), b) in out.iter_mut().zip(a).zip(b) {
        *o = *a + *b;
    }
}

fn add_into(y: &mut [f32], x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += *x;
    }
}

/// The strides that read a bias of `dims` as the scores [lead..., H, S, S] (0 along broadcast
/// axes).
fn broadcast_spec(dims: &[usize], lead: &[usize], geo: &Geometry) -> Result<BiasSpec, InferError> {
    let mut scores = lead.to_vec();
    scores.extend([geo.heads, geo.seq, geo.seq]);
    if dims.len() > scores.len() {
        return Err(InferError::Shape(format!("a bias of rank {} for scores {scores:?}", dims.len())));
    }
    let own: Vec<usize> = {
        let mut s = vec![1usize; dims.len()];
        for a in (0..dims.len().saturating_sub(1)).rev() {
            s[a] = s[a + 1] * dims[a + 1];
        }
        s
    };
    let skip = scores.len() - dims.len();
    let mut strides = vec![0usize; scores.len()];
    for (a, &n) in scores.iter().enumerate().skip(skip) {
        let b = a - skip;
        strides[a] = match dims[b] {
            1 => 0,
            v if v == n => own[b],
            v => {
                return Err(InferError::Shape(format!(
                    "a bias of dims {dims:?} does not broadcast to the scores {scores:?} (axis {a}: {v})"
                )))
            }
        };
    }
    Ok(BiasSpec::from_strides(lead, 0, &strides, geo))
}
