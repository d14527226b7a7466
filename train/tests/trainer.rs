//! The trainer end to end on procedural motion: checkpoints resume exactly, and the run folder
//! holds what it should.

use potr3d_augment::Sequence;
use potr3d_core::synthetic::walker_pose;
use potr3d_model::{Config, Lifter};
use potr3d_train::{TrainConfig, Trainer};

fn motions() -> Vec<Sequence> {
    (0..40)
        .map(|i| Sequence {
            name: format!("walk_{i:03}.bvh"),
            frames: (0..30)
                .map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 0.6 + 0.02 * i as f32, i as f32).map(|q| [q[0], -q[1], -q[2]]))
                .collect(),
        })
        .collect()
}

fn config(steps: u64) -> TrainConfig {
    TrainConfig {
        model: Config { name: "tiny".into(), dim: 8, heads: 2, layers: 1, t_max: 5, n_max: 2, mlp_ratio: 1.0, ..Config::default() },
        steps,
        batch: 2,
        warmup_steps: 50,
        val_clips: 4,
        val_every: 500,
        checkpoint_every: 1000,
        threads: 1,
        fused: false,
        ..TrainConfig::default()
    }
}

fn weights(t: &Trainer) -> Vec<(String, Vec<f32>)> {
    t.model.vars.iter().map(|(n, v)| (n.clone(), v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap())).collect()
}

#[test]
fn two_thousand_steps_straight_equal_one_thousand_resumed_twice() {
    let base = std::env::temp_dir().join(format!("potr3d-trainer-{}", std::process::id()));
    let (straight_dir, resumed_dir) = (base.join("straight"), base.join("resumed"));
    let mut straight = Trainer::open(config(2000), motions(), &straight_dir, false).unwrap();
    for _ in 0..2000 {
        straight.train_one().unwrap();
    }

    let mut first = Trainer::open(config(2000), motions(), &resumed_dir, false).unwrap();
    for _ in 0..1000 {
        first.train_one().unwrap();
    }
    first.save_checkpoint().unwrap();
    let after_1k = weights(&first);
    drop(first);
    // Opening the folder again without --resume is refused: nothing is overwritten.
    assert!(Trainer::open(config(2000), motions(), &resumed_dir, false).is_err());
    let mut second = Trainer::open(config(2000), motions(), &resumed_dir, true).unwrap();
    assert_eq!(second.step, 1000);
    assert_eq!(weights(&second), after_1k, "the checkpoint restores the weights bit for bit");
    for _ in 0..1000 {
        second.train_one().unwrap();
    }
    // Bitwise: the CPU backend is deterministic for a fixed thread count.
    assert_eq!(weights(&second), weights(&straight));
    // Negative control: the weights did move, so equality is not trivial.
    assert_ne!(weights(&second), after_1k);

    // A changed config is refused on resume (except the number of steps).
    let other = TrainConfig { lr: 3e-4, ..config(2000) };
    assert!(Trainer::open(other, motions(), &resumed_dir, true).is_err());
    assert!(Trainer::open(config(3000), motions(), &resumed_dir, true).is_ok());

    // The best model written by the trainer loads as a plain lifter.
    second.save_best().unwrap();
    let best = Lifter::load(&resumed_dir.join("best.safetensors"), None, &candle_core::Device::Cpu).unwrap();
    // Its config is the run's, with the focal lengths the run trained on (the runtime's lens
    // clamp reads them from the exported model).
    assert_eq!(best.cfg, config(2000).trained_model());
    assert_eq!(best.cfg.focal_over_width, Some(config(2000).augment.focal_over_width));
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn validation_uses_whole_held_out_motions() {
    let (train, val) = potr3d_augment::dataset::split_motions(motions(), 0.25);
    assert!(!train.is_empty() && !val.is_empty());
    for v in &val {
        assert!(train.iter().all(|t| t.name != v.name));
    }
    // The split is a function of the names only.
    let (train2, _) = potr3d_augment::dataset::split_motions(motions().into_iter().rev().collect(), 0.25);
    let mut a: Vec<_> = train.iter().map(|m| m.name.clone()).collect();
    let mut b: Vec<_> = train2.iter().map(|m| m.name.clone()).collect();
    a.sort();
    b.sort();
    assert_eq!(a, b);
}

/// A run killed mid-write: a stale temporary file, log lines past the checkpoint and a partial
/// last line. Resuming puts the folder back to the checkpoint's state.
#[test]
fn resume_cleans_what_a_killed_run_left() {
    use potr3d_train::trainer::LogLine;
    let dir = std::env::temp_dir().join(format!("potr3d-trainer-recover-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut t = Trainer::open(config(20), motions(), &dir, false).unwrap();
    let line = |step: u64| LogLine::Step { step, loss: 1.0, mpjpe_mm: 1.0, mpjve_mm: 1.0, lr: 1e-4, grad_norm: 1.0, step_s: 0.1 };
    for _ in 0..3 {
        t.train_one().unwrap();
        t.append_log(&line(t.step)).unwrap();
    }
    t.save_checkpoint().unwrap();
    for _ in 0..2 {
        t.train_one().unwrap();
        t.append_log(&line(t.step)).unwrap();
    }
    drop(t);
    let log = dir.join("log.jsonl");
    let mut text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(text.lines().count(), 5);
    text.push_str("{\"step\":6,\"loss\":1.0,\"mpj"); // killed mid-append
    std::fs::write(&log, &text).unwrap();
    let stale = dir.join(".last.ckpt.safetensors.tmp-999999-0");
    std::fs::write(&stale, b"half a checkpoint").unwrap();

    let t = Trainer::open(config(20), motions(), &dir, true).unwrap();
    assert_eq!(t.step, 3);
    assert!(!stale.exists(), "the stale temporary file is removed");
    let text = std::fs::read_to_string(&log).unwrap();
    let steps: Vec<u64> = text
        .lines()
        .map(|l| match serde_json::from_str::<LogLine>(l).unwrap() {
            LogLine::Step { step, .. } | LogLine::Val { step, .. } => step,
        })
        .collect();
    assert_eq!(steps, vec![1, 2, 3], "only whole lines up to the checkpoint's step remain");
    std::fs::remove_dir_all(&dir).ok();
}
