//! The map's errors.

use thiserror::Error;

/// What went wrong building or feeding an object map.
#[derive(Debug, Error)]
pub enum MapError {
    /// A configuration value is out of range: `field` names it.
    #[error("map option {field} = {value} is invalid: {requirement}")]
    InvalidConfig {
        /// The field's path in [`MapConfig`](crate::MapConfig).
        field: &'static str,
        /// The value given, as text.
        value: String,
        /// What it must be.
        requirement: &'static str,
    },
    /// One frame's inputs disagree with each other (sizes, counts).
    #[error("frame {frame}: {message}")]
    Frame {
        /// The frame's index in the sequence.
        frame: usize,
        /// What disagrees and how to fix it.
        message: String,
    },
}

/// The map's result type.
pub type Result<T, E = MapError> = std::result::Result<T, E>;
