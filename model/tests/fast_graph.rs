//! `FastCandleGraph` (the fused ops of `potr3d_kernels` swapped into the lifter's graph) against
//! the reference executor `CandleGraph` on the whole model: the outputs agree (`max |a - b| /
//! max |b|` at most `MODEL_FWD_TOL` = 1e-5), and the fused path keeps the exact masking of empty
//! person slots. The kernels themselves are checked op by op in `kernels/tests/`; the gradients
//! of a training step in `fused_vs_autograd.rs`.

use candle_core::{Device, Tensor};
use potr3d_core::batch::InputBatch;
use potr3d_model::{CandleGraph, Config, FastCandleGraph, Graph, Lifter, LifterInputs};

const MODEL_FWD_TOL: f64 = 1e-5;

fn dev() -> Device {
    Device::Cpu
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// `max |a - b| / max |b|`.
fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max);
    let den = b.iter().map(|y| (*y as f64).abs()).fold(0.0, f64::max);
    num / den.max(1e-30)
}

fn run(model: &Lifter, g: &mut impl Graph<T = Tensor>, inputs: &LifterInputs<Tensor>) -> (Vec<f32>, Vec<f32>) {
    let out = model.forward(g, inputs).unwrap();
    (values(&out.joints_cam), values(&out.raw))
}

#[test]
fn fast_inference_equals_reference_inference() {
    let cfg = Config::default();
    let model = Lifter::random(&cfg, 3, &dev()).unwrap();
    let mut batch = InputBatch::random(3, 27, 3, 15, 4);
    // A frame where every person slot is empty: every IPST key masked.
    for j in 0..3 * 15 {
        batch.confidence[(5 * 3) * 15 + j] = 0.0;
    }
    let inputs = LifterInputs::from_batch(&batch, &dev()).unwrap();
    let (jr, rr) = run(&model, &mut CandleGraph::inference(&dev()), &inputs);
    let (jf, rf) = run(&model, &mut FastCandleGraph::inference(&dev()), &inputs);
    let (ej, er) = (rel_err(&jf, &jr), rel_err(&rf, &rr));
    eprintln!("model forward: joints_cam {ej:.2e}, raw {er:.2e}");
    assert!(ej <= MODEL_FWD_TOL && er <= MODEL_FWD_TOL);
    assert!(jf.iter().all(|v| v.is_finite()));

    // The fused path keeps the reference's exact masking: moving an empty person's
    // keypoints in a frame changes nothing for the other persons in that frame.
    let (t, n, k) = (27, 3, 15);
    let f = (0..t)
        .find(|&f| (0..k).all(|j| batch.confidence[(f * n + 2) * k + j] == 0.0) && (0..k).any(|j| batch.confidence[(f * n) * k + j] > 0.5));
    if let Some(f) = f {
        let mut moved = batch.clone();
        for j in 0..k {
            moved.keypoints[2 * ((f * n + 2) * k + j)] += 400.0;
        }
        let (jm, _) = run(&model, &mut FastCandleGraph::inference(&dev()), &LifterInputs::from_batch(&moved, &dev()).unwrap());
        let p01 = |v: &[f32]| v[(f * n) * k * 3..(f * n + 2) * k * 3].to_vec();
        assert_eq!(p01(&jf), p01(&jm));
    }
}
