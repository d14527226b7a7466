//! `FastCandleGraph`: the reference executor with linear layers, LayerNorm, GELU and attention
//! replaced by the fused ops of this module. Everything else (dropout and drop path with their
//! generator included) is the inner [`CandleGraph`]'s, so a training run draws the same masks in
//! the same order.

use super::{attention, gelu, layer_norm, linear};
use crate::candle_graph::CandleGraph;
use crate::graph::{scaled_dot_product_attention, Dim, GResult, Graph, LayerNormParams, LinearParams, Param};
use candle_core::{Device, Tensor};
use potr3d_core::rng::Rng;

pub struct FastCandleGraph {
    pub inner: CandleGraph,
}

impl FastCandleGraph {
    /// Inference: dropout and drop path off.
    pub fn inference(device: &Device) -> Self {
        FastCandleGraph { inner: CandleGraph::inference(device) }
    }

    /// Training: dropout and drop path on, their masks drawn from `rng` (as `CandleGraph`).
    pub fn training(device: &Device, rng: Rng) -> Self {
        FastCandleGraph { inner: CandleGraph::training(device, rng) }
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
    fn add(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.add(a, b)
    }
    fn sub(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.sub(a, b)
    }
    fn mul(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.mul(a, b)
    }
    fn div(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        self.inner.div(a, b)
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
