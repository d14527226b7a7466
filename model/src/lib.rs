//! The POTR-3D lifter in candle.
//!
//! The forward pass is written once, in [`lifter`], against the [`graph::Graph`] trait. The
//! candle executor in [`candle_graph`] runs it (inference and training); the exporter crate
//! implements the same trait by emitting ONNX nodes. Executed and exported models therefore
//! cannot drift apart.

pub mod candle_graph;
pub mod config;
pub mod engine;
mod fast_graph;
pub mod graph;
pub mod init;
pub mod lifter;

pub use candle_graph::CandleGraph;
pub use config::Config;
pub use fast_graph::FastCandleGraph;
pub use graph::{Dim, Graph, GraphError};
pub use lifter::{Lifter, LifterInputs, LifterOutputs};

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("invalid model config: {0}")]
    Config(String),
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {problem}")]
    File { path: String, problem: String },
}

pub type Result<T> = std::result::Result<T, ModelError>;

/// The executor the trainer uses when `fused` is set: the reference executor with each
/// transformer block as one fused op of `potr3d_kernels` (and fused layers elsewhere) swapped in.
pub fn fast_graph_training(device: &candle_core::Device, rng: potr3d_core::rng::Rng) -> FastCandleGraph {
    FastCandleGraph::training(device, rng)
}
