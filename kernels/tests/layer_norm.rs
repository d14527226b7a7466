//! The fused LayerNorm against the reference composition and f64 finite differences, and its
//! negative controls.

mod common;

use candle_core::Tensor;
use common::exact::ln64;
use common::{check_op, randn, reference, Report, Res};
use potr3d_core::rng::Rng;
use potr3d_kernels::layer_norm::{layer_norm_with_fault, LnFault};

fn ln_reference(xs: &[Tensor]) -> Res<Tensor> {
    reference::layer_norm(&xs[0], &xs[1], &xs[2], 1e-5)
}

fn ln_case(fault: LnFault, rows: &[usize], seed: u64) -> Report {
    let mut rng = Rng::new(seed);
    let mut dims = rows.to_vec();
    dims.push(64);
    let inputs = [randn(&mut rng, &dims, 0.5, 2.0), randn(&mut rng, &[64], 1.0, 0.5), randn(&mut rng, &[64], 0.0, 0.5)];
    let fast = move |xs: &[Tensor]| layer_norm_with_fault(&xs[0], &xs[1], &xs[2], 1e-5, fault);
    let exact = |xs: &[Vec<f64>]| ln64(&xs[0], &xs[1], &xs[2], 1e-5);
    check_op(&fast, &ln_reference, &exact, &inputs, 3, &[2.0, 1.0, 1.0], seed + 1)
}

#[test]
fn layer_norm_matches_reference_and_finite_differences() {
    ln_case(LnFault::None, &[3, 5, 15], 1).assert_ok("layer norm [3,5,15,64]");
    // Enough rows for the multi-threaded path.
    ln_case(LnFault::None, &[16, 27, 15], 2).assert_ok("layer norm [16,27,15,64]");
}

#[test]
fn layer_norm_negative_controls_are_caught() {
    ln_case(LnFault::SignOfVarianceTerm, &[3, 5, 15], 3).assert_caught("layer norm, sign of the variance term");
    ln_case(LnFault::GammaUnnormalised, &[3, 5, 15], 4).assert_caught("layer norm, dgamma unnormalised");
}
