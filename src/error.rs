//! The typed errors of the pipeline and the exit codes the command maps them to.

use std::path::PathBuf;

use seg3d_lift::LiftError;
use seg3d_model::ModelError;
use seg3d_synth::SynthError;

/// Exit code: success.
pub const EXIT_OK: i32 = 0;
/// Exit code: any other failure (writing outputs, device errors while running).
pub const EXIT_OTHER: i32 = 1;
/// Exit code: bad usage or input (missing or corrupt file, wrong sizes, bad option values,
/// unreadable weights). Also what the argument parser uses.
pub const EXIT_INPUT: i32 = 2;
/// Exit code: the output folder or a file in it exists (pass `--force`).
pub const EXIT_OUTPUT_EXISTS: i32 = 3;
/// Exit code: the requested backend cannot start on this machine.
pub const EXIT_BACKEND: i32 = 4;
/// Exit code: a sequence ran but some of its frames failed (the others were written).
pub const EXIT_SOME_FRAMES_FAILED: i32 = 5;

/// Everything that can go wrong in seg3d; each message names the thing at fault and the fix.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A bad option value or combination.
    #[error("{0}")]
    Usage(String),
    /// An input file that is missing, unreadable or inconsistent with the others.
    #[error("{0}")]
    Input(String),
    /// The output folder exists.
    #[error("output folder {0} already exists; pass --force to write into it, or choose another --out")]
    OutputExists(PathBuf),
    /// The backend could not start.
    #[error("{0}")]
    Backend(String),
    /// The model failed to load or run.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Reading inputs, lifting or writing clouds failed.
    #[error(transparent)]
    Lift(#[from] LiftError),
    /// Generating or writing a synthetic scene failed.
    #[error(transparent)]
    Synth(#[from] SynthError),
    /// Writing an output failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// The process exit code for this error (see the `EXIT_*` constants).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Usage(_) | Error::Input(_) => EXIT_INPUT,
            Error::OutputExists(_) => EXIT_OUTPUT_EXISTS,
            Error::Backend(_) => EXIT_BACKEND,
            Error::Model(ModelError::Device(_)) => EXIT_OTHER,
            Error::Model(_) => EXIT_INPUT,
            Error::Lift(LiftError::OutputExists { .. }) => EXIT_OUTPUT_EXISTS,
            Error::Lift(LiftError::Write { .. }) => EXIT_OTHER,
            Error::Lift(LiftError::Report(_)) => EXIT_OTHER,
            Error::Lift(_) => EXIT_INPUT,
            Error::Synth(SynthError::InvalidConfig(_) | SynthError::Layout(_)) => EXIT_INPUT,
            Error::Synth(SynthError::OutputExists { .. }) => EXIT_OUTPUT_EXISTS,
            Error::Synth(_) => EXIT_OTHER,
            Error::Write { .. } => EXIT_OTHER,
        }
    }
}
