//! `y = x W^T + b` over the last axis as one op with its own backward.
//!
//! Where the CPU has AVX2+FMA and the product's vector dimension is a multiple of 8, the
//! products run in the row-parallel kernels of `gemm_avx2` (with the bias folded into the
//! forward's accumulators); otherwise in candle's CPU matmul as described next.
//!
//! The reference spends six graph nodes on a linear layer (reshape, transpose of W, matmul,
//! broadcast of b, add, reshape), each with its own gradient buffer (candle zero-fills one per
//! node and adds into it), and sums the bias gradient with candle's strided reduction. Here:
//! forward is one gemm (candle's CPU matmul on the storages, W read transposed through its
//! strides, no copy) and the bias added in place to the fresh result; backward is
//! `dx = dy W`, `dW = dy^T x` (two gemms, `dy^T` read through strides) and `db` = column sums of
//! `dy` (vectorised, per-thread partial sums).

use super::par::{for_parts, parts_for, OutPtr};
use super::simd::multiversion;
use super::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

const NAME: &str = "fast-linear";
const MIN_ROWS: usize = 2048;

/// A deliberately wrong backward, for negative controls in tests.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearFault {
    None,
    /// dW = x^T dy laid out [in, out] and reinterpreted as [out, in] (a transposed gradient).
    TransposedDw,
}

struct LinearOp {
    fault: LinearFault,
    /// Use candle's matmul even where the AVX2 kernels apply (tests).
    portable: bool,
}

impl LinearOp {
    /// Whether the AVX2 kernels run for a product whose vector dimension is `n`.
    fn kernel(&self, n: usize) -> bool {
        !self.portable && n % 8 == 0 && super::simd::has_avx2_fma() && cfg!(target_arch = "x86_64")
    }
}

/// `y = x b (+ bias)` row-parallel with the AVX2 kernel.
#[cfg(target_arch = "x86_64")]
fn rows_times_par(x: &[f32], b: &[f32], bias: Option<&[f32]>, k: usize, n: usize) -> Vec<f32> {
    let m = x.len() / k;
    let mut y = vec![0f32; m * n];
    let yo = OutPtr::new(&mut y);
    for_parts(m, MIN_ROWS, |_, r| {
        // SAFETY: the caller checked the CPU features (LinearOp::kernel); disjoint row ranges.
        unsafe { super::gemm_avx2::rows_times(&x[r.start * k..r.end * k], b, bias, yo.range(r.start * n..r.end * n), k, n) };
    });
    y
}

#[cfg(not(target_arch = "x86_64"))]
fn rows_times_par(_: &[f32], _: &[f32], _: Option<&[f32]>, _: usize, _: usize) -> Vec<f32> {
    unreachable!("LinearOp::kernel is false off x86_64")
}

/// `a^T b` for a [m, o], b [m, i], rows split over threads (partial sums added at the end).
#[cfg(target_arch = "x86_64")]
fn at_b_par(a: &[f32], b: &[f32], o: usize, i: usize) -> Vec<f32> {
    let m = a.len() / o;
    let parts = parts_for(m, MIN_ROWS);
    let mut partial = vec![0f32; parts * o * i];
    let po = OutPtr::new(&mut partial);
    for_parts(m, MIN_ROWS, |p, r| {
        // SAFETY: as in rows_times_par; part p owns its slice of `partial`.
        unsafe { super::gemm_avx2::at_b_acc(&a[r.start * o..r.end * o], &b[r.start * i..r.end * i], o, i, po.range(p * o * i..(p + 1) * o * i)) };
    });
    let (first, rest) = partial.split_at_mut(o * i);
    for p in rest.chunks_exact(o * i) {
        for (x, y) in first.iter_mut().zip(p) {
            *x += *y;
        }
    }
    partial.truncate(o * i);
    partial
}

#[cfg(not(target_arch = "x86_64"))]
fn at_b_par(_: &[f32], _: &[f32], _: usize, _: usize) -> Vec<f32> {
    unreachable!("LinearOp::kernel is false off x86_64")
}

multiversion! {
    fn add_bias(y: &mut [f32], b: &[f32]) {
        let n = b.len();
        for row in y.chunks_exact_mut(n) {
            for (v, bb) in row.iter_mut().zip(b) {
                *v += *bb;
            }
        }
    }
}

multiversion! {
    pub(super) fn column_sums(g: &[f32], acc: &mut [f32]) {
        let n = acc.len();
        for row in g.chunks_exact(n) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += *v;
            }
        }
    }
}

fn dims_of(x: &[usize], w: &[usize], b: usize) -> Result<(usize, usize)> {
    let (inp, out) = match (x.last(), w) {
        (Some(&i), &[o, wi]) if wi == i => (i, o),
        _ => bail!("{NAME}: x {x:?} and weight {w:?} (stored [out, in]) do not match"),
    };
    if b != out {
        bail!("{NAME}: bias of {b} for {out} outputs");
    }
    Ok((inp, out))
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        NAME
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout, s3: &CpuStorage, l3: &Layout) -> Result<(CpuStorage, Shape)> {
        let _timer = super::prof::timer(super::prof::Slot::LinearFwd);
        let (inp, out) = dims_of(l1.dims(), l2.dims(), l3.shape().elem_count())?;
        let (Some((x0, _)), Some((w0, _))) = (l1.contiguous_offsets(), l2.contiguous_offsets()) else {
            bail!("{NAME}: inputs must be contiguous");
        };
        let b = cpu_f32(NAME, s3, l3)?;
        cpu_f32(NAME, s1, l1)?;
        cpu_f32(NAME, s2, l2)?;
        let m = l1.shape().elem_count() / inp.max(1);
        let y = if self.kernel(out) && inp > 0 {
            let (x, w) = (cpu_f32(NAME, s1, l1)?, cpu_f32(NAME, s2, l2)?);
            // W^T [in, out], packed once per call.
            let mut wt = vec![0f32; inp * out];
            for o in 0..out {
                for i in 0..inp {
                    wt[i * out + o] = w[o * inp + i];
                }
            }
            rows_times_par(x, &wt, Some(b), inp, out)
        } else {
            let xl = Layout::contiguous_with_offset((m, inp), x0);
            // W^T: [in, out] read from W [out, in] through its strides.
            let wl = Layout::new(Shape::from((inp, out)), vec![1, inp], w0);
            let y = s1.matmul(s2, (1, m, out, inp), &xl, &wl)?;
            let CpuStorage::F32(mut y) = y else { bail!("{NAME}: matmul returned another dtype") };
            let yo = OutPtr::new(&mut y);
            for_parts(m, MIN_ROWS, |_, r| {
                // SAFETY: disjoint row ranges.
                add_bias(unsafe { yo.range(r.start * out..r.end * out) }, b);
            });
            y
        };
        let mut dims = l1.dims().to_vec();
        *dims.last_mut().unwrap() = out;
        Ok((CpuStorage::F32(y), Shape::from(dims)))
    }

    fn bwd(&self, x: &Tensor, w: &Tensor, b: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _timer = super::prof::timer(super::prof::Slot::LinearBwd);
        let (out, inp) = w.dims2()?;
        let m = x.elem_count() / inp.max(1);
        let g2 = grad.detach().contiguous()?.reshape((m, out))?;
        let x2 = x.detach().reshape((m, inp))?;
        let (dx, dw) = if self.kernel(inp) {
            let (gg, xg, wg) = (F32Guard::new(NAME, &g2)?, F32Guard::new(NAME, &x2)?, F32Guard::new(NAME, w)?);
            // dx = dy W: W [out, in] is already the [k, n] operand.
            let dx = tensor(rows_times_par(gg.slice(), wg.slice(), None, out, inp), x.dims())?;
            let dw = at_b_par(gg.slice(), xg.slice(), out, inp);
            (dx, tensor(dw, &[out, inp])?)
        } else {
            (g2.matmul(&w.detach())?.reshape(x.dims())?, g2.t()?.matmul(&x2)?)
        };
        let dw = match self.fault {
            LinearFault::None => dw,
            // dW^T's memory read as [out, in].
            LinearFault::TransposedDw => dw.t()?.contiguous()?.reshape((out, inp))?,
        };
        let db = {
            let gg = F32Guard::new(NAME, &g2)?;
            let gs = gg.slice();
            let parts = parts_for(m, MIN_ROWS);
            let mut partial = vec![0f32; parts * out];
            let po = OutPtr::new(&mut partial);
            for_parts(m, MIN_ROWS, |p, r| {
                // SAFETY: part p owns its slice of `partial`.
                column_sums(&gs[r.start * out..r.end * out], unsafe { po.range(p * out..(p + 1) * out) });
            });
            let mut db = vec![0f32; out];
            for p in 0..parts {
                for (d, v) in db.iter_mut().zip(&partial[p * out..(p + 1) * out]) {
                    *d += *v;
                }
            }
            tensor(db, b.dims())?
        };
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// `x W^T + b` over the last axis of `x` (`W` stored [out, in], as candle's `Linear`), with
/// gradients for x, W and b. f32 on the CPU only.
pub fn linear(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    linear_with_fault(x, weight, bias, LinearFault::None, false)
}

/// `linear` with a deliberately wrong backward and/or candle's matmul forced (tests only).
#[doc(hidden)]
pub fn linear_with_fault(x: &Tensor, weight: &Tensor, bias: &Tensor, fault: LinearFault, portable: bool) -> Result<Tensor> {
    for t in [x, weight, bias] {
        check_cpu_f32(NAME, t)?;
    }
    dims_of(x.dims(), weight.dims(), bias.elem_count())?;
    let bias = if bias.rank() == 1 { bias.contiguous()? } else { bias.contiguous()?.flatten_all()? };
    x.contiguous()?.apply_op3(&weight.contiguous()?, &bias, LinearOp { fault, portable })
}
