//! Evaluating a lifter: the paper's metrics (`potr3d_core::metrics`) on three protocols
//! ([`protocols`]), each read against simple [`baselines`] fitted on the training split.

pub mod baselines;
pub mod protocols;

pub use protocols::{evaluate, markdown, EvalLens, EvalModel, EvalOptions, EvalReport, Protocol};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Invalid(String),
    /// `context: problem`, as a chain of causes reads.
    #[error("{context}: {problem}")]
    Context { context: String, problem: String },
    #[error(transparent)]
    Dataset(#[from] potr3d_augment::dataset::DatasetError),
    #[error(transparent)]
    Augment(#[from] potr3d_augment::AugmentError),
    #[error(transparent)]
    Runtime(#[from] potr3d_runtime::RuntimeError),
    #[error(transparent)]
    Model(#[from] potr3d_model::ModelError),
}

impl EvalError {
    pub(crate) fn context(context: impl Into<String>, e: impl std::fmt::Display) -> Self {
        EvalError::Context { context: context.into(), problem: e.to_string() }
    }
}

pub type Result<T> = std::result::Result<T, EvalError>;
