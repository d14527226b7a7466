//! Guards against the mean-pose collapse of the first models (no ../shared needed): the trainer's
//! own path (fused kernels, decoupled loss) fits one small batch to a small root-relative error,
//! which an input without the pose cannot; a trained model's joints follow its keypoints; and
//! every parameter's gradient has the sign and size of the loss's finite differences.

use candle_core::{Device, Tensor};
use potr3d_augment::{AugmentConfig, Generator, Sequence};
use potr3d_core::rng::Rng;
use potr3d_core::synthetic::walker_pose;
use potr3d_model::{CandleGraph, Config, FastCandleGraph, Lifter, LifterInputs};
use potr3d_train::step::{train_step_with, AdamW, AdamWConfig, StepOptions, TrainBatch, TrainableLifter};
use potr3d_train::LossKind;

fn dev() -> Device {
    Device::Cpu
}

fn small() -> Config {
    Config { name: "small".into(), dim: 32, heads: 4, layers: 2, t_max: 9, n_max: 2, dropout: 0.0, drop_path: 0.0, ..Config::default() }
}

/// Clips of procedural walkers in several phases and styles, seen by the data engine.
fn clips(cfg: &Config, count: usize, seed: u64) -> Vec<potr3d_augment::Clip> {
    let motions: Vec<Sequence> = (0..4)
        .map(|i| Sequence {
            name: format!("walk{i}"),
            frames: (0..60)
                .map(|f| {
                    walker_pose(f as f32 / 30.0 + i as f32 * 0.3, [0.0, -0.95, 0.0], 1.0 + 0.1 * i as f32, i as f32)
                        .map(|q| [q[0], -q[1], -q[2]])
                })
                .collect(),
        })
        .collect();
    let aug = AugmentConfig { frames: cfg.t_max, persons_max: cfg.n_max, ..AugmentConfig::default() };
    Generator::new(aug, motions, seed).unwrap().clips(0, count, 1).unwrap()
}

/// Root-relative MPJPE (m) of the model's inference on `b`.
fn rel_error(lifter: &Lifter, b: &TrainBatch) -> f64 {
    let out = lifter.forward(&mut CandleGraph::inference(&dev()), &b.inputs).unwrap();
    potr3d_train::loss::mpjpe_rel(&out.joints_cam, &b.target, &b.mask).unwrap().to_scalar::<f32>().unwrap() as f64
}

/// Trains `steps` steps on one fixed batch through the trainer's path (fused blocks, decoupled
/// loss) and returns (error before, error after, the model).
fn overfit(b: &TrainBatch, steps: usize) -> (f64, f64, Lifter) {
    let cfg = small();
    let model = TrainableLifter::new(&Lifter::random(&cfg, 3, &dev()).unwrap(), &dev()).unwrap();
    let lr = 2e-3;
    let mut opt = AdamW::new(model.vars.clone(), AdamWConfig { lr, weight_decay: 0.0, ..Default::default() }).unwrap();
    let before = rel_error(&model.lifter, b);
    // The shipped run's root weight: at 1.0 the root term takes the shared trunk's capacity and
    // this batch reaches only 52 mm in 400 steps (0.3: 32 mm; 0: 16 mm).
    let o = StepOptions { lr, lambda: 1.0, root_weight: 0.3, clip: 1.0, rel_weight: 1.0, loss: LossKind::Decoupled };
    for s in 0..steps {
        let mut g = potr3d_model::fast_graph_training(&dev(), Rng::new(s as u64));
        train_step_with(&model, &mut opt, b, &mut g, o).unwrap();
    }
    let after = rel_error(&model.lifter, b);
    (before, after, model.lifter)
}

// With the root anchored at the hips (root_from_hips, the default since h6) this batch fits
// more slowly at first: 33.7 mm after 600 steps against 17.3 mm with the mean anchor, 13.6 mm
// after 900.
const OVERFIT_STEPS: usize = 900;
const OVERFIT_BOUND_M: f64 = 0.03;

#[test]
fn the_trainer_path_fits_one_batch_and_reads_the_keypoints() {
    let cfg = small();
    let cl = clips(&cfg, 4, 11);
    let b = TrainBatch::from_clips(&cl, cfg.mask_threshold, &dev()).unwrap();
    let (before, after, lifter) = overfit(&b, OVERFIT_STEPS);
    eprintln!("overfit one batch: MPJPE rel {:.1} mm -> {:.1} mm in {OVERFIT_STEPS} steps", before * 1e3, after * 1e3);
    assert!(after < OVERFIT_BOUND_M, "the trainer's path does not fit one batch: {:.1} mm", after * 1e3);

    // Negative control: the same batch with every keypoint in one place (the input holds no
    // pose) cannot be fitted: the network can only output one pose per slot and frame.
    let mut blind = TrainBatch::from_clips(&cl, cfg.mask_threshold, &dev()).unwrap();
    blind.inputs.keypoints = (blind.inputs.keypoints.zeros_like().unwrap() + 500.0).unwrap();
    let (_, blind_after, _) = overfit(&blind, OVERFIT_STEPS);
    eprintln!("negative control, keypoints without the pose: MPJPE rel {:.1} mm", blind_after * 1e3);
    assert!(blind_after > 2.0 * OVERFIT_BOUND_M, "{:.1} mm", blind_after * 1e3);

    // Sensitivity: moving the left wrist (joint 11) of person 0 in frame 4 by 60 px moves the
    // fitted model's left wrist more than any other joint, and by centimetres.
    let moved = move_keypoint(&b.inputs, 0, 4, 0, 11, 60.0);
    let (d_wrist, d_other) = joint_motion(&lifter, &b.inputs, &moved, 0, 4, 0, 11);
    eprintln!("sensitivity: 60 px moves the wrist {:.1} mm, other joints at most {:.1} mm", d_wrist * 1e3, d_other * 1e3);
    assert!(d_wrist > 0.03 && d_wrist > d_other, "wrist {d_wrist} other {d_other}");
    // Negative control: with the embedding's weights zeroed the model ignores its keypoints,
    // and the same check sees it.
    let mut tensors = lifter.tensors();
    let w = tensors["embed.weight"].zeros_like().unwrap();
    tensors.insert("embed.weight".into(), w);
    let deaf = Lifter::from_tensors(&lifter.cfg, tensors, &dev()).unwrap();
    let (d_wrist, _) = joint_motion(&deaf, &b.inputs, &moved, 0, 4, 0, 11);
    assert!(d_wrist < 1e-3, "a model without input weights moved the wrist {d_wrist}");

    // The trainer's logged probe sees the same: the fitted model moves the wrist, the deaf one
    // does not.
    let probe = potr3d_train::sensitivity_probe(&lifter, &cl, &dev()).unwrap();
    let deaf_probe = potr3d_train::sensitivity_probe(&deaf, &cl, &dev()).unwrap();
    eprintln!("probe: fitted {probe:?}, zero embedding {deaf_probe:?}");
    assert!(probe.persons > 0 && probe.wrist_mm > 30.0 && probe.wrist_mm > probe.others_mm, "{probe:?}");
    assert!(deaf_probe.wrist_mm < 1.0, "{deaf_probe:?}");
}

/// The inputs with keypoint (batch item, frame, person, joint) moved `dx` pixels right.
fn move_keypoint(inp: &LifterInputs<Tensor>, b: usize, t: usize, n: usize, k: usize, dx: f32) -> LifterInputs<Tensor> {
    let dims = inp.keypoints.dims().to_vec();
    let mut v: Vec<f32> = inp.keypoints.flatten_all().unwrap().to_vec1().unwrap();
    let i = ((((b * dims[1] + t) * dims[2] + n) * dims[3]) + k) * 2;
    v[i] += dx;
    LifterInputs { keypoints: Tensor::from_vec(v, dims, &dev()).unwrap(), ..inp.clone() }
}

/// How far joint k of (b, t, n) moves, root-relative, between two inputs, and the most any other
/// joint of that person and frame moves (m).
fn joint_motion(l: &Lifter, a: &LifterInputs<Tensor>, c: &LifterInputs<Tensor>, b: usize, t: usize, n: usize, k: usize) -> (f64, f64) {
    let run = |i: &LifterInputs<Tensor>| -> Vec<f32> {
        l.forward(&mut CandleGraph::inference(&dev()), i).unwrap().joints_cam.flatten_all().unwrap().to_vec1().unwrap()
    };
    let (pa, pc) = (run(a), run(c));
    let dims = a.keypoints.dims();
    let kk = dims[3];
    let base = ((b * dims[1] + t) * dims[2] + n) * kk * 3;
    let rel = |p: &[f32], j: usize| -> [f32; 3] { std::array::from_fn(|x| p[base + j * 3 + x] - p[base + x]) };
    let d = |j: usize| -> f64 {
        let (x, y) = (rel(&pa, j), rel(&pc, j));
        (0..3).map(|i| ((x[i] - y[i]) as f64).powi(2)).sum::<f64>().sqrt()
    };
    let other = (1..kk).filter(|&j| j != k).map(d).fold(0.0, f64::max);
    (d(k), other)
}

/// For each parameter, the loss's central difference along its gradient direction against the
/// gradient's norm: returns the parameters where the sign is wrong or the size off by more than
/// a factor of two. `flip` negates the named parameter's gradient (the negative control).
fn gradient_check(flip: Option<&str>) -> (Vec<String>, usize) {
    let cfg = Config { dim: 16, heads: 2, layers: 1, t_max: 5, n_max: 2, dropout: 0.0, drop_path: 0.0, ..Config::default() };
    let cl = clips(&cfg, 2, 5);
    let b = TrainBatch::from_clips(&cl, cfg.mask_threshold, &dev()).unwrap();
    let lifter = Lifter::random(&cfg, 9, &dev()).unwrap();
    let model = TrainableLifter::new(&lifter, &dev()).unwrap();
    let loss_of = |l: &Lifter| -> Tensor {
        let out = l.forward(&mut FastCandleGraph::inference(&dev()), &b.inputs).unwrap();
        potr3d_train::loss::decoupled_loss(&out.joints_cam, &b.target, &b.mask, 1.0, 1.0).unwrap().0
    };
    let grads = loss_of(&model.lifter).backward().unwrap();
    let mut bad = vec![];
    let base = lifter.tensors();
    for (name, var) in &model.vars {
        let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("no gradient reaches {name}"));
        let g = if flip == Some(name.as_str()) { g.neg().unwrap() } else { g.clone() };
        let norm = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap().sqrt() as f64;
        if norm < 1e-7 {
            // Exactly invariant directions (the attention key bias): nothing to check.
            continue;
        }
        let dir = (&g / norm).unwrap();
        let eps = 1e-2;
        let at = |s: f64| -> f64 {
            let mut t = base.clone();
            t.insert(name.clone(), (&base[name] + (&dir * (s * eps)).unwrap()).unwrap());
            loss_of(&Lifter::from_tensors(&cfg, t, &dev()).unwrap()).to_dtype(candle_core::DType::F64).unwrap().to_scalar::<f64>().unwrap()
        };
        let fd = (at(1.0) - at(-1.0)) / (2.0 * eps);
        if !(fd > 0.5 * norm && fd < 2.0 * norm) {
            bad.push(format!("{name}: finite difference {fd:.3e}, gradient norm {norm:.3e}"));
        }
    }
    (bad, model.vars.len())
}

#[test]
fn every_gradient_has_the_sign_and_size_of_the_finite_differences() {
    let (bad, n) = gradient_check(None);
    eprintln!("gradient check: {} of {n} parameters disagree: {bad:?}", bad.len());
    assert!(bad.is_empty(), "{bad:?}");
    // Negative control: the embedding's gradient with its sign flipped is caught.
    let (bad, _) = gradient_check(Some("embed.weight"));
    assert!(bad.iter().any(|b| b.starts_with("embed.weight")), "{bad:?}");
}
