//! Optimal assignment (the Hungarian algorithm, in its O(n^2 m) shortest-augmenting-path form
//! with dual potentials).

/// Minimum-cost assignment on a rectangular cost matrix (`cost[row][col]`).
///
/// Returns, for each row, the column assigned to it. Every row is assigned when there are no
/// more rows than columns, otherwise every column is assigned (and the other rows get `None`).
/// The total cost of the assigned pairs is the smallest possible among such assignments. Ties
/// are broken deterministically (the result depends only on the matrix).
///
/// Panics if the rows have different lengths or a cost is not finite.
pub fn hungarian(cost: &[Vec<f64>]) -> Vec<Option<usize>> {
    let n = cost.len();
    let m = cost.first().map_or(0, Vec::len);
    assert!(cost.iter().all(|r| r.len() == m), "hungarian: rows of different lengths");
    assert!(cost.iter().flatten().all(|c| c.is_finite()), "hungarian: costs must be finite");
    if n == 0 || m == 0 {
        return vec![None; n];
    }
    if n <= m {
        solve(n, m, |i, j| cost[i][j])
    } else {
        // Solve the transpose (columns as rows) and invert the answer.
        let by_col = solve(m, n, |i, j| cost[j][i]);
        let mut out = vec![None; n];
        for (col, row) in by_col.into_iter().enumerate() {
            if let Some(r) = row {
                out[r] = Some(col);
            }
        }
        out
    }
}

/// `n <= m`; every row gets a column.
fn solve(n: usize, m: usize, a: impl Fn(usize, usize) -> f64) -> Vec<Option<usize>> {
    // 1-based; column 0 and row 0 are the virtual start of each augmenting path.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1]; // p[j]: row matched to column j (0 = none)
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                if cur < minv[j] {
                    minv[j] = cur;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            debug_assert!(j1 != 0, "an unused column always exists when n <= m");
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_cases() {
        assert_eq!(hungarian(&[]), Vec::<Option<usize>>::new());
        assert_eq!(hungarian(&[vec![], vec![]]), vec![None, None]);
        assert_eq!(hungarian(&[vec![3.0]]), vec![Some(0)]);
        // Greedy would take (0,0)=1 and then (1,1)=10; the optimum is 2 + 2.
        let c = vec![vec![1.0, 2.0], vec![2.0, 10.0]];
        assert_eq!(hungarian(&c), vec![Some(1), Some(0)]);
        // More rows than columns.
        let c = vec![vec![5.0], vec![1.0], vec![3.0]];
        assert_eq!(hungarian(&c), vec![None, Some(0), None]);
    }
}
