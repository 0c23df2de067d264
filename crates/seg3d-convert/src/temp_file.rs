//! A file written next to its destination and renamed into place, so that a failed write
//! leaves nothing behind (the conversion's and the sealing's output).

use std::fs;
use std::path::{Path, PathBuf};

/// A file being written next to its destination, removed unless `keep` is set (after the
/// rename that puts it in place).
pub(crate) struct TempFile {
    pub(crate) path: PathBuf,
    pub(crate) keep: bool,
}

impl TempFile {
    /// A temporary name in `output`'s folder (so that the final rename stays on one file system).
    pub(crate) fn next_to(output: &Path) -> TempFile {
        let name = output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        TempFile { path: output.with_file_name(format!(".{name}.{}.partial", std::process::id())), keep: false }
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.keep {
            let _ = fs::remove_file(&self.path);
        }
    }
}
