//! Durability of training: `potr3d train` is killed with SIGKILL at seeded random moments, several
//! times. After every kill the last checkpoint loads (the whole file: weights, AdamW moments,
//! step), its step never goes backwards, and `--resume` continues; a last `--resume` runs to the
//! end. Data: procedural BVH files (CMU MotionBuilder joint names) written here.

use potr3d_core::rng::Rng;
use potr3d_model::Config;
use potr3d_train::{TrainConfig, Trainer};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STEPS: u64 = 400;

#[path = "support/bvh.rs"]
mod bvh;
use bvh::bvh_text;

fn config() -> TrainConfig {
    TrainConfig {
        model: Config { name: "tiny".into(), dim: 8, heads: 2, layers: 1, t_max: 5, n_max: 2, mlp_ratio: 1.0, ..Config::default() },
        steps: STEPS,
        batch: 2,
        warmup_steps: 10,
        val_fraction: 0.3,
        val_clips: 2,
        val_every: 10_000,
        checkpoint_every: 1,
        threads: 1,
        fused: false,
        ..TrainConfig::default()
    }
}

/// The motions as `potr3d train` loads them (augment/src/dataset.rs): body15 at 30 fps, named by their
/// path inside the data folder.
fn motions(data: &Path) -> Vec<potr3d_augment::Sequence> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(data).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    files
        .iter()
        .map(|p| potr3d_augment::Sequence {
            name: p.strip_prefix(data).unwrap().display().to_string(),
            frames: potr3d_mocap::load_body15(p, 30.0).unwrap().joints,
        })
        .collect()
}

fn train(cfg: &Path, data: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_potr3d"));
    c.args(["train", "--config", cfg.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--resume"]);
    c.stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

#[test]
fn sigkill_at_random_moments_never_loses_the_last_checkpoint() {
    let base = std::env::temp_dir().join(format!("potr3d-kill-{}", std::process::id()));
    let (data, run) = (base.join("data"), base.join("run"));
    std::fs::create_dir_all(&data).unwrap();
    for i in 0..12 {
        std::fs::write(data.join(format!("walk_{i:02}.bvh")), bvh_text(i)).unwrap();
    }
    let cfg_path = base.join("train.json");
    std::fs::write(&cfg_path, serde_json::to_vec_pretty(&config()).unwrap()).unwrap();
    let motions = motions(&data);
    let ckpt = run.join("last.ckpt.safetensors");

    let mut rng = Rng::new(20240605);
    let mut last_step = 0u64;
    let mut kills_with_checkpoint = 0;
    let started = Instant::now();
    for round in 0..6 {
        let mut child = train(&cfg_path, &data, &run).spawn().unwrap();
        // Wait for a checkpoint newer than the last one (or the process's end), then a random
        // further 0 to 400 ms, and kill it, mid-step or mid-write.
        let before = std::fs::metadata(&ckpt).and_then(|m| m.modified()).ok();
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Some(status) = child.try_wait().unwrap() {
                let mut err = String::new();
                std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
                panic!("round {round}: training ended by itself ({status}): {err}");
            }
            if std::fs::metadata(&ckpt).and_then(|m| m.modified()).ok() != before {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis((rng.uniform() * 400.0) as u64));
        child.kill().unwrap(); // SIGKILL on unix
        let status = child.wait().unwrap();
        assert!(!status.success(), "round {round}: the run finished before the kill");

        // The checkpoint in place is whole: it loads, with a step that never goes backwards.
        assert!(ckpt.exists(), "round {round}: no checkpoint after the kill");
        let t = Trainer::open(config(), motions.clone(), &run, true)
            .unwrap_or_else(|e| panic!("round {round}: the checkpoint does not load: {e}"));
        assert!(t.step >= last_step, "round {round}: step went back from {last_step} to {}", t.step);
        assert!(t.step > 0 && t.step < STEPS, "round {round}: step {}", t.step);
        eprintln!("round {round}: killed at checkpoint step {} (previous {last_step})", t.step);
        if t.step > last_step {
            kills_with_checkpoint += 1;
        }
        last_step = t.step;
    }
    assert!(kills_with_checkpoint >= 5, "training made no progress between kills");

    // A last --resume runs to the end.
    let out = train(&cfg_path, &data, &run).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t = Trainer::open(config(), motions, &run, true).unwrap();
    assert_eq!(t.step, STEPS);
    // The interrupted writes may leave temporary files (`.NAME.tmp-PID-N`), never a partial
    // file under a real name; the real files all parse.
    let names: Vec<String> = std::fs::read_dir(&run).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    eprintln!("run folder after {:.1} s: {names:?}", started.elapsed().as_secs_f64());
    for n in names.iter().filter(|n| !n.starts_with('.')) {
        assert!(
            ["last.ckpt.safetensors", "best.safetensors", "train.json", "log.jsonl", "loss.png"].contains(&n.as_str()),
            "unexpected {n}"
        );
    }
    let _: TrainConfig = serde_json::from_slice(&std::fs::read(run.join("train.json")).unwrap()).unwrap();
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn a_corrupted_checkpoint_is_refused_on_resume() {
    let base = std::env::temp_dir().join(format!("potr3d-kill-corrupt-{}", std::process::id()));
    let (data, run) = (base.join("data"), base.join("run"));
    std::fs::create_dir_all(&data).unwrap();
    for i in 0..12 {
        std::fs::write(data.join(format!("walk_{i:02}.bvh")), bvh_text(i)).unwrap();
    }
    let cfg_path = base.join("train.json");
    std::fs::write(&cfg_path, serde_json::to_vec_pretty(&config()).unwrap()).unwrap();
    let out = train(&cfg_path, &data, &run).args(["--max-steps-now", "2"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ckpt = run.join("last.ckpt.safetensors");
    let bytes = std::fs::read(&ckpt).unwrap();
    // Truncated (as a non-atomic writer killed mid-write would leave it): refused, named.
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).unwrap();
    let out = train(&cfg_path, &data, &run).args(["--max-steps-now", "1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("last.ckpt.safetensors: not a checkpoint: incomplete metadata"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // Garbage: refused as not a checkpoint.
    std::fs::write(&ckpt, b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!").unwrap();
    let out = train(&cfg_path, &data, &run).args(["--max-steps-now", "1"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("last.ckpt.safetensors: not a checkpoint"), "{err}");
    // Control: the intact checkpoint resumes.
    std::fs::write(&ckpt, &bytes).unwrap();
    let out = train(&cfg_path, &data, &run).args(["--max-steps-now", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&base).ok();
}
