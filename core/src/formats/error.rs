//! The one error of every reader: the file, the place in it and the problem, in words.

/// A refused input. Displays as `{source_name}: {place}: {problem}`, the form every potr3d
/// message about a file takes.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {place}: {problem}")]
pub struct FormatError {
    pub source_name: String,
    pub place: String,
    pub problem: String,
}

/// Shorthand for building a [`FormatError`].
pub(crate) fn err(source_name: &str, place: impl Into<String>, problem: impl Into<String>) -> FormatError {
    FormatError { source_name: source_name.to_string(), place: place.into(), problem: problem.into() }
}
