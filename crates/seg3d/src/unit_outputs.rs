//! The folder of one unit of a sharded or resumable run (a frame's outputs), written whole or
//! not at all: its files go into a hidden temporary folder beside it, then a done marker
//! recording the digests of the input, the model and the options, then one rename makes it
//! the unit's folder. A folder with its marker is a finished unit; a temporary one is a
//! partial unit, redone.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::OptionField;
use crate::{Error, Result, message};

/// The done marker's file name, inside a finished unit's folder.
pub const DONE_MARKER: &str = "done.json";

/// What a unit's outputs were made from: SHA-256 hex digests.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Digests {
    /// The unit's input files (colour, depth, camera).
    pub input: String,
    /// The weights file.
    pub model: String,
    /// The options that change the outputs.
    pub options: String,
}

impl Digests {
    /// The names of the digests that differ from `other`'s (`input`, `model`, `options`).
    pub fn differences(&self, other: &Digests) -> Vec<&'static str> {
        let mut d = Vec::new();
        if self.input != other.input {
            d.push("input");
        }
        if self.model != other.model {
            d.push("model");
        }
        if self.options != other.options {
            d.push("options");
        }
        d
    }
}

/// The done marker: the unit, its digests and the seg3d version that wrote it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoneMarker {
    /// The unit's name (`sequence/frame`).
    pub unit: String,
    /// What it was made from.
    pub digests: Digests,
    /// The seg3d version that made it.
    pub seg3d: String,
}

/// Where a unit stands on disk.
#[derive(Clone, Debug, PartialEq)]
pub enum UnitState {
    /// Nothing written yet (a partial temporary folder may exist; it is redone).
    Absent,
    /// Finished, from these digests.
    Done(Digests),
    /// A folder of this name that no finished unit made (no readable done marker).
    Foreign,
}

/// The folder of unit `name` under an output folder, and its temporary twin.
#[derive(Clone, Debug)]
pub struct UnitDir {
    name: String,
    dir: PathBuf,
    temp: PathBuf,
}

impl UnitDir {
    /// Unit `name` (`/`-separated folder names, each file-safe) under `out`.
    pub fn new(out: &Path, name: &str) -> UnitDir {
        let dir = name.split('/').fold(out.to_path_buf(), |p, part| p.join(part));
        let leaf = dir.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let temp = dir.with_file_name(format!(".{leaf}.partial"));
        UnitDir { name: name.to_string(), dir, temp }
    }

    /// The unit's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The temporary folder its files are written into.
    pub fn temp(&self) -> &Path {
        &self.temp
    }

    /// Where the unit stands.
    pub fn state(&self) -> UnitState {
        if !self.dir.exists() {
            return UnitState::Absent;
        }
        let marker = std::fs::read_to_string(self.dir.join(DONE_MARKER)).ok();
        match marker.and_then(|t| serde_json::from_str::<DoneMarker>(&t).ok()) {
            Some(m) => UnitState::Done(m.digests),
            None => UnitState::Foreign,
        }
    }

    /// Whether a unit made from `want` should be (re)made, given `resume` (skip finished units
    /// made from the same digests) and `force` (remake any). Refuses a finished unit without
    /// either, one made from other digests without `force` (a re-run with other options never
    /// mixes its results with the old ones), and a folder no unit made without `force`.
    pub fn needs_work(&self, want: &Digests, resume: bool, force: bool) -> Result<bool> {
        match self.state() {
            UnitState::Absent => Ok(true),
            _ if force => Ok(true),
            UnitState::Done(d) if d == *want && resume => Ok(false),
            UnitState::Done(d) if d == *want => Err(Error::invalid_option(message![
                format!("{} is already done; pass ", self.dir.display()),
                OptionField::Resume,
                " to skip finished units (or ",
                OptionField::Force,
                " to redo them)"
            ])),
            UnitState::Done(d) => Err(Error::invalid_option(message![
                format!(
                    "{} was made from another {} ({}); a run with other inputs, model or options needs its own ",
                    self.dir.display(),
                    d.differences(want).join(", "),
                    DONE_MARKER
                ),
                OptionField::Out,
                " (or pass ",
                OptionField::Force,
                " to replace the old results)"
            ])),
            UnitState::Foreign => Err(Error::OutputExists(self.dir.clone())),
        }
    }

    /// Makes an empty temporary folder for the unit's files (removing a partial one left by
    /// an interrupted run) and returns it.
    pub fn begin(&self) -> Result<&Path> {
        remove_dir(&self.temp)?;
        std::fs::create_dir_all(&self.temp).map_err(|e| write_err(&self.temp, e))?;
        Ok(&self.temp)
    }

    /// Finishes the unit: writes the done marker into the temporary folder, then renames it to
    /// the unit's folder (replacing an old one, which [`UnitDir::needs_work`] allowed).
    pub fn commit(&self, digests: &Digests) -> Result<()> {
        let marker = DoneMarker { unit: self.name.clone(), digests: digests.clone(), seg3d: crate::VERSION.into() };
        let path = self.temp.join(DONE_MARKER);
        let text = serde_json::to_string_pretty(&marker).map_err(|e| write_err(&path, e))? + "\n";
        std::fs::write(&path, text).map_err(|e| write_err(&path, e))?;
        remove_dir(&self.dir)?;
        std::fs::rename(&self.temp, &self.dir).map_err(|e| write_err(&self.dir, e))
    }

    /// Removes the temporary folder after a failure.
    pub fn abandon(&self) -> Result<()> {
        remove_dir(&self.temp)
    }
}

fn remove_dir(dir: &Path) -> Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(write_err(dir, e)),
        _ => Ok(()),
    }
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write { path: path.to_path_buf(), message: e.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn digests(options: &str) -> Digests {
        Digests { input: "i".into(), model: "m".into(), options: options.into() }
    }

    #[test]
    fn a_unit_appears_whole_and_is_skipped_only_when_asked_and_made_alike() {
        let out = tempfile::tempdir().unwrap();
        let unit = UnitDir::new(out.path(), "seq/0001");
        assert_eq!(unit.temp(), out.path().join("seq/.0001.partial"));
        assert!(unit.needs_work(&digests("a"), false, false).unwrap());
        std::fs::write(unit.begin().unwrap().join("report.json"), "{}").unwrap();
        assert_eq!(unit.state(), UnitState::Absent, "a partial unit is not done");
        // An interrupted unit: begun again from an empty folder.
        assert!(!unit.begin().unwrap().join("report.json").exists());
        std::fs::write(unit.temp().join("report.json"), "{}").unwrap();
        unit.commit(&digests("a")).unwrap();
        assert!(!unit.temp().exists() && unit.dir().join("report.json").exists());
        assert_eq!(unit.state(), UnitState::Done(digests("a")));
        assert!(!unit.needs_work(&digests("a"), true, false).unwrap());
        assert!(unit.needs_work(&digests("a"), true, true).unwrap());
        let e = unit.needs_work(&digests("a"), false, false).unwrap_err().to_string();
        assert!(e.contains("is already done; pass `resume`"), "{e}");
        let e = unit.needs_work(&digests("b"), true, false).unwrap_err().to_string();
        assert!(e.contains("was made from another options"), "{e}");
        std::fs::remove_file(unit.dir().join(DONE_MARKER)).unwrap();
        assert_eq!(unit.state(), UnitState::Foreign);
        assert!(matches!(unit.needs_work(&digests("a"), true, false), Err(Error::OutputExists(_))));
    }
}
