//! `seg3d merge`: the manifests of a sharded run's shards merged into one, against the plan
//! and the unit folders on disk: what is done, what failed (retryable or bad input) and what
//! is missing, and the exit code a pipeline can act on: 0 all done, 6 incomplete (missing
//! units or retryable failures: resubmit with --resume), 2 some unit has bad input.

use std::path::PathBuf;

use clap::Args;
use seg3d::Result;
use seg3d::manifest::{self, UnitStatus};

use super::exit_codes::{EXIT_INCOMPLETE, EXIT_INPUT, EXIT_OK};

#[derive(Args)]
pub struct MergeArgs {
    /// The --out of the sharded run (its manifest/ folder holds the plan and the shards' files).
    #[arg(value_name = "OUT")]
    out: PathBuf,
    /// How many missing or failed units to name (0: all).
    #[arg(long, value_name = "N", default_value_t = 20)]
    list: usize,
}

pub fn merge(a: MergeArgs) -> Result<u8> {
    let merge = manifest::merge(&a.out)?;
    let path = manifest::write_merge(&a.out, &merge)?;
    let n = merge.units.len();
    let done: Vec<_> = merge.with(UnitStatus::Done).collect();
    let failed: Vec<_> = merge.with(UnitStatus::Failed).collect();
    let missing: Vec<_> = merge.with(UnitStatus::Missing).collect();
    let frames: usize = done.iter().map(|r| r.frames).sum();
    let objects: usize = done.iter().map(|r| r.objects).sum();
    let seconds: f64 = done.iter().map(|r| r.seconds).sum();
    let rewritten = merge.units.iter().filter(|u| u.writes > 1).count();
    println!(
        "{} of {n} units done ({frames} frames, {objects} objects, {seconds:.1} s of work), {} failed, {} missing",
        done.len(),
        failed.len(),
        missing.len()
    );
    if rewritten > 0 {
        println!("{rewritten} units were written more than once (--force); their folders hold the last write");
    }
    let shown = if a.list == 0 { usize::MAX } else { a.list };
    for r in failed.iter().take(shown) {
        let kind = if r.retryable == Some(false) { "bad input" } else { "retryable" };
        println!(
            "failed ({kind}, shard {} of {}): {}: {}",
            r.shard,
            r.shard_count,
            r.unit,
            r.error.as_deref().unwrap_or("")
        );
    }
    for r in missing.iter().take(shown) {
        println!("missing: {}", r.unit);
    }
    if failed.len() > shown || missing.len() > shown {
        println!("... and more (--list 0 names all); every unit is in {}", path.display());
    }
    eprintln!("wrote {}", path.display());
    if merge.complete() {
        Ok(EXIT_OK)
    } else {
        let bad = failed.iter().filter(|r| r.retryable == Some(false)).count();
        if bad > 0 {
            eprintln!("seg3d: error: {bad} units have bad input; fix them, then resubmit with --resume");
            Ok(EXIT_INPUT)
        } else {
            eprintln!("seg3d: error: the run is incomplete; resubmit it with --resume (done units are skipped)");
            Ok(EXIT_INCOMPLETE)
        }
    }
}
