//! The operation set the lifter's forward pass is written in.
//!
//! A `Graph` is either an executor (candle tensors, see `CandleGraph`) or an emitter (ONNX
//! nodes, in the exporter crate). The forward may only use what is here, and may never read a
//! batch, frame or person count: those stay symbolic in the exported graph. Static sizes (K, D,
//! heads) come from the config.

use candle_core::Tensor;

#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("graph emission: {0}")]
    Emit(String),
}

pub type GResult<T> = std::result::Result<T, GraphError>;

/// One target dimension of a reshape: copy the input's (ONNX `0`), infer (ONNX `-1`, at most
/// one per reshape), or a static size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    Keep,
    Infer,
    Fixed(usize),
}

/// A named parameter: the name is its key in safetensors and its initializer name in ONNX.
#[derive(Debug, Clone)]
pub struct Param {
    pub name: String,
    pub value: Tensor,
}

/// `y = x W^T + b` with W stored [out, in] (candle's layout).
#[derive(Debug, Clone)]
pub struct LinearParams {
    pub weight: Param,
    pub bias: Param,
}

#[derive(Debug, Clone)]
pub struct LayerNormParams {
    pub gamma: Param,
    pub beta: Param,
    pub eps: f64,
}

/// Multi-head self-attention's projections (each `dim -> dim`) over `heads` heads, and the
/// dropout on its output.
#[derive(Debug, Clone)]
pub struct AttentionParams {
    pub q: LinearParams,
    pub k: LinearParams,
    pub v: LinearParams,
    pub out: LinearParams,
    pub heads: usize,
    pub dim: usize,
    pub dropout: f64,
}

/// A two-layer MLP with exact GELU, `fc2(GELU(fc1(x)))`, and the dropout on its output.
#[derive(Debug, Clone)]
pub struct MlpParams {
    pub fc1: LinearParams,
    pub fc2: LinearParams,
    pub dropout: f64,
}

/// A pre-norm transformer block, `x + attn(norm1(x))` then `x + mlp(norm2(x))`, each branch
/// with stochastic depth at rate `drop_path`. Described here, in the operation set, so that a
/// target can run a whole block in one piece ([`Graph::fused_block`]) without knowing the model.
#[derive(Debug, Clone)]
pub struct BlockParams {
    pub norm1: LayerNormParams,
    pub attn: AttentionParams,
    pub norm2: LayerNormParams,
    pub mlp: MlpParams,
    pub drop_path: f64,
}

/// The element-wise f32 operations (numpy broadcasting). Each is defined here once: its arity,
/// its candle execution ([`Elementwise::candle`]) and its ONNX operator
/// ([`Elementwise::onnx_op`]). Adding one is a variant, an entry in [`Elementwise::ALL`] and
/// an arm in each match below (the compiler asks for both); every executor and the exporter take
/// it through [`Graph::elementwise`] unchanged, and `export/tests/elementwise.rs` runs each op of
/// `ALL` in candle, in the fused executor and, exported, in tract. The runtime accepts only the
/// ONNX ops of `potr3d_core::contract::OPS` (`export/tests/contract.rs` keeps the two in step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Elementwise {
    Add,
    Sub,
    Mul,
    Div,
    Sqrt,
}

impl Elementwise {
    pub const ALL: &'static [Elementwise] = &[Elementwise::Add, Elementwise::Sub, Elementwise::Mul, Elementwise::Div, Elementwise::Sqrt];

    pub fn arity(self) -> usize {
        match self {
            Elementwise::Add | Elementwise::Sub | Elementwise::Mul | Elementwise::Div => 2,
            Elementwise::Sqrt => 1,
        }
    }

    /// The ONNX operator (default domain) with the same semantics.
    pub fn onnx_op(self) -> &'static str {
        match self {
            Elementwise::Add => "Add",
            Elementwise::Sub => "Sub",
            Elementwise::Mul => "Mul",
            Elementwise::Div => "Div",
            Elementwise::Sqrt => "Sqrt",
        }
    }

    /// The op on candle tensors (differentiable).
    pub fn candle(self, xs: &[&Tensor]) -> GResult<Tensor> {
        if xs.len() != self.arity() {
            return Err(GraphError::Emit(format!("{self:?} takes {} operands, given {}", self.arity(), xs.len())));
        }
        Ok(match self {
            Elementwise::Add => xs[0].broadcast_add(xs[1])?,
            Elementwise::Sub => xs[0].broadcast_sub(xs[1])?,
            Elementwise::Mul => xs[0].broadcast_mul(xs[1])?,
            Elementwise::Div => xs[0].broadcast_div(xs[1])?,
            Elementwise::Sqrt => xs[0].sqrt()?,
        })
    }
}

pub trait Graph {
    type T: Clone;

    // Values.
    fn param(&mut self, p: &Param) -> GResult<Self::T>;
    /// A rank-0 f32 constant (broadcasts against anything).
    fn scalar(&mut self, v: f32) -> GResult<Self::T>;
    fn rank(&self, x: &Self::T) -> usize;

    // Layout.
    fn reshape(&mut self, x: &Self::T, dims: &[Dim]) -> GResult<Self::T>;
    fn transpose(&mut self, x: &Self::T, perm: &[usize]) -> GResult<Self::T>;
    /// `x[..., start..end, ...]` along `axis`.
    fn slice(&mut self, x: &Self::T, axis: usize, start: usize, end: usize) -> GResult<Self::T>;
    /// The first `like.dim(like_axis)` rows (axis 0) of `table`.
    fn slice_rows_like(&mut self, table: &Self::T, like: &Self::T, like_axis: usize) -> GResult<Self::T>;
    fn concat(&mut self, xs: &[&Self::T], axis: usize) -> GResult<Self::T>;
    /// Broadcasts `x` to the shape of `like`.
    fn expand_like(&mut self, x: &Self::T, like: &Self::T) -> GResult<Self::T>;

    // Arithmetic with numpy broadcasting: one entry point for every op of [`Elementwise`].
    fn elementwise(&mut self, op: Elementwise, xs: &[&Self::T]) -> GResult<Self::T>;
    fn add(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T> {
        self.elementwise(Elementwise::Add, &[a, b])
    }
    fn sub(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T> {
        self.elementwise(Elementwise::Sub, &[a, b])
    }
    fn mul(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T> {
        self.elementwise(Elementwise::Mul, &[a, b])
    }
    fn div(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T> {
        self.elementwise(Elementwise::Div, &[a, b])
    }
    /// Element-wise square root.
    fn sqrt(&mut self, x: &Self::T) -> GResult<Self::T> {
        self.elementwise(Elementwise::Sqrt, &[x])
    }
    /// Batched matrix product over the last two axes; both operands have the same rank.
    fn matmul(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T>;
    fn softmax_last(&mut self, x: &Self::T) -> GResult<Self::T>;
    /// Max over the last axis, kept as size 1.
    fn reduce_max_last(&mut self, x: &Self::T) -> GResult<Self::T>;
    /// Sum over `axis`, kept as size 1.
    fn reduce_sum(&mut self, x: &Self::T, axis: usize) -> GResult<Self::T>;
    /// Element-wise `a >= b` as a boolean tensor.
    fn greater_equal(&mut self, a: &Self::T, b: &Self::T) -> GResult<Self::T>;
    /// Boolean to f32 (1.0 / 0.0).
    fn to_f32(&mut self, cond: &Self::T) -> GResult<Self::T>;
    /// `cond ? a : b`, broadcasting all three.
    fn select(&mut self, cond: &Self::T, a: &Self::T, b: &Self::T) -> GResult<Self::T>;

    // Layers with a fused form in the target.
    fn linear(&mut self, x: &Self::T, p: &LinearParams) -> GResult<Self::T>;
    fn layer_norm(&mut self, x: &Self::T, p: &LayerNormParams) -> GResult<Self::T>;
    /// Exact (erf) GELU.
    fn gelu(&mut self, x: &Self::T) -> GResult<Self::T>;
    /// Dropout; the identity outside training.
    fn dropout(&mut self, x: &Self::T, p: f64) -> GResult<Self::T>;
    /// Stochastic depth on a residual branch `x` of shape [B, ...]: each batch item's branch is
    /// dropped with probability `p`; the identity outside training.
    fn drop_path(&mut self, x: &Self::T, p: f64) -> GResult<Self::T>;

    /// A whole transformer block in one piece, attending over axis `seq_axis` of `x` (the
    /// block's other axes are per token), where the target has a fused form of it; `None` (the
    /// default) makes the caller compose the block from the operations here.
    fn fused_block(&mut self, _block: &BlockParams, _x: &Self::T, _bias: Option<&Self::T>, _seq_axis: usize) -> GResult<Option<Self::T>> {
        Ok(None)
    }

    /// Multi-head scaled dot-product attention over axis -2 of `q`, `k`, `v` ([..., S, D]),
    /// with an optional additive `bias` broadcastable to the scores [..., H, S, S].
    /// Provided in terms of the primitives above so every target computes the same thing;
    /// an emitter may override it to emit a fused form.
    fn attention(&mut self, q: &Self::T, k: &Self::T, v: &Self::T, bias: Option<&Self::T>, heads: usize, dim: usize) -> GResult<Self::T>
    where
        Self: Sized,
    {
        scaled_dot_product_attention(self, q, k, v, bias, heads, dim)
    }
}

/// The reference attention: split heads, softmax(q k^T / sqrt(dh) + bias) v, merge heads.
pub fn scaled_dot_product_attention<G: Graph>(
    g: &mut G,
    q: &G::T,
    k: &G::T,
    v: &G::T,
    bias: Option<&G::T>,
    heads: usize,
    dim: usize,
) -> GResult<G::T> {
    // q, k, v: [lead..., S, D], rank r.
    let r = g.rank(q);
    let dh = dim / heads;
    // [lead..., S, D] -> [lead..., S, H, dh] (rank r + 1)
    let mut split: Vec<Dim> = vec![Dim::Keep; r - 1];
    split.extend([Dim::Fixed(heads), Dim::Fixed(dh)]);
    // -> [lead..., H, S, dh]: swap axes r-2 (S) and r-1 (H).
    let mut perm: Vec<usize> = (0..r + 1).collect();
    perm.swap(r - 2, r - 1);
    let heads_first = |g: &mut G, x: &G::T| -> GResult<G::T> {
        let x = g.reshape(x, &split)?;
        g.transpose(&x, &perm)
    };
    let qh = heads_first(g, q)?;
    let kh = heads_first(g, k)?;
    let vh = heads_first(g, v)?;
    let scale = g.scalar(1.0 / (dh as f32).sqrt())?;
    let qh = g.mul(&qh, &scale)?;
    // k^T: [..., H, S, dh] -> [..., H, dh, S]
    let mut kt_perm: Vec<usize> = (0..r + 1).collect();
    kt_perm.swap(r - 1, r);
    let kt = g.transpose(&kh, &kt_perm)?;
    let mut scores = g.matmul(&qh, &kt)?; // [..., H, S, S]
    if let Some(b) = bias {
        scores = g.add(&scores, b)?;
    }
    let weights = g.softmax_last(&scores)?;
    let out = g.matmul(&weights, &vh)?; // [..., H, S, dh]
                                        // [..., H, S, dh] -> [..., S, H, dh] -> [..., S, D]
    let out = g.transpose(&out, &perm)?; // the swap of H and S is its own inverse
    let mut merge: Vec<Dim> = vec![Dim::Keep; r - 1];
    merge.push(Dim::Fixed(dim));
    g.reshape(&out, &merge)
}
