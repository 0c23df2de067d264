//! The flags of a sharded, resumable run, and the shard a process is: from `--shard-index` and
//! `--shard-count`, else from a Slurm job array's `SLURM_ARRAY_TASK_ID` (with
//! `SLURM_ARRAY_TASK_COUNT`, or `SLURM_ARRAY_TASK_MIN` and `_MAX`), else from a Kubernetes
//! Indexed Job's `JOB_COMPLETION_INDEX` (the count given by `--shard-count`, which Kubernetes
//! does not pass to the pod).

use std::path::{Path, PathBuf};

use clap::Args;
use seg3d::error::OptionField;
use seg3d::manifest::{UnitRecord, UnitStatus, Versions};
use seg3d::sharding::Shard;
use seg3d::{Error, Result, message};

#[derive(Args, Clone, Debug, Default)]
pub struct ShardFlags {
    /// This process's shard, from 0 (default: a Slurm array task's or a Kubernetes Indexed
    /// Job's index). Shard I of N does the I-th of N equal contiguous blocks of the sorted
    /// units (frames).
    #[arg(long, value_name = "I", requires = "shard_count")]
    pub shard_index: Option<usize>,
    /// How many shards the run is split into (default: the Slurm array's task count). Given
    /// inside a Slurm array, the task id itself is the shard index, so a resubmission of some
    /// ids (`sbatch --array=3,7`) redoes exactly those shards.
    #[arg(long, value_name = "N")]
    pub shard_count: Option<usize>,
    /// Skip the units already done with the same input, model and options (their done
    /// markers), redo partial ones; refuse units made with other ones (see --force).
    #[arg(long)]
    pub resume: bool,
}

impl ShardFlags {
    /// The shard these flags and the environment (`var` looks a variable up) give; `None`
    /// when neither names one.
    pub fn shard(&self, var: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        if let (Some(index), Some(count)) = (self.shard_index, self.shard_count) {
            return Shard::new(index, count).map(Some);
        }
        if let Some(id) = var("SLURM_ARRAY_TASK_ID") {
            let id = env_number("SLURM_ARRAY_TASK_ID", &id)?;
            if let Some(count) = self.shard_count {
                return in_range(Shard::new(id, count), "SLURM_ARRAY_TASK_ID").map(Some);
            }
            let num = |name: &str| var(name).map(|v| env_number(name, &v)).transpose();
            let (min, max, count) =
                (num("SLURM_ARRAY_TASK_MIN")?, num("SLURM_ARRAY_TASK_MAX")?, num("SLURM_ARRAY_TASK_COUNT")?);
            let (Some(min), Some(max)) = (min, max) else {
                return Err(Error::invalid_option(message![
                    "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_MIN and _MAX are not; give ",
                    OptionField::ShardCount
                ]));
            };
            let span = max.saturating_sub(min) + 1;
            if count.is_some_and(|c| c != span) || id < min {
                return Err(Error::invalid_option(message![
                    format!(
                        "the Slurm array is not one range of ids ({} tasks from {min} to {max}); submit --array=0-N \
                         (a % throttle is fine), or give ",
                        count.unwrap_or(span)
                    ),
                    OptionField::ShardCount,
                    " and use the task ids 0..N-1 as shard indices"
                ]));
            }
            return in_range(Shard::new(id - min, span), "SLURM_ARRAY_TASK_ID less SLURM_ARRAY_TASK_MIN").map(Some);
        }
        if let Some(index) = var("JOB_COMPLETION_INDEX") {
            let index = env_number("JOB_COMPLETION_INDEX", &index)?;
            let Some(count) = self.shard_count else {
                return Err(Error::invalid_option(message![
                    "JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job) but the shard count is not; pass ",
                    OptionField::ShardCount,
                    " equal to the Job's completions"
                ]));
            };
            return in_range(Shard::new(index, count), "JOB_COMPLETION_INDEX").map(Some);
        }
        if self.shard_count.is_some() {
            return Err(Error::invalid_option(message![
                OptionField::ShardCount,
                " needs ",
                OptionField::ShardIndex,
                ", or a Slurm array task (SLURM_ARRAY_TASK_ID) or a Kubernetes Indexed Job (JOB_COMPLETION_INDEX)"
            ]));
        }
        Ok(None)
    }

    /// Whether these flags ask for a run by units (sharded or resumable).
    pub fn asked(&self) -> bool {
        self.shard_index.is_some() || self.shard_count.is_some() || self.resume
    }
}

fn env_number(name: &str, value: &str) -> Result<usize> {
    value.trim().parse().map_err(|_| {
        Error::invalid_option(format!("{name}={value:?} is not a non-negative integer (the scheduler sets it)"))
    })
}

/// `shard`, its error saying that the index came from the variable `from`.
fn in_range(shard: Result<Shard>, from: &str) -> Result<Shard> {
    shard.map_err(|e| match e {
        Error::InvalidOption(m) => {
            let mut pieces = m.0;
            pieces.push(format!(" (the index is {from})").into());
            Error::InvalidOption(seg3d::error::Message(pieces))
        }
        e => e,
    })
}

/// The end of a shard's run: one line of what it did, and its exit code. Of its `total` units
/// `todo` ran now (the rest were done before) and `failed` failed (named with their errors);
/// `what` names the units and what was done to them (`("frames", "done")`). When every unit
/// that ran failed, the first one's error is the outcome.
pub fn finish(
    shard: Shard,
    (units, done): (&str, &str),
    total: usize,
    todo: usize,
    mut failed: Vec<(String, Error)>,
    out: &Path,
) -> Result<u8> {
    eprintln!(
        "shard {} of {}: {} of {total} {units} {done} ({} now, {} before) in {}",
        shard.index,
        shard.count,
        total - failed.len(),
        todo - failed.len(),
        total - todo,
        out.display()
    );
    if failed.is_empty() {
        Ok(super::exit_codes::EXIT_OK)
    } else if failed.len() == todo {
        Err(failed.remove(0).1)
    } else {
        eprintln!(
            "seg3d: error: {} of {total} {units} failed: {}",
            failed.len(),
            failed.iter().map(|f| f.0.as_str()).collect::<Vec<_>>().join(", ")
        );
        Ok(super::exit_codes::EXIT_SOME_FRAMES_FAILED)
    }
}

/// Each sequence folder with the name of its output folder (`--out/<name>/`); two folders of
/// the same name are refused.
pub fn named_sequences(dirs: Vec<PathBuf>) -> Result<Vec<(String, PathBuf)>> {
    let mut names = std::collections::BTreeMap::new();
    let mut named = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let name = seg3d::outputs::file_safe_keep_case(&dir.file_name().unwrap_or_default().to_string_lossy());
        if let Some(other) = names.insert(name.clone(), dir.clone()) {
            return Err(Error::input(message![
                OptionField::Sequences,
                format!(
                    " names two sequences that would both write --out/{name}/: {} and {}; rename one",
                    other.display(),
                    dir.display()
                )
            ]));
        }
        named.push((name, dir));
    }
    Ok(named)
}

/// What a shard's process says of its units: the line it starts with, and a manifest record
/// per unit.
pub struct ShardReport {
    /// The shard.
    pub shard: Shard,
    /// What made its outputs.
    pub versions: Versions,
}

impl ShardReport {
    /// The first line: which of the `total` units (`what`) are this shard's, how many of them
    /// are still `todo`, and where its manifest goes.
    pub fn started(&self, what: &str, total: usize, todo: usize, manifest: &Path) {
        let (shard, mine) = (self.shard, self.shard.range(total));
        eprintln!(
            "shard {} of {}: {what} {mine:?} of {total} ({todo} to do, {} done before); manifest {}",
            shard.index,
            shard.count,
            mine.len() - todo,
            manifest.display()
        );
    }

    /// The manifest record of `unit`; `error` says why it failed (and whether a retry can help).
    pub fn record(
        &self,
        unit: &str,
        status: UnitStatus,
        frames: usize,
        objects: usize,
        seconds: f64,
        error: Option<&Error>,
    ) -> UnitRecord {
        UnitRecord {
            unit: unit.to_string(),
            status,
            shard: self.shard.index,
            shard_count: self.shard.count,
            frames,
            objects,
            seconds: (seconds * 1000.0).round() / 1000.0,
            versions: self.versions.clone(),
            error: error.map(super::errors::describe),
            retryable: error.map(|e| super::exit_codes::exit_code(e) != super::exit_codes::EXIT_INPUT),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::errors::with_flags;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| vars.iter().find(|(n, _)| *n == name).map(|(_, v)| v.to_string())
    }

    fn flags(index: Option<usize>, count: Option<usize>) -> ShardFlags {
        ShardFlags { shard_index: index, shard_count: count, resume: false }
    }

    fn err(f: &ShardFlags, vars: &[(&str, &str)]) -> String {
        match f.shard(env(vars)).unwrap_err() {
            Error::InvalidOption(m) => with_flags(&m),
            e => e.to_string(),
        }
    }

    #[test]
    fn the_shard_comes_from_the_flags_then_slurm_then_kubernetes() {
        let slurm = [("SLURM_ARRAY_TASK_ID", "5"), ("SLURM_ARRAY_TASK_MIN", "4"), ("SLURM_ARRAY_TASK_MAX", "7")];
        assert_eq!(flags(Some(1), Some(3)).shard(env(&slurm)).unwrap(), Some(Shard { index: 1, count: 3 }));
        assert_eq!(flags(None, None).shard(env(&slurm)).unwrap(), Some(Shard { index: 1, count: 4 }));
        let with_count = [("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_MIN", "2"), ("SLURM_ARRAY_TASK_MAX", "2")];
        assert_eq!(flags(None, Some(8)).shard(env(&with_count)).unwrap(), Some(Shard { index: 2, count: 8 }));
        let k8s = [("JOB_COMPLETION_INDEX", "3")];
        assert_eq!(flags(None, Some(4)).shard(env(&k8s)).unwrap(), Some(Shard { index: 3, count: 4 }));
        assert_eq!(flags(None, None).shard(env(&[])).unwrap(), None);
    }

    #[test]
    fn a_shard_that_cannot_be_told_says_what_to_pass() {
        assert!(err(&flags(None, None), &[("JOB_COMPLETION_INDEX", "3")]).contains("pass --shard-count equal to"));
        assert!(
            err(&flags(None, Some(3)), &[("JOB_COMPLETION_INDEX", "3")])
                .contains("(the index is JOB_COMPLETION_INDEX)")
        );
        assert!(err(&flags(None, Some(2)), &[]).contains("--shard-count needs --shard-index"));
        let gaps = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "6"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert!(err(&flags(None, None), &gaps).contains("not one range of ids"));
        assert!(err(&flags(None, None), &[("SLURM_ARRAY_TASK_ID", "x")]).contains("not a non-negative integer"));
    }
}
