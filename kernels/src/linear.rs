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

use crate::fault::fault_is;
#[cfg(feature = "fault-injection")]
pub use crate::fault::LinearFault;
#[cfg(not(feature = "fault-injection"))]
use crate::fault::LinearFault;
use crate::par::{for_parts, parts_for, OutPtr};
use crate::simd::multiversion;
#[cfg(feature = "candle")]
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
#[cfg(feature = "candle")]
use candle_core::backend::BackendStorage;
#[cfg(feature = "candle")]
use candle_core::{bail, CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

#[cfg(feature = "candle")]
const NAME: &str = "fast-linear";
const MIN_ROWS: usize = 2048;

#[cfg(feature = "candle")]
struct LinearOp {
    fault: LinearFault,
    /// Use candle's matmul even where the AVX2 kernels apply (tests).
    portable: bool,
}

#[cfg(feature = "candle")]
impl LinearOp {
    /// Whether the AVX2 kernels run for a product whose vector dimension is `n`.
    fn kernel(&self, n: usize) -> bool {
        !self.portable && n % 8 == 0 && crate::simd::has_avx2_fma() && cfg!(target_arch = "x86_64")
    }
}

/// `y = x b (+ bias)`, or `y += x b` with `acc`, for x [m, k], b [k, n]: the AVX2 kernel over
/// row ranges split across threads. Callers check `simd::has_avx2_fma()` and `n % 8 == 0`.
#[cfg(target_arch = "x86_64")]
pub(crate) fn times_into(x: &[f32], b: &[f32], bias: Option<&[f32]>, y: &mut [f32], k: usize, n: usize, acc: bool) {
    let m = x.len() / k;
    let yo = OutPtr::new(y);
    for_parts(m, MIN_ROWS, |_, r| {
        let (xr, yr) = (&x[r.start * k..r.end * k], unsafe { yo.range(r.start * n..r.end * n) });
        // SAFETY: the caller checked the CPU features and n % 8 == 0; disjoint row ranges.
        unsafe {
            if acc {
                crate::gemm_avx2::rows_times_acc(xr, b, yr, k, n)
            } else {
                crate::gemm_avx2::rows_times(xr, b, bias, yr, k, n)
            }
        }
    });
}

#[cfg(not(target_arch = "x86_64"))]
pub(crate) fn times_into(_: &[f32], _: &[f32], _: Option<&[f32]>, _: &mut [f32], _: usize, _: usize, _: bool) {
    unreachable!("callers check for AVX2 first")
}

/// `c = a^T b` for a [m, o], b [m, i] (c [o, i]), and with `db` the column sums of `a` in the
/// same pass: rows split over threads, per-part partial sums added at the end. Callers check
/// `simd::has_avx2_fma()` and `i % 8 == 0`.
#[cfg(target_arch = "x86_64")]
pub(crate) fn at_b_into(a: &[f32], b: &[f32], o: usize, i: usize, c: &mut [f32], db: Option<&mut [f32]>) {
    let m = a.len() / o;
    let parts = parts_for(m, MIN_ROWS);
    let stride = o * i + o;
    let mut partial = vec![0f32; parts * stride];
    let po = OutPtr::new(&mut partial);
    for_parts(m, MIN_ROWS, |p, r| {
        // SAFETY: part p owns its slice of `partial`.
        let (cw, cb) = unsafe { po.range(p * stride..(p + 1) * stride) }.split_at_mut(o * i);
        let ar = &a[r.start * o..r.end * o];
        // SAFETY: as in `times_into`.
        unsafe { crate::gemm_avx2::at_b_acc(ar, &b[r.start * i..r.end * i], o, i, cw) };
        column_sums(ar, cb);
    });
    let (first, rest) = partial.split_at_mut(stride);
    for part in rest.chunks_exact(stride) {
        for (x, y) in first.iter_mut().zip(part) {
            *x += *y;
        }
    }
    c.copy_from_slice(&first[..o * i]);
    if let Some(db) = db {
        db.copy_from_slice(&first[o * i..]);
    }
}

#[cfg(not(target_arch = "x86_64"))]
pub(crate) fn at_b_into(_: &[f32], _: &[f32], _: usize, _: usize, _: &mut [f32], _: Option<&mut [f32]>) {
    unreachable!("callers check for AVX2 first")
}

/// W [out, in] -> W^T [in, out] (the `b` operand of the forward product).
pub(crate) fn transposed(w: &[f32], out: usize, inp: usize) -> Vec<f32> {
    let mut t = vec![0f32; w.len()];
    for o in 0..out {
        for i in 0..inp {
            t[i * out + o] = w[o * inp + i];
        }
    }
    t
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
    pub(crate) fn column_sums(g: &[f32], acc: &mut [f32]) {
        let n = acc.len();
        for row in g.chunks_exact(n) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += *v;
            }
        }
    }
}

#[cfg(feature = "candle")]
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

#[cfg(feature = "candle")]
impl CustomOp3 for LinearOp {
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
        let _timer = crate::prof::timer(crate::prof::Slot::LinearFwd);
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
            let mut y = vec![0f32; m * out];
            times_into(x, &transposed(w, out, inp), Some(b), &mut y, inp, out, false);
            y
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

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let _timer = crate::prof::timer(crate::prof::Slot::LinearBwd);
        let (out, inp) = w.dims2()?;
        let m = x.elem_count() / inp.max(1);
        let g2 = grad.detach().contiguous()?.reshape((m, out))?;
        let x2 = x.detach().reshape((m, inp))?;
        let mut db = vec![0f32; out];
        let (dx, dw) = if self.kernel(inp) {
            let (gg, xg, wg) = (F32Guard::new(NAME, &g2)?, F32Guard::new(NAME, &x2)?, F32Guard::new(NAME, w)?);
            // dx = dy W: W [out, in] is already the [k, n] operand.
            let mut dx = vec![0f32; m * inp];
            times_into(gg.slice(), wg.slice(), None, &mut dx, out, inp, false);
            let mut dw = vec![0f32; out * inp];
            at_b_into(gg.slice(), xg.slice(), out, inp, &mut dw, Some(&mut db));
            (tensor(dx, x.dims())?, tensor(dw, &[out, inp])?)
        } else {
            let gg = F32Guard::new(NAME, &g2)?;
            column_sums(gg.slice(), &mut db);
            (g2.matmul(&w.detach())?.reshape(x.dims())?, g2.t()?.matmul(&x2)?)
        };
        let dw = if fault_is!(self.fault, LinearFault::TransposedDw) {
            // dW^T's memory read as [out, in].
            dw.t()?.contiguous()?.reshape((out, inp))?
        } else {
            dw
        };
        let db = tensor(db, b.dims())?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

/// `x W^T + b` over the last axis of `x` (`W` stored [out, in], as candle's `Linear`), with
/// gradients for x, W and b. f32 on the CPU only.
#[cfg(feature = "candle")]
pub fn linear(x: &Tensor, weight: &Tensor, bias: &Tensor) -> Result<Tensor> {
    apply(x, weight, bias, LinearFault::None, false)
}

/// `linear` with a deliberately wrong backward and/or candle's matmul forced (tests only).
#[cfg(all(feature = "fault-injection", feature = "candle"))]
pub fn linear_with_fault(x: &Tensor, weight: &Tensor, bias: &Tensor, fault: LinearFault, portable: bool) -> Result<Tensor> {
    apply(x, weight, bias, fault, portable)
}

#[cfg(feature = "candle")]
fn apply(x: &Tensor, weight: &Tensor, bias: &Tensor, fault: LinearFault, portable: bool) -> Result<Tensor> {
    for t in [x, weight, bias] {
        check_cpu_f32(NAME, t)?;
    }
    dims_of(x.dims(), weight.dims(), bias.elem_count())?;
    let bias = if bias.rank() == 1 { bias.contiguous()? } else { bias.contiguous()?.flatten_all()? };
    x.contiguous()?.apply_op3(&weight.contiguous()?, &bias, LinearOp { fault, portable })
}
