//! Training pieces on procedural motion (no ../shared needed): gradients reach every parameter,
//! and a tiny model overfits one batch.

use candle_core::Device;
use potr3d_augment::{AugmentConfig, Generator, Sequence};
use potr3d_core::rng::Rng;
use potr3d_core::synthetic::walker_pose;
use potr3d_model::{CandleGraph, Config, Lifter};
use potr3d_train::step::{train_step, AdamW, AdamWConfig, StepOptions, TrainBatch, TrainableLifter};

fn tiny() -> Config {
    Config { name: "tiny".into(), dim: 16, heads: 2, layers: 1, t_max: 9, n_max: 2, dropout: 0.0, drop_path: 0.0, ..Config::default() }
}

fn batch(cfg: &Config, count: usize) -> TrainBatch {
    let motions: Vec<Sequence> = (0..3)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..40).map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 1.0, i as f32).map(|q| [q[0], -q[1], -q[2]])).collect(),
        })
        .collect();
    let aug = AugmentConfig { frames: cfg.t_max, persons_max: cfg.n_max, ..AugmentConfig::default() };
    let clips = Generator::new(aug, motions, 3).unwrap().clips(0, count, 1).unwrap();
    TrainBatch::from_clips(&clips, cfg.mask_threshold, &Device::Cpu).unwrap()
}

#[test]
fn every_parameter_receives_a_nonzero_gradient() {
    let dev = Device::Cpu;
    let cfg = tiny();
    let model = TrainableLifter::new(&Lifter::random(&cfg, 1, &dev).unwrap(), &dev).unwrap();
    let b = batch(&cfg, 4);
    let mut g = CandleGraph::training(&dev, Rng::new(1));
    let out = model.lifter.forward(&mut g, &b.inputs).unwrap();
    let (loss, _, _) = potr3d_train::loss::pose_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0, 1.0).unwrap();
    let grads = loss.backward().unwrap();
    let mut missing = vec![];
    for (name, var) in &model.vars {
        match grads.get(var.as_tensor()) {
            Some(gr) if gr.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0 => {}
            _ => missing.push(name.clone()),
        }
    }
    assert!(missing.is_empty(), "no gradient reaches: {missing:?}");
    assert!(model.vars.len() > 20);

    // Negative control: candle_nn's fast LayerNorm (no backward, ARCHITECTURE.md "Facts the code relies on") cuts the graph, and
    // this check sees it.
    let ln = candle_nn::LayerNorm::new(
        model.vars[5].1.as_tensor().ones_like().unwrap(),
        model.vars[5].1.as_tensor().zeros_like().unwrap(),
        1e-5,
    );
    let x = candle_core::Var::from_tensor(&candle_core::Tensor::randn(0f32, 1.0, (3, cfg.dim), &dev).unwrap()).unwrap();
    let y = candle_core::Module::forward(&ln, x.as_tensor()).unwrap().sqr().unwrap().sum_all().unwrap();
    let gx = y.backward().unwrap();
    assert!(gx.get(x.as_tensor()).is_none(), "candle's fast layer norm now has a backward pass: update ARCHITECTURE.md");
}

#[test]
fn a_tiny_model_overfits_one_batch() {
    let dev = Device::Cpu;
    let cfg = tiny();
    let model = TrainableLifter::new(&Lifter::random(&cfg, 2, &dev).unwrap(), &dev).unwrap();
    let mut opt = AdamW::new(model.vars.clone(), AdamWConfig { lr: 3e-3, weight_decay: 0.0, ..Default::default() }).unwrap();
    let b = batch(&cfg, 4);
    let mut rng = Rng::new(5);
    let o = StepOptions { lr: 3e-3, clip: 0.0, ..StepOptions::default() };
    let first = train_step(&model, &mut opt, &b, &mut rng, o).unwrap();
    let mut last = first;
    for _ in 0..300 {
        last = train_step(&model, &mut opt, &b, &mut rng, o).unwrap();
    }
    eprintln!("overfit: MPJPE {:.3} m -> {:.3} m", first.mpjpe_m, last.mpjpe_m);
    assert!(last.mpjpe_m < 0.1 * first.mpjpe_m, "{:.3} -> {:.3}", first.mpjpe_m, last.mpjpe_m);
}
