//! Many frames or images with one model load: the loop of `run` and `detect` over a set (the
//! next item read and detected while one is lifted and written), with the progress
//! bar, failed items reported and skipped, the one COCO results file of the set, and the exit
//! code.

use std::cell::RefCell;
use std::convert::Infallible;
use std::path::Path;
use std::time::Instant;

use crate::cli::exit_codes::{EXIT_OK, EXIT_SOME_FRAMES_FAILED};
use seg3d::{Error, Result, outputs};

use super::errors::describe;
use super::pipelined::{self, Overlap};
use super::progress::Progress;

/// The COCO results of a set, gathered by its steps, and where they go: `out/results.json` when
/// `wanted` (replacing it with `force`).
pub struct ResultsFile<'a> {
    /// The output folder.
    pub out: &'a Path,
    /// The results so far.
    pub results: &'a RefCell<Vec<seg3d_eval::CocoResult>>,
    /// Whether to write them.
    pub wanted: bool,
    /// Whether to replace an existing file.
    pub force: bool,
}

impl ResultsFile<'_> {
    /// Writes the results when wanted.
    fn write(&self) -> Result<()> {
        write_results(self.out, &self.results.borrow(), self.wanted, self.force)
    }
}

/// Runs each item `names[i]` (`what`: `frame`, `image`) in two stages, `front(i)` then
/// `back(i, its value)`, the front of the next item running during the back of this one when
/// `overlap` says so ([`pipelined::run`]), printing each item's message or its error (then
/// skipping it) above the progress bar in item order; then writes the `results` and the summary
/// of what was written into `results.out`. Success when no item failed, the first error when
/// all did, [`EXIT_SOME_FRAMES_FAILED`] otherwise: the messages, results and exit code are those
/// of `back(i, front(i))` run item after item.
pub fn for_each_staged<A: Send>(
    names: &[String],
    what: &str,
    overlap: Overlap,
    front: impl Fn(usize) -> A + Sync,
    mut back: impl FnMut(usize, A) -> Result<String>,
    results: ResultsFile<'_>,
) -> Result<u8> {
    let out = results.out;
    let n = names.len();
    let mut failed: Vec<(String, Error)> = Vec::new();
    let start = Instant::now();
    let mut progress = Progress::new(n);
    let Ok(()) = pipelined::run(n, overlap, front, |i, value| -> Result<(), Infallible> {
        let name = &names[i];
        match back(i, value) {
            Ok(m) => progress.message(&format!("{what} {name}: {m}")),
            Err(e) => {
                progress.message(&format!("{what} {name} FAILED, skipped: {}", describe(&e)));
                failed.push((name.clone(), e));
            }
        }
        progress.update(i + 1, start);
        Ok(())
    });
    progress.finish();
    results.write()?;
    let ok = n - failed.len();
    eprintln!(
        "{ok} of {n} {what}s written to {} ({:.2} {what}s/s)",
        out.display(),
        n as f64 / start.elapsed().as_secs_f64()
    );
    if failed.is_empty() {
        Ok(EXIT_OK)
    } else if ok == 0 {
        Err(failed.remove(0).1)
    } else {
        eprintln!(
            "seg3d: error: {} of {n} {what}s failed: {}",
            failed.len(),
            failed.iter().map(|f| f.0.as_str()).collect::<Vec<_>>().join(", ")
        );
        Ok(EXIT_SOME_FRAMES_FAILED)
    }
}

/// Runs the one item of a set of one: `step(0)`, then writes the `results`, then its message.
/// Its error is the command's.
pub fn one(step: impl FnOnce(usize) -> Result<String>, results: ResultsFile<'_>) -> Result<u8> {
    let message = step(0)?;
    results.write()?;
    eprintln!("{message}");
    Ok(EXIT_OK)
}

/// Writes the set's COCO results to `out/results.json` when `wanted` (replacing it with
/// `force`).
pub fn write_results(out: &Path, results: &[seg3d_eval::CocoResult], wanted: bool, force: bool) -> Result<()> {
    if wanted {
        let path = out.join("results.json");
        outputs::write_coco_results(&path, results, force)?;
        eprintln!("wrote {} COCO results to {}", results.len(), path.display());
    }
    Ok(())
}
