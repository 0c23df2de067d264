#!/usr/bin/env python3
"""The object map's figures (issue 28): held-out synthetic sequences in the paper's setting.

Makes `--count` sequences with `seg3d synth --sequence` (half orbits, half hand-held paths;
`--frames` frames each, 640x480, the paper's preset with its Kinect-like noise, seed 9200:
never used in training, nor in tuning the map, which used seed 9100), maps each with `seg3d map --ground-truth` under three conditions and
prints one table per condition:

- `gt`: ground-truth masks (label images), exact poses: what the fusion can do;
- `predicted`: the shipped paper-setting model's masks, exact poses;
- `pose-noise`: predicted masks, poses with 1 cm and 1 degree of noise (`--pose-noise 0.01 1`);
- `pose-drift`: predicted masks, poses drifting 1 mm and 0.1 degree a frame (`--pose-drift
  0.001 0.1`: 6 cm and 6 degrees off by frame 60), what the map does when the poses are wrong;
- `occluded`: predicted masks, hand-held paths with `--occluded` (one object behind two
  upright books, at least 30 % hidden in every frame that shows it; the arc narrowed to 60-80
  degrees so that this holds);
- `occluded-gt`: the same sequences with their true masks (the model misses the hidden cup).

Figures: objects seen unoccluded in 5+ frames found exactly once (share), fragmented, merged,
missed, false objects, id switches; fused |width| and |height| error pooled (median, p90) over
objects found once; the same for objects hidden 30 %+ in every view; the share of errors
within the stated 90 % interval; the median error against the number of views fused; the
map's own time per frame (association + fusion) against the detector's; the map's memory.

    benches/map_figures.py [--count 20] [--frames 60] [--work /tmp/seg3d-map-figures]
"""
import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "models" / "d2_paper_prn_r18n.safetensors"
SEED = 9200


def pct(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    k = (len(v) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


EXTRA = {
    "pose-noise": ["--pose-noise", "0.01", "1"],
    "pose-drift": ["--pose-drift", "0.001", "0.1"],
    "occluded": ["--occluded"],
}


def synth(seg3d, work, count, frames, cond):
    cond = cond.removesuffix("-gt")
    error = EXTRA.get(cond, [])
    out = work / ("sequences_" + cond if error else "sequences")
    if out.exists():
        return sorted(out.glob("sequence_*"))
    half = 0 if cond == "occluded" else count // 2
    for path, first, n in (("orbit", 0, half), ("handheld", half, count - half)):
        if n == 0:
            continue
        cmd = [seg3d, "synth", "--sequence", path, "--frames", str(frames), "--preset", "paper", "--noise",
               "--seed", str(SEED), "--first", str(first), "--count", str(n), "--out", str(out), "--force"]
        cmd += error
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return sorted(out.glob("sequence_*"))


def map_one(seg3d, seq, out, masks):
    gt = json.loads((seq / "ground_truth.json").read_text())
    cmd = [seg3d, "map", "--sequence", str(seq), "--camera", str(seq / "camera.json"), "--poses",
           str(seq / "poses.txt"), "--ground-truth", str(seq), "--out", str(out), "--force"]
    if masks == "gt":
        cmd += ["--labels", str(seq / "labels"), "--class-names", ",".join(gt["class_names"])]
    else:
        cmd += ["--weights", str(MODEL)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return json.loads((out / "objects.json").read_text()), json.loads((out / "score.json").read_text())


def report(name, runs):
    truths = [t for _, s in runs for t in s["truths"]]
    eligible = [t for t in truths if t["counts_for_found_once"]]
    outcome = lambda o: sum(t["outcome"] == o for t in eligible)
    found = [t for t in truths if t["fused_whd_mm"] is not None]
    err = lambda t, i: abs(t["fused_whd_mm"][i] - t["true_whd_mm"][i])
    pooled = [err(t, i) for t in found for i in (0, 1)]
    occl = [err(t, i) for t in found if t["hidden_in_every_view"] for i in (0, 1)]
    within = [err(t, i) <= t["uncertainty_mm"][i] for t in found for i in (0, 1)]
    ratios = [o["median_timings_ms"]["map_ms"] / o["median_timings_ms"]["detect_ms"]
              for o, _ in runs if o["median_timings_ms"]["detect_ms"] > 0]
    mem = max(o["memory_bytes"] for o, _ in runs)
    n = max(len(eligible), 1)
    print(f"\n## {name}: {len(runs)} sequences, {len(truths)} true objects, {len(eligible)} seen unoccluded in 5+ frames\n")
    print("| figure | value |\n|---|---|")
    print(f"| found exactly once | {outcome('found_once')} of {len(eligible)} ({100 * outcome('found_once') / n:.0f} %) |")
    print(f"| fragmented / merged / missed | {outcome('fragmented')} / {outcome('merged')} / {outcome('missed')} |")
    print(f"| false objects | {sum(len(s['false_objects']) for _, s in runs)} |")
    print(f"| id switches (all true objects) | {sum(t['id_switches'] for t in truths)} |")
    print(f"| fused \\|W\\|,\\|H\\| error, median / p90 | {pct(pooled, .5):.1f} / {pct(pooled, .9):.1f} mm ({len(pooled)} sizes) |")
    print(f"| hidden 30 %+ in every view, median / p90 | {pct(occl, .5):.1f} / {pct(occl, .9):.1f} mm ({len(occl)} sizes) |")
    print(f"| within the stated 90 % interval | {100 * sum(within) / max(len(within), 1):.0f} % |")
    if ratios:
        print(f"| map time / detector time per frame, median | {100 * statistics.median(ratios):.0f} % |")
    print(f"| largest map, heap bytes of the voxel grids | {mem / 1e6:.1f} MB |")
    curve = {}
    for t in found:
        for views, ew, eh in t["error_by_views"]:
            curve.setdefault(views, []).extend([ew, eh])
    if curve:
        print("\n| views fused | " + " | ".join(str(v) for v in sorted(curve)) + " |")
        print("|---|" + "---|" * len(curve))
        print("| median \\|W\\|,\\|H\\| error, mm | " + " | ".join(f"{pct(curve[v], .5):.1f}" for v in sorted(curve)) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--work", type=Path, default=Path("/tmp/seg3d-map-figures"))
    ap.add_argument("--seg3d", default=str(ROOT / "target" / "debug" / "seg3d"))
    ap.add_argument("--conditions", default="gt,predicted,pose-noise,pose-drift,occluded,occluded-gt")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    for cond in a.conditions.split(","):
        seqs = synth(a.seg3d, a.work, a.count, a.frames, cond)
        masks = "gt" if cond in ("gt", "occluded-gt") else "predicted"
        runs = [map_one(a.seg3d, s, a.work / "maps" / cond / s.name, masks) for s in seqs]
        report(cond, runs)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
