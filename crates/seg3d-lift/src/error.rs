//! The crate's error type.

use seg3d_core::CoreError;

/// What can go wrong while lifting a frame: an option out of range, or inputs that do not fit
/// together. Each message names the thing at fault and how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    /// A [`LiftConfig`](crate::LiftConfig) or argument value is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// An input is not what its type promises, or two inputs do not cover the same pixels.
    #[error(transparent)]
    Core(#[from] CoreError),
}

/// Short alias used throughout the crate.
pub type Result<T, E = LiftError> = std::result::Result<T, E>;
