#!/usr/bin/env python3
"""The note's figures for the shipped models: mask, box and boundary AP, and size errors, on held-out scenes.

Run from the repository root after `cargo build --workspace --all-targets` (plain python3, no
packages; it only runs the seg3d binary and reads the JSON it writes):

    python3 training/figures.py --scenes ~/.cache/seg3d-heldout --work /tmp/seg3d-figures

If --scenes does not exist it is generated first: `seg3d synth --seed 2000 --count 100
--size 320x240 --distance 1 3 --noise` (the training scenes are seed 1000, the demo's scene
seed 7). Then:

* `seg3d eval --weights W` on all scenes for each model (default: the shipped Mask R-CNN
  models/tv_synth_r18n.safetensors and PointRend models/d2_synth_prn_r18n.safetensors; the
  PointRend model also with `--subdivision-steps 0` and `2`): COCO mask, box and boundary AP
  (at the model's own score threshold, 0.05, as COCO evaluation wants every detection) and the
  matched objects' mean mask and boundary IoU, with the standard boundary band (0.02 of the
  diagonal, 8 px) and again with a 2 px band (`--boundary-dilation-ratio 0.005`);
* `seg3d demo --scene S --out W --force` for every scene, with the true masks
  (`--true-masks`) and with each model's (score >= 0.5, matched to the ground truth by mask
  IoU >= 0.5), each with the robust filter (`--filter mad`, the default: median +- max(8 MAD,
  2 cm)) and the mean band (`--filter mean-band`, mean +- 0.3 m), everything else at
  seg3d run's defaults (erode 2 px, fill holes); and the robust filter with a 1 px erosion
  (at 320x240 the default 2 px erosion alone shortens every extent by about 4 px);
* from the demo.json files: the median and 90th percentile of |measured - true| in mm and in
  pixels at the object's distance (error_m * fx / z), for width and height (the extents a
  single view shows), for depth (the visible surface only: a lower bound on the object), and
  over all three.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def default_bin() -> Path:
    target = os.environ.get("CARGO_TARGET_DIR", str(REPO / "target"))
    return Path(target) / "debug" / "seg3d"


def run(cmd: list[str]) -> str:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stdout}{p.stderr}")
    return p.stdout


def is_point_rend(weights: Path) -> bool:
    """Whether the seg3d config in the safetensors header has a PointRend mask head."""
    with weights.open("rb") as f:
        n = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(n))
    config = json.loads(header["__metadata__"]["seg3d_config"])
    return config["mask_head"]["kind"] == "point_rend"


def quantile(xs: list[float], q: float) -> float:
    """Linear interpolation between order statistics (numpy's default)."""
    if not xs:
        return float("nan")
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", type=Path, default=default_bin())
    ap.add_argument("--scenes", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True, help="scratch folder (demo outputs)")
    ap.add_argument("--weights", type=Path, nargs="+",
                    default=[REPO / "models" / "tv_synth_r18n.safetensors",
                             REPO / "models" / "d2_synth_prn_r18n.safetensors"])
    ap.add_argument("--count", type=int, default=100)
    args = ap.parse_args()
    seg3d = str(args.bin)
    if not args.scenes.exists():
        run([seg3d, "synth", "--out", str(args.scenes), "--seed", "2000", "--count", str(args.count),
             "--size", "320x240", "--distance", "1", "3", "--noise"])
    args.work.mkdir(parents=True, exist_ok=True)
    scenes = sorted(p for p in args.scenes.iterdir() if (p / "ground_truth.json").exists())

    def evaluate(source: list[str], tag: str, extra: list[str]) -> dict:
        out = args.work / f"eval_{tag}.json"
        run([seg3d, "eval", "--scenes", str(args.scenes), *source, "--out", str(out), "--force", *extra])
        return json.loads(out.read_text())

    print(f"{'model':<34} {'mask AP':>8} {'AP50':>6} {'AP75':>6} {'box AP':>7} "
          f"{'bnd AP':>7} {'bnd AP 2px':>10} {'matched':>8} {'mask IoU':>8} {'bnd IoU':>8} {'2px IoU':>8}")
    for weights in args.weights:
        variants = [("", [])]
        if is_point_rend(weights):
            variants += [(" steps 0 (7x7)", ["--subdivision-steps", "0"]),
                         (" steps 2 (56x56)", ["--subdivision-steps", "2"])]
        for label, extra in variants:
            tag = weights.stem + label.replace(" ", "_")
            preds = args.work / f"predictions_{tag}.json"
            ev = evaluate(["--weights", str(weights), "--write-predictions", str(preds)], tag, extra)
            # the 2 px band from the same predictions (the model runs once per variant)
            ev2 = evaluate(["--predictions", str(preds)], tag + "_2px", ["--boundary-dilation-ratio", "0.005"])
            m, m2 = ev["matched"], ev2["matched"]
            print(f"{weights.stem + label:<34} {ev['segm']['stats'][0]:>8.3f} {ev['segm']['stats'][1]:>6.3f} "
                  f"{ev['segm']['stats'][2]:>6.3f} {ev['bbox']['stats'][0]:>7.3f} {ev['boundary']['stats'][0]:>7.3f} "
                  f"{ev2['boundary']['stats'][0]:>10.3f} {m['matched_objects']:>4}/{m['objects']:<3} "
                  f"{m['mean_mask_iou_of_matched']:>8.4f} {m['mean_boundary_iou_of_matched']:>8.4f} "
                  f"{m2['mean_boundary_iou_of_matched']:>8.4f}", flush=True)
    print(f"({len(scenes)} held-out scenes; every detection at score >= 0.05 for AP; matched: score >= 0.5, "
          "same class, mask IoU >= 0.5; bnd = boundary at 0.02 of the diagonal (8 px), 2px = at 0.005)")

    configs = [("true masks", ["--true-masks"])]
    configs += [(w.stem, ["--weights", str(w)]) for w in args.weights]
    filters = [
        ("mad (robust)", ["--filter", "mad"]),
        ("mean-band", ["--filter", "mean-band"]),
        ("mad, erode 1", ["--filter", "mad", "--erode", "1"]),
    ]
    print(f"{'masks':<18} {'filter':<13} {'objects':>9}  "
          f"{'W,H mm p50/p90':>15} {'W,H px p50/p90':>15}  {'D mm p50/p90':>14} {'D px p50/p90':>14}  "
          f"{'all mm p50/p90':>15} {'all px p50/p90':>15}")
    for mname, margs in configs:
        for fname, fargs in filters:
            wh_mm, wh_px, d_mm, d_px = [], [], [], []
            matched = total = 0
            for sc in scenes:
                out = args.work / "demo"
                run([seg3d, "demo", "--tabletop", "--scene", str(sc), "--out", str(out), "--force", *margs, *fargs])
                rows = json.loads((out / "demo.json").read_text())["objects"]
                for r in rows:
                    total += 1
                    if r["error_mm"] is None:
                        continue
                    matched += 1
                    e, p = r["error_mm"], r["error_px"]
                    wh_mm += [abs(e[0]), abs(e[1])]
                    wh_px += [abs(p[0]), abs(p[1])]
                    d_mm.append(abs(e[2]))
                    d_px.append(abs(p[2]))
            all_mm, all_px = wh_mm + d_mm, wh_px + d_px

            def f(xs, nd):
                return f"{quantile(xs, 0.5):.{nd}f}/{quantile(xs, 0.9):.{nd}f}"

            print(f"{mname:<18} {fname:<13} {matched:>4}/{total:<4}  "
                  f"{f(wh_mm, 1):>15} {f(wh_px, 2):>15}  {f(d_mm, 1):>14} {f(d_px, 2):>14}  "
                  f"{f(all_mm, 1):>15} {f(all_px, 2):>15}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
