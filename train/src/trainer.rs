//! The trainer: endless augmented clips in, checkpoints, a metrics log and the best model out.
//!
//! A run folder holds `train.json` (the whole training config), `last.ckpt.safetensors` (weights,
//! AdamW moments and the step, written atomically every `checkpoint_every` steps),
//! `best.safetensors` (the weights with the lowest validation MPJPE, loadable by `Lifter::load`),
//! `log.jsonl` (one line per step and per validation) and `loss.png`.
//!
//! Determinism: the clips of step s are clips `s * batch ..` of the training generator's seeded
//! stream and its dropout masks come from `Rng::stream(seed, s)`, so a run resumed from a
//! checkpoint continues exactly as if it had never stopped.

use crate::config::TrainConfig;
use crate::probe::{sensitivity_probe, Probe};
use crate::step::{train_step_with, AdamW, AdamWConfig, StepOptions, StepStats, TrainBatch, TrainableLifter};
use crate::{Result, TrainError};
use candle_core::{Device, Tensor};
use potr3d_augment::dataset::split_motions;
use potr3d_augment::{Generator, Sequence};
use potr3d_core::formats::write_atomic;
use potr3d_core::metrics::{accumulate, MetricSums, Metrics};
use potr3d_core::rng::Rng;
use potr3d_model::{CandleGraph, Lifter};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One line of `log.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LogLine {
    Step {
        step: u64,
        loss: f64,
        mpjpe_mm: f64,
        mpjve_mm: f64,
        lr: f64,
        grad_norm: f64,
        step_s: f64,
    },
    Val {
        step: u64,
        val: Metrics,
        /// How much of the input reaches the output (absent in logs made before it existed).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        probe: Option<Probe>,
    },
}

const CKPT: &str = "last.ckpt.safetensors";
const BEST: &str = "best.safetensors";

pub struct Trainer {
    pub cfg: TrainConfig,
    pub dir: PathBuf,
    pub model: TrainableLifter,
    pub opt: AdamW,
    pub step: u64,
    pub best_val_mm: f64,
    train: Generator,
    val: Generator,
    device: Device,
}

impl Trainer {
    /// A new run in `dir` (which must not hold a checkpoint yet), or the run there continued when
    /// `resume` is set. On resume the stored config must match, except `steps`, which may grow.
    pub fn open(cfg: TrainConfig, motions: Vec<Sequence>, dir: &Path, resume: bool) -> Result<Self> {
        cfg.validate()?;
        let file_err = |p: &Path, m: String| TrainError::File { path: p.display().to_string(), problem: m };
        std::fs::create_dir_all(dir).map_err(|e| file_err(dir, format!("cannot create the run folder: {e}")))?;
        let device = Device::Cpu;
        let (train_m, val_m) = split_motions(motions, cfg.val_fraction);
        if train_m.is_empty() || val_m.is_empty() {
            return Err(TrainError::Config(format!("the split left {} training and {} validation motions", train_m.len(), val_m.len())));
        }
        let aug = cfg.augment();
        let train = Generator::new(aug.clone(), train_m, cfg.seed).map_err(|e| TrainError::Config(e.to_string()))?;
        let val = Generator::new(aug, val_m, cfg.seed ^ 0x5eed0fa1).map_err(|e| TrainError::Config(e.to_string()))?;
        let ckpt = dir.join(CKPT);
        let cfg_path = dir.join("train.json");
        if ckpt.exists() && !resume {
            return Err(file_err(&ckpt, "a run already exists here: pass --resume to continue it, or choose another --out".into()));
        }
        let mut t = if resume && ckpt.exists() {
            let stored: TrainConfig =
                serde_json::from_slice(&std::fs::read(&cfg_path).map_err(|e| file_err(&cfg_path, format!("cannot read: {e}")))?)
                    .map_err(|e| file_err(&cfg_path, e.to_string()))?;
            if (TrainConfig { steps: cfg.steps, ..stored.clone() }) != cfg {
                return Err(file_err(
                    &cfg_path,
                    "the stored training config differs from the one given (only steps may change on resume)".into(),
                ));
            }
            let t = Self::load_checkpoint(cfg.clone(), &ckpt, train, val, device)?;
            recover_run_folder(dir, t.step)?;
            t
        } else {
            let initial = match &cfg.init_from {
                None => Lifter::random(&cfg.trained_model(), cfg.seed, &device)?,
                // The stored config may differ from this run's where no tensor depends on it
                // (a fine-tune may decode the root differently); every tensor must still fit.
                Some(w) => Lifter::load(Path::new(w), None, &device)
                    .and_then(|l| {
                        let tensors = l.params().iter().map(|p| (p.name.clone(), p.value.clone())).collect();
                        Lifter::from_tensors(&cfg.trained_model(), tensors, &device)
                    })
                    .map_err(|e| file_err(Path::new(w), format!("cannot start from these weights: {e}")))?,
            };
            let model = TrainableLifter::new(&initial, &device)?;
            let opt = AdamW::new(model.vars.clone(), AdamWConfig { lr: cfg.lr, weight_decay: cfg.weight_decay, ..Default::default() })?;
            Trainer { cfg: cfg.clone(), dir: dir.to_path_buf(), model, opt, step: 0, best_val_mm: f64::INFINITY, train, val, device }
        };
        t.dir = dir.to_path_buf();
        write_atomic(&cfg_path, &serde_json::to_vec_pretty(&cfg).expect("config serialises"))
            .map_err(|e| file_err(&cfg_path, e.to_string()))?;
        Ok(t)
    }

    fn load_checkpoint(cfg: TrainConfig, path: &Path, train: Generator, val: Generator, device: Device) -> Result<Self> {
        let err = |m: String| TrainError::File { path: path.display().to_string(), problem: m };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("not a checkpoint: {e}")))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let get = |k: &str| meta.get(k).ok_or_else(|| err(format!("metadata {k} missing")));
        let step: u64 = get("step")?.parse().map_err(|e| err(format!("step: {e}")))?;
        let adam_step: u64 = get("adam_step")?.parse().map_err(|e| err(format!("adam_step: {e}")))?;
        let best: f64 = get("best_val_mm")?.parse().map_err(|e| err(format!("best_val_mm: {e}")))?;
        let mut tensors = candle_core::safetensors::load_buffer(&bytes, &device).map_err(|e| err(format!("cannot read tensors: {e}")))?;
        let mut take = |k: String| tensors.remove(&k).ok_or_else(|| err(format!("tensor {k} missing")));
        let initial = Lifter::random(&cfg.trained_model(), cfg.seed, &device)?;
        let mut weights = HashMap::new();
        for p in initial.params() {
            weights.insert(p.name.clone(), take(format!("param.{}", p.name))?);
        }
        let lifter = Lifter::from_tensors(&cfg.trained_model(), weights, &device)?;
        let model = TrainableLifter::new(&lifter, &device)?;
        let mut opt = AdamW::new(model.vars.clone(), AdamWConfig { lr: cfg.lr, weight_decay: cfg.weight_decay, ..Default::default() })?;
        opt.step = adam_step;
        for (name, _, m, v) in opt.state.iter_mut() {
            *m = take(format!("adam.m.{name}"))?;
            *v = take(format!("adam.v.{name}"))?;
        }
        Ok(Trainer { cfg, dir: PathBuf::new(), model, opt, step, best_val_mm: best, train, val, device })
    }

    /// Writes `last.ckpt.safetensors` atomically.
    pub fn save_checkpoint(&self) -> Result<()> {
        let mut named: Vec<(String, Tensor)> = vec![];
        for (name, var) in &self.model.vars {
            named.push((format!("param.{name}"), var.as_tensor().clone()));
        }
        for (name, _, m, v) in &self.opt.state {
            named.push((format!("adam.m.{name}"), m.clone()));
            named.push((format!("adam.v.{name}"), v.clone()));
        }
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let mut meta = HashMap::new();
        meta.insert("step".to_string(), self.step.to_string());
        meta.insert("adam_step".to_string(), self.opt.step.to_string());
        meta.insert("best_val_mm".to_string(), format!("{}", self.best_val_mm));
        meta.insert("train_config".to_string(), serde_json::to_string(&self.cfg).expect("config serialises"));
        let path = self.dir.join(CKPT);
        let bytes = safetensors::serialize(named.iter().map(|(k, v)| (k.as_str(), v)), Some(meta))
            .map_err(|e| TrainError::File { path: path.display().to_string(), problem: e.to_string() })?;
        write_atomic(&path, &bytes).map_err(|e| TrainError::File { path: path.display().to_string(), problem: e.to_string() })
    }

    fn step_graph_rng(&self, step: u64) -> Rng {
        Rng::stream(self.cfg.seed ^ 0xd0_0d, step)
    }

    /// Runs one training step (the next one).
    pub fn train_one(&mut self) -> Result<StepStats> {
        let clips = self
            .train
            .clips(self.step * self.cfg.batch as u64, self.cfg.batch, self.cfg.threads)
            .map_err(|e| TrainError::Config(e.to_string()))?;
        let batch = TrainBatch::from_clips(&clips, self.cfg.model.mask_threshold, &self.device)?;
        let o = StepOptions {
            lr: self.cfg.lr_at(self.step),
            lambda: self.cfg.lambda,
            root_weight: self.cfg.root_weight,
            clip: self.cfg.clip,
            rel_weight: self.cfg.rel_weight,
            loss: self.cfg.loss,
        };
        let rng = self.step_graph_rng(self.step);
        let stats = if self.cfg.fused {
            let mut g = potr3d_model::fast_graph_training(&self.device, rng);
            train_step_with(&self.model, &mut self.opt, &batch, &mut g, o)?
        } else {
            let mut g = CandleGraph::training(&self.device, rng);
            train_step_with(&self.model, &mut self.opt, &batch, &mut g, o)?
        };
        self.step += 1;
        Ok(stats)
    }

    /// Metrics on the fixed validation clips (dropout off), and the input-sensitivity probe on
    /// the first 16 of them.
    pub fn validate(&self) -> Result<(Metrics, Probe)> {
        let clips = self.val.clips(0, self.cfg.val_clips, self.cfg.threads).map_err(|e| TrainError::Config(e.to_string()))?;
        let (all, _) = evaluate_clips(&self.model.lifter, &clips, &self.device, 16)?;
        let probe = sensitivity_probe(&self.model.lifter, &clips[..clips.len().min(16)], &self.device)?;
        Ok((all, probe))
    }

    /// Saves the current weights as the best model.
    pub fn save_best(&self) -> Result<()> {
        Ok(self.model.lifter.save(&self.dir.join(BEST))?)
    }

    pub fn append_log(&self, line: &LogLine) -> Result<()> {
        use std::io::Write;
        let path = self.dir.join("log.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| TrainError::File { path: path.display().to_string(), problem: e.to_string() })?;
        writeln!(f, "{}", serde_json::to_string(line).expect("log line serialises"))
            .map_err(|e| TrainError::File { path: path.display().to_string(), problem: e.to_string() })
    }
}

/// Puts a run folder back to the state of its last checkpoint (`step`) before a resume: a run
/// killed mid-write leaves `.NAME.tmp-PID-N` files of interrupted atomic writes, a partial last
/// line in `log.jsonl`, and log lines of steps after the checkpoint that the resumed run will
/// do (and log) again. The log is rewritten atomically with only its whole lines up to `step`.
pub fn recover_run_folder(dir: &Path, step: u64) -> Result<()> {
    let file_err = |p: &Path, m: String| TrainError::File { path: p.display().to_string(), problem: m };
    let entries = std::fs::read_dir(dir).map_err(|e| file_err(dir, format!("cannot list the run folder: {e}")))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with('.') && name.contains(".tmp-") {
            std::fs::remove_file(e.path()).map_err(|err| file_err(&e.path(), format!("cannot remove a stale temporary file: {err}")))?;
        }
    }
    let log = dir.join("log.jsonl");
    let Ok(text) = std::fs::read_to_string(&log) else { return Ok(()) };
    let kept: String = text
        .split_inclusive('\n')
        .filter(|l| l.ends_with('\n'))
        .filter(|l| match serde_json::from_str::<LogLine>(l) {
            Ok(LogLine::Step { step: s, .. }) | Ok(LogLine::Val { step: s, .. }) => s <= step,
            Err(_) => false,
        })
        .collect();
    if kept.len() != text.len() {
        write_atomic(&log, kept.as_bytes()).map_err(|e| file_err(&log, e.to_string()))?;
    }
    Ok(())
}

/// Lifts `clips` with `lifter` (inference) and returns (all joints, occluded joints) metrics.
pub fn evaluate_clips(lifter: &Lifter, clips: &[potr3d_augment::Clip], device: &Device, batch: usize) -> Result<(Metrics, Metrics)> {
    let (mut all, mut occ) = (MetricSums::default(), MetricSums::default());
    let k = potr3d_augment::K;
    for chunk in clips.chunks(batch.max(1)) {
        let b = TrainBatch::from_clips(chunk, lifter.cfg.mask_threshold, device)?;
        let mut g = CandleGraph::inference(device);
        let out = lifter.forward(&mut g, &b.inputs)?;
        let pred: Vec<f32> = out.joints_cam.flatten_all()?.to_vec1()?;
        let mask: Vec<f32> = b.mask.flatten_all()?.to_vec1()?;
        for (ci, c) in chunk.iter().enumerate() {
            let (t, n) = (c.t, c.n);
            for ni in 0..c.persons {
                let at = |v: &[f32], ti: usize, j: usize| {
                    let i = ((((ci * t) + ti) * n + ni) * k + j) * 3;
                    [v[i], v[i + 1], v[i + 2]]
                };
                let p: Vec<Vec<[f32; 3]>> = (0..t).map(|ti| (0..k).map(|j| at(&pred, ti, j)).collect()).collect();
                let tr: Vec<Vec<[f32; 3]>> = (0..t).map(|ti| (0..k).map(|j| c.joint(ti, ni, j)).collect()).collect();
                let present: Vec<bool> = (0..t).map(|ti| mask[(ci * t + ti) * n + ni] > 0.0).collect();
                accumulate(&mut all, &p, &tr, &present, &|_, _| true);
                accumulate(&mut occ, &p, &tr, &present, &|ti, j| {
                    c.visibility[c.index_of(ti, ni, j)] != potr3d_augment::Visibility::Visible
                });
            }
        }
    }
    Ok((all.summary(), occ.summary()))
}
