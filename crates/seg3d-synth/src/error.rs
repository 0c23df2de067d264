//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while generating or writing a scene.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A configuration value is out of range.
    #[error("invalid synth configuration: {0}")]
    InvalidConfig(String),
    /// A configuration field is out of range; `field` is its path (`pose_error.noise_m`).
    #[error("invalid synth configuration: `{field}` = {value} must {requirement}")]
    InvalidField {
        /// The field's path in the configuration.
        field: &'static str,
        /// The value given.
        value: String,
        /// What it must satisfy.
        requirement: &'static str,
    },
    /// A ground-truth document is not of the format this reader knows.
    #[error("ground truth of format {found:?}, but this reader takes {expected:?}; regenerate it with this version")]
    Format {
        /// The document's `format` string.
        found: String,
        /// The format read.
        expected: &'static str,
    },
    /// No layout with enough visible objects was found.
    #[error("scene layout: {0}")]
    Layout(String),
    /// An output file exists and overwriting was not asked for.
    #[error("{path} already exists; pass --force (overwrite = true) to replace it, or choose another folder")]
    OutputExists {
        /// The file that was left untouched.
        path: PathBuf,
    },
    /// A file left from an earlier, different output would sit beside the new files and
    /// contradict them (a frame beyond the new sequence's last, true poses of a sequence
    /// without pose error).
    #[error(
        "{path} is left from an earlier output and would not match the new files; remove it or choose another folder"
    )]
    StaleFile {
        /// The file that was left untouched.
        path: PathBuf,
    },
    /// A file or folder could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An image could not be encoded.
    #[error("cannot encode {path}: {message}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// A JSON document could not be serialised.
    #[error("cannot serialise JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Short alias used throughout the crate.
pub type Result<T, E = SynthError> = std::result::Result<T, E>;
