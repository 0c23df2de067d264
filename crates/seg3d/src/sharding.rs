//! A run split over N processes (a Slurm job array, a Kubernetes Indexed Job): which shard a
//! process is, the deterministic share of the sorted units it does, and the sequences a run
//! reads from a list file or a folder of sequence folders.

use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::error::OptionField;
use crate::{Error, Result, message};

/// One shard of a run: `index` of `count`, from 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which shard, `0..count`.
    pub index: usize,
    /// How many shards the run is split into, at least 1.
    pub count: usize,
}

impl Shard {
    /// The whole run as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`, refused unless `count >= 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 {
            return Err(Error::invalid_option(message![OptionField::ShardCount, " is 0; a run has at least 1 shard"]));
        }
        if index >= count {
            return Err(Error::invalid_option(message![
                OptionField::ShardIndex,
                format!(" {index} is not below "),
                OptionField::ShardCount,
                format!(" {count}; shards are numbered 0 to {}", count - 1)
            ]));
        }
        Ok(Shard { index, count })
    }

    /// The positions of this shard's units among `n` sorted units: a contiguous block, the
    /// blocks of shards 0..count in order and covering `0..n` exactly once, their sizes
    /// differing by at most one (`index * n / count .. (index + 1) * n / count`).
    pub fn range(&self, n: usize) -> Range<usize> {
        (self.index * n / self.count)..((self.index + 1) * n / self.count)
    }

    /// `shard-0003-of-0008`: the shard's name in file names.
    pub fn file_stem(&self) -> String {
        format!("shard-{:04}-of-{:04}", self.index, self.count)
    }
}

/// The sequence folders `source` names, sorted by path and without duplicates: a folder whose
/// subfolders are sequences (each with `color/` or `rgb/`, and `depth/`), or a text file with
/// one sequence folder a line (relative paths are taken from the file's folder; blank lines and
/// lines starting with `#` are skipped).
pub fn sequence_list(source: &Path) -> Result<Vec<PathBuf>> {
    let mut found = if source.is_dir() { sequences_in(source)? } else { listed_sequences(source)? };
    found.sort();
    found.dedup();
    if found.is_empty() {
        return Err(Error::input(message![
            OptionField::Sequences,
            format!(
                " {} names no sequence; give a folder of sequence folders (each with color/ and depth/) or a file \
                 listing them, one a line",
                source.display()
            )
        ]));
    }
    Ok(found)
}

/// Whether `dir` looks like a sequence folder.
fn is_sequence(dir: &Path) -> bool {
    (dir.join("color").is_dir() || dir.join("rgb").is_dir()) && dir.join("depth").is_dir()
}

fn sequences_in(dir: &Path) -> Result<Vec<PathBuf>> {
    if is_sequence(dir) {
        return Err(Error::input(message![
            OptionField::Sequences,
            format!(
                " {} is one sequence (it has color/ and depth/); give its parent folder, a list file, or use ",
                dir.display()
            ),
            OptionField::Sequence,
            " for one sequence"
        ]));
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::input(format!("cannot list {}: {e}", dir.display())))?;
    let mut out = Vec::new();
    for e in entries {
        let path = e.map_err(|e| Error::input(format!("cannot list {}: {e}", dir.display())))?.path();
        if path.is_dir() && is_sequence(&path) {
            out.push(path);
        }
    }
    Ok(out)
}

fn listed_sequences(file: &Path) -> Result<Vec<PathBuf>> {
    let text = std::fs::read_to_string(file).map_err(|e| {
        Error::input(message![
            OptionField::Sequences,
            format!(" {}: cannot read it: {e} (give a folder of sequences or a file listing them)", file.display())
        ])
    })?;
    let base = file.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let path = base.join(line);
        if !is_sequence(&path) {
            return Err(Error::input(message![
                OptionField::Sequences,
                format!(
                    " {} line {}: {} is not a sequence folder (it needs color/ or rgb/, and depth/); fix or remove \
                     the line",
                    file.display(),
                    i + 1,
                    path.display()
                )
            ]));
        }
        out.push(path);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shards_cover_every_unit_once_in_order() {
        for n in [0, 1, 5, 12, 13] {
            for count in 1..=6 {
                let all: Vec<usize> = (0..count).flat_map(|i| Shard::new(i, count).unwrap().range(n)).collect();
                assert_eq!(all, (0..n).collect::<Vec<_>>(), "n {n} count {count}");
            }
        }
        assert_eq!(Shard::new(1, 4).unwrap().range(10), 2..5);
    }

    #[test]
    fn a_bad_shard_names_the_flags() {
        let e = Shard::new(4, 4).unwrap_err().to_string();
        assert!(e.contains("`shard_index` 4 is not below `shard_count` 4; shards are numbered 0 to 3"), "{e}");
        assert!(Shard::new(0, 0).unwrap_err().to_string().contains("`shard_count` is 0"));
    }

    #[test]
    fn sequences_come_from_a_folder_or_a_list_file() {
        let dir = tempfile::tempdir().unwrap();
        for s in ["b", "a"] {
            std::fs::create_dir_all(dir.path().join(s).join("color")).unwrap();
            std::fs::create_dir_all(dir.path().join(s).join("depth")).unwrap();
        }
        std::fs::create_dir_all(dir.path().join("not_one")).unwrap();
        let found = sequence_list(dir.path()).unwrap();
        assert_eq!(found, [dir.path().join("a"), dir.path().join("b")]);
        let list = dir.path().join("list.txt");
        std::fs::write(&list, "# scans\nb\n\na\nb\n").unwrap();
        assert_eq!(sequence_list(&list).unwrap(), found);
        std::fs::write(&list, "a\nnot_one\n").unwrap();
        let e = sequence_list(&list).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("not_one is not a sequence folder"), "{e}");
        let e = sequence_list(&dir.path().join("a")).unwrap_err().to_string();
        assert!(e.contains("is one sequence"), "{e}");
    }
}
