//! Timing the training step: the paths `potr3d bench train` compares on the same batches, each
//! one lever further than the last, and candle's matmul peak to read them against.

use crate::step::{train_step_with, AdamW, StepOptions, TrainBatch, TrainableLifter};
use crate::{Result, TrainError};
use potr3d_model::{Config, Lifter};

/// The CPU's model name as `lscpu` shows it (from /proc/cpuinfo): every speed figure is printed
/// beside it, since the machine varies between sessions.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// The median (the upper one of an even count); `v` is sorted in place.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One training path's medians over the timed steps.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct StepTimes {
    pub forward: f64,
    pub backward: f64,
    pub update: f64,
    pub step: f64,
}

/// The training paths the bench compares, each one lever further than the last.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainPath {
    /// `CandleGraph`: the reference composition of candle ops.
    Naive,
    /// `FastCandleGraph` with whole-block fusion off: LayerNorm, GELU, attention and linear
    /// layers as fused ops, the blocks composed of them.
    FusedOps,
    /// `FastCandleGraph` as the trainer uses it: each transformer block one fused op.
    FusedBlocks,
}

impl TrainPath {
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "naive" => TrainPath::Naive,
            "fused-ops" => TrainPath::FusedOps,
            "fused-blocks" => TrainPath::FusedBlocks,
            other => return Err(TrainError::Config(format!("--only: unknown path {other:?} (naive, fused-ops, fused-blocks)"))),
        })
    }
}

/// Times one training step per batch of `path` (the first one a warm-up, not counted) and
/// returns the medians.
pub fn time_path(cfg: &Config, batches: &[TrainBatch], path: TrainPath, seed: u64) -> Result<StepTimes> {
    let dev = candle_core::Device::Cpu;
    let model = TrainableLifter::new(&Lifter::random(cfg, seed, &dev)?, &dev)?;
    let mut opt = AdamW::new(model.vars.clone(), Default::default())?;
    let o = StepOptions::default();
    let (mut fwd, mut bwd, mut upd, mut total) = (vec![], vec![], vec![], vec![]);
    for (s, b) in batches.iter().enumerate() {
        let rng = potr3d_core::rng::Rng::stream(seed, s as u64);
        let t0 = std::time::Instant::now();
        let st = match path {
            TrainPath::Naive => train_step_with(&model, &mut opt, b, &mut potr3d_model::CandleGraph::training(&dev, rng), o)?,
            TrainPath::FusedOps => {
                train_step_with(&model, &mut opt, b, &mut potr3d_model::fast_graph_training(&dev, rng).with_fused_blocks(false), o)?
            }
            TrainPath::FusedBlocks => train_step_with(&model, &mut opt, b, &mut potr3d_model::fast_graph_training(&dev, rng), o)?,
        };
        let dt = t0.elapsed().as_secs_f64();
        if s > 0 {
            fwd.push(st.forward_s);
            bwd.push(st.backward_s);
            upd.push(st.update_s);
            total.push(dt);
        }
    }
    Ok(StepTimes { forward: median(&mut fwd), backward: median(&mut bwd), update: median(&mut upd), step: median(&mut total) })
}

/// GFLOP/s of a 1024^3 f32 matmul through candle (the gemm crate), median of 10.
pub fn candle_matmul_peak() -> Result<f64> {
    let n = 1024;
    let a = candle_core::Tensor::randn(0f32, 1.0, (n, n), &candle_core::Device::Cpu)?;
    a.matmul(&a)?;
    let mut t = vec![];
    for _ in 0..10 {
        let t0 = std::time::Instant::now();
        std::hint::black_box(a.matmul(&a)?);
        t.push(t0.elapsed().as_secs_f64());
    }
    Ok(2.0 * (n * n * n) as f64 / median(&mut t) * 1e-9)
}
