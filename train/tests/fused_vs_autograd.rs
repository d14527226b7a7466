//! One training step's gradients through `FastCandleGraph` (the fused ops, with and without
//! whole-block fusion) against candle's autograd through the reference executor `CandleGraph`,
//! at the shipped config with dropout and drop path on (both executors draw the same masks):
//! the loss within `MODEL_FWD_TOL` = 1e-5 and every parameter's gradient within
//! `MODEL_GRAD_TOL` = 1e-5 (`max |a - b| / max |b|`); and a timing of the step on both.

use candle_core::{Device, Tensor};
use potr3d_augment::{AugmentConfig, Generator, Sequence};
use potr3d_core::rng::Rng;
use potr3d_core::synthetic::walker_pose;
use potr3d_model::{CandleGraph, Config, FastCandleGraph, Lifter, LifterInputs};
use potr3d_train::step::{TrainBatch, TrainableLifter};

const MODEL_FWD_TOL: f64 = 1e-5;
const MODEL_GRAD_TOL: f64 = 1e-5;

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

fn train_batch(cfg: &Config, count: usize) -> TrainBatch {
    let motions: Vec<Sequence> = (0..3)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..60).map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 1.0, i as f32).map(|q| [q[0], -q[1], -q[2]])).collect(),
        })
        .collect();
    let aug = AugmentConfig { frames: cfg.t_max, persons_max: cfg.n_max, ..AugmentConfig::default() };
    let clips = Generator::new(aug, motions, 3).unwrap().clips(0, count, 1).unwrap();
    TrainBatch::from_clips(&clips, cfg.mask_threshold, &dev()).unwrap()
}

#[test]
fn fast_training_gradients_equal_reference_gradients() {
    // The shipped config, dropout and drop path on: both executors draw the same masks.
    let cfg = Config::default();
    let model = TrainableLifter::new(&Lifter::random(&cfg, 8, &dev()).unwrap(), &dev()).unwrap();
    let b = train_batch(&cfg, 3);
    // Both losses at once: the absolute one and the decoupled one the trainer uses.
    let grads = |g: &mut dyn FnMut(&LifterInputs<Tensor>) -> potr3d_model::LifterOutputs<Tensor>| {
        let out = g(&b.inputs);
        let (absolute, _, _) = potr3d_train::loss::pose_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0, 1.0).unwrap();
        let (decoupled, _, _) = potr3d_train::loss::decoupled_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0).unwrap();
        let loss = (absolute + decoupled).unwrap();
        (loss.to_scalar::<f32>().unwrap(), loss.backward().unwrap())
    };
    // Both fast paths: whole-block fusion (what the trainer runs) and the per-op fused layers
    // (its fallback where the block does not apply).
    for blocks in [true, false] {
        let path = if blocks { "fused blocks" } else { "fused ops" };
        let mut reference = CandleGraph::training(&dev(), Rng::new(21));
        let (lr, gr) = grads(&mut |i| model.lifter.forward(&mut reference, i).unwrap());
        let mut fused = FastCandleGraph::training(&dev(), Rng::new(21)).with_fused_blocks(blocks);
        let (lf, gf) = grads(&mut |i| model.lifter.forward(&mut fused, i).unwrap());
        assert_eq!(reference.rng().state(), fused.rng().state(), "both executors drew the same number of masks");
        let el = ((lf - lr) / lr).abs() as f64;
        let pairs: Vec<(String, Vec<f32>, Vec<f32>)> = model
            .vars
            .iter()
            .map(|(name, var)| {
                let a = gf.get(var.as_tensor()).unwrap_or_else(|| panic!("fast path: no gradient for {name}"));
                let r = gr.get(var.as_tensor()).unwrap_or_else(|| panic!("reference: no gradient for {name}"));
                (name.clone(), values(a), values(r))
            })
            .collect();
        let amax = |v: &[f32]| v.iter().map(|x| (*x as f64).abs()).fold(0.0, f64::max);
        let global = pairs.iter().map(|p| amax(&p.2)).fold(0.0, f64::max);
        // The attention key biases have an exactly zero true gradient (softmax is invariant to a
        // shift of all scores of a row): both paths give rounding noise there, which is
        // compared against the global gradient scale instead of its own.
        let (mut worst, mut zero) = ((0f64, String::new()), vec![]);
        for (name, a, r) in &pairs {
            let e = if amax(r) < 1e-4 * global {
                zero.push(name.clone());
                let d = a.iter().zip(r).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max);
                d / global
            } else {
                rel_err(a, r)
            };
            if e > worst.0 {
                worst = (e, name.clone());
            }
        }
        eprintln!(
            "training step ({path}): loss {lr:.6} vs {lf:.6} (rel {el:.2e}); worst parameter gradient {:.2e} ({}) over {} parameters; {} with a zero true gradient: {:?}",
            worst.0,
            worst.1,
            model.vars.len(),
            zero.len(),
            zero
        );
        // The query biases come close too: at initialisation the tokens one query attends
        // over carry nearly the same key (the frames of one joint in SJTT; on this batch, the
        // tokens of some SPST and IPST blocks too), so shifting every query
        // moves the scores very little. Their gradients are still compared, against the
        // global scale; any other parameter without a gradient is a broken path.
        assert!(zero.iter().all(|n| n.ends_with("attn.k.bias") || n.ends_with("attn.q.bias")), "unexpected zero gradients: {zero:?}");
        assert!(el <= MODEL_FWD_TOL);
        assert!(worst.0 <= MODEL_GRAD_TOL, "{path}: gradient of {} differs by {:.3e}", worst.1, worst.0);
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Timing only (nothing asserted): one training step at the shipped config, batch 16,
/// T = 27, N = 3, with both executors.
/// `cargo test --release -p potr3d-model --test fused_vs_autograd -- --ignored --nocapture
/// time_training_step`; `POTR3D_BENCH_STEPS` (default 5) steps after one warm-up,
/// `POTR3D_BENCH_PATHS` = `both` (default), `fast` or `reference`.
#[test]
#[ignore]
fn time_training_step() {
    use potr3d_train::step::{train_step_with, AdamW, StepOptions};
    let steps: usize = std::env::var("POTR3D_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let paths = std::env::var("POTR3D_BENCH_PATHS").unwrap_or_else(|_| "both".into());
    let cfg = Config::default();
    let batches: Vec<TrainBatch> = (0..2).map(|_| train_batch(&cfg, 16)).collect();
    let o = StepOptions::default();
    for path in ["reference", "fast"] {
        if paths != "both" && paths != path {
            continue;
        }
        let model = TrainableLifter::new(&Lifter::random(&cfg, 1, &dev()).unwrap(), &dev()).unwrap();
        let mut opt = AdamW::new(model.vars.clone(), Default::default()).unwrap();
        let (mut f, mut b, mut u, mut t) = (vec![], vec![], vec![], vec![]);
        let mut before = potr3d_kernels::prof::snapshot();
        for s in 0..steps + 1 {
            if s == 1 {
                before = potr3d_kernels::prof::snapshot();
            }
            let batch = &batches[s % 2];
            let t0 = std::time::Instant::now();
            let st = if path == "fast" {
                train_step_with(&model, &mut opt, batch, &mut FastCandleGraph::training(&dev(), Rng::new(s as u64)), o).unwrap()
            } else {
                train_step_with(&model, &mut opt, batch, &mut CandleGraph::training(&dev(), Rng::new(s as u64)), o).unwrap()
            };
            let dt = t0.elapsed().as_secs_f64();
            if s > 0 {
                f.push(st.forward_s);
                b.push(st.backward_s);
                u.push(st.update_s);
                t.push(dt);
            }
        }
        eprintln!(
            "{path:>9}: forward {:.3} s, backward {:.3} s, update {:.3} s, step {:.3} s (medians of {steps}; threads {})",
            median(&mut f),
            median(&mut b),
            median(&mut u),
            median(&mut t),
            potr3d_kernels::par::threads()
        );
        if path == "fast" {
            for ((slot, t1, c1), (_, t0, c0)) in potr3d_kernels::prof::snapshot().into_iter().zip(before) {
                eprintln!("    {slot:?}: {:.1} ms per step ({} calls)", (t1 - t0) * 1e3 / steps as f64, (c1 - c0) / steps as u64);
            }
        }
    }
}
