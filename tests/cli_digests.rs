//! Tensor digests through the command: a damaged copy of a shipped model is refused by
//! `inspect`, `detect` and `run`, naming the damaged tensor; a file that records no digests
//! still loads, with one warning line that names the command adding them; a shipped model
//! loads with no warning.

#[path = "common/cli.rs"]
mod cli;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use cli::{fails_with, ok, s, seg3d, text};
use safetensors::SafeTensors;

const SHIPPED: &str = "d2_synth_prn_r18n.safetensors";

fn shipped() -> PathBuf {
    seg3d_testkit::repo_root().join("models").join(SHIPPED)
}

fn sample(name: &str) -> String {
    seg3d_testkit::repo_root().join("data/sample").join(name).display().to_string()
}

/// A copy of the shipped model with one bit flipped in the middle of its largest tensor's
/// data; returns the copy and that tensor's name.
fn damaged_copy(dir: &Path) -> (PathBuf, String) {
    let mut bytes = std::fs::read(shipped()).unwrap();
    let (name, at) = {
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (name, view) = st.tensors().into_iter().max_by_key(|(n, v)| (v.data().len(), n.clone())).unwrap();
        let start = view.data().as_ptr() as usize - bytes.as_ptr() as usize;
        (name, start + view.data().len() / 2)
    };
    bytes[at] ^= 0x04;
    let path = dir.join("damaged.safetensors");
    std::fs::write(&path, &bytes).unwrap();
    (path, name)
}

/// A copy of the shipped model as seg3d wrote files before digests: the same tensors, only
/// the config in the metadata.
fn copy_without_digests(dir: &Path) -> PathBuf {
    let bytes = std::fs::read(shipped()).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let config = header.metadata().as_ref().unwrap()["seg3d_config"].clone();
    let out =
        safetensors::serialize(st.tensors(), Some(HashMap::from([("seg3d_config".to_string(), config)]))).unwrap();
    let path = dir.join("no_digests.safetensors");
    std::fs::write(&path, out).unwrap();
    path
}

fn run_args<'a>(weights: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["--weights", weights, "--out", out, "--min-size", "240"]
}

#[test]
fn a_damaged_shipped_model_is_refused_by_inspect_detect_and_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (damaged, tensor) = damaged_copy(tmp.path());
    let w = s(&damaged);
    let message = format!("tensor `{tensor}`: its bytes do not match the SHA-256 recorded");
    fails_with(&["inspect", &w], 2, &message);

    let det = s(&tmp.path().join("det"));
    let mut args = vec!["detect", "--color"];
    let color = sample("color.png");
    args.push(&color);
    args.extend(run_args(&w, &det));
    fails_with(&args, 2, &message);
    assert!(!tmp.path().join("det").join("detections.json").exists(), "detect wrote results from a damaged model");

    let run = s(&tmp.path().join("run"));
    let (depth, camera) = (sample("depth.png"), sample("camera.json"));
    let mut args = vec!["run", "--color", &color, "--depth", &depth, "--camera", &camera];
    args.extend(run_args(&w, &run));
    fails_with(&args, 2, &message);
    assert!(!tmp.path().join("run").join("report.json").exists(), "run wrote results from a damaged model");
}

fn warnings(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.starts_with("seg3d: warning:")).collect()
}

#[test]
fn a_file_without_digests_loads_with_one_warning_naming_the_fix() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = copy_without_digests(tmp.path());
    let w = s(&plain);
    let fix = format!("weights-convert {w} {w} --force");

    let o = seg3d(&["inspect", &w]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("no digests recorded, so damage to the tensor data cannot be detected"), "{}", text(&o));
    let stderr = String::from_utf8_lossy(&o.stderr);
    let warned = warnings(&stderr);
    assert_eq!(warned.len(), 1, "one warning line:\n{stderr}");
    assert!(warned[0].contains("cannot be detected") && warned[0].contains(&fix), "{stderr}");

    let det = tmp.path().join("det");
    let color = sample("color.png");
    let mut args = vec!["detect", "--color", &color];
    let det_s = s(&det);
    args.extend(run_args(&w, &det_s));
    let o = seg3d(&args);
    ok(&o);
    assert!(det.join("detections.json").is_file(), "a file without digests still loads and detects");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let warned = warnings(&stderr);
    assert_eq!(warned.len(), 1, "one warning line:\n{stderr}");
    assert!(warned[0].contains(&fix), "{stderr}");
}

#[test]
fn a_shipped_model_is_checked_and_loads_without_warning() {
    let o = seg3d(&["inspect", &s(&shipped())]);
    ok(&o);
    let t = text(&o);
    assert!(t.contains("checked:     SHA-256 digests of 146 tensors and the metadata match"), "{t}");
    assert!(warnings(&String::from_utf8_lossy(&o.stderr)).is_empty(), "{t}");

    let tmp = tempfile::tempdir().unwrap();
    let det = s(&tmp.path().join("det"));
    let color = sample("color.png");
    let mut args = vec!["detect", "--color", &color];
    let w = s(&shipped());
    args.extend(run_args(&w, &det));
    let o = seg3d(&args);
    ok(&o);
    assert!(warnings(&String::from_utf8_lossy(&o.stderr)).is_empty(), "{}", text(&o));
}
