//! The fused exact GELU against candle's `gelu_erf` and f64 finite differences (tails and zero
//! included), and its negative control.

mod common;

use candle_core::Tensor;
use common::exact::gelu64;
use common::{check_op, dev, randn, rel_err_t, Report, FWD_TOL};
use potr3d_core::rng::Rng;
use potr3d_kernels::gelu::{gelu_erf_with_fault, GeluFault};

fn gelu_case(fault: GeluFault, dims: &[usize], seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let inputs = [randn(&mut rng, dims, 0.0, 2.0)];
    let fast = move |xs: &[Tensor]| gelu_erf_with_fault(&xs[0], fault);
    let reference = |xs: &[Tensor]| xs[0].gelu_erf();
    let exact = |xs: &[Vec<f64>]| gelu64(&xs[0]);
    check_op(&fast, &reference, &exact, &inputs, 1, &[1.0], seed + 1)
}

#[test]
fn gelu_matches_reference_and_finite_differences() {
    gelu_case(GeluFault::None, &[7, 15, 128], 5).assert_ok("gelu [7,15,128]");
    gelu_case(GeluFault::None, &[64, 27, 128], 6).assert_ok("gelu [64,27,128]");
    // Extremes: far tails and zero.
    let x = Tensor::new(&[-30f32, -8.0, -5.5, -3.0, -1e-3, 0.0, 1e-3, 0.7, 3.0, 5.5, 8.0, 30.0], &dev()).unwrap();
    let e = rel_err_t(&potr3d_kernels::gelu_erf(&x).unwrap(), &x.gelu_erf().unwrap());
    eprintln!("gelu extremes: {e:.2e}");
    assert!(e <= FWD_TOL);
}

#[test]
fn gelu_negative_control_is_caught() {
    gelu_case(GeluFault::MissingDensityTerm, &[7, 15, 128], 7).assert_caught("gelu, missing x phi(x)");
}
