//! Durability of training: `potr3d train` is killed with SIGKILL at seeded random moments, several
//! times. After every kill the last checkpoint loads (the whole file: weights, AdamW moments,
//! step), its step never goes backwards, and `--resume` continues; a last `--resume` runs to the
//! end. Data: procedural BVH files (CMU MotionBuilder joint names) written here.

use potr3d_core::rng::Rng;
use potr3d_model::trainer::{TrainConfig, Trainer};
use potr3d_model::Config;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STEPS: u64 = 400;

/// A BVH file of the CMU MotionBuilder rig (the joint names `Rig::detect` knows) walking and
/// turning; `seed` varies speed and turn.
fn bvh_text(seed: usize) -> String {
    // (name, parent, offset, channels), parents first; "X/End" is the End Site of X.
    let nodes: [(&str, Option<&str>, [f32; 3], &str); 16] = [
        ("Hips", None, [0.0, 0.0, 0.0], "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"),
        ("LeftUpLeg", Some("Hips"), [1.0, -2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftLeg", Some("LeftUpLeg"), [0.0, -7.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftFoot", Some("LeftLeg"), [0.0, -7.0, 0.0], "0"),
        ("RightUpLeg", Some("Hips"), [-1.0, -2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightLeg", Some("RightUpLeg"), [0.0, -7.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightFoot", Some("RightLeg"), [0.0, -7.0, 0.0], "0"),
        ("Chest", Some("Hips"), [0.0, 4.0, 0.0], "0"),
        ("Head", Some("Chest"), [0.0, 4.0, 0.0], "0"),
        ("Head/End", Some("Head"), [0.0, 2.0, 0.0], ""),
        ("LeftArm", Some("Chest"), [3.0, 2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("LeftForeArm", Some("LeftArm"), [4.0, 0.0, 0.0], "0"),
        ("LeftHand", Some("LeftForeArm"), [3.0, 0.0, 0.0], "0"),
        ("RightArm", Some("Chest"), [-3.0, 2.0, 0.0], "3 Zrotation Yrotation Xrotation"),
        ("RightForeArm", Some("RightArm"), [-4.0, 0.0, 0.0], "0"),
        ("RightHand", Some("RightForeArm"), [-3.0, 0.0, 0.0], "0"),
    ];
    fn write(nodes: &[(&str, Option<&str>, [f32; 3], &str)], at: usize, depth: usize, out: &mut String) {
        let (name, _, off, ch) = nodes[at];
        let pad = "  ".repeat(depth);
        let head = if name.ends_with("/End") { "End Site".to_string() } else if depth == 0 { format!("ROOT {name}") } else { format!("JOINT {name}") };
        out.push_str(&format!("{pad}{head}\n{pad}{{\n{pad}  OFFSET {} {} {}\n", off[0], off[1], off[2]));
        if !name.ends_with("/End") {
            out.push_str(&format!("{pad}  CHANNELS {ch}\n"));
        }
        for (i, n) in nodes.iter().enumerate() {
            if n.1 == Some(name) {
                write(nodes, i, depth + 1, out);
            }
        }
        out.push_str(&format!("{pad}}}\n"));
    }
    let mut text = String::from("HIERARCHY\n");
    write(&nodes, 0, 0, &mut text);
    let frames = 61;
    text.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n"));
    let speed = 0.5 + 0.05 * seed as f32;
    for f in 0..frames {
        let t = f as f32 / 30.0;
        let swing = 30.0 * (6.0 * speed * t).sin();
        // Root: position (x forward, y height 17 units, z), rotation Z Y X; then per joint Z Y X.
        let mut v = vec![t * speed * 20.0, 17.0, 0.0, 0.0, seed as f32 * 20.0 + 10.0 * t, 0.0];
        v.extend([0.0, 0.0, swing, 0.0, 0.0, swing.abs() * 0.5]); // left hip, knee
        v.extend([0.0, 0.0, -swing, 0.0, 0.0, swing.abs() * 0.5]); // right hip, knee
        v.extend([70.0, 0.0, -swing * 0.5, -70.0, 0.0, swing * 0.5]); // arms
        text.push_str(&v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(" "));
        text.push('\n');
    }
    text
}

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

/// The motions as `potr3d train` loads them (src/data.rs): body15 at 30 fps, named by their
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
        let t = Trainer::open(config(), motions.clone(), &run, true).unwrap_or_else(|e| panic!("round {round}: the checkpoint does not load: {e}"));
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
        assert!(["last.ckpt.safetensors", "best.safetensors", "train.json", "log.jsonl", "loss.png"].contains(&n.as_str()), "unexpected {n}");
    }
    let _: TrainConfig = serde_json::from_slice(&std::fs::read(run.join("train.json")).unwrap()).unwrap();
    std::fs::remove_dir_all(&base).ok();
}
