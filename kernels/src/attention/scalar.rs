//! The portable attention kernels: plain loops over the per-thread scratch that LLVM
//! vectorises where it can, for every supported head dim (the AVX2 kernels in `avx2` cover
//! head dims that are a multiple of 8 on CPUs that have the instructions). Per head the whole
//! [S, sp] score matrix is built row by row, queries as rows and keys padded to `sp`.

use super::job::{Job, Scratch};
use crate::fault::{fault_is, AttnFault};
use crate::simd;

#[inline(always)]
fn load_head<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch, with_ks: bool, with_vt: bool) {
    let (geo, sp) = (job.geo, job.geo.padded());
    for s in 0..geo.seq {
        let o = geo.at(h, s);
        let (q, k, v) = (&job.q[o..o + DH], &job.k[o..o + DH], &job.v[o..o + DH]);
        for d in 0..DH {
            sc.qs[s * DH + d] = q[d] * job.scale;
            sc.kt[d * sp + s] = k[d];
        }
        if with_ks {
            sc.ks[s * DH..(s + 1) * DH].copy_from_slice(k);
        }
        sc.vs[s * DH..(s + 1) * DH].copy_from_slice(v);
        if with_vt {
            for d in 0..DH {
                sc.vt[d * sp + s] = v[d];
            }
        }
    }
}

/// `out[i, :] = a[i, :] b` for `a` [S, DH] and `bt` = b^T [DH, sp]: out [S, sp].
#[inline(always)]
fn rows_times_t<const DH: usize>(a: &[f32], bt: &[f32], n: usize, sp: usize, out: &mut [f32]) {
    for i in 0..n {
        let ai: [f32; DH] = a[i * DH..(i + 1) * DH].try_into().unwrap();
        let row = &mut out[i * sp..(i + 1) * sp];
        row.fill(0.0);
        for d in 0..DH {
            let x = ai[d];
            for (r, b) in row.iter_mut().zip(&bt[d * sp..(d + 1) * sp]) {
                *r += x * *b;
            }
        }
    }
}

/// `sum_j c[j] m[j, :]` for `c` [sp] and `m` [sp, DH] (rows past S are zero).
#[inline(always)]
fn combine<const DH: usize>(c: &[f32], m: &[f32], sp: usize) -> [f32; DH] {
    let mut acc = [[0f32; DH]; 4];
    for j in (0..sp).step_by(4) {
        for u in 0..4 {
            let cj = c[j + u];
            let r = &m[(j + u) * DH..(j + u + 1) * DH];
            for d in 0..DH {
                acc[u][d] += cj * r[d];
            }
        }
    }
    let mut out = [0f32; DH];
    for d in 0..DH {
        out[d] = (acc[0][d] + acc[1][d]) + (acc[2][d] + acc[3][d]);
    }
    out
}

/// `m[j, :] += c[j] v` for j < n.
#[inline(always)]
fn rank1<const DH: usize>(c: &[f32], v: &[f32; DH], n: usize, m: &mut [f32]) {
    for j in 0..n {
        let cj = c[j];
        let r = &mut m[j * DH..(j + 1) * DH];
        for d in 0..DH {
            r[d] += cj * v[d];
        }
    }
}

/// The probabilities of head `h` into `sc.p` [S, sp] (padded keys get exactly 0).
#[inline(always)]
fn probabilities<const DH: usize>(job: &Job, h: usize, sc: &mut Scratch) {
    let (geo, sp) = (job.geo, job.geo.padded());
    let n = geo.seq;
    rows_times_t::<DH>(&sc.qs, &sc.kt, n, sp, &mut sc.p);
    for i in 0..n {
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
        let m = simd::max(row);
        for x in row.iter_mut() {
            *x = simd::exp(*x - m);
        }
        let total = simd::sum(row);
        for x in row.iter_mut() {
            *x /= total;
        }
    }
}

#[inline(always)]
pub(super) fn fwd_block<const DH: usize>(job: &Job, out: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let sp = geo.padded();
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, false, false);
        probabilities::<DH>(job, h, sc);
        for i in 0..geo.seq {
            let o = combine::<DH>(&sc.p[i * sp..(i + 1) * sp], &sc.vs, sp);
            out[geo.at(h, i)..geo.at(h, i) + DH].copy_from_slice(&o);
        }
    }
}

#[inline(always)]
pub(super) fn bwd_block<const DH: usize>(job: &Job, dout: &[f32], dq: &mut [f32], dk: &mut [f32], dv: &mut [f32], sc: &mut Scratch) {
    let geo = job.geo;
    let (n, sp) = (geo.seq, geo.padded());
    for h in 0..geo.heads {
        load_head::<DH>(job, h, sc, true, true);
        probabilities::<DH>(job, h, sc);
        for i in 0..n {
            let o = geo.at(h, i);
            sc.dout[i * DH..(i + 1) * DH].copy_from_slice(&dout[o..o + DH]);
        }
        // dP = dO V^T
        rows_times_t::<DH>(&sc.dout, &sc.vt, n, sp, &mut sc.dp);
        sc.dk.fill(0.0);
        sc.dv.fill(0.0);
        for i in 0..n {
            let (p, ds) = (&sc.p[i * sp..(i + 1) * sp], &mut sc.dp[i * sp..(i + 1) * sp]);
            // dS_i = p_i * (dP_i - D_i)
            let di = if fault_is!(job.fault, AttnFault::MissingSoftmaxCorrection) { 0.0 } else { simd::dot(p, ds) };
            for (s, &pj) in ds.iter_mut().zip(p) {
                *s = pj * (*s - di);
            }
            // dV += p_i^T dO_i
            let go: [f32; DH] = sc.dout[i * DH..(i + 1) * DH].try_into().unwrap();
            rank1::<DH>(p, &go, n, &mut sc.dv);
            // dQ_i = scale * dS_i K
            let g = combine::<DH>(ds, &sc.ks, sp);
            let o = &mut dq[geo.at(h, i)..geo.at(h, i) + DH];
            for d in 0..DH {
                o[d] = job.scale * g[d];
            }
            if fault_is!(job.fault, AttnFault::TransposedDk) {
                // dK_i = sum_j dS_ij (scale q_j): the wrong orientation.
                let g = combine::<DH>(ds, &sc.qs, sp);
                sc.dk[i * DH..(i + 1) * DH].copy_from_slice(&g);
            } else {
                // dK += dS_i^T (scale q_i)
                let qi: [f32; DH] = sc.qs[i * DH..(i + 1) * DH].try_into().unwrap();
                rank1::<DH>(ds, &qi, n, &mut sc.dk);
            }
        }
        for s in 0..n {
            let o = geo.at(h, s);
            dk[o..o + DH].copy_from_slice(&sc.dk[s * DH..(s + 1) * DH]);
            dv[o..o + DH].copy_from_slice(&sc.dv[s * DH..(s + 1) * DH]);
        }
    }
}
