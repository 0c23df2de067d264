//! The crate's error type.

use seg3d_io::IoError;

/// What can go wrong while writing a viewer page. Each message names the thing at fault and the
/// fix.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// A [`ViewerOptions`](crate::ViewerOptions) or [`ViewPoint`](crate::ViewPoint) value is out of
    /// range.
    #[error("invalid configuration: {0}")]
    InvalidOptions(String),
    /// The scene holds what the page cannot draw (a non-finite point or box).
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// The page's data could not be serialised.
    #[error("cannot serialise the viewer's data: {0}")]
    Json(#[from] serde_json::Error),
    /// Writing the page failed.
    #[error(transparent)]
    Io(#[from] IoError),
}

/// Short alias used throughout the crate.
pub type Result<T, E = ViewerError> = std::result::Result<T, E>;
