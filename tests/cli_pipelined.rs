//! `seg3d run` over a set of frames, pipelined (the next frame read and detected while one is
//! lifted and written) against `--no-pipeline` (each frame's stages in turn): the same files
//! byte for byte but for the timings, the same per-frame lines in frame order, the same COCO
//! results file, a bad frame in the middle reported and skipped at its place, and the same
//! for `run --sequences` by units, resumed too, and for `seg3d detect` over many images.

use std::path::{Path, PathBuf};
use std::process::Output;

#[path = "common/cli.rs"]
mod cli;
#[path = "common/shard_outputs.rs"]
mod shard_outputs;

use cli::{json, s, seg3d, text};
use serde_json::Value;
use shard_outputs::{assert_same_outputs, records};

fn weights() -> String {
    s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models/tv_synth_r18n.safetensors"))
}

/// `count` synthetic sequences of `frames` 320x240 frames each, in `dir/seqs`.
fn sequences(dir: &Path, frames: usize, count: usize) -> PathBuf {
    let seqs = dir.join("seqs");
    let (frames, count) = (frames.to_string(), count.to_string());
    let args = ["synth", "--sequence", "orbit", "--frames", &frames, "--size", "320x240", "--seed", "5"];
    let o = seg3d(&[&args[..], &["--count", &count, "--out", &s(&seqs)]].concat());
    assert!(o.status.success(), "{}", text(&o));
    seqs
}

/// `seg3d run --sequence seq --out out` with the shipped Mask R-CNN, COCO results and `more`.
fn run_sequence(seq: &Path, out: &Path, more: &[&str]) -> Output {
    let (seq, camera) = (s(seq), s(&seq.join("camera.json")));
    let args = ["run", "--sequence", &seq, "--camera", &camera, "--weights", &weights(), "--out", &s(out)];
    seg3d(&[&args[..], &["--results", "coco"], more].concat())
}

/// `seg3d run --sequences seqs --out out` with the shipped Mask R-CNN and `more`.
fn run_sequences(seqs: &Path, out: &Path, more: &[&str]) -> Output {
    seg3d(&[&["run", "--sequences", &s(seqs), "--weights", &weights(), "--out", &s(out)][..], more].concat())
}

/// The lines a run prints per frame (`frame NAME: ...`, `frame NAME FAILED, ...`), in order.
fn frame_lines(o: &Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr).lines().filter(|l| l.starts_with("frame ")).map(String::from).collect()
}

/// The records of a run's manifests in the order they were written, without their `seconds`
/// (the only field that measures time).
fn manifest(out: &Path) -> Vec<Value> {
    let mut all = records(out);
    for r in &mut all {
        r.as_object_mut().unwrap().remove("seconds");
    }
    all
}

/// The units of a run's manifests with their status, in the order they were recorded.
fn unit_statuses(out: &Path) -> Vec<(String, String)> {
    let unit = |r: &Value| (r["unit"].as_str().unwrap().to_string(), r["status"].as_str().unwrap().to_string());
    records(out).iter().map(unit).collect()
}

#[test]
fn a_pipelined_sequence_writes_the_files_lines_and_results_of_one_run_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let seq = sequences(dir.path(), 6, 1).join("sequence_0000");
    std::fs::write(seq.join("color/000003.png"), b"not a png").unwrap();
    let (in_turn, pipelined) = (dir.path().join("in_turn"), dir.path().join("pipelined"));
    let a = run_sequence(&seq, &in_turn, &["--no-pipeline"]);
    let b = run_sequence(&seq, &pipelined, &[]);
    for o in [&a, &b] {
        assert_eq!(o.status.code(), Some(5), "some frames failed: {}", text(o));
        let t = text(o);
        assert!(t.contains("5 of 6 frames written") && t.contains("1 of 6 frames failed: 000003"), "{t}");
    }
    // Every file equal (report.json but for its timings), results.json byte for byte.
    assert_same_outputs(&in_turn, &pipelined, 5 * 10 + 1);
    assert!(!pipelined.join("000003").exists(), "the bad frame has no folder");

    // The frames' lines in frame order, the bad one at its place, naming its file.
    let lines = frame_lines(&b);
    assert_eq!(lines, frame_lines(&a));
    let names: Vec<&str> = lines.iter().map(|l| &l["frame ".len()..]).map(|l| &l[..6]).collect();
    assert_eq!(names, ["000000", "000001", "000002", "000003", "000004", "000005"]);
    assert!(
        lines[3].starts_with("frame 000003 FAILED, skipped: image ") && lines[3].contains("000003.png"),
        "{lines:?}"
    );

    // The COCO results by frame, in frame order, none of the bad frame, one per instance.
    let results = json(&pipelined.join("results.json"));
    let ids: Vec<u64> = results.as_array().unwrap().iter().map(|r| r["image_id"].as_u64().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[0] <= w[1]) && !ids.contains(&3), "{ids:?}");
    for frame in [0, 1, 2, 4, 5] {
        let report = json(&pipelined.join(format!("{frame:06}/report.json")));
        let found = ids.iter().filter(|&&i| i == frame).count();
        assert_eq!(found, report["detections"].as_array().unwrap().len(), "frame {frame}");
        assert!(found > 0, "frame {frame} has detections");
    }
}

/// `seg3d detect` over a folder of images, pipelined and `--no-pipeline`: the same files
/// (`detections.json` but for its `detect_ms`), the same COCO results, the same per-image lines
/// in order with a bad image reported and skipped at its place.
#[test]
fn detect_over_images_pipelined_writes_the_files_lines_and_results_of_one_run_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let images = sequences(dir.path(), 5, 1).join("sequence_0000/color");
    std::fs::write(images.join("000002.png"), b"not a png").unwrap();
    let detect = |out: &Path, more: &[&str]| {
        let args = ["detect", "--images", &s(&images), "--weights", &weights(), "--out", &s(out)];
        seg3d(&[&args[..], &["--results", "coco"], more].concat())
    };
    let (in_turn, pipelined) = (dir.path().join("in_turn"), dir.path().join("pipelined"));
    let a = detect(&in_turn, &["--no-pipeline"]);
    let b = detect(&pipelined, &[]);
    for o in [&a, &b] {
        assert_eq!(o.status.code(), Some(5), "some images failed: {}", text(o));
        let t = text(o);
        assert!(t.contains("4 of 5 images written") && t.contains("1 of 5 images failed: 000002"), "{t}");
    }
    // Four images of detections.json, instances.png and overlay.png, and results.json.
    assert_same_outputs(&in_turn, &pipelined, 4 * 3 + 1);
    let lines = |o: &Output| -> Vec<String> {
        String::from_utf8_lossy(&o.stderr).lines().filter(|l| l.starts_with("image ")).map(String::from).collect()
    };
    let names: Vec<String> = lines(&b).iter().map(|l| l["image ".len().."image ".len() + 6].to_string()).collect();
    assert_eq!(lines(&b), lines(&a));
    assert_eq!(names, ["000000", "000001", "000002", "000003", "000004"]);
    assert!(lines(&b)[2].starts_with("image 000002 FAILED, skipped: "), "{:?}", lines(&b));
    let results = json(&pipelined.join("results.json"));
    let ids: Vec<u64> = results.as_array().unwrap().iter().map(|r| r["image_id"].as_u64().unwrap()).collect();
    assert!(!ids.is_empty() && ids.windows(2).all(|w| w[0] <= w[1]) && !ids.contains(&2), "{ids:?}");
}

#[test]
fn a_sequence_of_bad_frames_fails_with_the_first_ones_error_either_way() {
    let dir = tempfile::tempdir().unwrap();
    let seq = sequences(dir.path(), 3, 1).join("sequence_0000");
    for f in ["000000", "000001", "000002"] {
        std::fs::write(seq.join(format!("depth/{f}.png")), b"not a png").unwrap();
    }
    let a = run_sequence(&seq, &dir.path().join("a"), &["--no-pipeline"]);
    let b = run_sequence(&seq, &dir.path().join("b"), &[]);
    assert_eq!(a.status.code(), Some(2), "bad input: {}", text(&a));
    assert_eq!(b.status.code(), a.status.code(), "{}", text(&b));
    assert_eq!(frame_lines(&b), frame_lines(&a));
    let error = |o: &Output| String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or_default().to_string();
    assert!(error(&b).starts_with("seg3d: error: ") && error(&b).contains("000000.png"), "{}", text(&b));
    assert_eq!(error(&b), error(&a));
}

#[test]
fn run_sequences_by_units_pipelined_makes_the_units_of_a_run_in_turn_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path(), 3, 2);
    let bad = seqs.join("sequence_0001/depth/000001.png");
    let good = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, b"not a png").unwrap();
    let (in_turn, pipelined) = (dir.path().join("in_turn"), dir.path().join("pipelined"));
    let a = run_sequences(&seqs, &in_turn, &["--no-pipeline"]);
    let b = run_sequences(&seqs, &pipelined, &[]);
    for o in [&a, &b] {
        assert_eq!(o.status.code(), Some(5), "some frames failed: {}", text(o));
    }
    assert_same_outputs(&in_turn, &pipelined, 5 * 8);
    assert_eq!(frame_lines(&b), frame_lines(&a));
    assert_eq!(manifest(&pipelined), manifest(&in_turn), "the same records in the same order");
    let statuses = unit_statuses(&pipelined);
    let failed: Vec<&str> = statuses.iter().filter(|u| u.1 == "failed").map(|u| u.0.as_str()).collect();
    assert_eq!(failed, ["sequence_0001/000001"], "{statuses:?}");
    assert_eq!(statuses.len(), 6, "{statuses:?}");

    // The frame mended, --resume (pipelined) skips the five done units and makes the sixth:
    // the files of a run in turn of the mended frames.
    std::fs::write(&bad, good).unwrap();
    let c = run_sequences(&seqs, &pipelined, &["--resume"]);
    assert!(c.status.success(), "{}", text(&c));
    let lines = frame_lines(&c);
    assert!(lines.len() == 1 && lines[0].starts_with("frame sequence_0001/000001: "), "{lines:?}");
    let mended = dir.path().join("mended");
    let d = run_sequences(&seqs, &mended, &["--no-pipeline"]);
    assert!(d.status.success(), "{}", text(&d));
    assert_same_outputs(&mended, &pipelined, 6 * 8);
    let skipped = unit_statuses(&pipelined).iter().filter(|u| u.1 == "skipped").count();
    assert_eq!(skipped, 5);
}
