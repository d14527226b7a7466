//! The fused linear layer (AVX2 kernels and candle's matmul) against the reference composition
//! and f64 finite differences at the model's shapes and odd ones, its negative control, and a
//! timing of candle's gemm at the model's shapes.

mod common;

use candle_core::Tensor;
use common::exact::linear64;
use common::{check_op, randn, reference, Report, Res};
use potr3d_core::rng::Rng;
use potr3d_kernels::linear::{linear_with_fault, LinearFault};

fn linear_reference(xs: &[Tensor]) -> Res<Tensor> {
    reference::linear(&xs[0], &xs[1], &xs[2])
}

/// `portable` forces candle's matmul (the AVX2 kernels run otherwise where they apply).
fn linear_case(fault: LinearFault, portable: bool, rows: &[usize], inp: usize, out: usize, seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let mut dims = rows.to_vec();
    dims.push(inp);
    let inputs = [randn(&mut rng, &dims, 0.0, 1.0), randn(&mut rng, &[out, inp], 0.0, 0.2), randn(&mut rng, &[out], 0.0, 0.2)];
    let fast = move |xs: &[Tensor]| linear_with_fault(&xs[0], &xs[1], &xs[2], fault, portable);
    let exact = |xs: &[Vec<f64>]| linear64(&xs[0], &xs[1], &xs[2]);
    check_op(&fast, &linear_reference, &exact, &inputs, 3, &[1.0, 0.2, 0.2], seed + 1)
}

#[test]
fn linear_matches_reference_and_finite_differences() {
    for portable in [false, true] {
        let kernel = if portable { "candle matmul" } else { "default" };
        // The model's linear layers: embed 2 -> 64, q/k/v/out 64 -> 64, fc1 64 -> 128,
        // fc2 128 -> 64, head 64 -> 3; and odd sizes (row and column remainders of the tiles).
        for (i, (inp, out)) in [(2usize, 64usize), (64, 64), (64, 128), (128, 64), (64, 3), (24, 40), (8, 8)].into_iter().enumerate() {
            linear_case(LinearFault::None, portable, &[3, 5, 13], inp, out, 40 + i as u64)
                .assert_ok(&format!("linear ({kernel}) [3,5,13,{inp}] -> {out}"));
        }
        // Enough rows for the multi-threaded paths.
        linear_case(LinearFault::None, portable, &[16, 27, 15], 64, 128, 49).assert_ok(&format!("linear ({kernel}) [16,27,15,64] -> 128"));
    }
}

#[test]
fn linear_negative_control_is_caught() {
    linear_case(LinearFault::TransposedDw, false, &[3, 5, 15], 64, 64, 47).assert_caught("linear (default), transposed dW");
    linear_case(LinearFault::TransposedDw, true, &[3, 5, 15], 64, 64, 48).assert_caught("linear (candle matmul), transposed dW");
}

/// Timing only: does a large gemm scale over the machine's threads?
#[test]
#[ignore]
fn time_big_gemm() {
    let mut rng = Rng::new(1);
    let a = randn(&mut rng, &[1024, 1024], 0.0, 1.0);
    let b = randn(&mut rng, &[1024, 1024], 0.0, 1.0);
    let _ = a.matmul(&b).unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..10 {
        let _ = a.matmul(&b).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 10.0;
    eprintln!("gemm 1024^3: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 1024f64.powi(3) / dt * 1e-9);
    let x = randn(&mut rng, &[19440, 64], 0.0, 1.0);
    let w = randn(&mut rng, &[64, 64], 0.0, 1.0);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = x.matmul(&w.t().unwrap()).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm 19440x64x64: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
    let g = randn(&mut rng, &[19440, 64], 0.0, 1.0);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = g.t().unwrap().matmul(&x).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm dW = g^T x (64x19440 @ 19440x64): {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
    let t0 = std::time::Instant::now();
    for _ in 0..20 {
        let _ = g.matmul(&w).unwrap();
    }
    let dt = t0.elapsed().as_secs_f64() / 20.0;
    eprintln!("gemm dx = g W: {:.2} ms, {:.1} GFLOP/s", dt * 1e3, 2.0 * 19440.0 * 64.0 * 64.0 / dt * 1e-9);
}
