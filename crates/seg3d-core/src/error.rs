//! The errors of the vocabulary's constructors: a value that does not describe what its type
//! promises (a buffer of the wrong length, unusable intrinsics, mismatched sizes).

pub use crate::rle_error::RleError;
pub use crate::transform_error::TransformError;

/// A value that cannot be what its type promises. Each message names the value and the fix.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// Camera intrinsics are unusable (non-positive focal length, zero size, NaN ...).
    #[error("invalid camera intrinsics: {0}")]
    InvalidCamera(String),
    /// An in-memory buffer has the wrong length or invalid values.
    #[error("invalid buffer: {0}")]
    InvalidBuffer(String),
    /// A number that is out of its range (a depth scale that is not positive).
    #[error("invalid value: {0}")]
    InvalidValue(String),
    /// Two values that must cover the same pixels do not.
    #[error(
        "{what} is {}x{} but {reference} is {}x{}; {hint}",
        found.0, found.1, expected.0, expected.1
    )]
    SizeMismatch {
        /// The value with the unexpected size.
        what: String,
        /// Its size, width x height.
        found: (u32, u32),
        /// The value it was compared with.
        reference: String,
        /// The size it should have had.
        expected: (u32, u32),
        /// How to fix it.
        hint: String,
    },
    /// A mask's RLE is malformed.
    #[error(transparent)]
    Rle(#[from] RleError),
    /// A pose is not a rigid transform.
    #[error(transparent)]
    Transform(#[from] TransformError),
}

/// Short alias used throughout the crate.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;
