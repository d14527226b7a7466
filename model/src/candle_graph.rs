//! Executes the lifter's forward with candle tensors. With `train` set, dropout and drop path
//! are active and draw their masks from the seeded generator; everything stays differentiable.

use crate::graph::{Dim, Elementwise, GResult, Graph, GraphError, LayerNormParams, LinearParams, Param};
use candle_core::{DType, Device, Tensor, D};
use potr3d_core::rng::Rng;

pub struct CandleGraph {
    pub device: Device,
    pub train: bool,
    rng: Rng,
}

impl CandleGraph {
    /// Inference: dropout and drop path off.
    pub fn inference(device: &Device) -> Self {
        CandleGraph { device: device.clone(), train: false, rng: Rng::new(0) }
    }

    /// Training: dropout and drop path on, their masks drawn from `rng`.
    pub fn training(device: &Device, rng: Rng) -> Self {
        CandleGraph { device: device.clone(), train: true, rng }
    }

    pub fn rng(&self) -> &Rng {
        &self.rng
    }

    /// A 0/1 mask scaled by 1 / (1 - p), drawn from our generator (candle's own CPU random
    /// source cannot be seeded).
    fn keep_mask(&mut self, shape: &[usize], p: f64) -> GResult<Tensor> {
        let mut v = vec![0f32; shape.iter().product()];
        self.fill_keep_mask(&mut v, p);
        Ok(Tensor::from_vec(v, shape, &self.device)?)
    }

    /// Fills `out` with the values `keep_mask` would draw (same generator, same order), for
    /// fused kernels that apply dropout themselves. One draw from the generator per mask; the
    /// values come from a counter-based hash of that draw (`potr3d_kernels::mask`).
    pub(crate) fn fill_keep_mask(&mut self, out: &mut [f32], p: f64) {
        potr3d_kernels::mask::fill_keep_mask(out, p, || self.rng.next_u64());
    }
}

fn broadcast_shape(a: &[usize], b: &[usize]) -> GResult<Vec<usize>> {
    let r = a.len().max(b.len());
    let mut out = vec![0; r];
    for i in 0..r {
        let da = if i + a.len() >= r { a[i + a.len() - r] } else { 1 };
        let db = if i + b.len() >= r { b[i + b.len() - r] } else { 1 };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return Err(GraphError::Emit(format!("shapes {a:?} and {b:?} do not broadcast"))),
        };
    }
    Ok(out)
}

impl Graph for CandleGraph {
    type T = Tensor;

    fn param(&mut self, p: &Param) -> GResult<Tensor> {
        Ok(p.value.clone())
    }

    fn scalar(&mut self, v: f32) -> GResult<Tensor> {
        Ok(Tensor::new(v, &self.device)?)
    }

    fn rank(&self, x: &Tensor) -> usize {
        x.rank()
    }

    fn reshape(&mut self, x: &Tensor, dims: &[Dim]) -> GResult<Tensor> {
        let src = x.dims();
        let known: usize = dims
            .iter()
            .enumerate()
            .map(|(i, d)| match d {
                Dim::Keep => src[i],
                Dim::Fixed(n) => *n,
                Dim::Infer => 1,
            })
            .product();
        let out: Vec<usize> = dims
            .iter()
            .enumerate()
            .map(|(i, d)| match d {
                Dim::Keep => src[i],
                Dim::Fixed(n) => *n,
                Dim::Infer => x.elem_count() / known.max(1),
            })
            .collect();
        Ok(x.reshape(out)?)
    }

    fn transpose(&mut self, x: &Tensor, perm: &[usize]) -> GResult<Tensor> {
        Ok(x.permute(perm)?.contiguous()?)
    }

    fn slice(&mut self, x: &Tensor, axis: usize, start: usize, end: usize) -> GResult<Tensor> {
        Ok(x.narrow(axis, start, end - start)?)
    }

    fn slice_rows_like(&mut self, table: &Tensor, like: &Tensor, like_axis: usize) -> GResult<Tensor> {
        let n = like.dim(like_axis)?;
        if n > table.dim(0)? {
            return Err(GraphError::Emit(format!("{n} rows asked of a table of {}", table.dim(0)?)));
        }
        Ok(table.narrow(0, 0, n)?)
    }

    fn concat(&mut self, xs: &[&Tensor], axis: usize) -> GResult<Tensor> {
        Ok(Tensor::cat(xs, axis)?)
    }

    fn expand_like(&mut self, x: &Tensor, like: &Tensor) -> GResult<Tensor> {
        Ok(x.broadcast_as(like.shape())?.contiguous()?)
    }

    fn elementwise(&mut self, op: Elementwise, xs: &[&Tensor]) -> GResult<Tensor> {
        op.candle(xs)
    }

    fn matmul(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        // candle's CPU matmul mis-handles batch strides above rank 4: flatten the batch axes.
        let (ad, bd) = (a.dims().to_vec(), b.dims().to_vec());
        let r = ad.len();
        if r <= 3 || ad[..r - 2] != bd[..r - 2] {
            return Ok(a.contiguous()?.broadcast_matmul(&b.contiguous()?)?);
        }
        let batch: usize = ad[..r - 2].iter().product();
        let a3 = a.contiguous()?.reshape((batch, ad[r - 2], ad[r - 1]))?;
        let b3 = b.contiguous()?.reshape((batch, bd[r - 2], bd[r - 1]))?;
        let mut out = ad[..r - 1].to_vec();
        out.push(bd[r - 1]);
        Ok(a3.matmul(&b3)?.reshape(out)?)
    }

    fn softmax_last(&mut self, x: &Tensor) -> GResult<Tensor> {
        // `ops::softmax_last_dim` has no backward pass (ARCHITECTURE.md, "Facts the code relies on"); this one does.
        Ok(candle_nn::ops::softmax(x, D::Minus1)?)
    }

    fn reduce_sum(&mut self, x: &Tensor, axis: usize) -> GResult<Tensor> {
        Ok(x.sum_keepdim(axis)?)
    }

    fn reduce_max_last(&mut self, x: &Tensor) -> GResult<Tensor> {
        Ok(x.max_keepdim(D::Minus1)?)
    }

    fn greater_equal(&mut self, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        Ok(a.broadcast_ge(b)?)
    }

    fn to_f32(&mut self, cond: &Tensor) -> GResult<Tensor> {
        Ok(cond.to_dtype(DType::F32)?)
    }

    fn select(&mut self, cond: &Tensor, a: &Tensor, b: &Tensor) -> GResult<Tensor> {
        // `where_cond` needs equal shapes.
        let shape = broadcast_shape(&broadcast_shape(cond.dims(), a.dims())?, b.dims())?;
        let c = cond.broadcast_as(shape.as_slice())?.contiguous()?;
        let a = a.broadcast_as(shape.as_slice())?.contiguous()?;
        let b = b.broadcast_as(shape.as_slice())?.contiguous()?;
        Ok(c.where_cond(&a, &b)?)
    }

    fn linear(&mut self, x: &Tensor, p: &LinearParams) -> GResult<Tensor> {
        // [lead..., in] -> [M, in] @ [in, out] -> [lead..., out]: one gemm instead of one per
        // batch element.
        let dims = x.dims().to_vec();
        let (inp, out) = (dims[dims.len() - 1], p.weight.value.dim(0)?);
        let m = x.elem_count() / inp;
        let y = x.contiguous()?.reshape((m, inp))?.matmul(&p.weight.value.t()?)?.broadcast_add(&p.bias.value)?;
        let mut out_dims = dims;
        *out_dims.last_mut().unwrap() = out;
        Ok(y.reshape(out_dims)?)
    }

    fn layer_norm(&mut self, x: &Tensor, p: &LayerNormParams) -> GResult<Tensor> {
        // Built from differentiable ops: candle_nn's fast LayerNorm has no backward (ARCHITECTURE.md, "Facts the code relies on").
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + p.eps)?.sqrt()?)?;
        Ok(xn.broadcast_mul(&p.gamma.value)?.broadcast_add(&p.beta.value)?)
    }

    fn gelu(&mut self, x: &Tensor) -> GResult<Tensor> {
        // Exact GELU; `Tensor::gelu` is the tanh approximation.
        Ok(x.gelu_erf()?)
    }

    fn dropout(&mut self, x: &Tensor, p: f64) -> GResult<Tensor> {
        if !self.train || p == 0.0 {
            return Ok(x.clone());
        }
        let mask = self.keep_mask(x.dims(), p)?;
        Ok(x.mul(&mask)?)
    }

    fn drop_path(&mut self, x: &Tensor, p: f64) -> GResult<Tensor> {
        if !self.train || p == 0.0 {
            return Ok(x.clone());
        }
        let mut shape = vec![1; x.rank()];
        shape[0] = x.dim(0)?;
        let mask = self.keep_mask(&shape, p)?;
        Ok(x.broadcast_mul(&mask)?)
    }
}
