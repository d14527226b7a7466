//! The attention kernels of [`crate::attention`] written with AVX2+FMA intrinsics, for head
//! dims that are a multiple of 8. Same results and the same negative-control faults as the
//! portable kernels, but a transposed formulation: per head the scores are held as
//! S^T [keys, queries], queries along the vector lanes (rounded up to `sq`, a multiple of 8).
//! The softmax over keys is then element-wise across rows (no horizontal max or sum per
//! query, no key padding), and every product is one of the row-tiled kernels of `gemm_avx2`:
//!
//! ```text
//! forward:  S^T = K Q^T (q scaled); P^T = softmax over rows; O^T = V^T P^T
//! backward: dP^T = V dO^T; D = sum over rows of P^T * dP^T; dS^T = P^T * (dP^T - D)
//!           dQ^T = scale K^T dS^T; dK = dS^T Q (q scaled); dV = P^T dO
//! ```
//!
//! Padded query columns of Q^T and dO^T and padded rows of Q and dO stay zero, which keeps the
//! padded columns out of every result (dS^T is exactly 0 there).

use super::job::{Job, Scratch};
use crate::fault::{fault_is, AttnFault};
use crate::gemm_avx2::{at_b_acc, rows_times};
use std::arch::x86_64::*;

/// exp(x) for x <= 0 (as in a max-subtracted softmax): Cody-Waite reduction and a degree-7
/// polynomial, exactly 0 below -87, NaN for NaN.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_nonpositive(x: __m256) -> __m256 {
    let lo = _mm256_set1_ps(-87.0);
    let magic = _mm256_set1_ps(12_582_912.0);
    let under = _mm256_cmp_ps::<_CMP_LT_OQ>(x, lo);
    // max_ps returns its second operand when either is NaN: a NaN score stays NaN.
    let xc = _mm256_max_ps(lo, x);
    let t = _mm256_fmadd_ps(xc, _mm256_set1_ps(std::f32::consts::LOG2_E), magic);
    let n = _mm256_sub_ps(t, magic);
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693_359_4), xc);
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.121_944_4e-4), r);
    let mut p = _mm256_set1_ps(1.0 / 5040.0);
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
    }
    let ni = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_castps_si256(magic));
    let scale = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(ni, _mm256_set1_epi32(127))));
    _mm256_andnot_ps(under, _mm256_mul_ps(p, scale))
}

/// Queries rounded up to a whole register.
#[inline]
fn sq(seq: usize) -> usize {
    seq.div_ceil(8) * 8
}

/// Head `h` of the job into the scratch: scaled q as rows (`qs`) and transposed (`qt`), k and
/// v as rows; with `grad`, dO as rows (`dout`) and transposed (`dot`).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn load_head<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch, dout: Option<&[f32]>) {
    let (geo, q) = (job.geo, sq(job.geo.seq));
    let scale = _mm256_set1_ps(job.scale);
    for s in 0..geo.seq {
        let o = geo.at(h, s);
        for r in 0..DH / 8 {
            let qv = _mm256_mul_ps(_mm256_loadu_ps(job.q.as_ptr().add(o + 8 * r)), scale);
            _mm256_storeu_ps(sc.qs.as_mut_ptr().add(s * DH + 8 * r), qv);
            _mm256_storeu_ps(sc.ks.as_mut_ptr().add(s * DH + 8 * r), _mm256_loadu_ps(job.k.as_ptr().add(o + 8 * r)));
            _mm256_storeu_ps(sc.vs.as_mut_ptr().add(s * DH + 8 * r), _mm256_loadu_ps(job.v.as_ptr().add(o + 8 * r)));
        }
        for d in 0..DH {
            sc.qt[d * q + s] = sc.qs[s * DH + d];
        }
        if let Some(g) = dout {
            sc.dout[s * DH..(s + 1) * DH].copy_from_slice(&g[o..o + DH]);
            for d in 0..DH {
                sc.dot[d * q + s] = g[o + d];
            }
        }
    }
}

/// P^T of head `h` into `sc.p` [S, sq]: scores, bias, softmax over the rows (keys).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn probabilities<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch) {
    let (n, q) = (job.geo.seq, sq(job.geo.seq));
    let pt = &mut sc.p[..n * q];
    rows_times(&sc.ks[..n * DH], &sc.qt[..DH * q], None, pt, DH, q);
    if let Some(b) = job.bias {
        let base = b.spec.outer_offsets[job.outer] + h * b.spec.sh;
        for j in 0..n {
            let row = &mut pt[j * q..(j + 1) * q];
            let col = base + j * b.spec.sj;
            if b.spec.si == 0 {
                // The same bias for every query (key padding): one value per row.
                let v = b.data[col];
                for x in row.iter_mut() {
                    *x += v;
                }
            } else {
                for (i, x) in row[..n].iter_mut().enumerate() {
                    *x += b.data[col + i * b.spec.si];
                }
            }
        }
    }
    let p = pt.as_mut_ptr();
    for c in (0..q).step_by(8) {
        let mut m = _mm256_loadu_ps(p.add(c));
        for j in 1..n {
            m = _mm256_max_ps(m, _mm256_loadu_ps(p.add(j * q + c)));
        }
        let mut total = _mm256_setzero_ps();
        for j in 0..n {
            let e = exp_nonpositive(_mm256_sub_ps(_mm256_loadu_ps(p.add(j * q + c)), m));
            _mm256_storeu_ps(p.add(j * q + c), e);
            total = _mm256_add_ps(total, e);
        }
        let inv = _mm256_div_ps(_mm256_set1_ps(1.0), total);
        for j in 0..n {
            _mm256_storeu_ps(p.add(j * q + c), _mm256_mul_ps(_mm256_loadu_ps(p.add(j * q + c)), inv));
        }
    }
}

/// `out[at(h, i) + d] = scale * t[d * sq + i]` for queries i < S: a transposed result back
/// into the packed layout.
#[inline]
fn store_transposed<const DH: usize>(job: &Job, h: usize, t: &[f32], scale: f32, out: &mut [f32]) {
    let (geo, q) = (job.geo, sq(job.geo.seq));
    for i in 0..geo.seq {
        let o = geo.at(h, i);
        for d in 0..DH {
            out[o + d] = scale * t[d * q + i];
        }
    }
}

/// Rows [S, DH] of the scratch back into the packed layout.
#[inline]
fn store_rows<const DH: usize>(job: &Job, h: usize, rows: &[f32], out: &mut [f32]) {
    for s in 0..job.geo.seq {
        let o = job.geo.at(h, s);
        out[o..o + DH].copy_from_slice(&rows[s * DH..(s + 1) * DH]);
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; `DH % 8 == 0`; `out` is the job's output block.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn fwd_block<const DH: usize>(job: &Job, out: &mut [f32], sc: &mut Scratch) {
    let (n, q) = (job.geo.seq, sq(job.geo.seq));
    assert!(DH % 8 == 0 && out.len() >= job.geo.block() && sc.qt.len() >= DH * q && sc.p.len() >= n * q && sc.qs.len() >= q * DH);
    for h in 0..job.geo.heads {
        load_head::<DH>(job, h, sc, None);
        probabilities::<DH>(job, h, sc);
        // O^T = V^T P^T
        let ot = &mut sc.ot[..DH * q];
        ot.fill(0.0);
        at_b_acc(&sc.vs[..n * DH], &sc.p[..n * q], DH, q, ot);
        store_transposed::<DH>(job, h, ot, 1.0, out);
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; `DH % 8 == 0`; the slices are the job's blocks.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn bwd_block<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let (n, q) = (geo.seq, sq(geo.seq));
    let blk = geo.block();
    assert!(DH % 8 == 0 && dout.len() >= blk && dq.len() >= blk && dk.len() >= blk && dv.len() >= blk);
    assert!(sc.dot.len() >= DH * q && sc.dp.len() >= n * q && sc.dout.len() >= q * DH && sc.dk.len() >= n * DH && sc.dv.len() >= n * DH);
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, Some(dout));
        probabilities::<DH>(job, h, sc);
        let (pt, dst) = (&sc.p[..n * q], &mut sc.dp[..n * q]);
        // dP^T = V dO^T
        rows_times(&sc.vs[..n * DH], &sc.dot[..DH * q], None, dst, DH, q);
        // D = column sums of P^T * dP^T, then dS^T = P^T * (dP^T - D) in place.
        let (p, ds) = (pt.as_ptr(), dst.as_mut_ptr());
        for c in (0..q).step_by(8) {
            let mut d = _mm256_setzero_ps();
            if !fault_is!(job.fault, AttnFault::MissingSoftmaxCorrection) {
                for j in 0..n {
                    d = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(j * q + c)), _mm256_loadu_ps(ds.add(j * q + c)), d);
                }
            }
            for j in 0..n {
                let v = _mm256_mul_ps(_mm256_loadu_ps(p.add(j * q + c)), _mm256_sub_ps(_mm256_loadu_ps(ds.add(j * q + c)), d));
                _mm256_storeu_ps(ds.add(j * q + c), v);
            }
        }
        let dst = &sc.dp[..n * q];
        // dQ^T = scale K^T dS^T
        let t = &mut sc.ot[..DH * q];
        t.fill(0.0);
        at_b_acc(&sc.ks[..n * DH], dst, DH, q, t);
        store_transposed::<DH>(job, h, t, job.scale, dq);
        // dK = dS^T Q (q scaled), or the wrong orientation dK_i = sum_j dS_ij q_j.
        if fault_is!(job.fault, AttnFault::TransposedDk) {
            let t = &mut sc.ot[..DH * q];
            t.fill(0.0);
            at_b_acc(&sc.qs[..n * DH], dst, DH, q, t);
            store_transposed::<DH>(job, h, t, 1.0, dk);
        } else {
            rows_times(dst, &sc.qs[..q * DH], None, &mut sc.dk[..n * DH], q, DH);
            store_rows::<DH>(job, h, &sc.dk[..n * DH], dk);
        }
        // dV = P^T dO
        rows_times(&sc.p[..n * q], &sc.dout[..q * DH], None, &mut sc.dv[..n * DH], q, DH);
        store_rows::<DH>(job, h, &sc.dv[..n * DH], dv);
    }
}
