//! The manifest of a sharded run, in the output folder's `manifest/`: the plan every shard
//! shares (`plan.json`: the units in order and the digests of the model and options), one
//! JSON-lines file per shard with a line per unit as it ends (unit, status, frames, objects,
//! seconds, versions), and the merge of them all against the units on disk, which says what
//! is done, failed or missing.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::OptionField;
use crate::sharding::Shard;
use crate::unit_outputs::{UnitDir, UnitState};
use crate::{Error, Result, message};

/// The manifest folder's name inside the output folder.
pub const MANIFEST_DIR: &str = "manifest";
/// The plan's file name in [`MANIFEST_DIR`].
pub const PLAN_FILE: &str = "plan.json";
/// The merged manifest's file name in the output folder.
pub const MERGED_FILE: &str = "manifest.jsonl";

/// What every shard of a run does: the same for all of them, written by the first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The subcommand (`run`).
    pub command: String,
    /// SHA-256 of the weights file.
    pub model: String,
    /// SHA-256 of the options that change the outputs.
    pub options: String,
    /// Every unit of the run, in the order shards split them.
    pub units: Vec<String>,
}

/// How a unit ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UnitStatus {
    /// Written now.
    Done,
    /// Already done by an earlier run with the same digests (`resume`).
    Skipped,
    /// Failed; see the record's error.
    Failed,
    /// In a merge only: no shard finished it.
    Missing,
}

/// The versions a unit was made with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Versions {
    /// seg3d's version.
    pub seg3d: String,
    /// SHA-256 of the weights file.
    pub model: String,
}

/// One line of a shard's manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnitRecord {
    /// The unit (`sequence/frame`).
    pub unit: String,
    /// How it ended.
    pub status: UnitStatus,
    /// The shard that ran it, and of how many.
    pub shard: usize,
    /// The run's shard count.
    pub shard_count: usize,
    /// Frames written.
    pub frames: usize,
    /// Objects found.
    pub objects: usize,
    /// Wall time of the unit, seconds.
    pub seconds: f64,
    /// What made it.
    pub versions: Versions,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Whether running it again may succeed (false: its input is bad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retryable: Option<bool>,
}

/// Writes `plan` to `out/manifest/plan.json` when no shard has yet; otherwise checks that the
/// one there is the same run (same units, model and options), refusing to mix two runs in one
/// folder unless `force` (which replaces it).
pub fn settle_plan(out: &Path, plan: &Plan, force: bool) -> Result<()> {
    let dir = out.join(MANIFEST_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| write_err(&dir, e))?;
    let path = dir.join(PLAN_FILE);
    if !force && path.exists() {
        let old = read_plan(out)?;
        let mut differs = Vec::new();
        if old.command != plan.command {
            differs.push(format!("command ({} there, {} here)", old.command, plan.command));
        }
        if old.model != plan.model {
            differs.push("model".to_string());
        }
        if old.options != plan.options {
            differs.push("options".to_string());
        }
        if old.units != plan.units {
            differs.push(format!("units ({} there, {} here)", old.units.len(), plan.units.len()));
        }
        if differs.is_empty() {
            return Ok(());
        }
        return Err(Error::invalid_option(message![
            OptionField::Out,
            format!(
                " {} holds another run (other {} in {}); give this run its own ",
                out.display(),
                differs.join(", "),
                path.display()
            ),
            OptionField::Out,
            ", or pass ",
            OptionField::Force,
            " to replace that run's units as they come"
        ]));
    }
    // Written under a temporary name, then renamed: shards starting together each write the
    // same plan, and a reader never sees half of one.
    let temp = dir.join(format!(".{PLAN_FILE}.{}", unique_suffix()));
    let text = serde_json::to_string_pretty(plan).map_err(|e| write_err(&path, e))? + "\n";
    std::fs::write(&temp, text).map_err(|e| write_err(&temp, e))?;
    std::fs::rename(&temp, &path).map_err(|e| write_err(&path, e))
}

/// The plan in `out/manifest/plan.json`.
pub fn read_plan(out: &Path) -> Result<Plan> {
    let path = out.join(MANIFEST_DIR).join(PLAN_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        Error::input(format!(
            "cannot read {}: {e} (is {} the --out of a sharded seg3d run?)",
            path.display(),
            out.display()
        ))
    })?;
    serde_json::from_str(&text).map_err(|e| {
        Error::input(format!("{} is not a seg3d plan: {e}; it is written by seg3d run, do not edit it", path.display()))
    })
}

/// A shard's manifest, appended a line per unit as it ends (flushed, so a cancelled shard
/// leaves every line it finished).
pub struct ManifestWriter {
    path: PathBuf,
    file: std::fs::File,
}

impl ManifestWriter {
    /// Opens `out/manifest/shard-IIII-of-NNNN.jsonl` for appending (a resumed shard adds to it).
    pub fn open(out: &Path, shard: Shard) -> Result<ManifestWriter> {
        let dir = out.join(MANIFEST_DIR);
        std::fs::create_dir_all(&dir).map_err(|e| write_err(&dir, e))?;
        let path = dir.join(format!("{}.jsonl", shard.file_stem()));
        let file =
            std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| write_err(&path, e))?;
        Ok(ManifestWriter { path, file })
    }

    /// Appends `record` as one line.
    pub fn record(&mut self, record: &UnitRecord) -> Result<()> {
        let line = serde_json::to_string(record).map_err(|e| write_err(&self.path, e))? + "\n";
        self.file.write_all(line.as_bytes()).and_then(|_| self.file.sync_data()).map_err(|e| write_err(&self.path, e))
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Every shard manifest's records in `out/manifest/`, file by file in name order, line by line.
pub fn read_records(out: &Path) -> Result<Vec<UnitRecord>> {
    let dir = out.join(MANIFEST_DIR);
    let entries = std::fs::read_dir(&dir).map_err(|e| Error::input(format!("cannot list {}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("shard-")))
        .collect();
    files.sort();
    let mut records = Vec::new();
    for file in files {
        let text =
            std::fs::read_to_string(&file).map_err(|e| Error::input(format!("cannot read {}: {e}", file.display())))?;
        let lines: Vec<&str> = text.split('\n').collect();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<UnitRecord>(line) {
                Ok(r) => records.push(r),
                // A last line cut short: the shard was killed while writing it. Its unit is
                // judged by its folder, like any other.
                Err(_) if i + 1 == lines.len() => {}
                Err(e) => {
                    return Err(Error::input(format!(
                        "{} line {}: not a manifest record: {e}; remove the line (the unit's folder is what \
                         counts) and merge again",
                        file.display(),
                        i + 1
                    )));
                }
            }
        }
    }
    Ok(records)
}

/// One unit in a merge.
#[derive(Clone, Debug, PartialEq)]
pub struct MergedUnit {
    /// Its line in the merged manifest: the record that finished it (status done), or the
    /// last failure, or a line with status missing.
    pub record: UnitRecord,
    /// How many shard records claim to have written it (more than one: it was redone with
    /// `force`; its folder holds the last one).
    pub writes: usize,
}

/// The merge of a run's manifests.
#[derive(Clone, Debug)]
pub struct Merge {
    /// Every unit of the plan, in order.
    pub units: Vec<MergedUnit>,
}

impl Merge {
    /// The units with `status`.
    pub fn with(&self, status: UnitStatus) -> impl Iterator<Item = &UnitRecord> {
        self.units.iter().map(|u| &u.record).filter(move |r| r.status == status)
    }

    /// Whether every unit is done.
    pub fn complete(&self) -> bool {
        self.units.iter().all(|u| u.record.status == UnitStatus::Done)
    }
}

/// Merges the manifests of the run in `out` against its plan and its folders: a unit is done
/// when its folder has a done marker from the plan's model and options, failed when not and
/// its last record says it failed, missing otherwise (never started, or cancelled mid-way).
pub fn merge(out: &Path) -> Result<Merge> {
    let plan = read_plan(out)?;
    let mut by_unit: BTreeMap<&str, Vec<&UnitRecord>> = BTreeMap::new();
    let records = read_records(out)?;
    for r in &records {
        by_unit.entry(r.unit.as_str()).or_default().push(r);
    }
    let units = plan
        .units
        .iter()
        .map(|unit| {
            let recs = by_unit.get(unit.as_str()).cloned().unwrap_or_default();
            let writes = recs.iter().filter(|r| r.status == UnitStatus::Done).count();
            let done = matches!(UnitDir::new(out, unit).state(),
                UnitState::Done(d) if d.model == plan.model && d.options == plan.options);
            let last_finished = recs.iter().rev().find(|r| matches!(r.status, UnitStatus::Done | UnitStatus::Skipped));
            let record = match (done, last_finished, recs.last()) {
                (true, Some(r), _) => UnitRecord { status: UnitStatus::Done, ..(*r).clone() },
                (false, _, Some(r)) if r.status == UnitStatus::Failed => (*r).clone(),
                (done, _, _) => UnitRecord {
                    unit: unit.clone(),
                    status: if done { UnitStatus::Done } else { UnitStatus::Missing },
                    shard: 0,
                    shard_count: 0,
                    frames: 0,
                    objects: 0,
                    seconds: 0.0,
                    versions: Versions { seg3d: String::new(), model: plan.model.clone() },
                    error: None,
                    retryable: None,
                },
            };
            MergedUnit { record, writes }
        })
        .collect();
    Ok(Merge { units })
}

/// Writes the merge as `out/manifest.jsonl`, one line per unit of the plan, replacing an older
/// merge. Returns its path.
pub fn write_merge(out: &Path, merge: &Merge) -> Result<PathBuf> {
    let path = out.join(MERGED_FILE);
    let mut text = String::new();
    for u in &merge.units {
        text += &(serde_json::to_string(&u.record).map_err(|e| write_err(&path, e))? + "\n");
    }
    let temp = out.join(format!(".{MERGED_FILE}.{}", unique_suffix()));
    std::fs::write(&temp, text).map_err(|e| write_err(&temp, e))?;
    std::fs::rename(&temp, &path).map_err(|e| write_err(&path, e))?;
    Ok(path)
}

/// A temporary file's suffix that no other process writing into the same (shared) folder
/// uses at the same time: the host's name, the process id and the time in nanoseconds.
fn unique_suffix() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    format!("{}.{}.{nanos}", host.trim(), std::process::id())
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write { path: path.to_path_buf(), message: e.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unit_outputs::Digests;

    fn record(unit: &str, status: UnitStatus) -> UnitRecord {
        UnitRecord {
            unit: unit.into(),
            status,
            shard: 0,
            shard_count: 2,
            frames: 1,
            objects: 3,
            seconds: 0.5,
            versions: Versions { seg3d: "0.1.0".into(), model: "m".into() },
            error: (status == UnitStatus::Failed).then(|| "bad png".into()),
            retryable: (status == UnitStatus::Failed).then_some(false),
        }
    }

    #[test]
    fn a_merge_judges_units_by_their_folders_and_names_failures() {
        let out = tempfile::tempdir().unwrap();
        let plan = Plan {
            command: "run".into(),
            model: "m".into(),
            options: "o".into(),
            units: vec!["a".into(), "b".into(), "c".into()],
        };
        settle_plan(out.path(), &plan, false).unwrap();
        settle_plan(out.path(), &plan, false).unwrap();
        let other = Plan { options: "p".into(), ..plan.clone() };
        let e = settle_plan(out.path(), &other, false).unwrap_err().to_string();
        assert!(e.contains("holds another run (other options in"), "{e}");
        let digests = Digests { input: "i".into(), model: "m".into(), options: "o".into() };
        let a = UnitDir::new(out.path(), "a");
        a.begin().unwrap();
        a.commit(&digests).unwrap();
        let mut w = ManifestWriter::open(out.path(), Shard::new(0, 2).unwrap()).unwrap();
        w.record(&record("a", UnitStatus::Done)).unwrap();
        w.record(&record("b", UnitStatus::Failed)).unwrap();
        // A line cut short by a kill is skipped.
        std::fs::OpenOptions::new().append(true).open(w.path()).unwrap().write_all(b"{\"unit\":\"c\",\"sta").unwrap();
        let m = merge(out.path()).unwrap();
        let status: Vec<_> = m.units.iter().map(|u| u.record.status).collect();
        assert_eq!(status, [UnitStatus::Done, UnitStatus::Failed, UnitStatus::Missing]);
        assert!(!m.complete());
        assert_eq!(m.units[1].record.error.as_deref(), Some("bad png"));
        let path = write_merge(out.path(), &m).unwrap();
        assert_eq!(std::fs::read_to_string(path).unwrap().lines().count(), 3);
        // A bad line before the last is an error that names the file and line.
        std::fs::write(w.path(), "nope\n{}\n").unwrap();
        let e = merge(out.path()).unwrap_err().to_string();
        assert!(e.contains("shard-0000-of-0002.jsonl line 1: not a manifest record"), "{e}");
    }
}
