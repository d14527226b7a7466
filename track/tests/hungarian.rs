//! Property 4: the Hungarian algorithm finds an optimal assignment (checked by brute force on
//! random small matrices, square and rectangular, with and without ties).

use potr3d_core::rng::Rng;
use potr3d_track::hungarian;

/// The smallest total cost over all assignments of min(n, m) pairs, by enumeration.
fn brute_force(cost: &[Vec<f64>]) -> f64 {
    let (n, m) = (cost.len(), cost[0].len());
    fn go(cost: &[Vec<f64>], row: usize, used: &mut Vec<bool>, skips_left: usize, acc: f64, best: &mut f64) {
        if row == cost.len() {
            *best = best.min(acc);
            return;
        }
        if skips_left > 0 {
            go(cost, row + 1, used, skips_left - 1, acc, best); // leave this row unassigned
        }
        for j in 0..used.len() {
            if !used[j] {
                used[j] = true;
                go(cost, row + 1, used, skips_left, acc + cost[row][j], best);
                used[j] = false;
            }
        }
    }
    let mut best = f64::INFINITY;
    go(cost, 0, &mut vec![false; m], n.saturating_sub(m), 0.0, &mut best);
    best
}

fn check(cost: &[Vec<f64>]) -> f64 {
    let (n, m) = (cost.len(), cost[0].len());
    let a = hungarian(cost);
    assert_eq!(a.len(), n);
    let cols: Vec<usize> = a.iter().flatten().copied().collect();
    assert_eq!(cols.len(), n.min(m), "{cost:?} -> {a:?}");
    let mut sorted = cols.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), cols.len(), "a column assigned twice: {a:?}");
    assert!(cols.iter().all(|&c| c < m));
    let total: f64 = a.iter().enumerate().filter_map(|(i, c)| c.map(|c| cost[i][c])).sum();
    let best = brute_force(cost);
    assert!((total - best).abs() < 1e-9, "{cost:?}: hungarian {total} vs brute force {best}");
    total
}

/// Row by row, the cheapest free column (the naive alternative).
fn greedy_total(cost: &[Vec<f64>]) -> f64 {
    let mut used = vec![false; cost[0].len()];
    let mut total = 0.0;
    for r in cost.iter().take(cost[0].len()) {
        let j = (0..used.len()).filter(|&j| !used[j]).min_by(|&a, &b| r[a].total_cmp(&r[b])).unwrap();
        used[j] = true;
        total += r[j];
    }
    total
}

#[test]
fn hungarian_matches_brute_force() {
    let mut rng = Rng::new(2024);
    let mut greedy_worse = 0;
    let mut cases = 0;
    for n in 1..=6 {
        for m in 1..=6 {
            for rep in 0..40 {
                let cost: Vec<Vec<f64>> = (0..n)
                    .map(|_| {
                        (0..m)
                            .map(|_| match rep % 4 {
                                0 => rng.uniform(),
                                1 => rng.below(4) as f64, // many ties
                                2 => rng.range(-100.0, 100.0),
                                _ => -rng.uniform(), // the tracker's costs are <= 0
                            })
                            .collect()
                    })
                    .collect();
                let total = check(&cost);
                cases += 1;
                if n <= m && greedy_total(&cost) > total + 1e-9 {
                    greedy_worse += 1;
                }
            }
        }
    }
    // Negative control: the brute-force check can tell a suboptimal matcher apart.
    assert!(greedy_worse > cases / 10, "greedy was worse in only {greedy_worse} of {cases} cases");
}

#[test]
fn hungarian_edge_cases() {
    assert!(hungarian(&[]).is_empty());
    assert_eq!(hungarian(&[vec![], vec![]]), vec![None, None]);
    assert_eq!(hungarian(&vec![vec![0.0; 3]; 3]).iter().flatten().count(), 3);
    // Deterministic: the same matrix always gives the same answer.
    let c = vec![vec![1.0, 1.0, 1.0], vec![1.0, 1.0, 1.0]];
    assert_eq!(hungarian(&c), hungarian(&c));
    // Large and small magnitudes together.
    let c = vec![vec![1e9, 1.0], vec![1.0, 1e9], vec![0.5, 0.5]];
    check(&c);
}
