//! The training config (`train.json` of a run folder) and the choices it names: the loss, the
//! figure the best checkpoint is chosen by, and the learning-rate schedule.

use crate::{Result, TrainError};
use potr3d_augment::AugmentConfig;
use potr3d_core::metrics::Metrics;
use potr3d_model::Config;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub model: Config,
    /// Frames and person slots are taken from the model config.
    pub augment: AugmentConfig,
    pub seed: u64,
    pub steps: u64,
    pub batch: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub warmup_steps: u64,
    /// The cosine schedule decays to lr * min_lr_ratio at the last step.
    pub min_lr_ratio: f64,
    /// Weight of MPJVE in the loss.
    pub lambda: f64,
    /// Extra weight of the root joint.
    pub root_weight: f64,
    /// Weight of the root-relative MPJPE term added to the loss.
    #[serde(default = "default_rel_weight")]
    pub rel_weight: f64,
    /// Clip the global gradient norm to this (0: off).
    pub clip: f64,
    /// Which loss (absent in configs made before it existed: the absolute one).
    #[serde(default)]
    pub loss: LossKind,
    /// Which validation figure chooses `best.safetensors` (absent: the absolute MPJPE).
    #[serde(default)]
    pub best_by: BestBy,
    /// Share of motion files held out for validation (whole files, never frames of a training clip).
    pub val_fraction: f64,
    pub val_clips: usize,
    pub val_every: u64,
    pub checkpoint_every: u64,
    /// Threads of the clip generator.
    pub threads: usize,
    /// Use the fused training executor when available.
    pub fused: bool,
    /// Start from these weights (a `Lifter::load` file, e.g. another run's `best.safetensors`)
    /// instead of a random initialisation: a fine-tune. The optimiser and the schedule start
    /// afresh. Absent: random.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<String>,
}

fn default_rel_weight() -> f64 {
    1.0
}

/// The training loss.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    /// MPJPE + lambda MPJVE in camera space (root-weighted) + rel_weight root-relative MPJPE.
    #[default]
    Absolute,
    /// `loss::decoupled_loss`: the pose and the root as separate terms (rel_weight unused).
    Decoupled,
}

/// The validation figure the best checkpoint is chosen by (lower is better).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BestBy {
    /// MPJPE in camera space: improves with the root while the pose may collapse.
    #[default]
    MpjpeAbs,
    /// Root-relative MPJPE plus PA-MPJPE: the pose itself.
    Pose,
    /// The pose (MPJPE rel + PA-MPJPE) plus a tenth of MPJPE abs and the root-relative MPJVE:
    /// for runs that work on the root and the smoothness without giving up the pose (a tenth,
    /// because MPJPE abs is about ten times MPJPE rel on val).
    PoseRootSmooth,
}

impl BestBy {
    /// The figure (mm) to minimise.
    pub fn value(self, m: &Metrics) -> f64 {
        match self {
            BestBy::MpjpeAbs => m.mpjpe_abs_mm,
            BestBy::Pose => m.mpjpe_rel_mm + m.pa_mpjpe_mm,
            BestBy::PoseRootSmooth => m.mpjpe_rel_mm + m.pa_mpjpe_mm + 0.1 * m.mpjpe_abs_mm + m.mpjve_rel_mm,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            model: Config::default(),
            augment: AugmentConfig::default(),
            seed: 0,
            steps: 20_000,
            batch: 16,
            lr: 1e-4,
            weight_decay: 0.1,
            warmup_steps: 500,
            min_lr_ratio: 0.05,
            lambda: 1.0,
            root_weight: 1.0,
            rel_weight: default_rel_weight(),
            clip: 1.0,
            loss: LossKind::Decoupled,
            best_by: BestBy::Pose,
            val_fraction: potr3d_augment::dataset::VAL_FRACTION,
            val_clips: 128,
            val_every: 500,
            checkpoint_every: 100,
            threads: 2,
            fused: true,
            init_from: None,
        }
    }
}

impl TrainConfig {
    pub fn validate(&self) -> Result<()> {
        self.model.validate()?;
        let bad = |m: &str| Err(TrainError::Config(m.to_string()));
        if self.batch == 0 || self.steps == 0 || self.val_every == 0 || self.checkpoint_every == 0 {
            return bad("batch, steps, val_every and checkpoint_every must be positive");
        }
        let lr_ok = self.lr > 0.0 && self.lr < 1.0; // false for NaN too
        if !lr_ok || !(0.0..=1.0).contains(&self.min_lr_ratio) || self.weight_decay < 0.0 {
            return bad("lr in (0, 1), min_lr_ratio in [0, 1], weight_decay >= 0");
        }
        if !(0.0 < self.val_fraction && self.val_fraction < 1.0) || self.val_clips == 0 {
            return bad("val_fraction in (0, 1) and val_clips > 0");
        }
        self.augment().validate().map_err(|e| TrainError::Config(e.to_string()))
    }

    /// The augmentation config with the model's clip shape.
    /// The model config the weights carry: this run's, with the focal lengths it trains on.
    pub fn trained_model(&self) -> Config {
        Config { focal_over_width: Some(self.augment.focal_over_width), ..self.model.clone() }
    }

    pub fn augment(&self) -> AugmentConfig {
        AugmentConfig { frames: self.model.t_max, persons_max: self.model.n_max, ..self.augment.clone() }
    }

    /// Linear warm-up, then cosine decay to lr * min_lr_ratio.
    pub fn lr_at(&self, step: u64) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = (self.steps.saturating_sub(self.warmup_steps)).max(1) as f64;
        let p = ((step - self.warmup_steps) as f64 / span).min(1.0);
        let min = self.lr * self.min_lr_ratio;
        min + 0.5 * (self.lr - min) * (1.0 + (std::f64::consts::PI * p).cos())
    }
}

/// Reads `path` as a training config, or as a model config trained with the default training
/// settings; `None` gives the default training config.
pub fn load_train_config(path: Option<&Path>) -> Result<TrainConfig> {
    let Some(p) = path else { return Ok(TrainConfig::default()) };
    let file_err = |m: String| TrainError::File { path: p.display().to_string(), problem: m };
    let text = std::fs::read_to_string(p).map_err(|e| file_err(format!("cannot read: {e}")))?;
    if let Ok(cfg) = serde_json::from_str::<TrainConfig>(&text) {
        return Ok(cfg);
    }
    let model = Config::from_json(&text).map_err(|e| file_err(format!("neither a training config nor a model config: {e}")))?;
    Ok(TrainConfig { model, ..TrainConfig::default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weights_carry_the_focal_lengths_the_run_trains_on() {
        let mut cfg = TrainConfig::default();
        cfg.augment.focal_over_width = [0.7, 1.7];
        assert_eq!(cfg.trained_model().focal_over_width, Some([0.7, 1.7]));
        assert_eq!(cfg.model.focal_over_width, None, "the given model config is left as it is");
    }
}
