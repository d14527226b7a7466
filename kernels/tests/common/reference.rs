//! The reference compositions the fused ops are held to: candle's differentiable ops, composed
//! as `potr3d_model::CandleGraph` composes them (same ops in the same order, so its autograd
//! gradients), written out here because this crate must not depend on the model. The model's
//! own tests hold `FastCandleGraph` to `CandleGraph` on the whole lifter.

use super::Res;
use candle_core::{Tensor, D};

/// `(x - mean) / sqrt(var + eps) * gamma + beta` over the last axis (`CandleGraph::layer_norm`).
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Res<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    let xn = xc.broadcast_div(&(var + eps)?.sqrt()?)?;
    xn.broadcast_mul(gamma)?.broadcast_add(beta)
}

/// `x W^T + b` with W stored [out, in], as one [M, in] gemm (`CandleGraph::linear`).
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Res<Tensor> {
    let dims = x.dims().to_vec();
    let (inp, out) = (dims[dims.len() - 1], w.dim(0)?);
    let m = x.elem_count() / inp;
    let y = x.contiguous()?.reshape((m, inp))?.matmul(&w.t()?)?.broadcast_add(b)?;
    let mut out_dims = dims;
    *out_dims.last_mut().unwrap() = out;
    y.reshape(out_dims)
}

/// Batched matrix product over the last two axes (`CandleGraph::matmul`: candle's CPU matmul
/// mis-handles batch strides above rank 4, so the batch axes are flattened).
pub fn matmul(a: &Tensor, b: &Tensor) -> Res<Tensor> {
    let (ad, bd) = (a.dims().to_vec(), b.dims().to_vec());
    let r = ad.len();
    if r <= 3 || ad[..r - 2] != bd[..r - 2] {
        return a.contiguous()?.broadcast_matmul(&b.contiguous()?);
    }
    let batch: usize = ad[..r - 2].iter().product();
    let a3 = a.contiguous()?.reshape((batch, ad[r - 2], ad[r - 1]))?;
    let b3 = b.contiguous()?.reshape((batch, bd[r - 2], bd[r - 1]))?;
    let mut out = ad[..r - 1].to_vec();
    out.push(bd[r - 1]);
    a3.matmul(&b3)?.reshape(out)
}

/// `softmax(q k^T / sqrt(dh) + bias) v` for heads-first q, k, v [..., H, S, dh].
pub fn attention_heads_first(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>) -> Res<Tensor> {
    let dh = q.dim(D::Minus1)?;
    let qs = (q * (1.0 / (dh as f64).sqrt()))?;
    let mut scores = matmul(&qs, &k.transpose(D::Minus2, D::Minus1)?.contiguous()?)?;
    if let Some(b) = bias {
        scores = scores.broadcast_add(b)?;
    }
    let w = candle_nn::ops::softmax(&scores, D::Minus1)?;
    matmul(&w, v)
}

/// Multi-head attention on packed q, k, v [..., S, H * dh]: split heads, attend, merge heads
/// (`potr3d_model::graph::scaled_dot_product_attention` on `CandleGraph`).
pub fn attention_packed(q: &Tensor, k: &Tensor, v: &Tensor, bias: Option<&Tensor>, heads: usize) -> Res<Tensor> {
    let r = q.rank();
    let dim = q.dim(D::Minus1)?;
    let dh = dim / heads;
    // [lead..., S, D] -> [lead..., S, H, dh] -> [lead..., H, S, dh]
    let mut split = q.dims()[..r - 1].to_vec();
    split.extend([heads, dh]);
    let mut perm: Vec<usize> = (0..r + 1).collect();
    perm.swap(r - 2, r - 1);
    let heads_first = |x: &Tensor| -> Res<Tensor> { x.reshape(split.as_slice())?.permute(perm.as_slice())?.contiguous() };
    let (qh, kh, vh) = (heads_first(q)?, heads_first(k)?, heads_first(v)?);
    let scale = Tensor::new(1.0 / (dh as f32).sqrt(), q.device())?;
    let qh = qh.broadcast_mul(&scale)?;
    let mut kt_perm: Vec<usize> = (0..r + 1).collect();
    kt_perm.swap(r - 1, r);
    let kt = kh.permute(kt_perm)?.contiguous()?;
    let mut scores = matmul(&qh, &kt)?;
    if let Some(b) = bias {
        scores = scores.broadcast_add(b)?;
    }
    let weights = candle_nn::ops::softmax(&scores, D::Minus1)?;
    let out = matmul(&weights, &vh)?;
    // [..., H, S, dh] -> [..., S, H, dh] -> [..., S, D]
    let out = out.permute(perm.as_slice())?.contiguous()?;
    let mut merge = q.dims()[..r - 1].to_vec();
    merge.push(dim);
    out.reshape(merge)
}
