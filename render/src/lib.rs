//! Every picture potr3d draws, in one place: a small RGB [`canvas`] with a PNG encoder, line and
//! bar [`plot`]s (loss curves, benchmark bars), renders of a [`lift`] (2D input beside front,
//! side and top views of the 3D skeletons, as a GIF or PNGs), previews of augmented training
//! [`clips`], and a self-contained HTML [`viewer`] of lifted poses.

pub mod canvas;
pub mod clips;
pub mod font;
pub mod lift;
pub mod plot;
pub mod viewer;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("render: {0}")]
    Mismatch(String),
    #[error("gif encoder: {0}")]
    Gif(String),
    #[error("{path}: {what}: {problem}")]
    File { path: String, what: &'static str, problem: String },
}

impl RenderError {
    fn file(path: &std::path::Path, what: &'static str, e: impl std::fmt::Display) -> Self {
        RenderError::File { path: path.display().to_string(), what, problem: e.to_string() }
    }
}

pub type Result<T> = std::result::Result<T, RenderError>;
