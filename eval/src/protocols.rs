//! `potr3d eval`: the paper's metrics on three protocols.
//!
//! - `val`: clips from the validation split of the training data (whole motion files held out
//!   by name, as the trainer does), default augmentation, fixed seed;
//! - `unseen-views`: the same motions seen from cameras outside the training ranges (higher,
//!   farther, steeper);
//! - `holdout`: the real two-person interactions of `data/holdout/cmu-pairs`, each pair kept in
//!   its captured relative placement and seen by sampled cameras with the same detector-noise
//!   model. Evaluation only: nothing here trains or tunes on it.

use crate::baselines;
use crate::{EvalError, Result};
use potr3d_augment::dataset::{load_for_evaluation, load_motions, split_motions, VAL_FRACTION};
use potr3d_augment::{occlusion, AugmentConfig, Clip, Generator, Visibility, K};
use potr3d_core::batch::InputBatch;
use potr3d_core::bones::{fit_batch, BoneFit};
use potr3d_core::metrics::{accumulate, MetricSums, Metrics};
use potr3d_core::rng::Rng;
use potr3d_core::skeleton::DetectorDefinitions;
use std::path::{Path, PathBuf};

/// Where the evaluation clips come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Clips of the validation split of the training data, default augmentation.
    Val,
    /// The validation motions seen from cameras outside the training ranges.
    UnseenViews,
    /// The real two-person interactions of `data/holdout/cmu-pairs`.
    Holdout,
}

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Val => "val",
            Protocol::UnseenViews => "unseen-views",
            Protocol::Holdout => "holdout",
        }
    }
}

/// The fixed seed of every protocol's clips (the user's `--seed` is added to it).
const PROTOCOL_SEED: u64 = 2023;

/// The model under evaluation: a `.onnx` through the runtime (any of its engines), or a
/// `.safetensors` in candle directly (a training checkpoint, before export).
// One value per evaluation: its size does not matter.
#[allow(clippy::large_enum_variant)]
pub enum EvalModel {
    Runtime(potr3d_runtime::Model),
    Candle { lifter: potr3d_model::Lifter, path: String },
}

impl EvalModel {
    /// A `.onnx` with the tract engine, or a `.safetensors` in candle.
    pub fn load(path: &Path) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        Ok(match ext {
            "onnx" => EvalModel::Runtime(potr3d_runtime::Model::load(path)?),
            "safetensors" => EvalModel::Candle {
                lifter: potr3d_model::Lifter::load(path, None, &candle_core::Device::Cpu)?,
                path: path.display().to_string(),
            },
            _ => return Err(EvalError::Invalid(format!("{}: expected a .onnx or .safetensors model", path.display()))),
        })
    }
    fn limits(&self) -> (usize, usize, f32) {
        match self {
            EvalModel::Runtime(m) => (m.info().t_max, m.info().n_max, m.info().mask_threshold),
            EvalModel::Candle { lifter: l, .. } => (l.cfg.t_max, l.cfg.n_max, l.cfg.mask_threshold),
        }
    }
    fn run(&self, b: &InputBatch) -> Result<Vec<f32>> {
        Ok(match self {
            EvalModel::Runtime(m) => m.run(b)?.joints_cam,
            EvalModel::Candle { lifter: l, .. } => l.infer(b, &candle_core::Device::Cpu)?.0,
        })
    }
    /// The model's file, and the engine when it is not tract.
    fn label(&self) -> String {
        match self {
            EvalModel::Runtime(m) if m.engine_name() == "tract" => m.path().to_string(),
            EvalModel::Runtime(m) => format!("{} (engine {})", m.path(), m.engine_name()),
            EvalModel::Candle { path, .. } => path.clone(),
        }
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

/// One holdout pair: the two motions' names and their time-aligned frames.
type Pair = (Vec<String>, Vec<Vec<[[f32; 3]; K]>>);

/// Pairs `SS_TT.bvh` with `(SS+1)_TT.bvh` for even SS: the CMU two-subject trials.
fn holdout_pairs(motions: Vec<potr3d_augment::Sequence>) -> Result<Vec<Pair>> {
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
        return Err(EvalError::Invalid("no subject pairs (SS_TT.bvh with (SS+1)_TT.bvh) found".into()));
    }
    Ok(out)
}

fn holdout_clips(cfg: &AugmentConfig, dir: &Path, views: usize, seed: u64) -> Result<Vec<Clip>> {
    let pairs = holdout_pairs(load_for_evaluation(dir, 2)?)?;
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

/// Person `n` of clip `c` as a clip of one person: what the model sees when the others are
/// cut out (their occlusion of this person stays in its 2D).
fn person_batch(c: &Clip, n: usize) -> InputBatch {
    let mut keypoints = Vec::with_capacity(c.t * K * 2);
    let mut confidence = Vec::with_capacity(c.t * K);
    for t in 0..c.t {
        for k in 0..K {
            let i = c.index_of(t, n, k);
            keypoints.extend_from_slice(&c.keypoints[i * 2..i * 2 + 2]);
            confidence.push(c.confidence[i]);
        }
    }
    InputBatch { n: 1, keypoints, confidence, ..clip_batch(c) }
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
    /// Each person lifted alone (`EvalOptions::alone`).
    pub alone: bool,
    /// The bone fit applied to the model's output (`EvalOptions::bone_fit`).
    pub bone_fit: bool,
    /// The cameras' and the shown focal lengths over the image width (`EvalOptions::lens`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lens: Option<EvalLens>,
    pub clips: usize,
    pub all: Metrics,
    pub occluded: Metrics,
    /// The simple lifters of `potr3d_core::baselines` on the same clips, all joints.
    pub baselines: Baselines,
}

#[derive(serde::Serialize)]
pub struct Baselines {
    /// Every keypoint back-projected at the depth of a 0.46 m torso.
    pub flat: Metrics,
    /// The mean training pose at the model's root.
    pub mean_pose: Metrics,
    /// Ridge least squares from normalised 2D to the root-relative pose (fitted on training
    /// clips), at the model's root.
    pub linear: Metrics,
    /// Person-frames the mean pose and the linear lifter were fitted on.
    pub fitted_on: usize,
}

/// Clips of the training split the mean pose and the linear lifter are fitted on.
const BASELINE_FIT_CLIPS: usize = 384;
/// The linear lifter's ridge, per sample.
const LINEAR_RIDGE: f64 = 1e-4;

type Pose = [[f32; 3]; K];

fn person_track(c: &Clip, n: usize, threshold: f32) -> (Vec<[[f32; 2]; K]>, Vec<[bool; K]>) {
    let kp = (0..c.t).map(|t| std::array::from_fn(|k| c.keypoint(t, n, k))).collect();
    let valid = (0..c.t).map(|t| std::array::from_fn(|k| c.confidence[c.index_of(t, n, k)] >= threshold)).collect();
    (kp, valid)
}

fn truth_pose(c: &Clip, t: usize, n: usize) -> Pose {
    std::array::from_fn(|k| c.joint(t, n, k))
}

/// The mean pose and the linear lifter, fitted on clips of the training split of `train_dir`.
fn fit_baselines(
    train_dir: &Path,
    base: &AugmentConfig,
    threshold: f32,
    seed: u64,
) -> Result<(baselines::MeanPose, baselines::LinearLifter, usize)> {
    let motions = load_motions(train_dir, 2)
        .map_err(|e| EvalError::context("the baselines are fitted on the training split: pass --train-data", e))?;
    let (train, _) = split_motions(motions, VAL_FRACTION);
    let clips = Generator::new(base.clone(), train, seed ^ 0xba5e)?.clips(0, BASELINE_FIT_CLIPS, 2)?;
    let mut samples = vec![];
    for c in &clips {
        for n in 0..c.persons {
            let (kp, valid) = person_track(c, n, threshold);
            for t in 0..c.t {
                if valid[t].iter().any(|&v| v) {
                    samples.push((kp[t], valid[t], truth_pose(c, t, n)));
                }
            }
        }
    }
    let poses: Vec<Pose> = samples.iter().map(|s| s.2).collect();
    let mean = baselines::MeanPose::fit(&poses).ok_or_else(|| EvalError::Invalid("no person-frame to fit the mean pose on".into()))?;
    let linear = baselines::LinearLifter::fit(&samples, LINEAR_RIDGE)
        .ok_or_else(|| EvalError::Invalid("the linear lifter's normal equations are singular".into()))?;
    Ok((mean, linear, samples.len()))
}

/// How many clips, from which draw, and how the model sees them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Clips (val and unseen-views).
    pub clips: usize,
    pub seed: u64,
    /// Camera views per window (holdout).
    pub views: usize,
    /// Lift each person alone, the others cut out of the input: what attention across persons
    /// (IPST) contributes, measured on the same clips. The baselines do not change.
    pub alone: bool,
    /// The bone fit `potr3d lift` applies (`potr3d_core::bones`), on each clip's own 2D;
    /// `None`: the lifter's own bone lengths. The baselines do not change.
    pub bone_fit: Option<BoneFit>,
    /// Every camera shown to the model as the same rays through another focal length
    /// (`InputBatch::zoomed`): how the lift's lens step does. `None`: the protocol's cameras
    /// as they are.
    pub lens: Option<EvalLens>,
}

/// The lens `potr3d eval --lens [DRAWN,]SHOWN` evaluates through, as focal lengths over the image
/// width.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EvalLens {
    /// Every camera drawn with this focal length; `None`: the protocol's own draw.
    pub drawn: Option<f32>,
    /// What each camera is shown to the model through.
    pub shown: f32,
}

pub fn evaluate(model: &EvalModel, data_dir: &Path, train_dir: &Path, protocol: Protocol, opts: &EvalOptions) -> Result<EvalReport> {
    let EvalOptions { clips: clips_n, seed, views, alone, bone_fit, lens } = *opts;
    let (t_max, n_max, threshold) = model.limits();
    let base = AugmentConfig { frames: t_max, persons_max: n_max, ..AugmentConfig::default() };
    let seed = PROTOCOL_SEED.wrapping_add(seed);
    // The protocol's cameras (the baselines' training clips keep the default ones).
    let cameras = match lens.and_then(|l| l.drawn) {
        Some(drawn) => AugmentConfig { focal_over_width: [drawn, drawn], ..base.clone() },
        None => base.clone(),
    };
    // Each clip's zoom from its own camera: `shown` over its focal length over the width.
    let zoom = |b: &InputBatch| lens.map_or(1.0, |l| l.shown / (b.intrinsics[0] / b.image_size[0]));
    let clips = match protocol {
        Protocol::Val | Protocol::UnseenViews => {
            let motions = load_motions(data_dir, 2)?;
            let (_, val) = split_motions(motions, VAL_FRACTION);
            let cfg = if protocol == Protocol::Val { cameras } else { unseen_views(&cameras) };
            Generator::new(cfg, val, seed)?.clips(0, clips_n, 2)?
        }
        Protocol::Holdout => holdout_clips(&cameras, data_dir, views, seed)?,
    };
    let (mean_pose, linear, fitted_on) = fit_baselines(train_dir, &base, threshold, seed)?;
    let (mut all, mut occ) = (MetricSums::default(), MetricSums::default());
    let (mut flat_s, mut mean_s, mut lin_s) = (MetricSums::default(), MetricSums::default(), MetricSums::default());
    let bar = indicatif::ProgressBar::new(clips.len() as u64);
    for c in &clips {
        let run = |b: InputBatch| {
            let s = zoom(&b);
            let b = &b.zoomed(s);
            let mut joints = model.run(b).map_err(|e| EvalError::context(format!("clip {}", c.index), e))?;
            if let Some(fit) = &bone_fit {
                // Synthetic 2D is drawn on the rigs' joints: nothing to undo.
                fit_batch(fit, b, &mut joints, threshold, DetectorDefinitions::IDENTITY);
            }
            Ok(joints)
        };
        // Predictions as [T, N, K, 3] (together) or one [T, 1, K, 3] per person (alone).
        let preds =
            if alone { (0..c.persons).map(|n| run(person_batch(c, n))).collect::<Result<Vec<_>>>()? } else { vec![run(clip_batch(c))?] };
        for n in 0..c.persons {
            let (pred, slots, slot) = if alone { (&preds[n], 1, 0) } else { (&preds[0], c.n, n) };
            let at = |t: usize, k: usize| {
                let i = ((t * slots + slot) * K + k) * 3;
                [pred[i], pred[i + 1], pred[i + 2]]
            };
            let p: Vec<Vec<[f32; 3]>> = (0..c.t).map(|t| (0..K).map(|k| at(t, k)).collect()).collect();
            let truth: Vec<Vec<[f32; 3]>> = (0..c.t).map(|t| (0..K).map(|k| c.joint(t, n, k)).collect()).collect();
            let present: Vec<bool> = (0..c.t).map(|t| (0..K).any(|k| c.confidence[c.index_of(t, n, k)] >= threshold)).collect();
            accumulate(&mut all, &p, &truth, &present, &|_, _| true);
            accumulate(&mut occ, &p, &truth, &present, &|t, k| c.visibility[c.index_of(t, n, k)] != Visibility::Visible);
            // Baselines, on the same frames. The flat skeleton places its own root; the others
            // stand at the model's.
            let (kp, valid) = person_track(c, n, threshold);
            let flat = baselines::flat_skeleton(&baselines::Track2d { keypoints: &kp, valid: &valid }, &c.intrinsics);
            // None only where the person has no valid keypoint, a frame no metric counts.
            let flat: Vec<Vec<[f32; 3]>> = flat.iter().map(|f| f.map_or_else(|| vec![[0.0; 3]; K], |f| f.to_vec())).collect();
            accumulate(&mut flat_s, &flat, &truth, &present, &|_, _| true);
            let mean: Vec<Vec<[f32; 3]>> = p.iter().map(|m| mean_pose.place(m[0]).to_vec()).collect();
            accumulate(&mut mean_s, &mean, &truth, &present, &|_, _| true);
            let lin: Vec<Vec<[f32; 3]>> = (0..c.t)
                .map(|t| {
                    let root = p[t][0];
                    let off = linear.offsets(&kp[t], &valid[t]).unwrap_or([[0.0; 3]; K]);
                    off.iter().map(|o| [root[0] + o[0], root[1] + o[1], root[2] + o[2]]).collect()
                })
                .collect();
            accumulate(&mut lin_s, &lin, &truth, &present, &|_, _| true);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(EvalReport {
        protocol: protocol.name().into(),
        model: model.label(),
        alone,
        bone_fit: bone_fit.is_some(),
        lens,
        clips: clips.len(),
        all: all.summary(),
        occluded: occ.summary(),
        baselines: Baselines { flat: flat_s.summary(), mean_pose: mean_s.summary(), linear: lin_s.summary(), fitted_on },
    })
}

pub fn markdown(r: &EvalReport) -> String {
    let row = |name: &str, m: &Metrics| {
        format!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            m.joints,
            m.mpjpe_abs_mm,
            m.mpjpe_rel_mm,
            m.pa_mpjpe_mm,
            m.mpjve_abs_mm,
            m.mpjve_rel_mm,
            m.pck_abs,
            m.pck_rel,
            m.bone_err_mm,
            m.shoulder_ratio,
            m.hip_ratio
        )
    };
    let b = &r.baselines;
    format!(
        "protocol {} ({} clips), model {}{}{}{}\n\n| rows | count | MPJPE abs (mm) | MPJPE rel (mm) | PA-MPJPE (mm) | MPJVE abs (mm) | MPJVE rel (mm) | PCK_abs@150 (%) | PCK_rel@150 (%) | bone err (mm) | shoulder width ratio | hip width ratio |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n{}\n{}\n{}\n{}\n{}\n\nBaselines: flat = every keypoint at the depth of a 0.46 m torso; mean pose and linear (ridge least squares on normalised 2D, fitted on {} training person-frames) stand at the model's root. Width ratios are predicted over true.\n",
        r.protocol,
        r.clips,
        r.model,
        if r.alone { ", each person lifted alone" } else { "" },
        if r.bone_fit { ", bone fit" } else { ", the lifter's own bone lengths" },
        r.lens.map_or(String::new(), |l| match l.drawn {
            Some(d) => format!(", cameras of {d} x width shown through {} x", l.shown),
            None => format!(", every camera shown through {} x width", l.shown),
        }),
        row("model, all joints", &r.all),
        row("model, occluded joints", &r.occluded),
        row("baseline: flat skeleton", &b.flat),
        row("baseline: mean pose", &b.mean_pose),
        row("baseline: linear lifter", &b.linear),
        b.fitted_on,
    ) + &root_table(r)
}

/// Where the root error comes from: depth (as a fraction of the true depth) or across the line
/// of sight, for the model and the flat skeleton (the other baselines stand at the model's root).
fn root_table(r: &EvalReport) -> String {
    let row = |name: &str, m: &Metrics| {
        format!("| {name} | {:+.1} | {:.1} | {:.1} |\n", m.root_depth_bias_pct, m.root_depth_err_pct, m.root_lateral_mm)
    };
    format!(
        "\n| root | depth bias (%) | depth error (%) | lateral error (mm) |\n|---|---|---|---|\n{}{}",
        row("model", &r.all),
        row("baseline: flat skeleton", &r.baselines.flat)
    )
}

/// The training data the baselines are fitted on when none is given: the data itself, or for
/// the holdout protocol the `train` folder beside `holdout/` (`../shared/data/holdout/cmu-pairs`
/// -> `../shared/data/train`).
pub fn default_train_dir(data: &Path, protocol: Protocol) -> Result<PathBuf> {
    if protocol != Protocol::Holdout {
        return Ok(data.to_path_buf());
    }
    match data.parent().and_then(|p| p.parent()).map(|p| p.join("train")) {
        Some(g) if g.is_dir() => Ok(g),
        _ => Err(EvalError::Invalid(format!(
            "{}: the holdout protocol fits its baselines on training clips: pass --train-data",
            data.display()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use potr3d_augment::Sequence;
    use potr3d_core::synthetic::walker_pose;
    use potr3d_model::{Config, Lifter};

    /// Three procedural walkers in one clip of the data engine.
    fn three_walkers() -> Clip {
        let motions: Vec<Sequence> = (0..3)
            .map(|i| Sequence {
                name: format!("walk{i}"),
                frames: (0..60)
                    .map(|f| walker_pose(f as f32 / 30.0, [0.0, -0.95, 0.0], 1.0, i as f32).map(|q| [q[0], -q[1], -q[2]]))
                    .collect(),
            })
            .collect();
        let aug = AugmentConfig { frames: 9, persons_min: 3, persons_max: 3, ..AugmentConfig::default() };
        Generator::new(aug, motions, 5).unwrap().clips(0, 1, 1).unwrap().remove(0)
    }

    /// Person n's rows of a [T, N, K, 3] output.
    fn rows(out: &[f32], c: &Clip, n: usize) -> Vec<f32> {
        (0..c.t).flat_map(|t| out[(t * c.n + n) * K * 3..(t * c.n + n + 1) * K * 3].to_vec()).collect()
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    /// Without IPST nothing mixes persons, so each person lifted alone must come out as it does
    /// in the whole clip: `person_batch` cuts out the right person. Negative control: with
    /// IPST the persons see each other and the two differ.
    #[test]
    fn a_person_alone_is_lifted_as_in_the_clip_when_nothing_mixes_persons() {
        let c = three_walkers();
        let dev = candle_core::Device::Cpu;
        for ipst in [false, true] {
            let cfg = Config { name: "tiny".into(), dim: 16, heads: 2, layers: 2, t_max: 9, n_max: 3, ipst, ..Config::default() };
            let lifter = Lifter::random(&cfg, 7, &dev).unwrap();
            let together = lifter.infer(&clip_batch(&c), &dev).unwrap().0;
            let worst = (0..c.persons)
                .map(|n| max_diff(&lifter.infer(&person_batch(&c, n), &dev).unwrap().0, &rows(&together, &c, n)))
                .fold(0.0, f32::max);
            if ipst {
                assert!(worst > 1e-3, "with IPST, alone and together agree to {worst}");
            } else {
                assert!(worst < 1e-5, "without IPST, alone and together differ by {worst}");
            }
        }
    }
}
