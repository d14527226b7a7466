//! What every inference engine does: one batch of the ONNX contract's inputs in, its two outputs
//! out. tract and onnxruntime (in `potr3d-runtime`) run the `.onnx`; candle (in `potr3d-model`)
//! runs the same weights from their `.safetensors`. Everything around the engine (reading the
//! model's metadata, checking inputs and output shapes, clips, stitching, streaming) is the
//! runtime's and the same for all of them.

use crate::batch::InputBatch;

/// The outputs of one run, each [B, T, N, K, 3] row-major (the batch's shape).
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutput {
    /// Every joint in metres, in camera space (x right, y down, z forward): graph output
    /// `joints_cam`.
    pub joints_cam: Vec<f32>,
    /// The head's output (root: screen x, screen y, depth / (2 fx / width); others: metric
    /// offset from the root): graph output `raw`.
    pub raw: Vec<f32>,
}

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The engine cannot be set up (its library is missing, it refuses the model).
    #[error("{0}")]
    Setup(String),
    /// A run failed.
    #[error("{0}")]
    Run(String),
}

/// An inference engine for one loaded model. `run` may be called from several threads at once
/// (the runtime lifts independent clips in parallel).
pub trait Engine: Send + Sync {
    /// A short name for messages and benchmark rows: "tract", "ort", "candle".
    fn name(&self) -> &'static str;

    /// Runs one batch. The caller has checked the batch against the model (joints, frames,
    /// persons) and checks the output lengths.
    fn run(&self, batch: &InputBatch) -> Result<RunOutput, EngineError>;
}

/// A shared engine is an engine: one loaded engine can serve a model and be read elsewhere
/// (the lift bench records the clips a lift ran through it).
impl<E: Engine + ?Sized> Engine for std::sync::Arc<E> {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn run(&self, batch: &InputBatch) -> Result<RunOutput, EngineError> {
        (**self).run(batch)
    }
}
