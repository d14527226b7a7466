//! The fused block's whole-buffer passes, each split over threads: the permutation to and from
//! the layout attention runs in, and the element-wise residual, mask and add passes of the
//! forward and backward (over caller-owned buffers, so the block decides where memory lives).

use crate::par::{for_parts, OutPtr};
use crate::pool;
use std::ops::Range;

/// Elements per thread below which one thread does an element-wise pass alone.
const MIN_ITEMS: usize = 1 << 16;

/// Where the attention axis sits: the input is [outer, seq, inner, D].
#[derive(Debug, Clone, Copy)]
pub(super) struct SeqAxes {
    pub outer: usize,
    pub seq: usize,
    pub inner: usize,
}

impl SeqAxes {
    /// [outer, seq, inner, D] -> [outer, inner, seq, D] (`back`: the inverse).
    pub fn permute(&self, x: &[f32], d: usize, back: bool) -> Vec<f32> {
        let SeqAxes { outer, seq, inner } = *self;
        let mut y = pool::take(x.len());
        let yo = OutPtr::new(&mut y);
        let chunk = seq * inner * d;
        for_parts(outer, 1, |_, r| {
            for o in r {
                // SAFETY: each outer index owns its chunk.
                let (src, dst) = (&x[o * chunk..(o + 1) * chunk], unsafe { yo.range(o * chunk..(o + 1) * chunk) });
                for s in 0..seq {
                    for i in 0..inner {
                        let (a, b) = ((s * inner + i) * d, (i * seq + s) * d);
                        let (from, to) = if back { (b, a) } else { (a, b) };
                        dst[to..to + d].copy_from_slice(&src[from..from + d]);
                    }
                }
            }
        });
        y
    }
}

/// Element-wise over `n` items split over threads: `f(range)`.
pub(super) fn elementwise(n: usize, f: impl Fn(Range<usize>) + Sync) {
    for_parts(n, MIN_ITEMS, |_, r| f(r));
}

/// `out = base + mask * branch` (mask `None`: all ones).
pub(super) fn residual(base: &[f32], branch: &[f32], mask: Option<&[f32]>, out: &mut [f32]) {
    let oo = OutPtr::new(out);
    elementwise(out.len(), |r| {
        // SAFETY: disjoint ranges.
        let o = unsafe { oo.range(r.clone()) };
        let (b, h) = (&base[r.clone()], &branch[r.clone()]);
        match mask {
            Some(m) => {
                for (((o, b), h), m) in o.iter_mut().zip(b).zip(h).zip(&m[r]) {
                    *o = *b + *h * *m;
                }
            }
            None => {
                for ((o, b), h) in o.iter_mut().zip(b).zip(h) {
                    *o = *b + *h;
                }
            }
        }
    });
}

/// `out = mask * g`.
pub(super) fn masked(g: &[f32], mask: &[f32], out: &mut [f32]) {
    let oo = OutPtr::new(out);
    elementwise(out.len(), |r| {
        // SAFETY: disjoint ranges.
        let o = unsafe { oo.range(r.clone()) };
        for ((o, g), m) in o.iter_mut().zip(&g[r.clone()]).zip(&mask[r]) {
            *o = *g * *m;
        }
    });
}

/// `y += x`.
pub(super) fn add_into(y: &mut [f32], x: &[f32]) {
    let yo = OutPtr::new(y);
    elementwise(x.len(), |r| {
        // SAFETY: disjoint ranges.
        let o = unsafe { yo.range(r.clone()) };
        for (o, x) in o.iter_mut().zip(&x[r]) {
            *o += *x;
        }
    });
}
