#!/usr/bin/env python3
"""Object-size figures in the paper's setting, as README.md's table gives them.

Runs `seg3d demo --paper` on held-out scenes (100 by default: seed 2001 at the paper's sizes,
seed 2000 at random sizes; neither seed is among the training scenes of
models/d2_paper_prn_r18n) with the model's masks and with the true masks, sensor noise on and
off, and prints one markdown table of the median and 90th-percentile |width, height error| in
mm and in pixels, for unoccluded objects and for occluded or truncated ones, read from each
run's demo.json; then, for the model's masks with noise, the same by class with the share of
errors inside the stated ± (the model's calibrated 90 % interval,
models/d2_paper_prn_r18n.size-calibration.json, made on seeds 3000 and 3001), and issue 31's
goals, each stated as met or not met. Needs only Python's standard library and a built seg3d:

    cargo build --workspace --all-targets
    python3 benches/size_figures.py [--seg3d target/debug/seg3d] [--scenes 100] [--out DIR]

The CPU model does not change these figures (they are sizes, not times), but the scene
generator and the model are deterministic, so a rerun prints the same table.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile


def run(seg3d, out, seed, sizes, scenes, true_masks, noise):
    cmd = [seg3d, "demo", "--paper", "--seed", str(seed), "--index", "0", "--scenes", str(scenes),
           "--sizes", sizes, "--out", out, "--force"]
    if true_masks:
        cmd.append("--true-masks")
    if not noise:
        cmd.append("--no-noise")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "demo.json")) as f:
        return json.load(f)


def cell(s):
    if s is None:
        return "- | - | 0"
    return (f"{s['median_mm']:.1f} mm ({s['median_px']:.2f} px) | {s['p90_mm']:.1f} mm ({s['p90_px']:.2f} px)"
            f" | {s['objects']}")


def quantile(v, q):
    """NumPy's default (linear) quantile, as seg3d's demo computes it."""
    v = sorted(v)
    if not v:
        return None
    pos = q * (len(v) - 1)
    lo, hi = int(pos // 1), int(-(-pos // 1))
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def per_class(d):
    """Per true class over the unoccluded objects: |W|, |H| errors (mm) and how many fell within
    the stated ±."""
    out = {}
    for r in d["objects"]:
        if r["occlusion"] > d["unoccluded_share"] or r["truncated"] or r.get("error_mm") is None:
            continue
        c = out.setdefault(r["class"], {"errors": [], "within": 0})
        for k in (0, 1):
            e = abs(r["error_mm"][k])
            c["errors"].append(e)
            c["within"] += e <= r["uncertainty_mm"][k]
    return out


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seg3d", default=os.path.join(here, "..", "target", "debug", "seg3d"))
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--out", default=None, help="folder for the runs (default a temporary one)")
    a = ap.parse_args()
    if not os.path.isfile(a.seg3d):
        sys.exit(f"{a.seg3d} not found: build it with `cargo build --workspace --all-targets` or pass --seg3d")
    root = a.out or tempfile.mkdtemp(prefix="seg3d-size-figures-")
    print(f"| sizes (seed) | masks | noise | unoccluded median | p90 | n | occluded/truncated median | p90 | n |")
    print("|---|---|---|---|---|---|---|---|---|")
    predicted = {}
    for sizes, seed in [("paper", 2001), ("random", 2000)]:
        for true_masks in [True, False]:
            for noise in [False, True]:
                name = f"{sizes}-{'true' if true_masks else 'model'}-{'noise' if noise else 'clean'}"
                d = run(a.seg3d, os.path.join(root, name), seed, sizes, a.scenes, true_masks, noise)
                if not true_masks and noise:
                    predicted[sizes] = d
                print(f"| {sizes} ({seed}) | {'true' if true_masks else 'predicted'} | {'on' if noise else 'off'} | "
                      f"{cell(d['unoccluded'])} | {cell(d['occluded'])} |", flush=True)
    print(f"\n{a.scenes} scenes per row; runs in {root}")

    # Per class, predicted masks with noise: the goals of issue 31 are on these.
    level = {k: d.get("interval_level") for k, d in predicted.items()}
    print("\nPredicted masks, noise on, unoccluded objects, |width| and |height| errors by class; "
          "`within ±`: the share inside the stated ± "
          f"({'a calibrated %.0f %% interval' % (100 * level['paper']) if level['paper'] else 'the bound'}):\n")
    print("| sizes (seed) | class | median | p90 | within ± | n |")
    print("|---|---|---|---|---|---|")
    classes = {}
    for sizes, d in predicted.items():
        for cls, c in sorted(per_class(d).items()):
            e = c["errors"]
            share = c["within"] / len(e)
            classes.setdefault(cls, []).append((sizes, quantile(e, 0.9), share))
            print(f"| {sizes} ({2001 if sizes == 'paper' else 2000}) | {cls} | {quantile(e, 0.5):.1f} mm | "
                  f"{quantile(e, 0.9):.1f} mm | {100 * share:.0f} % | {len(e) // 2} |")

    def verdict(ok):
        return "met" if ok else "NOT met"

    p, r = predicted["paper"]["unoccluded"], predicted["random"]["unoccluded"]
    print("\nGoals (held-out seeds, predicted masks, noise on, unoccluded objects):")
    print(f"- median <= 1.5 mm: paper {p['median_mm']:.1f} mm, random {r['median_mm']:.1f} mm: "
          f"{verdict(max(p['median_mm'], r['median_mm']) <= 1.5)}")
    print(f"- p90 <= 4 mm (paper sizes): {p['p90_mm']:.1f} mm: {verdict(p['p90_mm'] <= 4.0)}")
    worst = {cls: max(v[1] for v in vals) for cls, vals in classes.items()}
    print("- every class p90 <= 6 mm: " + ", ".join(f"{c} {w:.1f} mm" for c, w in sorted(worst.items()))
          + f": {verdict(all(w <= 6.0 for w in worst.values()))}")
    print(f"- random sizes p90 <= 6 mm: {r['p90_mm']:.1f} mm: {verdict(r['p90_mm'] <= 6.0)}")
    shares = [(cls, s, share) for cls, vals in classes.items() for s, _, share in vals]
    print("- the 90 % interval holds for 85-95 % in every class: "
          + ", ".join(f"{c} ({s}) {100 * sh:.0f} %" for c, s, sh in sorted(shares))
          + f": {verdict(all(0.85 <= sh <= 0.95 for _, _, sh in shares) and level['paper'] is not None)}")


if __name__ == "__main__":
    main()
