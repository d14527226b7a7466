//! The loop `potr3d train` runs: steps with a progress bar, validation every `val_every` steps
//! (best model by the config's figure), checkpoints and the loss plot every `checkpoint_every`.

use crate::trainer::{LogLine, Trainer};
use crate::{Result, TrainError};
use indicatif::{ProgressBar, ProgressStyle};
use potr3d_core::formats::write_atomic;
use std::path::Path;

#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Stop after this many steps of this invocation (the run itself stays resumable).
    pub max_steps_now: Option<u64>,
}

#[derive(Debug, Clone, Copy)]
pub struct RunSummary {
    /// The step the run stopped at.
    pub step: u64,
    pub seconds: f64,
}

/// Trains `t` from its current step to the config's last step (or `max_steps_now` more).
pub fn run(t: &mut Trainer, opts: RunOptions) -> Result<RunSummary> {
    let cfg = t.cfg.clone();
    let end = opts.max_steps_now.map_or(cfg.steps, |m| (t.step + m).min(cfg.steps));
    let bar = ProgressBar::new(cfg.steps)
        .with_style(ProgressStyle::with_template("step {pos}/{len} [{bar:30}] {msg} {per_sec} ETA {eta}").expect("template"));
    bar.set_position(t.step);
    let started = std::time::Instant::now();
    while t.step < end {
        let t0 = std::time::Instant::now();
        let st = t.train_one()?;
        let dt = t0.elapsed().as_secs_f64();
        t.append_log(&LogLine::Step {
            step: t.step,
            loss: st.loss,
            mpjpe_mm: st.mpjpe_m * 1e3,
            mpjve_mm: st.mpjve_m * 1e3,
            lr: cfg.lr_at(t.step - 1),
            grad_norm: st.grad_norm,
            step_s: dt,
        })?;
        bar.set_position(t.step);
        bar.set_message(format!("loss {:.4} mpjpe {:.0} mm", st.loss, st.mpjpe_m * 1e3));
        if t.step % cfg.val_every == 0 || t.step == cfg.steps {
            let (m, probe) = t.validate()?;
            t.append_log(&LogLine::Val { step: t.step, val: m, probe: Some(probe) })?;
            let score = cfg.best_by.value(&m);
            if score < t.best_val_mm {
                t.best_val_mm = score;
                t.save_best()?;
            }
            bar.println(format!(
                "step {}: validation MPJPE abs {:.1} rel {:.1} PA {:.1} mm, shoulder/hip width {:.2}/{:.2}, PCK_abs {:.1} %; wrist probe {:.0} mm (others {:.0}); {:?} {:.1} (best {:.1})",
                t.step, m.mpjpe_abs_mm, m.mpjpe_rel_mm, m.pa_mpjpe_mm, m.shoulder_ratio, m.hip_ratio, m.pck_abs, probe.wrist_mm, probe.others_mm, cfg.best_by, score, t.best_val_mm
            ));
        }
        if t.step % cfg.checkpoint_every == 0 || t.step == end {
            t.save_checkpoint()?;
            plot_run(&t.dir)?;
        }
    }
    bar.finish_and_clear();
    Ok(RunSummary { step: t.step, seconds: started.elapsed().as_secs_f64() })
}

/// Draws `loss.png` of a run folder from its `log.jsonl`: the training MPJPE (smoothed) and the
/// validation MPJPE absolute, root-relative and Procrustes-aligned.
pub fn plot_run(dir: &Path) -> Result<()> {
    use potr3d_render::plot::{line_plot, Series};
    let text = std::fs::read_to_string(dir.join("log.jsonl")).unwrap_or_default();
    let (mut train, mut val, mut val_rel, mut val_pa) = (vec![], vec![], vec![], vec![]);
    let mut ema: Option<f64> = None;
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        let step = v["step"].as_f64().unwrap_or(0.0);
        if let Some(m) = v["val"]["mpjpe_abs_mm"].as_f64() {
            val.push((step, m));
            if let Some(r) = v["val"]["mpjpe_rel_mm"].as_f64() {
                val_rel.push((step, r));
            }
            if let Some(r) = v["val"]["pa_mpjpe_mm"].as_f64() {
                val_pa.push((step, r));
            }
        } else if let Some(m) = v["mpjpe_mm"].as_f64() {
            let e = ema.map_or(m, |e| 0.98 * e + 0.02 * m);
            ema = Some(e);
            train.push((step, e));
        }
    }
    let c = line_plot(
        "mpjpe (mm)",
        "step",
        &[
            Series { label: "train (ema)", colour: [0, 90, 200], points: &train },
            Series { label: "validation abs", colour: [220, 30, 30], points: &val },
            Series { label: "validation rel", colour: [20, 150, 60], points: &val_rel },
            Series { label: "validation PA", colour: [150, 60, 200], points: &val_pa },
        ],
        720,
        420,
    );
    let p = dir.join("loss.png");
    write_atomic(&p, &c.to_png()).map_err(|e| TrainError::File { path: p.display().to_string(), problem: format!("cannot write: {e}") })
}
