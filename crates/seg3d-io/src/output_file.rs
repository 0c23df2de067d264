//! Creating output files without silently replacing existing ones.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::{IoError, Result};

/// Opens `path` for writing. Without `overwrite`, an existing file is an
/// [`IoError::OutputExists`] error and is left untouched (the check and
/// the creation are one atomic `create_new`).
pub(crate) fn create(path: &Path, overwrite: bool) -> Result<BufWriter<File>> {
    let mut opts = OpenOptions::new();
    opts.write(true);
    if overwrite {
        opts.create(true).truncate(true);
    } else {
        opts.create_new(true);
    }
    match opts.open(path) {
        Ok(f) => Ok(BufWriter::with_capacity(1 << 20, f)),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            Err(IoError::OutputExists { path: path.to_path_buf() })
        }
        Err(source) => Err(IoError::Write { path: path.to_path_buf(), source }),
    }
}

/// Writes with `body` into a new file at `path`, then flushes.
pub fn write_output_with(
    path: &Path,
    overwrite: bool,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    let mut w = create(path, overwrite)?;
    body(&mut w).and_then(|_| w.flush()).map_err(|source| IoError::Write { path: path.to_path_buf(), source })
}

/// Writes `json` and a final newline into a new file at `path`.
pub(crate) fn write_json(path: &Path, json: &str, overwrite: bool) -> Result<()> {
    write_output_with(path, overwrite, |w| {
        w.write_all(json.as_bytes())?;
        w.write_all(b"\n")
    })
}

/// Writes `bytes` to `path` as every writer of this crate does: with
/// `overwrite = false` an existing file is a [`IoError::OutputExists`]
/// error and is left untouched (checked and created in one atomic step).
pub fn write_output_file(path: impl AsRef<Path>, bytes: &[u8], overwrite: bool) -> Result<()> {
    write_output_with(path.as_ref(), overwrite, |w| w.write_all(bytes))
}
