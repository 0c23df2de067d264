//! The crate's error type.

use seg3d_core::CoreError;

/// What can go wrong while lifting a frame: an option out of range, or inputs that do not fit
/// together. Each message names the thing at fault and how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    /// A [`LiftConfig`](crate::LiftConfig) value is out of range: `field` is its path in the
    /// config (`depth_range`, `filter.k`, `size.ring_px`), by which a front end names its own
    /// option for it.
    #[error("invalid configuration: {field} = {value} must {requirement}")]
    InvalidConfig {
        /// The field's path in [`LiftConfig`](crate::LiftConfig), as its JSON names it.
        field: &'static str,
        /// The value given.
        value: String,
        /// What it must be or satisfy.
        requirement: String,
    },
    /// An input is not what its type promises, or two inputs do not cover the same pixels.
    #[error(transparent)]
    Core(#[from] CoreError),
}

/// Short alias used throughout the crate.
pub type Result<T, E = LiftError> = std::result::Result<T, E>;
