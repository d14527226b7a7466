//! `potr3d eval`: the paper's metrics on three protocols.
//!
//! - `val`: clips from the validation split of the training data (whole motion files held out
//!   by name, as the trainer does), default augmentation, fixed seed;
//! - `unseen-views`: the same motions seen from cameras outside the training ranges (higher,
//!   farther, steeper);
//! - `holdout`: the real two-person interactions of `data/holdout/cmu-pairs`, each pair kept in
//!   its captured relative placement and seen by sampled cameras with the same detector-noise
//!   model. Evaluation only: nothing here trains or tunes on it.

use crate::data;
use anyhow::{bail, Context, Result};
use potr3d_augment::{occlusion, AugmentConfig, Clip, Generator, Visibility, K};
use potr3d_core::batch::InputBatch;
use potr3d_core::metrics::{accumulate, MetricSums, Metrics};
use potr3d_core::rng::Rng;
use std::path::{Path, PathBuf};

/// The fixed seed of every protocol's clips (the user's `--seed` is added to it).
const PROTOCOL_SEED: u64 = 2023;

pub enum EvalModel {
    Onnx(potr3d_runtime::Model),
    Candle(potr3d_model::Lifter),
}

impl EvalModel {
    pub fn load(path: &Path) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        Ok(match ext {
            "onnx" => EvalModel::Onnx(potr3d_runtime::Model::load(path)?),
            "safetensors" => EvalModel::Candle(potr3d_model::Lifter::load(path, None, &candle_core::Device::Cpu)?),
            _ => bail!("{}: expected a .onnx or .safetensors model", path.display()),
        })
    }
    fn limits(&self) -> (usize, usize, f32) {
        match self {
            EvalModel::Onnx(m) => (m.info().t_max, m.info().n_max, m.info().mask_threshold),
            EvalModel::Candle(l) => (l.cfg.t_max, l.cfg.n_max, l.cfg.mask_threshold),
        }
    }
    fn run(&self, b: &InputBatch) -> Result<Vec<f32>> {
        Ok(match self {
            EvalModel::Onnx(m) => m.run(b)?.0,
            EvalModel::Candle(l) => l.infer(b, &candle_core::Device::Cpu)?.0,
        })
    }
}

pub fn unseen_views(base: &AugmentConfig) -> AugmentConfig {
    use std::f32::consts::PI;
    AugmentConfig {
        camera_height: [2.5, 4.0],
        distance: [9.0, 14.0],
        gpr_choices: vec![-PI / 4.0, PI / 4.0],
        gpt_choices: vec![0.0],
        ..base.clone()
    }
}

/// Pairs `SS_TT.bvh` with `(SS+1)_TT.bvh` for even SS: the CMU two-subject trials.
fn holdout_pairs(motions: Vec<potr3d_augment::Sequence>) -> Result<Vec<(Vec<String>, Vec<Vec<[[f32; 3]; K]>>)>> {
    let parse = |n: &str| -> Option<(u32, u32)> {
        let stem = Path::new(n).file_stem()?.to_str()?;
        let (a, b) = stem.split_once('_')?;
        Some((a.parse().ok()?, b.parse().ok()?))
    };
    let mut out = vec![];
    for m in &motions {
        let Some((s, t)) = parse(&m.name) else { continue };
        if s % 2 != 0 {
            continue;
        }
        if let Some(partner) = motions.iter().find(|o| parse(&o.name) == Some((s + 1, t))) {
            let len = m.frames.len().min(partner.frames.len());
            out.push((vec![m.name.clone(), partner.name.clone()], vec![m.frames[..len].to_vec(), partner.frames[..len].to_vec()]));
        }
    }
    if out.is_empty() {
        bail!("no subject pairs (SS_TT.bvh with (SS+1)_TT.bvh) found");
    }
    Ok(out)
}

fn holdout_clips(cfg: &AugmentConfig, dir: &Path, views: usize, seed: u64) -> Result<Vec<Clip>> {
    let pairs = holdout_pairs(data::load_for_evaluation(dir, 2)?)?;
    let mut clips = vec![];
    let cfg = AugmentConfig { persons_min: 2, persons_max: 2, ..cfg.clone() };
    let mut index = 0u64;
    for (names, persons) in &pairs {
        let len = persons[0].len();
        if len < cfg.frames {
            continue;
        }
        let mut start = 0;
        while start + cfg.frames <= len {
            let window: Vec<Vec<[[f32; 3]; K]>> = persons.iter().map(|p| p[start..start + cfg.frames].to_vec()).collect();
            for _ in 0..views {
                let mut rng = Rng::stream(seed, index);
                let scene = (0..cfg.max_attempts).find_map(|_| potr3d_augment::group::compose_group(&cfg, &window, names, &mut rng));
                if let Some(scene) = scene {
                    clips.push(occlusion::observe(&cfg, scene, index, &mut rng));
                }
                index += 1;
            }
            start += cfg.frames / 3;
        }
    }
    Ok(clips)
}

fn clip_batch(c: &Clip) -> InputBatch {
    InputBatch {
        b: 1,
        t: c.t,
        n: c.n,
        k: K,
        keypoints: c.keypoints.clone(),
        confidence: c.confidence.clone(),
        intrinsics: vec![c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy],
        image_size: vec![c.image.width, c.image.height],
    }
}

#[derive(serde::Serialize)]
pub struct EvalReport {
    pub protocol: String,
    pub model: String,
    pub clips: usize,
    pub all: Metrics,
    pub occluded: Metrics,
}

pub fn evaluate(model_path: &Path, data_dir: &Path, protocol: &str, clips_n: usize, seed: u64, views: usize) -> Result<EvalReport> {
    let model = EvalModel::load(model_path)?;
    let (t_max, n_max, threshold) = model.limits();
    let base = AugmentConfig { frames: t_max, persons_max: n_max, ..AugmentConfig::default() };
    let seed = PROTOCOL_SEED.wrapping_add(seed);
    let clips = match protocol {
        "val" | "unseen-views" => {
            let motions = data::load_motions(data_dir, 2)?;
            let (_, val) = potr3d_model::trainer::split_motions(motions, potr3d_model::trainer::TrainConfig::default().val_fraction);
            let cfg = if protocol == "val" { base } else { unseen_views(&base) };
            Generator::new(cfg, val, seed)?.clips(0, clips_n, 2)?
        }
        "holdout" => holdout_clips(&base, data_dir, views, seed)?,
        other => bail!("unknown protocol {other}: use val, unseen-views or holdout"),
    };
    let (mut all, mut occ) = (MetricSums::default(), MetricSums::default());
    let bar = indicatif::ProgressBar::new(clips.len() as u64);
    for c in &clips {
        let pred = model.run(&clip_batch(c)).with_context(|| format!("clip {}", c.index))?;
        for n in 0..c.persons {
            let at = |t: usize, k: usize| {
                let i = ((t * c.n + n) * K + k) * 3;
                [pred[i], pred[i + 1], pred[i + 2]]
            };
            let p: Vec<Vec<[f32; 3]>> = (0..c.t).map(|t| (0..K).map(|k| at(t, k)).collect()).collect();
            let truth: Vec<Vec<[f32; 3]>> = (0..c.t).map(|t| (0..K).map(|k| c.joint(t, n, k)).collect()).collect();
            let present: Vec<bool> = (0..c.t).map(|t| (0..K).any(|k| c.confidence[c.index_of(t, n, k)] >= threshold)).collect();
            accumulate(&mut all, &p, &truth, &present, &|_, _| true);
            accumulate(&mut occ, &p, &truth, &present, &|t, k| c.visibility[c.index_of(t, n, k)] != Visibility::Visible);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(EvalReport { protocol: protocol.into(), model: model_path.display().to_string(), clips: clips.len(), all: all.summary(), occluded: occ.summary() })
}

pub fn markdown(r: &EvalReport) -> String {
    let row = |name: &str, m: &Metrics| {
        format!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            m.joints, m.mpjpe_abs_mm, m.mpjpe_rel_mm, m.mpjve_abs_mm, m.mpjve_rel_mm, m.pck_abs, m.pck_rel
        )
    };
    format!(
        "protocol {} ({} clips), model {}\n\n| joints | count | MPJPE abs (mm) | MPJPE rel (mm) | MPJVE abs (mm) | MPJVE rel (mm) | PCK_abs@150 (%) | PCK_rel@150 (%) |\n|---|---|---|---|---|---|---|---|\n{}\n{}\n",
        r.protocol,
        r.clips,
        r.model,
        row("all", &r.all),
        row("occluded", &r.occluded)
    )
}

pub fn run(model: PathBuf, data: PathBuf, protocol: String, clips: usize, seed: u64, views: usize, out: Option<PathBuf>) -> Result<()> {
    if clips == 0 || views == 0 {
        bail!("--clips and --views must be positive");
    }
    let r = evaluate(&model, &data, &protocol, clips, seed, views)?;
    print!("{}", markdown(&r));
    if let Some(p) = out {
        potr3d_core::formats::write_atomic(&p, &serde_json::to_vec_pretty(&r)?).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    Ok(())
}
