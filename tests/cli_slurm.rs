//! `seg3d run` sharded by a real Slurm: a one-node cluster on the loopback (slurmctld, slurmd
//! and munged as root, started by tests/slurm/cluster.sh), the job array of
//! deploy/slurm/seg3d-array.sbatch over four small synthetic sequences. The union of the
//! shards equals an unsharded run bit for bit (report.json's `timings_ms` aside, the one field
//! that measures time); a task cancelled mid-way with scancel, then the array resubmitted
//! (the script always resumes), loses and duplicates nothing.
//!
//! Needs root and Debian's slurm-wlm and munge (scripts/test.sh installs them); without them
//! it fails and says what to run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

#[path = "common/cli.rs"]
mod cli;
#[path = "common/shard_outputs.rs"]
mod shard_outputs;

use cli::{ok, s, seg3d, text};
use shard_outputs::{assert_same_outputs, count, files, records};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The cluster, stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: String,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        // A port of this process's own, so that a stale cluster of an earlier run is no clash.
        let port = 20000 + (std::process::id() % 20000) as u16 / 2 * 2;
        let o = Command::new(repo("tests/slurm/cluster.sh"))
            .args(["start", &s(dir)])
            .env("SEG3D_SLURM_PORT", port.to_string())
            .output()
            .expect("bash runs tests/slurm/cluster.sh");
        assert!(
            o.status.success(),
            "the one-node Slurm cluster did not start; this test needs root and slurm-wlm and munge (run the tests \
             as root with scripts/test.sh, which installs them: apt-get install -y slurm-wlm munge):\n{}",
            text(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        let conf = out.trim().strip_prefix("export SLURM_CONF=").expect("cluster.sh prints SLURM_CONF").to_string();
        Cluster { dir: dir.to_path_buf(), conf }
    }

    /// Runs a Slurm client command against this cluster.
    fn slurm(&self, program: &str, args: &[&str]) -> Output {
        Command::new(program).args(args).env("SLURM_CONF", &self.conf).output().expect("the Slurm client runs")
    }

    /// Submits the array script with `array` (sbatch's --array) over `sequences` into `out`.
    fn submit(&self, array: &str, sequences: &Path, out: &Path, logs: &Path) -> String {
        let export = format!(
            "ALL,SEG3D_BIN={},SEG3D_SEQUENCES={},SEG3D_OUT={},SEG3D_WEIGHTS={}",
            cli::bin(),
            s(sequences),
            s(out),
            s(&repo("models/tv_synth_r18n.safetensors"))
        );
        let o = self.slurm(
            "sbatch",
            &[
                "--parsable",
                &format!("--array={array}"),
                &format!("--output={}/seg3d-%A_%a.out", s(logs)),
                &format!("--export={export}"),
                &s(&repo("deploy/slurm/seg3d-array.sbatch")),
            ],
        );
        assert!(o.status.success(), "sbatch failed:\n{}", text(&o));
        String::from_utf8_lossy(&o.stdout).trim().split(';').next().unwrap().to_string()
    }

    /// Whether any task of `job` is pending or running.
    fn queued(&self, job: &str) -> bool {
        let o = self.slurm("squeue", &["-h", "-r", "-j", job, "-o", "%i %T"]);
        !String::from_utf8_lossy(&o.stdout).trim().is_empty()
    }

    /// Waits until every task of `job` has ended.
    fn wait(&self, job: &str, logs: &Path) {
        let t0 = Instant::now();
        while self.queued(job) {
            assert!(
                t0.elapsed() < Duration::from_secs(300),
                "job {job} still queued after 300 s\n{}",
                self.diagnose(logs)
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Each task of `job` with its state and exit code, from the job completion log.
    fn states(&self, job: &str) -> BTreeMap<u32, (String, String)> {
        let log = std::fs::read_to_string(self.dir.join("logs/jobcomp.txt")).unwrap_or_default();
        let mut states = BTreeMap::new();
        for line in log.lines() {
            let field = |k: &str| {
                line.split_whitespace().find_map(|f| f.strip_prefix(&format!("{k}="))).unwrap_or("").to_string()
            };
            if field("ArrayJobId") == job {
                states.insert(field("ArrayTaskId").parse().unwrap(), (field("JobState"), field("ExitCode")));
            }
        }
        states
    }

    /// The daemons' logs and the tasks' logs, for a failure message.
    fn diagnose(&self, logs: &Path) -> String {
        let mut t = String::new();
        for f in ["logs/slurmctld.log", "logs/slurmd.log"] {
            let log = std::fs::read_to_string(self.dir.join(f)).unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(15).collect();
            t += &format!("--- {f} (last lines)\n{}\n", tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
        }
        for e in std::fs::read_dir(logs).into_iter().flatten().flatten() {
            t += &format!("--- {}\n{}\n", e.path().display(), std::fs::read_to_string(e.path()).unwrap_or_default());
        }
        t
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(repo("tests/slurm/cluster.sh")).args(["stop", &s(&self.dir)]).output();
    }
}

#[test]
fn a_slurm_array_equals_an_unsharded_run_and_a_cancelled_task_resumes() {
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let cluster = Cluster::start(&dir.path().join("cluster"));
    let started = t0.elapsed();

    // Four sequences of five 320x240 frames: 20 units.
    let seqs = dir.path().join("seqs");
    let args = ["synth", "--sequence", "orbit", "--frames", "5", "--size", "320x240", "--seed", "3", "--count", "4"];
    ok(&seg3d(&[&args[..], &["--out", &s(&seqs)]].concat()));
    let weights = s(&repo("models/tv_synth_r18n.safetensors"));
    let reference = dir.path().join("reference");
    ok(&seg3d(&["run", "--sequences", &s(&seqs), "--weights", &weights, "--out", &s(&reference)]));

    // The array, four tasks of five frames each.
    let (out, logs) = (dir.path().join("sharded"), dir.path().join("logs"));
    std::fs::create_dir_all(&logs).unwrap();
    let job = cluster.submit("0-3", &seqs, &out, &logs);
    cluster.wait(&job, &logs);
    let states = cluster.states(&job);
    let done = ("COMPLETED".to_string(), "0:0".to_string());
    assert!(states.len() == 4 && states.values().all(|s| *s == done), "{states:?}\n{}", cluster.diagnose(&logs));
    assert_same_outputs(&reference, &out, 20 * 8);
    let o = seg3d(&["merge", &s(&out)]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stdout).contains("20 of 20 units done"), "{}", text(&o));
    let first_array = t0.elapsed();

    // Two tasks of ten frames, one at a time; task 0 cancelled once it has written two.
    let (out, logs) = (dir.path().join("cancelled"), dir.path().join("logs-cancelled"));
    std::fs::create_dir_all(&logs).unwrap();
    let job = cluster.submit("0-1%1", &seqs, &out, &logs);
    let manifest = out.join("manifest/shard-0000-of-0002.jsonl");
    let t = Instant::now();
    while std::fs::read_to_string(&manifest).map_or(0, |m| m.lines().count()) < 2 {
        assert!(t.elapsed() < Duration::from_secs(120), "task 0 wrote no two units\n{}", cluster.diagnose(&logs));
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = cluster.slurm("scancel", &[&format!("{job}_0")]);
    assert!(o.status.success(), "scancel: {}", text(&o));
    cluster.wait(&job, &logs);
    let states = cluster.states(&job);
    assert_eq!(states.get(&0).map(|s| s.0.as_str()), Some("CANCELLED"), "{states:?}");
    assert_eq!(states.get(&1), Some(&done), "{states:?}");
    let before = count(&records(&out), "done");
    assert!(
        (2..10).contains(&before.keys().filter(|u| u.as_str() < "sequence_0002").count()),
        "task 0 was to be cancelled mid-way, it did {:?}",
        before
    );
    let o = seg3d(&["merge", &s(&out)]);
    assert_eq!(o.status.code(), Some(6), "merge of a cancelled run: {}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("missing: sequence_0001/000004"), "{}", text(&o));

    // Resubmitted: the script resumes.
    let job = cluster.submit("0-1", &seqs, &out, &logs);
    cluster.wait(&job, &logs);
    let states = cluster.states(&job);
    assert!(states.len() == 2 && states.values().all(|s| *s == done), "{states:?}\n{}", cluster.diagnose(&logs));
    assert_same_outputs(&reference, &out, 20 * 8);
    let all = records(&out);
    let written = count(&all, "done");
    assert_eq!(written.len(), 20, "every unit written: {written:?}");
    assert!(written.values().all(|&n| n == 1), "no unit written twice: {written:?}");
    let skipped = count(&all, "skipped");
    assert_eq!(
        skipped.keys().collect::<Vec<_>>(),
        before.keys().collect::<Vec<_>>(),
        "the resumed tasks skip what was done"
    );
    let o = seg3d(&["merge", &s(&out)]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stdout).contains("20 of 20 units done (20 frames"), "{}", text(&o));
    let partial: Vec<_> = files(&out).into_iter().filter(|p| s(p).contains(".partial")).collect();
    assert!(partial.is_empty(), "partial folders left: {partial:?}");
    eprintln!(
        "slurm test: cluster up in {:.1} s, first array done at {:.1} s, all done in {:.1} s",
        started.as_secs_f64(),
        first_array.as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
}
