//! candle as the runtime's third engine: the lifter's own forward on the weights of a
//! `.safetensors`, behind `potr3d_core::engine::Engine`, so that `potr3d lift | eval | bench
//! --engine candle` runs through the same runtime path (metadata, checks, clips, stitching) as
//! tract and onnxruntime. The forward is the fused one (`FastCandleGraph`: the training path's
//! kernels, no dropout), which falls back to the reference ops where the kernels do not apply.

use crate::{FastCandleGraph, Lifter, LifterInputs};
use candle_core::Device;
use potr3d_core::batch::InputBatch;
use potr3d_core::engine::{Engine, EngineError, RunOutput};
use std::path::Path;

pub struct CandleEngine {
    lifter: Lifter,
    device: Device,
}

impl CandleEngine {
    /// An engine running `lifter` (already in memory, e.g. a test's random weights).
    pub fn new(lifter: Lifter) -> Self {
        CandleEngine { lifter, device: Device::Cpu }
    }

    /// The weights at `weights`, which must be those of the `.onnx` whose stored exporter config
    /// is `config` (the runtime's `ModelInfo::config`).
    pub fn load(weights: &Path, config: &serde_json::Value) -> Result<Self, EngineError> {
        let device = Device::Cpu;
        let cfg = crate::Config::from_json(&config.to_string())
            .map_err(|e| EngineError::Setup(format!("the model's stored config is not a lifter config: {e}")))?;
        let lifter = Lifter::load(weights, Some(&cfg), &device)
            .map_err(|e| EngineError::Setup(format!("the candle engine needs the model's weights: {e}")))?;
        Ok(CandleEngine { lifter, device })
    }
}

impl Engine for CandleEngine {
    fn name(&self) -> &'static str {
        "candle"
    }

    fn run(&self, batch: &InputBatch) -> Result<RunOutput, EngineError> {
        fn run<E: std::fmt::Display>(e: E) -> EngineError {
            EngineError::Run(format!("candle: {e}"))
        }
        let inputs = LifterInputs::from_batch(batch, &self.device).map_err(run)?;
        let mut g = FastCandleGraph::inference(&self.device);
        let out = self.lifter.forward(&mut g, &inputs).map_err(run)?;
        let flat = |t: &candle_core::Tensor| t.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(run);
        Ok(RunOutput { joints_cam: flat(&out.joints_cam)?, raw: flat(&out.raw)? })
    }
}
