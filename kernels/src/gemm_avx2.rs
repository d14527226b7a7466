//! Register-tiled AVX2+FMA matrix products for the linear layers' shapes: many rows (B*T*N*K,
//! about 20k) against a small matrix (64 or 128 wide). The `gemm` crate behind candle's matmul
//! gets about 80 GFLOP/s on two threads here for `x W^T`, and does worse on `dy^T x` (a
//! 64 x 64 result reduced over 20k rows: 33 GFLOP/s on two threads, 60 on one), because it
//! parallelises over output tiles. These kernels split rows over threads instead.
//!
//! Both need the contiguous (vector) dimension to be a multiple of 8.

use std::arch::x86_64::*;

/// Rows per register tile in `rows_times`, and output rows per tile in `at_b_acc`.
const MB: usize = 6;
/// Rows per cache block in `at_b_acc`.
const M_BLOCK: usize = 128;

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn tile<const R: usize, const NB: usize, const ACC: bool>(
    x: *const f32,
    b: *const f32,
    bias: *const f32,
    y: *mut f32,
    k: usize,
    n: usize,
    c0: usize,
) {
    let mut acc = [[_mm256_setzero_ps(); NB]; R];
    if ACC {
        for (r, a) in acc.iter_mut().enumerate() {
            for (c, v) in a.iter_mut().enumerate() {
                *v = _mm256_loadu_ps(y.add(r * n + c0 + 8 * c));
            }
        }
    } else if !bias.is_null() {
        for c in 0..NB {
            let v = _mm256_loadu_ps(bias.add(c0 + 8 * c));
            for a in acc.iter_mut() {
                a[c] = v;
            }
        }
    }
    for kk in 0..k {
        let br = b.add(kk * n + c0);
        let mut bv = [_mm256_setzero_ps(); NB];
        for (c, v) in bv.iter_mut().enumerate() {
            *v = _mm256_loadu_ps(br.add(8 * c));
        }
        for (r, a) in acc.iter_mut().enumerate() {
            let s = _mm256_broadcast_ss(&*x.add(r * k + kk));
            for c in 0..NB {
                a[c] = _mm256_fmadd_ps(s, bv[c], a[c]);
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        for (c, v) in a.iter().enumerate() {
            _mm256_storeu_ps(y.add(r * n + c0 + 8 * c), *v);
        }
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_block<const R: usize, const ACC: bool>(x: *const f32, b: *const f32, bias: *const f32, y: *mut f32, k: usize, n: usize) {
    let mut c0 = 0;
    while c0 + 16 <= n {
        tile::<R, 2, ACC>(x, b, bias, y, k, n, c0);
        c0 += 16;
    }
    if c0 < n {
        tile::<R, 1, ACC>(x, b, bias, y, k, n, c0);
    }
}

/// `y = x b (+ bias)` for x [m, k], b [k, n], bias [n], y [m, n], all contiguous.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn rows_times(x: &[f32], b: &[f32], bias: Option<&[f32]>, y: &mut [f32], k: usize, n: usize) {
    rows_times_impl::<false>(x, b, bias, y, k, n)
}

/// `y += x b` for x [m, k], b [k, n], y [m, n], all contiguous.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn rows_times_acc(x: &[f32], b: &[f32], y: &mut [f32], k: usize, n: usize) {
    rows_times_impl::<true>(x, b, None, y, k, n)
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_times_impl<const ACC: bool>(x: &[f32], b: &[f32], bias: Option<&[f32]>, y: &mut [f32], k: usize, n: usize) {
    assert!(n % 8 == 0 && k > 0 && b.len() == k * n && x.len() % k == 0);
    let m = x.len() / k;
    assert!(y.len() == m * n && bias.is_none_or(|v| v.len() == n));
    let (xp, bp, yp) = (x.as_ptr(), b.as_ptr(), y.as_mut_ptr());
    let bias = bias.map_or(std::ptr::null(), |v| v.as_ptr());
    let mut r = 0;
    while r + MB <= m {
        row_block::<MB, ACC>(xp.add(r * k), bp, bias, yp.add(r * n), k, n);
        r += MB;
    }
    while r < m {
        row_block::<1, ACC>(xp.add(r * k), bp, bias, yp.add(r * n), k, n);
        r += 1;
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn at_b_tile<const R: usize, const NB: usize>(
    a: *const f32,
    b: *const f32,
    rows: usize,
    o: usize,
    i: usize,
    o0: usize,
    i0: usize,
    c: *mut f32,
) {
    let mut acc = [[_mm256_setzero_ps(); NB]; R];
    for (r, v) in acc.iter_mut().enumerate() {
        for (cc, x) in v.iter_mut().enumerate() {
            *x = _mm256_loadu_ps(c.add((o0 + r) * i + i0 + 8 * cc));
        }
    }
    for mm in 0..rows {
        let br = b.add(mm * i + i0);
        let mut bv = [_mm256_setzero_ps(); NB];
        for (cc, v) in bv.iter_mut().enumerate() {
            *v = _mm256_loadu_ps(br.add(8 * cc));
        }
        for (r, v) in acc.iter_mut().enumerate() {
            let s = _mm256_broadcast_ss(&*a.add(mm * o + o0 + r));
            for cc in 0..NB {
                v[cc] = _mm256_fmadd_ps(s, bv[cc], v[cc]);
            }
        }
    }
    for (r, v) in acc.iter().enumerate() {
        for (cc, x) in v.iter().enumerate() {
            _mm256_storeu_ps(c.add((o0 + r) * i + i0 + 8 * cc), *x);
        }
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn at_b_rows<const R: usize>(a: *const f32, b: *const f32, rows: usize, o: usize, i: usize, o0: usize, c: *mut f32) {
    let mut i0 = 0;
    while i0 + 16 <= i {
        at_b_tile::<R, 2>(a, b, rows, o, i, o0, i0, c);
        i0 += 16;
    }
    if i0 < i {
        at_b_tile::<R, 1>(a, b, rows, o, i, o0, i0, c);
    }
}

/// `c += a^T b` for a [m, o], b [m, i], c [o, i], all contiguous.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn at_b_acc(a: &[f32], b: &[f32], o: usize, i: usize, c: &mut [f32]) {
    assert!(i % 8 == 0 && o > 0 && i > 0 && a.len() % o == 0);
    let m = a.len() / o;
    assert!(b.len() == m * i && c.len() == o * i);
    let cp = c.as_mut_ptr();
    let mut m0 = 0;
    while m0 < m {
        let rows = M_BLOCK.min(m - m0);
        let (ap, bp) = (a.as_ptr().add(m0 * o), b.as_ptr().add(m0 * i));
        let mut o0 = 0;
        while o0 + MB <= o {
            at_b_rows::<MB>(ap, bp, rows, o, i, o0, cp);
            o0 += MB;
        }
        while o0 < o {
            at_b_rows::<1>(ap, bp, rows, o, i, o0, cp);
            o0 += 1;
        }
        m0 += rows;
    }
}
