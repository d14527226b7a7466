//! The ops re-implemented in f64, for the finite-difference checks (and, composed, the fused
//! block's).

pub fn ln64(x: &[f64], g: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
    let c = g.len();
    let mut y = vec![0.0; x.len()];
    for (xr, yr) in x.chunks(c).zip(y.chunks_mut(c)) {
        let mean = xr.iter().sum::<f64>() / c as f64;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / c as f64;
        for j in 0..c {
            yr[j] = (xr[j] - mean) / (var + eps).sqrt() * g[j] + b[j];
        }
    }
    y
}

pub fn gelu64(x: &[f64]) -> Vec<f64> {
    x.iter().map(|&v| 0.5 * v * (1.0 + candle_core::cpu::erf::erf_f64(v / std::f64::consts::SQRT_2))).collect()
}

/// Attention on [outer, H, S, dh] (heads first) or [outer, S, H * dh] (packed); `bias` is the
/// full [outer, H, S, S] bias or empty.
pub fn attn64(q: &[f64], k: &[f64], v: &[f64], bias: &[f64], outer: usize, heads: usize, s: usize, dh: usize, packed: bool) -> Vec<f64> {
    let at = |b: usize, h: usize, i: usize, d: usize| {
        if packed {
            ((b * s + i) * heads + h) * dh + d
        } else {
            ((b * heads + h) * s + i) * dh + d
        }
    };
    let scale = 1.0 / (dh as f64).sqrt();
    let mut out = vec![0.0; q.len()];
    for b in 0..outer {
        for h in 0..heads {
            for i in 0..s {
                let mut sc: Vec<f64> = (0..s)
                    .map(|j| {
                        let dot: f64 = (0..dh).map(|d| q[at(b, h, i, d)] * k[at(b, h, j, d)]).sum();
                        dot * scale + if bias.is_empty() { 0.0 } else { bias[((b * heads + h) * s + i) * s + j] }
                    })
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                sc.iter_mut().for_each(|x| *x = (*x - m).exp());
                let z: f64 = sc.iter().sum();
                for d in 0..dh {
                    out[at(b, h, i, d)] = (0..s).map(|j| sc[j] / z * v[at(b, h, j, d)]).sum();
                }
            }
        }
    }
    out
}

pub fn linear64(x: &[f64], w: &[f64], b: &[f64]) -> Vec<f64> {
    let out = b.len();
    let inp = w.len() / out;
    let mut y = vec![0.0; x.len() / inp * out];
    for (xr, yr) in x.chunks(inp).zip(y.chunks_mut(out)) {
        for o in 0..out {
            yr[o] = b[o] + (0..inp).map(|i| xr[i] * w[o * inp + i]).sum::<f64>();
        }
    }
    y
}
