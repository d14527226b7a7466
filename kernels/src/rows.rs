//! Row-broadcast operations with fast backward passes: `a + b` and `cond ? a : b` where `a`
//! has the result's shape [..., C] and `b` broadcasts to it with the same last axis (the
//! lifter's positional encodings [K, D] and [T, 1, 1, D], and its mask token [D]).
//!
//! In candle the gradient of a broadcast operand is a sum over the broadcast axes through its
//! generic strided reduction (3.7 % of a `perf record` profile of the fused-block step at one
//! thread, before this op); here it is
//! one pass over the rows adding each gradient row into the `b` row it came from (per-thread
//! partial sums, added at the end).

use crate::par::{for_parts, parts_for, OutPtr};
use crate::storage::{check_cpu_f32, cpu_f32, tensor, F32Guard};
use candle_core::{bail, CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};

const NAME: &str = "fast-rows";
const MIN_ROWS: usize = 2048;

/// For each row of `a` (all axes but the last), the row of `b` it meets, or `None` when `b`
/// does not broadcast to `a` row-wise (different last axis, or `a` itself broadcast).
fn row_map(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let (ra, rb) = (a.len(), b.len());
    if ra == 0 || rb == 0 || rb > ra || a[ra - 1] != b[rb - 1] {
        return None;
    }
    // b's dims aligned right to a's leading axes; stride 0 where b broadcasts.
    let lead = &a[..ra - 1];
    let mut bdims = vec![1; ra - rb];
    bdims.extend_from_slice(&b[..rb - 1]);
    let mut strides = vec![0; lead.len()];
    let mut s = 1;
    for i in (0..lead.len()).rev() {
        match (bdims[i], lead[i]) {
            (1, _) => strides[i] = 0,
            (x, y) if x == y => strides[i] = s,
            _ => return None,
        }
        s *= bdims[i];
    }
    let rows: usize = lead.iter().product();
    let mut map = Vec::with_capacity(rows);
    let mut idx = vec![0; lead.len()];
    for _ in 0..rows {
        map.push(idx.iter().zip(&strides).map(|(i, s)| i * s).sum());
        for i in (0..lead.len()).rev() {
            idx[i] += 1;
            if idx[i] < lead[i] {
                break;
            }
            idx[i] = 0;
        }
    }
    Some(map)
}

enum Kind {
    Add,
    /// Per row of `a`: take `a` (true) or `b` (false).
    Select(Vec<bool>),
}

struct RowsOp {
    kind: Kind,
    map: Vec<usize>,
    width: usize,
}

impl CustomOp2 for RowsOp {
    fn name(&self) -> &'static str {
        NAME
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (a, b, c) = (cpu_f32(NAME, s1, l1)?, cpu_f32(NAME, s2, l2)?, self.width);
        if a.len() != self.map.len() * c {
            bail!("{NAME}: {} values for {} rows of {c}", a.len(), self.map.len());
        }
        let mut y = vec![0f32; a.len()];
        let yo = OutPtr::new(&mut y);
        for_parts(self.map.len(), MIN_ROWS, |_, r| {
            // SAFETY: disjoint row ranges.
            let out = unsafe { yo.range(r.start * c..r.end * c) };
            for (i, row) in r.clone().zip(out.chunks_exact_mut(c)) {
                let (ar, br) = (&a[i * c..(i + 1) * c], &b[self.map[i] * c..(self.map[i] + 1) * c]);
                match &self.kind {
                    Kind::Add => {
                        for ((o, x), y) in row.iter_mut().zip(ar).zip(br) {
                            *o = *x + *y;
                        }
                    }
                    Kind::Select(take_a) => row.copy_from_slice(if take_a[i] { ar } else { br }),
                }
            }
        });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(&self, a: &Tensor, b: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let c = self.width;
        let rows = self.map.len();
        let (da, gsum) = {
            let gg = F32Guard::new(NAME, &grad)?;
            let g = gg.slice();
            let parts = parts_for(rows, MIN_ROWS);
            let bl = b.elem_count();
            let mut partial = vec![0f32; parts * bl];
            let po = OutPtr::new(&mut partial);
            for_parts(rows, MIN_ROWS, |p, r| {
                // SAFETY: part p owns its slice of `partial`.
                let acc = unsafe { po.range(p * bl..(p + 1) * bl) };
                for i in r {
                    if let Kind::Select(take_a) = &self.kind {
                        if take_a[i] {
                            continue;
                        }
                    }
                    let o = self.map[i] * c;
                    for (s, v) in acc[o..o + c].iter_mut().zip(&g[i * c..(i + 1) * c]) {
                        *s += *v;
                    }
                }
            });
            let (first, rest) = partial.split_at_mut(bl);
            for p in rest.chunks_exact(bl) {
                for (x, y) in first.iter_mut().zip(p) {
                    *x += *y;
                }
            }
            partial.truncate(bl);
            let da = match &self.kind {
                Kind::Add => grad.clone(),
                Kind::Select(take_a) => {
                    let mut d = g.to_vec();
                    for (row, keep) in d.chunks_exact_mut(c).zip(take_a) {
                        if !keep {
                            row.fill(0.0);
                        }
                    }
                    tensor(d, a.dims())?
                }
            };
            (da, partial)
        };
        Ok((Some(da), Some(tensor(gsum, b.dims())?)))
    }
}

fn prepare(a: &Tensor, b: &Tensor) -> Result<Option<Vec<usize>>> {
    check_cpu_f32(NAME, a)?;
    check_cpu_f32(NAME, b)?;
    Ok(row_map(a.dims(), b.dims()))
}

/// `a + b` with `b` broadcast row-wise to `a`'s shape (same last axis); `None` when the shapes
/// are not of that form (the caller then uses candle's broadcast).
pub fn add_rows(a: &Tensor, b: &Tensor) -> Result<Option<Tensor>> {
    let Some(map) = prepare(a, b)? else { return Ok(None) };
    let width = *a.dims().last().expect("row_map checked the rank");
    Ok(Some(a.contiguous()?.apply_op2(&b.contiguous()?, RowsOp { kind: Kind::Add, map, width })?))
}

/// `cond ? a : b` per row, `cond` one flag per row of `a` (no gradient), `b` broadcast
/// row-wise; `None` when the shapes are not of that form.
pub fn select_rows(take_a: Vec<bool>, a: &Tensor, b: &Tensor) -> Result<Option<Tensor>> {
    let Some(map) = prepare(a, b)? else { return Ok(None) };
    if take_a.len() != map.len() {
        return Ok(None);
    }
    let width = *a.dims().last().expect("row_map checked the rank");
    Ok(Some(a.contiguous()?.apply_op2(&b.contiguous()?, RowsOp { kind: Kind::Select(take_a), map, width })?))
}

#[cfg(test)]
mod tests {
    use super::row_map;

    #[test]
    fn row_maps_follow_broadcasting() {
        // [2, 3, 4] + [3, 4]: row (i, j) meets row j.
        assert_eq!(row_map(&[2, 3, 4], &[3, 4]).unwrap(), vec![0, 1, 2, 0, 1, 2]);
        // [2, 3, 4] + [2, 1, 4]: row (i, j) meets row i.
        assert_eq!(row_map(&[2, 3, 4], &[2, 1, 4]).unwrap(), vec![0, 0, 0, 1, 1, 1]);
        // [2, 3, 4] + [4]: every row meets row 0.
        assert_eq!(row_map(&[2, 3, 4], &[4]).unwrap(), vec![0; 6]);
        // Not row-wise: a different last axis, a broadcast `a`, mismatched dims.
        assert!(row_map(&[2, 3, 4], &[3, 1]).is_none());
        assert!(row_map(&[1, 4], &[3, 4]).is_none());
        assert!(row_map(&[2, 3, 4], &[2, 4]).is_none());
    }
}
