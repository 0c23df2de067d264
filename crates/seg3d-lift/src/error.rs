//! The crate's error type.

use std::path::PathBuf;

use crate::rle_error::RleError;
use crate::transform_error::TransformError;

/// Everything that can go wrong while reading inputs, lifting a frame or
/// writing outputs. Each message names the thing at fault and how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A file could not be created or written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The output file exists and the caller did not ask to replace it.
    #[error("{path} already exists; pass overwrite = true to replace it, or choose another path")]
    OutputExists {
        /// The file that was left untouched.
        path: PathBuf,
    },
    /// A camera file could not be parsed (missing field, wrong layout, unsupported model).
    #[error("camera file {path}: {message}")]
    CameraFile {
        /// The file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// Camera intrinsics are unusable (non-positive focal length, zero size, NaN ...).
    #[error("invalid camera intrinsics: {0}")]
    InvalidCamera(String),
    /// A depth file could not be decoded as depth.
    #[error("depth image {path}: {message}")]
    DepthFile {
        /// The file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A colour or mask image could not be decoded.
    #[error("image {path}: {message}")]
    ImageFile {
        /// The file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// Two inputs that must cover the same pixels do not.
    #[error(
        "{what} is {}x{} but {reference} is {}x{}; {hint}",
        found.0, found.1, expected.0, expected.1
    )]
    SizeMismatch {
        /// The input with the unexpected size.
        what: String,
        /// Its size, width x height.
        found: (u32, u32),
        /// The input it was compared with.
        reference: String,
        /// The size it should have had.
        expected: (u32, u32),
        /// How to fix it.
        hint: String,
    },
    /// An in-memory buffer has the wrong length or invalid values.
    #[error("invalid buffer: {0}")]
    InvalidBuffer(String),
    /// A [`LiftConfig`](crate::LiftConfig) or argument value is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// A pose file (TUM `groundtruth.txt`, Open3D `trajectory.log`,
    /// extrinsics JSON) is not in its format.
    #[error("pose file {path}, {location}: {message}")]
    PoseFile {
        /// The file.
        path: PathBuf,
        /// Where in it (`line 12`, `field "matrix"`).
        location: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A pose in a file is not a rigid transform (a malformed quaternion, a
    /// non-rigid matrix).
    #[error("pose file {path}, {location}: {source}")]
    InvalidPose {
        /// The file.
        path: PathBuf,
        /// Where in it.
        location: String,
        /// Why it is not rigid.
        #[source]
        source: TransformError,
    },
    /// No pose of a timestamped trajectory lies within the tolerance of a
    /// frame's timestamp.
    #[error(
        "no pose in {path} within {tolerance_s} s of the frame at timestamp {timestamp:.6}: the nearest \
         is at {nearest:.6} (line {nearest_line}, {difference:.6} s away); use the poses recorded with \
         these frames, or raise max_time_difference_s"
    )]
    NoPoseNear {
        /// The pose file.
        path: PathBuf,
        /// The frame's timestamp, seconds.
        timestamp: f64,
        /// The nearest pose's timestamp.
        nearest: f64,
        /// Its line in the file.
        nearest_line: usize,
        /// `|nearest - timestamp|`, seconds.
        difference: f64,
        /// The tolerance, seconds.
        tolerance_s: f64,
    },
    /// A frame that a pose file cannot give a pose for (an index past the
    /// end of a `trajectory.log`, a frame without a timestamp for a TUM file).
    #[error("{path}: {message}")]
    NoPoseForFrame {
        /// The pose file.
        path: PathBuf,
        /// Which frame and what would fix it.
        message: String,
    },
    /// A mask's RLE is malformed.
    #[error(transparent)]
    Rle(#[from] RleError),
    /// The report could not be serialised.
    #[error("cannot serialise the report: {0}")]
    Report(#[from] serde_json::Error),
}

/// Short alias used throughout the crate.
pub type Result<T, E = LiftError> = std::result::Result<T, E>;
