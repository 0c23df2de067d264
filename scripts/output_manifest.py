#!/usr/bin/env python3
"""The SHA-256 of everything seg3d writes for a fixed set of inputs: the check that a change
which should not change behaviour (a move of code between files or crates) changed none.

    python3 scripts/output_manifest.py --seg3d target/debug/seg3d > before.txt
    # ... the change, rebuilt ...
    python3 scripts/output_manifest.py --seg3d target/debug/seg3d > after.txt
    diff before.txt after.txt && echo "outputs byte-identical"

It runs, in a scratch folder with relative output paths (so that paths written into the
outputs are the same from run to run):
  - `run` on data/sample with the seeded PointRend fixture, and on the TUM desk frame with the
    seeded torchvision fixture;
  - `detect` on data/sample;
  - `demo` (the paper's setting, 2 scenes) and `demo --tabletop`;
  - `synth` of 3 scenes and `eval` of the shipped Mask R-CNN on them.
and prints one line per output file, `sha256  command/relative/path`, then one line per
command's stdout. Only what differs by nature from run to run is left out: the timings,
that is the `timings_ms` objects and the numbers under keys ending in `_ms` of the JSON files
(re-serialised with sorted keys once they are removed), and every duration (`354 ms`,
`3.4 s`) in stdout; every other byte counts. Exits non-zero if a command fails.
Compare manifests made on the same CPU with the same kernel path: the model's outputs are
deterministic there (two runs give the same 220 lines), but the AVX2 and scalar paths round
differently in the last bits (`SEG3D_CPU_ISA=scalar` changes 29 of the 220 on an AMD EPYC).
Needs only Python's standard library and a built seg3d.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DURATION = re.compile(r"\b\d+(\.\d+)? (ms|s)\b")


def commands() -> list[tuple[str, list[str]]]:
    sample = REPO / "data" / "sample"
    tum = REPO / "data" / "rgbd" / "tum_desk"
    fx = REPO / "tests" / "fixtures"
    return [
        ("run_sample", ["run", "--color", str(sample / "color.png"), "--depth", str(sample / "depth.png"),
                        "--camera", str(sample / "camera.json"), "--weights", str(fx / "d2_prn.safetensors"),
                        "--score-thresh", "0.18", "--out", "run_sample"]),
        ("run_tum", ["run", "--color", str(tum / "color.png"), "--depth", str(tum / "depth.png"),
                     "--camera", str(tum / "camera.json"), "--weights", str(fx / "tv_r18n.safetensors"),
                     "--out", "run_tum"]),
        ("detect_sample", ["detect", "--color", str(sample / "color.png"), "--weights", str(fx / "d2_prn.safetensors"),
                           "--out", "detect_sample"]),
        ("demo_paper", ["demo", "--scenes", "2", "--out", "demo_paper"]),
        ("demo_tabletop", ["demo", "--tabletop", "--out", "demo_tabletop"]),
        ("synth", ["synth", "--out", "synth", "--seed", "7", "--count", "3", "--size", "320x240", "--distance", "1", "3",
                   "--noise"]),
        ("eval", ["eval", "--scenes", "synth", "--weights", str(REPO / "models" / "tv_synth_r18n.safetensors"),
                  "--out", "eval/eval.json", "--write-predictions", "eval/predictions.json"]),
    ]


def without_timings(v):
    if isinstance(v, dict):
        return {k: without_timings(x) for k, x in v.items()
                if k != "timings_ms" and not (k.endswith("_ms") and isinstance(x, (int, float)))}
    if isinstance(v, list):
        return [without_timings(x) for x in v]
    return v


def digest(path: Path) -> str:
    data = path.read_bytes()
    if path.suffix == ".json":
        data = json.dumps(without_timings(json.loads(data)), sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seg3d", default=str(REPO / "target" / "debug" / "seg3d"), help="the binary (default %(default)s)")
    args = ap.parse_args()
    seg3d = Path(args.seg3d).resolve()
    if not seg3d.is_file():
        sys.exit(f"output_manifest.py: {seg3d} does not exist: build with `cargo build --workspace --all-targets`, "
                 "or pass --seg3d BIN")
    env = dict(os.environ, SEG3D_MODELS=str(REPO / "models"))
    with tempfile.TemporaryDirectory(prefix="seg3d-manifest-") as tmp:
        work = Path(tmp)
        (work / "eval").mkdir()
        stdouts = []
        for name, cmd in commands():
            r = subprocess.run([str(seg3d), *cmd], cwd=work, env=env, capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit(f"output_manifest.py: `seg3d {' '.join(cmd)}` failed ({r.returncode}):\n{r.stderr}")
            kept = DURATION.sub("<duration>", r.stdout)
            stdouts.append((name, hashlib.sha256(kept.encode()).hexdigest()))
        for p in sorted(q for q in work.rglob("*") if q.is_file()):
            print(f"{digest(p)}  {p.relative_to(work)}")
        for name, h in stdouts:
            print(f"{h}  stdout of {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
