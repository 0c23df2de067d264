//! `seg3d run --sequences` sharded by hand, and `seg3d merge`: three shards make exactly the
//! files of one unsharded run; `--resume` skips what is done and redoes a partial frame; a
//! re-run with other options or another model is refused; a merge names what is missing or
//! failed, with its exit code; bad flags, variables and list files are refused by name. `seg3d
//! map --sequences` shards whole sequences the same way.
//! tests/cli_slurm.rs runs the same through a real Slurm.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/cli.rs"]
mod cli;
#[path = "common/shard_outputs.rs"]
mod shard_outputs;

use cli::{fails_with, ok, s, seg3d, text};
use shard_outputs::{assert_same_outputs, count, records};

fn repo(p: &str) -> String {
    s(&Path::new(env!("CARGO_MANIFEST_DIR")).join(p))
}

/// Three synthetic sequences of two 320x240 frames: six units.
fn sequences(dir: &Path) -> PathBuf {
    let seqs = dir.join("seqs");
    let args = ["synth", "--sequence", "orbit", "--frames", "2", "--size", "320x240", "--seed", "5", "--count", "3"];
    ok(&seg3d(&[&args[..], &["--out", &s(&seqs)]].concat()));
    seqs
}

/// `seg3d run --sequences seqs --out out` with the shipped Mask R-CNN and `more` flags.
fn run(seqs: &Path, out: &Path, more: &[&str]) -> std::process::Output {
    let weights = repo("models/tv_synth_r18n.safetensors");
    seg3d(&[&["run", "--sequences", &s(seqs), "--weights", &weights, "--out", &s(out)][..], more].concat())
}

fn run_args(seqs: &Path, out: &Path, more: &[&str]) -> Vec<String> {
    let weights = repo("models/tv_synth_r18n.safetensors");
    let base = ["run", "--sequences", &s(seqs), "--weights", &weights, "--out", &s(out)].map(String::from);
    base.into_iter().chain(more.iter().map(|m| m.to_string())).collect()
}

fn merge(out: &Path) -> (Option<i32>, String) {
    let o = seg3d(&["merge", &s(out)]);
    (o.status.code(), text(&o))
}

#[test]
fn shards_make_the_unsharded_run_and_resume_redoes_only_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path());
    let reference = dir.path().join("reference");
    ok(&run(&seqs, &reference, &[]));
    let out = dir.path().join("sharded");
    for i in ["0", "1", "2"] {
        let o = run(&seqs, &out, &["--shard-index", i, "--shard-count", "3"]);
        ok(&o);
        assert!(text(&o).contains(&format!("shard {i} of 3: units")), "{}", text(&o));
    }
    assert_same_outputs(&reference, &out, 6 * 8);
    let (code, t) = merge(&out);
    assert_eq!(code, Some(0), "{t}");
    assert!(t.contains("6 of 6 units done (6 frames"), "{t}");
    assert_eq!(std::fs::read_to_string(out.join("manifest.jsonl")).unwrap().lines().count(), 6);

    // A done shard again: refused without --resume, skipped with it.
    let again = run_args(&seqs, &out, &["--shard-index", "1", "--shard-count", "3"]);
    let again: Vec<&str> = again.iter().map(String::as_str).collect();
    fails_with(&again, 2, "sequence_0001/000000 is already done; pass --resume to skip finished units");
    let o = run(&seqs, &out, &["--shard-index", "1", "--shard-count", "3", "--resume"]);
    ok(&o);
    assert!(text(&o).contains("(0 to do, 2 done before)"), "{}", text(&o));
    assert!(!text(&o).contains("loaded"), "nothing to do loads no model:\n{}", text(&o));

    // A unit lost and one interrupted mid-write: merge says so; --resume redoes exactly them.
    std::fs::remove_dir_all(out.join("sequence_0000/000001")).unwrap();
    std::fs::rename(out.join("sequence_0002/000000"), out.join("sequence_0002/.000000.partial")).unwrap();
    std::fs::remove_file(out.join("sequence_0002/.000000.partial/done.json")).unwrap();
    let (code, t) = merge(&out);
    assert_eq!(code, Some(6), "{t}");
    assert!(t.contains("4 of 6 units done") && t.contains("2 missing"), "{t}");
    assert!(t.contains("missing: sequence_0000/000001\nmissing: sequence_0002/000000"), "{t}");
    let o = run(&seqs, &out, &["--resume"]);
    ok(&o);
    assert!(text(&o).contains("(2 to do, 4 done before)"), "{}", text(&o));
    assert_same_outputs(&reference, &out, 6 * 8);
    assert!(!out.join("sequence_0002/.000000.partial").exists());
    let done = count(&records(&out), "done");
    assert_eq!(done.get("sequence_0000/000001"), Some(&2), "{done:?}");
    assert_eq!(done.get("sequence_0001/000000"), Some(&1), "{done:?}");
    assert_eq!(merge(&out).0, Some(0));

    // Other options or another model never mix into this run.
    let other = run_args(&seqs, &out, &["--resume", "--score-thresh", "0.9"]);
    let other: Vec<&str> = other.iter().map(String::as_str).collect();
    fails_with(&other, 2, "holds another run (other options in");
    let d2 = repo("models/d2_synth_prn_r18n.safetensors");
    let model = ["run", "--sequences", &s(&seqs), "--weights", &d2, "--out", &s(&out), "--resume"];
    fails_with(&model, 2, "holds another run (other model in");
}

/// A size calibration found beside the weights is part of a run's options: replaced between a
/// run and its resumption, the run is refused (its units' ± would come from two calibrations);
/// put back, the run resumes.
#[test]
fn a_calibration_beside_the_weights_is_part_of_the_options() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path());
    let weights = dir.path().join("model.safetensors");
    std::fs::copy(repo("models/tv_synth_r18n.safetensors"), &weights).unwrap();
    let calibration = dir.path().join("model.size-calibration.json");
    let shipped = std::fs::read_to_string(repo("models/d2_paper_prn_r18n.size-calibration.json")).unwrap();
    std::fs::write(&calibration, &shipped).unwrap();
    let out = dir.path().join("out");
    let args = |more: &[&str]| -> Vec<String> {
        let base = ["run", "--sequences", &s(&seqs), "--weights", &s(&weights), "--out", &s(&out)];
        let shard = ["--shard-index", "0", "--shard-count", "3"];
        base.iter().chain(&shard).chain(more).map(|a| a.to_string()).collect()
    };
    let first = args(&[]);
    ok(&seg3d(&first.iter().map(String::as_str).collect::<Vec<_>>()));
    let mut other: serde_json::Value = serde_json::from_str(&shipped).unwrap();
    let factor = &mut other["classes"]["cup"]["factors"][0];
    *factor = (factor.as_f64().expect("the shipped calibration has a cup's width factor") * 2.0).into();
    std::fs::write(&calibration, other.to_string()).unwrap();
    let resume = args(&["--resume"]);
    let resume: Vec<&str> = resume.iter().map(String::as_str).collect();
    fails_with(&resume, 2, "holds another run (other options in");
    std::fs::write(&calibration, &shipped).unwrap();
    let o = seg3d(&resume);
    ok(&o);
    assert!(text(&o).contains("(0 to do, 2 done before)"), "{}", text(&o));
}

#[test]
fn a_failed_frame_is_in_the_manifest_as_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path());
    std::fs::write(seqs.join("sequence_0001/depth/000001.png"), b"not a png").unwrap();
    let out = dir.path().join("out");
    let o = run(&seqs, &out, &[]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let (code, t) = merge(&out);
    assert_eq!(code, Some(2), "{t}");
    assert!(t.contains("5 of 6 units done") && t.contains("1 failed"), "{t}");
    assert!(t.contains("failed (bad input, shard 0 of 1): sequence_0001/000001:"), "{t}");
    assert!(!out.join("sequence_0001/.000001.partial").exists() && !out.join("sequence_0001/000001").exists());
}

#[test]
fn bad_shards_lists_and_manifests_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path());
    let out = s(&dir.path().join("out"));
    let w = repo("models/tv_synth_r18n.safetensors");
    let base = ["run", "--sequences", &s(&seqs), "--weights", &w, "--out", &out];
    fails_with(
        &[&base[..], &["--shard-index", "3", "--shard-count", "3"]].concat(),
        2,
        "--shard-index 3 is not below --shard-count 3",
    );
    fails_with(&[&base[..], &["--shard-count", "2"]].concat(), 2, "--shard-count needs --shard-index");
    fails_with(&[&base[..], &["--shard-index", "1"]].concat(), 2, "--shard-count");
    fails_with(&[&base[..], &["--results", "coco"]].concat(), 2, "--results writes one file for a whole run");
    let frame = repo("data/sample/color.png");
    let one = ["run", "--color", &frame, "--depth", &frame, "--camera", &frame, "--weights", &w, "--out", &out];
    fails_with(&[&one[..], &["--resume"]].concat(), 2, "split a set of frames; give --sequences");

    let list = dir.path().join("list.txt");
    std::fs::write(&list, "seqs/sequence_0000\nseqs/nope\n").unwrap();
    let listed = ["run", "--sequences", &s(&list), "--weights", &w, "--out", &out];
    fails_with(&listed, 2, "list.txt line 2:");
    fails_with(
        &["run", "--sequences", &s(&seqs.join("sequence_0000")), "--weights", &w, "--out", &out],
        2,
        "is one sequence",
    );

    // The scheduler's variables.
    let env_run = |vars: &[(&str, &str)]| {
        let mut c = Command::new(cli::bin());
        c.args(base).env("XDG_RUNTIME_DIR", "/tmp/seg3d-xdg");
        for (k, v) in vars {
            c.env(k, v);
        }
        c.output().unwrap()
    };
    let o = env_run(&[("JOB_COMPLETION_INDEX", "1")]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("a Kubernetes Indexed Job) but the shard count is not; pass --shard-count"),
        "{}",
        text(&o)
    );
    let gaps = [
        ("SLURM_ARRAY_TASK_ID", "4"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_MAX", "6"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
    ];
    let o = env_run(&gaps);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("the Slurm array is not one range of ids (3 tasks from 0 to 6)"), "{}", text(&o));
    let o = env_run(&[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_MAX", "2")]);
    ok(&o);
    assert!(text(&o).contains("shard 1 of 3: units 2..4 of 6"), "{}", text(&o));

    // merge of a folder that is no sharded run, and of a damaged manifest.
    fails_with(&["merge", &s(dir.path())], 2, "plan.json");
    let manifest = dir.path().join("out/manifest/shard-0001-of-0003.jsonl");
    let kept = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, format!("garbage\n{kept}")).unwrap();
    fails_with(&["merge", &out], 2, "shard-0001-of-0003.jsonl line 1: not a manifest record");
}

#[test]
fn map_shards_whole_sequences() {
    let dir = tempfile::tempdir().unwrap();
    let seqs = sequences(dir.path());
    let map = |out: &Path, more: &[&str]| {
        let names = "ball,bottle,book,cup,box";
        let base = ["map", "--sequences", &s(&seqs), "--labels", "labels", "--class-names", names, "--min-views", "1"];
        seg3d(&[&base[..], &["--out", &s(out)], more].concat())
    };
    let reference = dir.path().join("reference");
    ok(&map(&reference, &[]));
    let out = dir.path().join("sharded");
    for i in ["0", "1"] {
        let o = map(&out, &["--shard-index", i, "--shard-count", "2"]);
        ok(&o);
        assert!(text(&o).contains(&format!("shard {i} of 2: sequences")), "{}", text(&o));
    }
    assert!(out.join("sequence_0002/objects.json").is_file() && out.join("sequence_0002/done.json").is_file());
    assert_same_outputs(&reference, &out, 3 * 8);
    let (code, t) = merge(&out);
    assert_eq!(code, Some(0), "{t}");
    assert!(t.contains("3 of 3 units done (6 frames"), "{t}");
    std::fs::remove_dir_all(out.join("sequence_0001")).unwrap();
    let o = map(&out, &["--resume"]);
    ok(&o);
    assert!(text(&o).contains("(1 to do, 2 done before)"), "{}", text(&o));
    assert_same_outputs(&reference, &out, 3 * 8);
    let one = ["map", "--sequence", &s(&seqs.join("sequence_0000")), "--camera", "c", "--poses", "p", "--labels", "l"];
    fails_with(
        &[&one[..], &["--out", &s(&dir.path().join("x")), "--resume"]].concat(),
        2,
        "a map shards whole sequences",
    );
}

/// The Indexed Job passes its completion count to seg3d (Kubernetes does not), retries each
/// index on its own and never retries bad input.
#[test]
fn the_kubernetes_job_passes_its_count_and_retries_per_index() {
    let yaml = std::fs::read_to_string(repo("deploy/k8s/seg3d-shards.yaml")).unwrap();
    let value = |key: &str| {
        let line = yaml.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("no {key}"));
        line.trim_start()[key.len()..].split_whitespace().next().unwrap().to_string()
    };
    assert_eq!(value("completionMode:"), "Indexed");
    assert_eq!(value("completions:"), value("- --shard-count="), "completions and --shard-count differ");
    assert!(value("backoffLimitPerIndex:").parse::<u32>().unwrap() > 0);
    assert_eq!(value("restartPolicy:"), "Never");
    assert!(yaml.contains("action: FailIndex\n        onExitCodes: {containerName: seg3d, operator: In, values: [2]}"));
    assert!(yaml.contains("- --resume"));
}
