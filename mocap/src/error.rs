//! The one error type of the crate.
//!
//! Every variant names the file it came from, and parse errors also name the 1-based line, so a
//! message such as `dataset-1_walk_normal_001.bvh:140: expected 126 channel values, found 125`
//! is enough to open the file at the right place.

/// Anything that can go wrong between a path on disk and a body15 [`crate::Motion`].
#[derive(Debug, thiserror::Error)]
pub enum MocapError {
    /// The file could not be read (missing, unreadable, a directory, ...).
    #[error("{file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// The text is not a well-formed BVH file; `line` is 1-based.
    #[error("{file}:{line}: {message}")]
    Parse { file: String, line: usize, message: String },
    /// The file is well formed but larger than this reader accepts (checked before allocating).
    #[error("{file}: too large: {message}")]
    TooLarge { file: String, message: String },
    /// The skeleton is not one of the known rigs, or lacks a joint the chosen rig needs.
    #[error("{file}: {message}")]
    Rig { file: String, message: String },
    /// Nothing is left to return (no frames, or only the T-pose frame that is dropped).
    #[error("{file}: {message}")]
    Empty { file: String, message: String },
    /// A caller-side argument is out of range (for example a target frame rate of 0).
    #[error("{file}: invalid argument: {message}")]
    InvalidArgument { file: String, message: String },
}

impl MocapError {
    pub(crate) fn parse(file: &str, line: usize, message: impl Into<String>) -> Self {
        MocapError::Parse { file: file.to_string(), line, message: message.into() }
    }

    /// The 1-based line of a parse error, `None` for the other kinds (handy in tests and tools).
    pub fn line(&self) -> Option<usize> {
        match self {
            MocapError::Parse { line, .. } => Some(*line),
            _ => None,
        }
    }
}
