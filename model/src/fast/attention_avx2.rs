//! The attention kernels of [`super::attention`] written with AVX2+FMA intrinsics, for head
//! dims that are a multiple of 8 (one or more 8-lane registers per row of q, k, v). Same
//! algorithm, same scratch layout and the same negative-control faults as the portable kernels;
//! LLVM did not vectorise the portable ones well at these short lengths (16 to 48 keys: below
//! its vector-times-interleave width, so the loops ran in their scalar remainders, exp included).

use super::attention::{load_head, AttnFault, Job, Scratch};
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

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn hsum(v: __m256) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(s, s));
    _mm_cvtss_f32(s)
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn hmax(v: __m256) -> f32 {
    let s = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let s = _mm_max_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_max_ss(s, _mm_shuffle_ps::<0b01>(s, s));
    _mm_cvtss_f32(s)
}

/// `out[j] = sum_d a[d] bt[d * sp + j]` for j < sp (a multiple of 16).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_times_t<const DH: usize>(a: *const f32, bt: *const f32, sp: usize, out: *mut f32) {
    let mut c = 0;
    while c < sp {
        let (mut a0, mut a1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        for d in 0..DH {
            let x = _mm256_broadcast_ss(&*a.add(d));
            a0 = _mm256_fmadd_ps(x, _mm256_loadu_ps(bt.add(d * sp + c)), a0);
            a1 = _mm256_fmadd_ps(x, _mm256_loadu_ps(bt.add(d * sp + c + 8)), a1);
        }
        _mm256_storeu_ps(out.add(c), a0);
        _mm256_storeu_ps(out.add(c + 8), a1);
        c += 16;
    }
}

/// `out[:] = scale * sum_j c[j] m[j * DH..][..DH]` over j < sp (rows of m past S are zero).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn combine<const DH: usize>(c: *const f32, m: *const f32, sp: usize, scale: f32, out: *mut f32) {
    let mut acc = [[_mm256_setzero_ps(); 8]; 4];
    let mut j = 0;
    while j < sp {
        for (u, a) in acc.iter_mut().enumerate() {
            let cj = _mm256_broadcast_ss(&*c.add(j + u));
            for r in 0..DH / 8 {
                a[r] = _mm256_fmadd_ps(cj, _mm256_loadu_ps(m.add((j + u) * DH + r * 8)), a[r]);
            }
        }
        j += 4;
    }
    let s = _mm256_set1_ps(scale);
    for r in 0..DH / 8 {
        let v = _mm256_add_ps(_mm256_add_ps(acc[0][r], acc[1][r]), _mm256_add_ps(acc[2][r], acc[3][r]));
        _mm256_storeu_ps(out.add(r * 8), _mm256_mul_ps(s, v));
    }
}

/// `out[j * DH..][..DH] = sum_i a[i * sp + j] b[i * DH..][..DH]` for i < n and j < n rounded up
/// to 8 (a^T b with a [n, sp] and b [n, DH]); eight output rows at a time stay in registers.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn at_b_small<const DH: usize>(a: *const f32, b: *const f32, n: usize, sp: usize, out: *mut f32) {
    let mut j0 = 0;
    while j0 < n {
        let mut acc = [[_mm256_setzero_ps(); 8]; 8];
        for i in 0..n {
            let mut bv = [_mm256_setzero_ps(); 8];
            for r in 0..DH / 8 {
                bv[r] = _mm256_loadu_ps(b.add(i * DH + r * 8));
            }
            let ar = a.add(i * sp + j0);
            for (jj, acc_j) in acc.iter_mut().enumerate() {
                let s = _mm256_broadcast_ss(&*ar.add(jj));
                for r in 0..DH / 8 {
                    acc_j[r] = _mm256_fmadd_ps(s, bv[r], acc_j[r]);
                }
            }
        }
        for (jj, acc_j) in acc.iter().enumerate() {
            for r in 0..DH / 8 {
                _mm256_storeu_ps(out.add((j0 + jj) * DH + r * 8), acc_j[r]);
            }
        }
        j0 += 8;
    }
}

/// The probabilities of head `h` into `sc.p` [S, sp] (padded keys get exactly 0). Done in
/// passes over the whole [S, sp] matrix (scores and row maxima, then exponentials and row sums,
/// then the normalisation) so that the exponentials of different rows overlap in the pipeline.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn probabilities<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch) {
    let (geo, sp) = (job.geo, job.geo.padded());
    let n = geo.seq;
    assert!(sc.p.len() >= n * sp && sc.qs.len() >= n * DH && sc.kt.len() >= DH * sp && sc.rowstat.len() >= n);
    for i in 0..n {
        row_times_t::<DH>(sc.qs.as_ptr().add(i * DH), sc.kt.as_ptr(), sp, sc.p.as_mut_ptr().add(i * sp));
        let row = &mut sc.p[i * sp..(i + 1) * sp];
        if let Some(b) = job.bias {
            let base = b.spec.outer_offsets[job.outer] + h * b.spec.sh + i * b.spec.si;
            let sj = b.spec.sj;
            if sj == 1 {
                for (r, x) in row[..n].iter_mut().zip(&b.data[base..base + n]) {
                    *r += *x;
                }
            } else {
                for (j, r) in row[..n].iter_mut().enumerate() {
                    *r += b.data[base + j * sj];
                }
            }
        }
        row[n..].fill(f32::NEG_INFINITY);
        let p = row.as_ptr();
        let mut m = _mm256_loadu_ps(p);
        for c in (8..sp).step_by(8) {
            m = _mm256_max_ps(m, _mm256_loadu_ps(p.add(c)));
        }
        sc.rowstat[i] = hmax(m);
    }
    let p = sc.p.as_mut_ptr();
    for i in 0..n {
        let m = _mm256_set1_ps(sc.rowstat[i]);
        let row = p.add(i * sp);
        let mut s = _mm256_setzero_ps();
        for c in (0..sp).step_by(8) {
            let e = exp_nonpositive(_mm256_sub_ps(_mm256_loadu_ps(row.add(c)), m));
            _mm256_storeu_ps(row.add(c), e);
            s = _mm256_add_ps(s, e);
        }
        sc.rowstat[i] = hsum(s);
    }
    for i in 0..n {
        let total = _mm256_set1_ps(sc.rowstat[i]);
        let row = p.add(i * sp);
        for c in (0..sp).step_by(8) {
            _mm256_storeu_ps(row.add(c), _mm256_div_ps(_mm256_loadu_ps(row.add(c)), total));
        }
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; `DH % 8 == 0`; `out` is the job's output block.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn fwd_block<const DH: usize>(job: &Job, out: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let sp = geo.padded();
    assert!(DH % 8 == 0 && out.len() >= geo.block() && sc.vs.len() >= sp * DH);
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, false, false);
        probabilities::<DH>(job, h, sc);
        for i in 0..geo.seq {
            combine::<DH>(sc.p.as_ptr().add(i * sp), sc.vs.as_ptr(), sp, 1.0, out.as_mut_ptr().add(geo.at(h, i)));
        }
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; `DH % 8 == 0`; the slices are the job's blocks.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn bwd_block<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let (n, sp) = (geo.seq, geo.padded());
    let blk = geo.block();
    assert!(DH % 8 == 0 && dout.len() >= blk && dq.len() >= blk && dk.len() >= blk && dv.len() >= blk);
    assert!(sc.dout.len() >= sp * DH && sc.dp.len() >= n * sp && sc.dk.len() >= sp * DH && sc.dv.len() >= sp * DH);
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, true, true);
        probabilities::<DH>(job, h, sc);
        for i in 0..n {
            let o = geo.at(h, i);
            sc.dout[i * DH..(i + 1) * DH].copy_from_slice(&dout[o..o + DH]);
        }
        // dP = dO V^T
        for i in 0..n {
            row_times_t::<DH>(sc.dout.as_ptr().add(i * DH), sc.vt.as_ptr(), sp, sc.dp.as_mut_ptr().add(i * sp));
        }
        for i in 0..n {
            let p = sc.p.as_ptr().add(i * sp);
            let ds = sc.dp.as_mut_ptr().add(i * sp);
            // D_i = p_i . dP_i, then dS_i = p_i * (dP_i - D_i) in place.
            let di = if job.fault == AttnFault::MissingSoftmaxCorrection {
                0.0
            } else {
                let mut acc = _mm256_setzero_ps();
                for c in (0..sp).step_by(8) {
                    acc = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(c)), _mm256_loadu_ps(ds.add(c)), acc);
                }
                hsum(acc)
            };
            let dv8 = _mm256_set1_ps(di);
            for c in (0..sp).step_by(8) {
                let v = _mm256_mul_ps(_mm256_loadu_ps(p.add(c)), _mm256_sub_ps(_mm256_loadu_ps(ds.add(c)), dv8));
                _mm256_storeu_ps(ds.add(c), v);
            }
            // dQ_i = scale * dS_i K
            combine::<DH>(ds, sc.ks.as_ptr(), sp, job.scale, dq.as_mut_ptr().add(geo.at(h, i)));
            if job.fault == AttnFault::TransposedDk {
                // dK_i = sum_j dS_ij (scale q_j): the wrong orientation.
                combine::<DH>(ds, sc.qs.as_ptr(), sp, 1.0, sc.dk.as_mut_ptr().add(i * DH));
            }
        }
        // dV = P^T dO, dK = dS^T (scale q)
        at_b_small::<DH>(sc.p.as_ptr(), sc.dout.as_ptr(), n, sp, sc.dv.as_mut_ptr());
        if job.fault != AttnFault::TransposedDk {
            at_b_small::<DH>(sc.dp.as_ptr(), sc.qs.as_ptr(), n, sp, sc.dk.as_mut_ptr());
        }
        for s in 0..n {
            let o = geo.at(h, s);
            dk[o..o + DH].copy_from_slice(&sc.dk[s * DH..(s + 1) * DH]);
            dv[o..o + DH].copy_from_slice(&sc.dv[s * DH..(s + 1) * DH]);
        }
    }
}
