//! `FastCandleGraph`: the reference executor with linear layers, LayerNorm, GELU, attention and
//! whole transformer blocks replaced by the fused ops of `potr3d_kernels`. Everything else
//! (dropout and drop path with their generator included) is the inner [`CandleGraph`]'s, so a
//! training run draws the same masks in the same order.

use crate::candle_graph::CandleGraph;
use crate::graph::{scaled_dot_product_attention, BlockParams, Dim, Elementwise, GResult, Graph, LayerNormParams, LinearParams, Param};
use candle_core::{Device, Tensor};
use potr3d_core::rng::Rng;
use potr3d_kernels::block::{self as fused, BlockShape};
use potr3d_kernels::{attention, gelu, layer_norm, linear, pool, rows};

pub struct FastCandleGraph {
    pub inner: CandleGraph,
    /// Run each transformer block as one fused op (`potr3d_kernels::block`) where it applies;
    /// off, the blocks are composed of the per-layer fused ops (a lever the training bench
    /// measures).
    pub fused_blocks: bool,
}

impl FastCandleGraph {
    /// Inference: dropout and drop path off.
    pub fn inference(device: &Device) -> Self {
        FastCandleGraph { inner: CandleGraph::inference(device), fused_blocks: true }
    }

    /// Training: dropout and drop path on, their masks drawn from `rng` (as `CandleGraph`).
    pub fn training(device: &Device, rng: Rng) -> Self {
        FastCandleGraph { inner: CandleGraph::training(device, rng), fused_blocks: true }
    }

    /// The same graph with whole-block fusion switched on or off.
    pub fn with_fused_blocks(mut self, on: bool) -> Self {
        self.fused_blocks = on;
        self
    }

    /// One residual branch's multipliers for a block input of `n` values and `batch` items:
    /// its dropout mask times its drop-path mask, drawn in the reference's order (dropout
    /// first); `None` outside training or with both rates 0.
    fn branch_mask(&mut self, n: usize, batch: usize, dropout: f64, drop_path: f64) -> Option<Vec<f32>> {
        if !self.inner.train {
            return None;
        }
        let drop = (dropout > 0.0).then(|| {
            let mut v = pool::take(n);
            self.inner.fill_keep_mask(&mut v, dropout);
            v
        });
        if drop_path <= 0.0 {
            return drop;
        }
        let mut path = vec![0f32; batch];
        self.inner.fill_keep_mask(&mut path, drop_path);
        let mut m = drop.unwrap_or_else(|| {
            let mut v = pool::take(n);
            v.fill(1.0);
            v
        });
        for (item, scale) in m.chunks_mut(n / batch).zip(&path) {
            for v in item {
                *v *= *scale;
            }
        }
        Some(m)
    }

    pub fn rng(&self) -> &Rng {
        self.inner.rng()
    }

    fn fused(&self, x: &Tensor) -> bool {
        x.device().is_cpu() && x.dtype() == candle_core::DType::F32
    }
}

impl Graph for FastCandleGraph {
    type T = Tensor;

    fn param(&mut self, p: &Param) -> GResult<Tensor> {
        self.inner.param(p)
    }
    fn scalar(&mut self, v: f32) -> GResult<Tensor> {
        self.inner.scalar(v)
    }
    fn rank(&self, x: &Tensor) -> usize {
        self.inner.rank(x)
    }
    fn reshape(&mut self, x: &Tensor, dims: &[Dim]) -> GResult<Tensor> {
        self.inner.reshape(x, dims)
    }
    fn transpose(&mut self, x: &Tensor, perm: &[usize]) -> GResult<Tensor> {
        self.inner.transpose(x, perm)
    }
    fn slice(&mut self, x: &Tensor, axis: usize, start: usize, end: usize) -> GResult<Tensor> {
        self.inner.slice(x, axis, start, end)
    }
    fn slice_rows_like(&mut self, table: &Tensor, like: &Tensor, like_axis: usize) -> GResult<Tensor> {
        self.inner.slice_rows_like(table, like, like_axis)
    }
    fn concat(&mut self, xs: &[&Tensor], axis: usize) -> GResult<Tensor> {
        self.inner.concat(xs, axis)
    }
    fn expand_like(&mut self, x: &Tensor, like: &Tensor) -> GResult<Tensor> {
        self.inner.expand_like(x, like)
    }
    fn elementwise(&mut self, op: Elementwise, xs: &[&Tensor]) -> GResult<Tensor> {
        // A row-broadcast operand of an Add (positional encodings, biases) gets its gradient in
        // one pass.
        if let (Elementwise::Add, [a, b]) = (op, xs) {
            if self.fused(a) && self.fused(b) && a.elem_count() != b.elem_count() {
                let (big, small) = if a.elem_count() > b.elem_count() { (a, b) } else { (b, a) };
                if let Some(y) = rows::add_rows(big, small)? {
                    return Ok(y);
                }
            }
        }
        self.inner.elementwise(op, xs)
    }
    fn matmul(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.matmul(a, b)
    }
    fn softmax_last(&mut self, x: &Tensor) -> GResult<Tensor> {
        self.inner.softmax_last(x)
    }
    fn reduce_max_last(&mut self, x: &Tensor) -> GResult<Tensor> {
        self.inner.reduce_max_last(x)
    }
    fn reduce_sum(&mut self, x: &Tensor, axis: usize) -> GResult<Tensor> {
        self.inner.reduce_sum(x, axis)
    }
    fn greater_equal(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.greater_equal(a, b)
    }
    fn to_f32(&mut self, cond: &Tensor) -> GResult<Tensor> {
        self.inner.to_f32(cond)
    }
    fn select(&mut self, cond: &Tensor, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        // One flag per row of `a` and a row-broadcast `b` (the mask token).
        let r = a.rank();
        let per_row = r >= 1 && cond.rank() == r && cond.dims()[..r - 1] == a.dims()[..r - 1] && cond.dims()[r - 1] == 1;
        if per_row && cond.dtype() == candle_core::DType::U8 && self.fused(a) && self.fused(b) && b.elem_count() < a.elem_count() {
            let flags = cond.flatten_all()?.to_vec1::<u8>()?.into_iter().map(|v| v != 0).collect();
            if let Some(y) = rows::select_rows(flags, a, b)? {
                return Ok(y);
            }
        }
        self.inner.select(cond, a, b)
    }
    fn linear(&mut self, x: &Tensor, p: &LinearParams) -> GResult<Tensor> {
        let (w, b) = (&p.weight.value, &p.bias.value);
        if !(self.fused(x) && self.fused(w) && self.fused(b) && w.rank() == 2 && b.rank() == 1) {
            return self.inner.linear(x, p);
        }
        Ok(linear::linear(x, w, b)?)
    }

    fn layer_norm(&mut self, x: &Tensor, p: &LayerNormParams) -> GResult<Tensor> {
        if !self.fused(x) {
            return self.inner.layer_norm(x, p);
        }
        Ok(layer_norm::layer_norm(x, &p.gamma.value, &p.beta.value, p.eps)?)
    }

    fn gelu(&mut self, x: &Tensor) -> GResult<Tensor> {
        if !self.fused(x) {
            return self.inner.gelu(x);
        }
        Ok(gelu::gelu_erf(x)?)
    }

    fn dropout(&mut self, x: &Tensor, p: f64) -> GResult<Tensor> {
        self.inner.dropout(x, p)
    }
    fn drop_path(&mut self, x: &Tensor, p: f64) -> GResult<Tensor> {
        self.inner.drop_path(x, p)
    }

    fn fused_block(&mut self, block: &BlockParams, x: &Tensor, bias: Option<&Tensor>, seq_axis: usize) -> GResult<Option<Tensor>> {
        let (a, mlp) = (&block.attn, &block.mlp);
        let shape = BlockShape { dim: a.dim, hidden: mlp.fc1.bias.value.elem_count(), heads: a.heads, eps: block.norm1.eps as f32 };
        let params = fused_order(block);
        let usable = self.fused_blocks
            && self.fused(x)
            && x.rank() >= 3
            && seq_axis >= 1
            && seq_axis + 1 < x.rank()
            && (bias.is_none() || seq_axis + 2 == x.rank())
            && x.dim(candle_core::D::Minus1)? == a.dim
            && x.dim(0)? > 0
            && shape.supported()
            && params.iter().all(|p| self.fused(&p.value))
            && bias.is_none_or(|b| self.fused(b));
        if !usable {
            return Ok(None);
        }
        let params = fused::flat_params(&params.map(|p| &p.value))?;
        let (n, batch) = (x.elem_count(), x.dim(0)?);
        let m1 = self.branch_mask(n, batch, a.dropout, block.drop_path);
        let m2 = self.branch_mask(n, batch, mlp.dropout, block.drop_path);
        Ok(Some(fused::block(x, &params, shape, bias, seq_axis, [m1, m2])?))
    }

    fn attention(&mut self, q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>, heads: usize, dim: usize) -> GResult<Tensor> {
        let usable = self.fused(q)
            && q.rank() >= 2
            && heads > 0
            && dim % heads == 0
            && q.dim(candle_core::D::Minus1)? == dim
            && attention::supported_head_dim(dim / heads)
            && bias.is_none_or(|b| self.fused(b));
        if !usable {
            return scaled_dot_product_attention(self, q, k, v, bias, heads, dim);
        }
        Ok(attention::attention_packed(q, k, v, bias, heads)?)
    }
}

/// A block's parameters in the order `potr3d_kernels::block::flat_params` takes them (LN1 gamma,
/// beta; q, k, v, out weight and bias; LN2 gamma, beta; fc1, fc2 weight and bias).
fn fused_order(b: &BlockParams) -> [&Param; 16] {
    let (a, m) = (&b.attn, &b.mlp);
    [
        &b.norm1.gamma,
        &b.norm1.beta,
        &a.q.weight,
        &a.q.bias,
        &a.k.weight,
        &a.k.bias,
        &a.v.weight,
        &a.v.bias,
        &a.out.weight,
        &a.out.bias,
        &b.norm2.gamma,
        &b.norm2.beta,
        &m.fc1.weight,
        &m.fc1.bias,
        &m.fc2.weight,
        &m.fc2.bias,
    ]
}
