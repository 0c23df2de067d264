//! The outputs of a sharded `seg3d run`, compared and counted by tests/cli_shards.rs and
//! tests/cli_slurm.rs (`#[path]`-included by them).

#![allow(dead_code)] // each test file uses a different part

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;

/// Every file under `dir` but the manifests, by path relative to it.
pub fn files(dir: &Path) -> BTreeSet<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeSet<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).unwrap().to_path_buf();
            if rel == Path::new("manifest") || rel == Path::new("manifest.jsonl") {
                continue;
            }
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(rel);
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(dir, dir, &mut out);
    out
}

/// `value` without its timings: the objects `timings_ms` and `median_timings_ms` and the
/// number `detect_ms` (`seg3d detect`'s; the only fields that measure time) removed wherever
/// they are.
fn without_timings(value: &mut Value) {
    match value {
        Value::Object(m) => {
            m.remove("timings_ms");
            m.remove("median_timings_ms");
            m.remove("detect_ms");
            m.values_mut().for_each(without_timings);
        }
        Value::Array(a) => a.iter_mut().for_each(without_timings),
        _ => {}
    }
}

/// The JSON values of a .json or .jsonl file's bytes, without their timings.
fn json_values(bytes: &[u8]) -> Vec<Value> {
    let text = std::str::from_utf8(bytes).unwrap();
    let mut values: Vec<Value> = match serde_json::from_str(text) {
        Ok(v) => vec![v],
        Err(_) => text.lines().map(|l| serde_json::from_str(l).unwrap()).collect(),
    };
    values.iter_mut().for_each(without_timings);
    values
}

/// `sharded` holds exactly the files of `reference`, byte for byte, but for the timings of
/// the JSON files (report.json's `timings_ms`, a map's `frames.jsonl` and `objects.json`
/// timings, `seg3d detect`'s `detections.json` `detect_ms`: the only fields that measure time,
/// compared as JSON without them); at least
/// `min_files` of them.
pub fn assert_same_outputs(reference: &Path, sharded: &Path, min_files: usize) {
    let (want, got) = (files(reference), files(sharded));
    assert_eq!(got, want, "the shards' files differ from the unsharded run's");
    assert!(want.len() >= min_files, "{} files", want.len());
    for rel in &want {
        let (a, b) = (std::fs::read(reference.join(rel)).unwrap(), std::fs::read(sharded.join(rel)).unwrap());
        let name = rel.file_name().unwrap().to_string_lossy();
        if matches!(&*name, "report.json" | "frames.jsonl" | "objects.json" | "detections.json") {
            assert_eq!(json_values(&a), json_values(&b), "{} differs", rel.display());
        } else {
            assert!(a == b, "{} differs between the unsharded and the sharded run", rel.display());
        }
    }
}

/// Every record of every shard manifest in `out` (a last line cut short skipped).
pub fn records(out: &Path) -> Vec<Value> {
    let mut all = Vec::new();
    for e in std::fs::read_dir(out.join("manifest")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "jsonl") {
            let text = std::fs::read_to_string(e.path()).unwrap();
            all.extend(text.lines().filter_map(|l| serde_json::from_str::<Value>(l).ok()));
        }
    }
    all
}

/// How many records of each unit have `status`.
pub fn count(records: &[Value], status: &str) -> BTreeMap<String, usize> {
    let mut c = BTreeMap::new();
    for r in records.iter().filter(|r| r["status"] == status) {
        *c.entry(r["unit"].as_str().unwrap().to_string()).or_default() += 1;
    }
    c
}
