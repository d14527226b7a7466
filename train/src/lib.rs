//! Training the potr3d lifter on augmented clips.
//!
//! - [`loss`]: MPJPE, MPJVE and the decoupled pose / root loss, as candle ops;
//! - [`step`]: batches from clips, AdamW with saveable state, one training step (reference or
//!   fused executor);
//! - [`config`]: the training config, the loss and best-model choices, the learning-rate schedule;
//! - [`trainer`]: a run folder (checkpoints, log, best model) and its resume;
//! - [`probe`]: the input-sensitivity probe logged at every validation;
//! - [`run`]: the loop `potr3d train` runs, with progress, validation and the loss plot;
//! - [`bench`]: timing the training step's paths side by side.

pub mod bench;
pub mod config;
pub mod loss;
pub mod probe;
pub mod run;
pub mod step;
pub mod trainer;

pub use config::{load_train_config, BestBy, LossKind, TrainConfig};
pub use probe::{sensitivity_probe, Probe};
pub use run::{plot_run, run, RunOptions, RunSummary};
pub use trainer::{evaluate_clips, recover_run_folder, LogLine, Trainer};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A training config that cannot be trained (the message names the field).
    #[error("invalid model config: {0}")]
    Config(String),
    #[error("{path}: {problem}")]
    File { path: String, problem: String },
    #[error(transparent)]
    Model(#[from] potr3d_model::ModelError),
    #[error(transparent)]
    Graph(#[from] potr3d_model::GraphError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

pub type Result<T> = std::result::Result<T, TrainError>;
