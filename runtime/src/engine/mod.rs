//! The engines the runtime itself can run a `.onnx` with. Each implements
//! `potr3d_core::engine::Engine`; [`crate::Model`] holds one and does everything around it
//! (metadata, input and output checks, clips, stitching), so every engine gives the same
//! outputs through the same path. candle, from the same weights, is a third engine, in
//! `potr3d-model` (this crate never links candle): see [`crate::Model::with_engine`].

pub mod ort;
pub mod tract;

pub use self::ort::OrtEngine;
pub use self::tract::TractEngine;

/// Which of the runtime's engines runs the model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum EngineKind {
    /// tract: pure Rust, any CPU, nothing to install (the default).
    #[default]
    Tract,
    /// onnxruntime, loaded at run time (`ORT_DYLIB_PATH` or the README's `.venv`).
    Ort,
}

/// How a model is loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadOptions {
    pub engine: EngineKind,
    /// The most runs that may be in flight at once (the lift's clip workers); each run uses
    /// one thread.
    pub threads: usize,
    /// tract only: replace each transformer block by one fused node ([`crate::fused`]). The
    /// default is on unless `POTR3D_TRACT_FUSION=0`, and only where the kernels run (AVX2 +
    /// FMA); elsewhere the plain graph runs.
    pub fuse_blocks: bool,
    /// A deliberately wrong fusion (tests' negative controls).
    #[cfg(feature = "fault-injection")]
    pub fault: crate::fused::Fault,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            engine: EngineKind::Tract,
            threads: 1,
            fuse_blocks: crate::fused::enabled_by_default(),
            #[cfg(feature = "fault-injection")]
            fault: crate::fused::Fault::None,
        }
    }
}
