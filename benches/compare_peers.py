#!/usr/bin/env python3
"""seg3d against the Python stacks, on the same machine, in one go (issue 8).

Runs the same full-size weights on the same image through

  torch   torchvision's Mask R-CNN (R50-FPN, COCO layout), torch eager, stage by stage
  ort     ONNX Runtime (CPU) on torchvision's ONNX export of that model, end to end only
  prn     the PyTorch PointRend reference (tests/reference/detectron2_ref), stage by stage
  seg3d   seg3d's stage_times benchmark (cargo bench, or --seg3d-bin) on each --backends backend

checks that every side found the same detections as its reference (torch for ort and for
seg3d's Mask R-CNN, prn for seg3d's PointRend: same count, each reference detection matched
one to one with the same label, box IoU >= 0.99, score within 1e-3; when the reference side is
left out, against the reference's cached run from the preparation), and prints per model
and per N detections a Markdown table: the median of --runs runs per stage and end to end,
the ratio seg3d / each peer, peak resident memory and threads of each side. A side whose
check fails gets no times, only the reason.

Run from the repository root, on an idle machine:

    $SEG3D_REF_VENV/bin/pip install -r benches/requirements.txt
    export CARGO_TARGET_DIR=$HOME/.cache/seg3d-target
    $SEG3D_REF_VENV/bin/python benches/compare_peers.py                # everything (long)
    $SEG3D_REF_VENV/bin/python benches/compare_peers.py --quick        # smoke test: 1 run, N=10
    ... --sides torch,ort --detections 100 --runs 7 --backends flex,ndarray --json out.json
    ... --alternate 5          # seg3d's PointRend / Mask R-CNN, the two in turn, 5 rounds per N
    ... --alternate-ort 5      # Mask R-CNN: ONNX Runtime and seg3d flex in turn, 5 rounds per N

Inputs: the TUM desk frame (640x480, resized by both models to 800x1067) from
$SEG3D_SAMPLE_DATA or data/rgbd of the repository (tum_desk/color.png); the script stops with an
error when it is absent. ``--images tum,sample`` adds the repository's data/sample/color.png.

The first run builds, into the cache folder (--cache, default $SEG3D_BENCH_CACHE or
~/.cache/seg3d-bench; outside the repository, about 0.9 GB in all):
  * tv_r50_fpn_coco.safetensors, d2_pointrend_r50_fpn_3x_coco.safetensors: full-size seeded
    weights (about 170 MB each, a few minutes each; benches/peer_weights.py says how) as
    seg3d weights files (float32 state_dict + {"seg3d_config": ...} metadata);
  * <name>.json: per image and N the score threshold (midway between the N-th and the
    (N+1)-th score of an uncapped reference run) that every side is given together with
    max detections = N, so all keep the same N detections;
  * tv_r50_fpn_coco_<image>_n<N>.onnx: the ONNX export per (image, N) (threshold and cap baked in).

Each side runs in its own subprocess (peer_sides.py, or cargo bench), so their memory does
not mix: peak RSS is the child's ru_maxrss from wait4 (seg3d: the peak_rss_kb its benchmark
reports, since cargo's own process sits in between). Threads: --threads (default: all CPUs)
for torch (set_num_threads), ONNX Runtime (intra_op_num_threads) and seg3d (RAYON_NUM_THREADS);
each side reports the count it ran with.
Python's requirements: benches/requirements.txt (not needed by cargo test or CI).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SIDES = ["torch", "ort", "prn", "seg3d"]
STAGES = ["preprocess", "backbone", "fpn", "backbone_fpn", "rpn", "box_roi_align", "box_head", "box_post",
          "mask_roi_align", "mask_head", "paste"]
STAGE_LABEL = {"backbone_fpn": "backbone + FPN", "mask_head": "mask head", "box_post": "box post-processing",
               "box_roi_align": "box RoIAlign", "mask_roi_align": "mask RoIAlign", "box_head": "box head",
               "paste": "paste masks", "preprocess": "preprocess", "backbone": "backbone (body)", "fpn": "FPN",
               "rpn": "RPN"}
MIN_IOU = 0.99
MAX_SCORE_DIFF = 1e-3
TV_NAME = "tv_r50_fpn_coco"
PRN_NAME = "d2_pointrend_r50_fpn_3x_coco"


def say(msg: str) -> None:
    print(f"[compare_peers {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def die(msg: str, code: int = 2) -> None:
    print(f"\n*** compare_peers: {msg}\n", file=sys.stderr, flush=True)
    sys.exit(code)


# ------------------------------------------------------------------------------ subprocesses


def run_child(cmd: list, env=None, cwd=REPO) -> tuple[int, int, float]:
    """Runs cmd (stdout/stderr passed through to stderr); returns (exit code, peak RSS in kB
    of the child and its descendants, wall seconds)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=sys.stderr, stderr=sys.stderr)
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, int(ru.ru_maxrss), time.perf_counter() - t0


def python_side(args, side: str, image: Path, n: int) -> dict:
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "out.json"
        cmd = [sys.executable, str(HERE / "peer_sides.py"), side, "--cache", str(args.cache), "--image", str(image),
               "--n", str(n), "--runs", str(args.runs), "--warmup", str(args.warmup), "--threads", str(args.threads),
               "--out", str(out)]
        say(f"{side}: N={n}, {image.parent.name}/{image.name}, {args.warmup} warm-up + {args.runs} runs")
        rc, rss, wall = run_child(cmd)
        if rc != 0 or not out.exists():
            return {"error": f"{side} side failed (exit {rc})"}
        rec = json.loads(out.read_text())
    rec["peak_rss_kb"] = rss
    rec["wall_s"] = wall
    return rec


def seg3d_side(args, model: str, backend: str, image: Path, n: int, thresh: float) -> dict:
    weights = args.cache / f"{model}.safetensors"
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "out.json"
        runner = [str(args.seg3d_bin), "--bench"] if args.seg3d_bin else \
            ["cargo", "bench", "--workspace", "--bench", "stage_times", "--"]
        cmd = runner + ["--weights", str(weights), "--image", str(image), "--max-detections", str(n), "--score-thresh", repr(thresh),
               "--backend", backend, "--warmup", str(args.warmup), "--runs", str(args.runs), "--json", str(out)]
        say(f"seg3d {backend}: {model}, N={n}, {image.parent.name}/{image.name}")
        rc, rss, wall = run_child(cmd, env=seg3d_env(args))
        if rc != 0 or not out.exists():
            return {"error": f"seg3d {backend} failed (exit {rc})"}
        rec = json.loads(out.read_text())
    rec["side"] = f"seg3d-{backend}"
    rec["wait4_rss_kb"] = rss  # includes cargo itself; the table uses the benchmark's own peak_rss_kb
    rec["wall_s"] = wall
    return rec


def seg3d_env(args) -> dict:
    env = dict(os.environ)
    env.setdefault("CARGO_TARGET_DIR", str(Path.home() / ".cache" / "seg3d-target"))
    env["RAYON_NUM_THREADS"] = str(args.threads)  # flex's pool; stage_times reports it as its threads
    return env


def build_seg3d(args) -> None:
    """Compiles the benchmark once, before anything is timed (its compile is not a side's run)."""
    if shutil.which("cargo") is None:
        die("cargo not found: install Rust or leave seg3d out (--sides torch,ort,prn)")
    say("building seg3d's stage_times benchmark (cargo bench --no-run)")
    rc, _, _ = run_child(["cargo", "bench", "--workspace", "--bench", "stage_times", "--no-run"], env=seg3d_env(args))
    if rc != 0:
        die(f"cargo bench --bench stage_times --no-run failed (exit {rc})")


# ------------------------------------------------------------------------------ checks


def iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def compare(ref: list, got: list) -> dict:
    """One-to-one matching: each reference detection (by descending score) takes the unmatched
    detection with the same label and the largest IoU. Returns ok, worst IoU / score diff, why."""
    res = {"ref_count": len(ref), "count": len(got), "worst_iou": None, "worst_score_diff": None}
    if len(ref) != len(got):
        return dict(res, ok=False, why=f"{len(got)} detections, reference {len(ref)}")
    free = list(range(len(got)))
    worst_iou, worst_ds, bad = 1.0, 0.0, []
    for i, r in sorted(enumerate(ref), key=lambda t: -t[1]["score"]):
        cands = [(iou(r["box"], got[j]["box"]), j) for j in free if got[j]["label"] == r["label"]]
        if not cands:
            bad.append(f"reference detection {i} (label {r['label']}, score {r['score']:.4f}) unmatched")
            continue
        best, j = max(cands)
        free.remove(j)
        ds = abs(r["score"] - got[j]["score"])
        worst_iou, worst_ds = min(worst_iou, best), max(worst_ds, ds)
        if best < MIN_IOU or ds > MAX_SCORE_DIFF:
            bad.append(f"detection {i} (label {r['label']}): IoU {best:.4f}, score diff {ds:.2e}")
    res.update(worst_iou=worst_iou, worst_score_diff=worst_ds)
    if bad:
        return dict(res, ok=False, why="; ".join(bad[:3]) + (f" (+{len(bad) - 3} more)" if len(bad) > 3 else ""))
    return dict(res, ok=True, why="")


# ------------------------------------------------------------------------------ table


def med(v):
    return statistics.median(v) if v else None


def medians(rec: dict) -> dict:
    st = {k: med(v) for k, v in rec.get("stages_ms", {}).items()}
    if "backbone" in st and "fpn" in st and "backbone_fpn" not in st:
        st["backbone_fpn"] = st["backbone"] + st["fpn"]
    return st


def fmt_ms(v) -> str:
    if v is None:
        return "–"
    return f"{v:.1f}" if v < 100 else f"{v:.0f}"


def fmt_ratio(a, b) -> str:
    if a is None or b is None or b <= 0:
        return "–"
    r = a / b
    return f"{r:.2f}x" if r >= 0.1 else f"{r:.3f}x" if r >= 0.001 else f"{r:.1e}x"


def table(title: str, peers: list, seg: list, recs: dict, checks: dict) -> str:
    """peers / seg: side keys (in recs); recs[side] = record or {"error"}; checks[side] = compare()."""
    usable = {s: r for s, r in recs.items() if "error" not in r and checks.get(s, {"ok": True})["ok"]}
    cols = [s for s in peers + seg if s in recs]
    ratios = [(a, b) for a in seg if a in usable for b in peers if b in usable]
    head = ["stage"] + [label(s) for s in cols] + [f"{label(a)} / {label(b)}" for a, b in ratios]
    rows = []
    m = {s: medians(r) for s, r in usable.items()}
    for st in STAGES:
        if not any(st in m.get(s, {}) for s in cols):
            continue
        rows.append([STAGE_LABEL[st]] + [fmt_ms(m[s].get(st)) if s in usable else "–" for s in cols]
                    + [fmt_ratio(m[a].get(st), m[b].get(st)) for a, b in ratios])
    e2e = {s: med(r.get("end_to_end_ms", [])) for s, r in usable.items()}
    rows.append(["**end to end**"] + [f"**{fmt_ms(e2e.get(s))}**" if s in usable else "–" for s in cols]
                + [f"**{fmt_ratio(e2e[a], e2e[b])}**" for a, b in ratios])
    rss = {s: r.get("peak_rss_kb") for s, r in usable.items()}
    rows.append(["peak RSS MB"] + [f"{rss[s] / 1024:.0f}" if rss.get(s) else "–" for s in cols]
                + [fmt_ratio(rss.get(a), rss.get(b)) for a, b in ratios])
    rows.append(["threads"] + [str(usable[s].get("threads", "–")) if s in usable else "–" for s in cols]
                + [""] * len(ratios))
    rows.append(["load ms"] + [fmt_ms(usable[s].get("load_ms")) if s in usable else "–" for s in cols]
                + [""] * len(ratios))
    out = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    notes = []
    for s in cols:
        r = recs[s]
        if "error" in r:
            notes.append(f"* {label(s)}: **no result**: {r['error']}")
        elif s in checks:
            c = checks[s]
            vs = label(c["against"])  # a side name, or already a label
            if c["ok"]:
                notes.append(f"* {label(s)} = {vs}: {c['count']} detections, worst box IoU {c['worst_iou']:.5f}, "
                             f"worst score diff {c['worst_score_diff']:.1e}")
            else:
                notes.append(f"* {label(s)}: **detections differ from {vs}, times not reported**: {c['why']}")
    return "\n".join(out + [""] + notes + [""])


def label(side: str) -> str:
    return {"torch": "torch eager", "ort": "ONNX Runtime", "prn": "PointRend ref"}.get(side, side)


# ------------------------------------------------------------------------------ main


def data_dir() -> Path:
    env = os.environ.get("SEG3D_SAMPLE_DATA")
    return Path(env) if env else (REPO / "data" / "rgbd").resolve()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sides", default=",".join(SIDES), help="subset of " + ",".join(SIDES))
    ap.add_argument("--models", default="maskrcnn,pointrend", help="maskrcnn, pointrend or both")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per side (median reported)")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--detections", default="10,50,100", help="values of N (max detections)")
    ap.add_argument("--backends", default="flex", help="seg3d backends: flex[,ndarray,wgpu]")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--images", default="tum", help="tum and/or sample (data/sample/color.png)")
    ap.add_argument("--cache", type=Path,
                    default=Path(os.environ.get("SEG3D_BENCH_CACHE", Path.home() / ".cache" / "seg3d-bench")))
    ap.add_argument("--json", type=Path, help="also write every record and check here")
    ap.add_argument("--seg3d-bin", type=Path,
                    help="run this prebuilt stage_times binary instead of cargo bench (e.g. one built elsewhere)")
    ap.add_argument("--quick", action="store_true", help="smoke test: 1 run, no warm-up, N=10")
    ap.add_argument("--alternate", type=int, metavar="K",
                    help="seg3d only: K rounds of one Mask R-CNN and one PointRend process in turn per N "
                         "(each --warmup warm-ups + 1 run), for their ratio in the same windows of the machine's speed")
    ap.add_argument("--alternate-ort", type=int, metavar="K",
                    help="Mask R-CNN only: K rounds of one ONNX Runtime and one seg3d process in turn per N "
                         "(each --warmup warm-ups + 1 run), for seg3d / ORT in the same windows of the machine's speed")
    args = ap.parse_args()
    if args.alternate and args.alternate_ort:
        die("--alternate and --alternate-ort each take the whole run: give one of them")
    if args.alternate_ort:
        sides, models = ["ort", "seg3d"], ["maskrcnn"]
        args.sides, args.models = ",".join(sides), "maskrcnn"
    if args.quick:
        args.runs, args.warmup, args.detections = 1, 0, "10"
    sides = [s for s in args.sides.split(",") if s]
    if args.alternate_ort and set(sides) != {"ort", "seg3d"}:
        die("--alternate-ort runs the ort and seg3d sides only; leave --sides out")
    if set(sides) - set(SIDES):
        die(f"unknown side(s) {set(sides) - set(SIDES)}; use {','.join(SIDES)}")
    models = args.models.split(",")
    ns = [int(x) for x in args.detections.split(",")]
    backends = [b for b in args.backends.split(",") if b]
    args.cache = args.cache.expanduser().resolve()
    if REPO in args.cache.parents or args.cache == REPO:
        die(f"--cache {args.cache} is inside the repository: keep the large files outside it")

    tum = data_dir() / "tum_desk" / "color.png"
    sample = REPO / "data" / "sample" / "color.png"
    if not tum.exists():
        die(f"SHARED SAMPLE DATA ABSENT: {tum} not found.\n    Set SEG3D_SAMPLE_DATA to the folder holding "
            "tum_desk/ (the real RGB-D frames, committed under data/rgbd); the benchmark needs the real TUM desk frame.", 3)
    images = []
    for name in args.images.split(","):
        images.append({"tum": tum, "sample": sample}.get(name) or die(f"unknown image {name}: use tum, sample"))

    # 1. weights, thresholds, ONNX exports (cached)
    want = (["tv"] if "maskrcnn" in models and ({"torch", "ort", "seg3d"} & set(sides)) else []) + \
           (["prn"] if "pointrend" in models and ({"prn", "seg3d"} & set(sides)) else [])
    if want:
        cmd = [sys.executable, str(HERE / "peer_sides.py"), "prepare", "--cache", str(args.cache),
               "--calib", f"{tum},{sample}", "--images", ",".join(str(i) for i in images), "--models", ",".join(want),
               "--ns", ",".join(str(n) for n in ns), "--threads", str(args.threads)]
        if "ort" in sides and "tv" in want:
            cmd.append("--onnx")
        say("preparing weights / thresholds / exports in " + str(args.cache))
        rc, _, _ = run_child(cmd)
        if rc != 0:
            die(f"preparation failed (exit {rc})")
    if "seg3d" in sides and not args.seg3d_bin:
        build_seg3d(args)

    if args.alternate:
        return alternate(args, images, ns, backends)
    if args.alternate_ort:
        return alternate_ort(args, images, ns)

    # 2. the runs
    report = {"args": {k: str(v) for k, v in vars(args).items()}, "cases": []}
    md = [f"## seg3d vs the Python stacks ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} CPUs, "
          f"--threads {args.threads}, median of {args.runs} runs after {args.warmup} warm-up; times in ms)", ""]
    print("\n".join(md), flush=True)
    for model in models:
        name = TV_NAME if model == "maskrcnn" else PRN_NAME
        if model == "maskrcnn":
            peers, ref = [s for s in ("torch", "ort") if s in sides], "torch"
        else:
            peers, ref = (["prn"] if "prn" in sides else []), "prn"
        if not peers and "seg3d" not in sides:
            continue  # no side of this model was asked for
        info = json.loads((args.cache / f"{name}.json").read_text()) if (args.cache / f"{name}.json").exists() else {}
        for image in images:
            for n in ns:
                thresh = thresh_for(info, image, n)
                recs, checks = {}, {}
                for s in peers:
                    recs[s] = python_side(args, s, image, n)
                seg = []
                if "seg3d" in sides:
                    for b in backends:
                        key = f"seg3d {b}"
                        seg.append(key)
                        recs[key] = seg3d_side(args, name, b, image, n, thresh)
                if ref in recs and "error" not in recs[ref]:
                    ref_dets, against = recs[ref]["detections"], ref
                else:  # the reference side was not run (or failed): its cached uncapped run's first N
                    cached = info.get("images", {}).get(image_key(image, info), {}).get("detections")
                    ref_dets = cached[:n] if cached and len(cached) > n else None
                    against = f"{label(ref)} (cached run)"
                for s, r in recs.items():
                    if s == ref or "error" in r:
                        continue
                    if ref_dets is not None:
                        checks[s] = dict(compare(ref_dets, r["detections"]), against=against)
                    else:
                        checks[s] = {"ok": False, "why": f"no {label(ref)} result to check against", "against": ref}
                if ref in recs and "error" not in recs[ref] and len(recs[ref]["detections"]) != n:
                    checks[ref] = {"ok": False, "against": ref,
                                   "why": f"kept {len(recs[ref]['detections'])} detections, not {n}"}
                gap = info.get("images", {}).get(image_key(image, info), {}).get("per_n", {}).get(str(n), {})
                title = (f"{'Mask R-CNN R50-FPN (torchvision COCO)' if model == 'maskrcnn' else 'PointRend R50-FPN (detectron2 COCO)'}"
                         f", N = {n}, {image.parent.name}/{image.name} (score threshold {thresh:.4f}, gap {gap.get('gap', 0):.1e})")
                text = table(title, peers, seg, recs, checks)
                print(text, flush=True)
                md.append(text)
                report["cases"].append({"model": model, "image": str(image), "n": n, "score_thresh": thresh,
                                        "records": recs, "checks": checks})
    report["markdown"] = "\n".join(md)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
        say(f"wrote {args.json}")
    failed = [c for case in report["cases"] for c in case["checks"].values() if not c["ok"]] + \
             [r for case in report["cases"] for r in case["records"].values() if "error" in r]
    return 1 if failed else 0


def in_turn(rounds: int, sides: list, n: int) -> tuple[dict, int]:
    """Runs each side (name, run, cached reference detections) in turn, `rounds` times. A round
    in which a side fails or finds other detections than its reference's first n is said and
    dropped whole, so the rounds kept pair up. Returns {name: [record per kept round]} and the
    number of failures."""
    runs = {name: [] for name, _, _ in sides}
    failed = 0
    for _ in range(rounds):
        got = {}
        for name, run, cached in sides:
            r = run()
            if "error" in r or cached is None or not compare(cached[:n], r["detections"])["ok"]:
                say(f"{name} N={n}: {r.get('error') or 'detections differ from the reference'}; round dropped")
                failed += 1
                break
            got[name] = r
        else:
            for name, r in got.items():
                runs[name].append(r)
    return runs, failed


def in_turn_summary(runs: dict, first: str, second: str) -> tuple[list, dict, dict]:
    """Per kept round second / first (end to end), and per side the median time and the peak RSS
    in MB."""
    e2e = lambda r: statistics.median(r["end_to_end_ms"])
    ratios = [e2e(b) / e2e(a) for a, b in zip(runs[first], runs[second])]
    med = {k: statistics.median(e2e(r) for r in v) for k, v in runs.items()}
    rss = {k: max(r["peak_rss_kb"] for r in v) // 1024 for k, v in runs.items()}
    return ratios, med, rss


def in_turn_report(args, lines: list, report: dict, failed: int) -> int:
    """Prints an in-turn table, writes its record to --json, and gives the exit status (1 if a
    round failed)."""
    print("\n".join(lines), flush=True)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
        say(f"wrote {args.json}")
    return 1 if failed else 0


def alternate(args, images: list, ns: list, backends: list) -> int:
    """seg3d's two models in turn, one process each per round, so that both see the same windows
    of the machine's speed (which drifted by up to 1.7x within minutes on the project's
    machines): prints per N the medians and each round's PointRend / Mask R-CNN ratio."""
    args.runs = 1
    infos = {m: json.loads((args.cache / f"{name}.json").read_text())
             for m, name in (("maskrcnn", TV_NAME), ("pointrend", PRN_NAME))}
    report = {"args": {k: str(v) for k, v in vars(args).items()}, "alternate": []}
    lines = [f"## seg3d PointRend / Mask R-CNN, alternating ({time.strftime('%Y-%m-%d')}, --threads {args.threads}, "
             f"{args.alternate} rounds of {args.warmup} warm-up + 1 run each; times in ms)", "",
             "| backend | N | Mask R-CNN (head) | PointRend (head) | PointRend / Mask R-CNN per round | median ratio | peak RSS MB |",
             "|---|---|---|---|---|---|---|"]
    failed = 0
    for image in images:
        for n in ns:
            for b in backends:
                sides = []
                for model, name in (("maskrcnn", TV_NAME), ("pointrend", PRN_NAME)):
                    info = infos[model]
                    cached = info.get("images", {}).get(image_key(image, info), {}).get("detections")
                    run = lambda name=name, info=info: seg3d_side(args, name, b, image, n, thresh_for(info, image, n))
                    sides.append((model, run, cached))
                runs, fails = in_turn(args.alternate, sides, n)
                failed += fails
                if not runs["maskrcnn"]:
                    continue
                ratios, med, rss = in_turn_summary(runs, "maskrcnn", "pointrend")
                head = lambda r: r["stages_ms"]["mask_head"][0]
                heads = {k: statistics.median(head(r) for r in v) for k, v in runs.items()}
                lines.append(f"| {b} | {n} | {med['maskrcnn']:.0f} ({heads['maskrcnn']:.0f}) | {med['pointrend']:.0f} "
                             f"({heads['pointrend']:.0f}) | {' '.join(f'{x:.2f}' for x in ratios)} | "
                             f"**{statistics.median(ratios):.2f}x** | {rss['maskrcnn']} / {rss['pointrend']} |")
                report["alternate"].append({"backend": b, "image": str(image), "n": n, "runs": runs, "ratios": ratios})
    return in_turn_report(args, lines, report, failed)


def alternate_ort(args, images: list, ns: list) -> int:
    """ONNX Runtime and seg3d flex on Mask R-CNN in turn, one process each per round, so that both
    see the same windows of the machine's speed: prints per N the medians, each round's
    seg3d / ORT ratio and their median. Both sides' detections are checked against the
    reference's cached run (torch eager, from the preparation) before a round counts."""
    args.runs = 1
    info = json.loads((args.cache / f"{TV_NAME}.json").read_text())
    report = {"args": {k: str(v) for k, v in vars(args).items()}, "alternate_ort": []}
    lines = [f"## seg3d flex / ONNX Runtime on Mask R-CNN, alternating ({time.strftime('%Y-%m-%d')}, --threads "
             f"{args.threads}, {args.alternate_ort} rounds of {args.warmup} warm-up + 1 run each; times in ms)", "",
             "| N | ONNX Runtime | seg3d flex | seg3d / ORT per round | median ratio | peak RSS MB, ORT / seg3d |",
             "|---|---|---|---|---|---|"]
    failed = 0
    for image in images:
        cached = info.get("images", {}).get(image_key(image, info), {}).get("detections")
        if cached is None:
            die(f"no reference detections for {image.name} in the cache (preparation incomplete?)")
        for n in ns:
            sides = [("ort", lambda: python_side(args, "ort", image, n), cached),
                     ("seg3d", lambda: seg3d_side(args, TV_NAME, "flex", image, n, thresh_for(info, image, n)), cached)]
            runs, fails = in_turn(args.alternate_ort, sides, n)
            failed += fails
            if not runs["ort"]:
                continue
            ratios, med, rss = in_turn_summary(runs, "ort", "seg3d")
            lines.append(f"| {n} | {med['ort']:.0f} | {med['seg3d']:.0f} | {' '.join(f'{x:.2f}' for x in ratios)} | "
                         f"**{statistics.median(ratios):.2f}x** | {rss['ort']} / {rss['seg3d']} |")
            report["alternate_ort"].append({"image": str(image), "n": n, "runs": runs, "ratios": ratios})
    return in_turn_report(args, lines, report, failed)


def image_key(image: Path, info: dict) -> str:
    for k, v in info.get("images", {}).items():
        if Path(v["path"]).resolve() == image.resolve():
            return k
    return ""


def thresh_for(info: dict, image: Path, n: int) -> float:
    try:
        return info["images"][image_key(image, info)]["per_n"][str(n)]["score_thresh"]
    except KeyError:
        die(f"no score threshold for {image.name}, N={n} in the cache (preparation incomplete?)")


if __name__ == "__main__":
    sys.exit(main())
