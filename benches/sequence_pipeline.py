#!/usr/bin/env python3
"""`seg3d run --sequence` pipelined against `--no-pipeline`, and both against detection alone.

Makes (once) a 100-frame 640x480 orbit sequence in the paper's setting with sensor noise
(`seg3d synth --sequence orbit --frames 100 --preset paper --noise`), then runs the shipped
model models/d2_paper_prn_r18n.safetensors over it in rounds, each round both ways, the order
alternating (sequential first in even rounds, pipelined first in odd ones), because the speed
of a shared machine drifts between minutes and only figures of the same minutes compare.

For each run it reads the frames/s that seg3d prints (frames over the loop's wall time, the
model load excluded), the CPU seconds of the process and its peak resident memory (wait4), and
the mean stage times of the frames' report.json. The detection bound is 1 / (mean detect_ms of
the sequential run of the same round): the rate a run would have if reading, lifting and
writing cost nothing. The CPU bound is cores / (CPU seconds per frame of the sequential run):
no overlap of the stages can beat it. The last column is the most cores that other processes
kept busy during the round's runs: a round beside a build or another benchmark (above about
0.1) measures the machine's load, not seg3d (--wait makes each round wait for a quiet moment
first). Needs only Python's standard library and a built seg3d:

    cargo build --workspace --tests --benches
    python3 benches/sequence_pipeline.py [--seg3d $CARGO_TARGET_DIR/debug/seg3d] [--rounds 3]

It prints one markdown row per round and the medians of the ratios over the quiet rounds, and
with --json writes every run's figures.
"""

import argparse
import glob
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def default_seg3d():
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
    return os.path.join(target, "debug", "seg3d")


def sequence(seg3d, work, frames):
    """The synthetic sequence's folder, made on first use."""
    seqs = os.path.join(work, f"paper_orbit_{frames}")
    seq = os.path.join(seqs, "sequence_0000")
    if not os.path.isdir(seq):
        cmd = [seg3d, "synth", "--sequence", "orbit", "--frames", str(frames), "--preset", "paper", "--noise",
               "--out", seqs, "--force"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return seq


def busy_s():
    """CPU seconds the whole machine has been busy (all cores, /proc/stat), or None."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None
    idle = fields[3] + fields[4]  # idle, iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def run(seg3d, seq, weights, out, pipelined):
    """One run: frames/s, CPU seconds, peak memory, mean stage times, and the cores that other
    processes kept busy meanwhile (a run beside a build is no measurement)."""
    cmd = [seg3d, "run", "--sequence", seq, "--camera", os.path.join(seq, "camera.json"), "--weights", weights,
           "--out", out, "--force"]
    if not pipelined:
        cmd.append("--no-pipeline")
    with tempfile.TemporaryFile() as err:
        t0, b0 = time.monotonic(), busy_s()
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(p.pid, 0)
        wall, b1 = time.monotonic() - t0, busy_s()
        err.seek(0)
        text = err.read().decode(errors="replace")
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"seg3d failed:\n{text}")
    rate = re.search(r"frames written to .* \(([0-9.]+) frames/s\)", text)
    cpu = usage.ru_utime + usage.ru_stime
    reports = [json.load(open(f))["timings_ms"] for f in sorted(glob.glob(os.path.join(out, "*", "report.json")))]
    stages = {k: statistics.mean(r[k] for r in reports) for k in reports[0]}
    return {
        "pipelined": pipelined,
        "frames": len(reports),
        "frames_per_s": float(rate.group(1)),
        "wall_s": wall,
        "cpu_s": cpu,
        "others_cores": None if b0 is None else max(0.0, (b1 - b0 - cpu) / wall),
        "peak_rss_mb": usage.ru_maxrss / 1024,
        "mean_ms": stages,
    }


def wait_quiet(threshold, timeout):
    """Waits (at most `timeout` seconds) for 5 seconds in which the machine is busy with at most
    `threshold` cores; whether it found them."""
    end = time.monotonic() + timeout
    while True:
        b0 = busy_s()
        if b0 is None:
            return False
        time.sleep(5)
        if (busy_s() - b0) / 5 <= threshold:
            return True
        if time.monotonic() > end:
            return False


def others(runs):
    """The load of other processes during a round's runs, as text."""
    loads = [r["others_cores"] for r in runs.values()]
    return "?" if None in loads else f"{max(loads):.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seg3d", default=default_seg3d())
    ap.add_argument("--weights", default=os.path.join(REPO, "models", "d2_paper_prn_r18n.safetensors"))
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "seg3d-sequence-bench"))
    ap.add_argument("--quiet", type=float, default=0.1,
                    help="a round is quiet when other processes kept at most this many cores busy")
    ap.add_argument("--wait", type=float, default=0,
                    help="before each round, wait up to this many seconds for the machine to be quiet")
    ap.add_argument("--json", help="write every run's figures here")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    seq = sequence(a.seg3d, a.work, a.frames)
    cores = os.cpu_count()
    print(f"{a.frames} frames of {seq}, {cores} cores, {a.weights}\n")
    print("| round | sequential frames/s | pipelined frames/s | pipelined / sequential | 1 / detect (frames/s) "
          "| pipelined / (1 / detect) | CPU bound (frames/s) | detect ms seq / pipe | lift + write ms seq / pipe "
          "| others' load (cores) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rounds = []
    for r in range(a.rounds):
        order = [False, True] if r % 2 == 0 else [True, False]
        if a.wait > 0:
            wait_quiet(a.quiet, a.wait)
        runs = {p: run(a.seg3d, seq, a.weights, os.path.join(a.work, "out"), p) for p in order}
        seq_run, pipe = runs[False], runs[True]
        detect_bound = 1e3 / seq_run["mean_ms"]["detect_ms"]
        cpu_bound = cores * seq_run["frames"] / seq_run["cpu_s"]
        back = {k: v["mean_ms"]["lift_ms"] + v["mean_ms"]["write_ms"] for k, v in runs.items()}
        row = {
            "sequential": seq_run,
            "pipelined": pipe,
            "speedup": pipe["frames_per_s"] / seq_run["frames_per_s"],
            "detect_bound": detect_bound,
            "of_detect_bound": pipe["frames_per_s"] / detect_bound,
            "cpu_bound": cpu_bound,
        }
        rounds.append(row)
        print(f"| {r} | {seq_run['frames_per_s']:.2f} | {pipe['frames_per_s']:.2f} | {row['speedup']:.2f} "
              f"| {detect_bound:.2f} | {row['of_detect_bound']:.2f} | {cpu_bound:.2f} "
              f"| {seq_run['mean_ms']['detect_ms']:.0f} / {pipe['mean_ms']['detect_ms']:.0f} "
              f"| {back[False]:.0f} / {back[True]:.0f} | {others(runs)} |", flush=True)
    quiet = [r for r in rounds if all((r[k]["others_cores"] or 0.0) <= a.quiet for k in ["sequential", "pipelined"])]
    if quiet:
        print(f"\nmedians of the {len(quiet)} quiet rounds (others' load at most {a.quiet} cores):")
    else:
        quiet = rounds
        print(f"\nno round was quiet (others' load at most {a.quiet} cores); medians of all, measuring the load:")
    med = {k: statistics.median(r[k] for r in quiet) for k in ["speedup", "of_detect_bound"]}
    print(f"pipelined / sequential: {med['speedup']:.2f}; pipelined / (1 / detect): "
          f"{med['of_detect_bound']:.2f} (goal: at least 0.95)")
    rss = {k: statistics.median(r[k]["peak_rss_mb"] for r in quiet) for k in ["sequential", "pipelined"]}
    print(f"peak resident memory: sequential {rss['sequential']:.0f} MB, pipelined {rss['pipelined']:.0f} MB")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"cores": cores, "frames": a.frames, "rounds": rounds}, f, indent=1)


if __name__ == "__main__":
    main()
