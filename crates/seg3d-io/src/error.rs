//! The crate's error type.

use std::path::PathBuf;

use seg3d_core::{CoreError, TransformError};

/// Everything that can go wrong while reading or writing a file. Each message names the thing at fault and how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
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
    /// A depth file could not be decoded as depth.
    #[error("depth image {path}: {message}")]
    DepthFile {
        /// The file.
        path: PathBuf,
        /// What is wrong and what was expected.
        message: String,
    },
    /// An encoded image held in memory (not a file) could not be decoded.
    #[error("{what}: {message}")]
    Encoded {
        /// What it is (e.g. "input `image`").
        what: String,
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
    /// A value that its file format cannot hold (a timestamp out of range, too many instances
    /// for a 16-bit label image).
    #[error("{0}")]
    Unrepresentable(String),
    /// A value read or to be written is not what its type promises (a wrong-sized mask, NaN
    /// intrinsics, a malformed RLE).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// The report could not be serialised.
    #[error("cannot serialise the report: {0}")]
    Report(#[from] serde_json::Error),
}

/// Short alias used throughout the crate.
pub type Result<T, E = IoError> = std::result::Result<T, E>;
