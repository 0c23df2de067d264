//! The exit codes of the `seg3d` command, and the one each library error maps to.

use seg3d::Error;
use seg3d_io::IoError;
use seg3d_model::ModelError;
use seg3d_synth::SynthError;
use seg3d_viewer::ViewerError;

/// Exit code: success.
pub const EXIT_OK: u8 = 0;
/// Exit code: any other failure (writing outputs, device errors while running).
pub const EXIT_OTHER: u8 = 1;
/// Exit code: bad usage or input (missing or corrupt file, wrong sizes, bad option values,
/// unreadable weights). Also what the argument parser uses.
pub const EXIT_INPUT: u8 = 2;
/// Exit code: the output folder or a file in it exists and replacing it was not asked for.
pub const EXIT_OUTPUT_EXISTS: u8 = 3;
/// Exit code: the requested backend cannot start on this machine.
pub const EXIT_BACKEND: u8 = 4;
/// Exit code: a sequence ran but some of its frames failed (the others were written).
pub const EXIT_SOME_FRAMES_FAILED: u8 = 5;
/// Exit code of `seg3d merge`: the sharded run is incomplete (units missing, or failed in a
/// way a retry may fix); resubmitting it with `--resume` does the rest.
pub const EXIT_INCOMPLETE: u8 = 6;

/// The process exit code for `e`.
pub fn exit_code(e: &Error) -> u8 {
    match e {
        Error::InvalidOption(_) | Error::Input(_) => EXIT_INPUT,
        Error::OutputExists(_) | Error::FileExists(_) => EXIT_OUTPUT_EXISTS,
        Error::Backend(_) => EXIT_BACKEND,
        Error::Model(ModelError::Device(_)) => EXIT_OTHER,
        Error::Model(_) => EXIT_INPUT,
        Error::Core(_) | Error::Lift(_) | Error::Map(_) => EXIT_INPUT,
        Error::Io(io) | Error::Viewer(ViewerError::Io(io)) => io_exit_code(io),
        Error::Viewer(_) => EXIT_INPUT,
        Error::Synth(
            SynthError::InvalidConfig(_)
            | SynthError::InvalidField { .. }
            | SynthError::Format { .. }
            | SynthError::Layout(_),
        ) => EXIT_INPUT,
        Error::Synth(SynthError::OutputExists { .. } | SynthError::StaleFile { .. }) => EXIT_OUTPUT_EXISTS,
        Error::Synth(_) => EXIT_OTHER,
        Error::Write { .. } => EXIT_OTHER,
    }
}

fn io_exit_code(e: &IoError) -> u8 {
    match e {
        IoError::OutputExists { .. } => EXIT_OUTPUT_EXISTS,
        IoError::Write { .. } | IoError::Report(_) => EXIT_OTHER,
        _ => EXIT_INPUT,
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    #[test]
    fn each_kind_of_error_has_its_code() {
        assert_eq!(exit_code(&Error::invalid_option("x")), EXIT_INPUT);
        assert_eq!(exit_code(&Error::input("x")), EXIT_INPUT);
        assert_eq!(exit_code(&Error::backend("x")), EXIT_BACKEND);
        assert_eq!(exit_code(&Error::OutputExists(PathBuf::from("o"))), EXIT_OUTPUT_EXISTS);
        let exists = IoError::OutputExists { path: PathBuf::from("o/a.ply") };
        assert_eq!(exit_code(&Error::Io(exists)), EXIT_OUTPUT_EXISTS);
        let exists = IoError::OutputExists { path: PathBuf::from("o/viewer.html") };
        assert_eq!(exit_code(&Error::Viewer(ViewerError::Io(exists))), EXIT_OUTPUT_EXISTS);
        let write = IoError::Write { path: PathBuf::from("o/a.ply"), source: std::io::Error::other("disk full") };
        assert_eq!(exit_code(&Error::Io(write)), EXIT_OTHER);
        let read = IoError::Read { path: PathBuf::from("c.json"), source: std::io::Error::other("gone") };
        assert_eq!(exit_code(&Error::Io(read)), EXIT_INPUT);
    }
}
