#!/usr/bin/env python3
"""PyTorch's detections of a shipped model on a held-out scene: tests/fixtures/MODEL_heldout.safetensors.

Run from the repository root with the reference venv, on the scene `seg3d demo` runs by
default (seed 7, scene 6; the training scenes are seed 1000):

    ./target/debug/seg3d synth --out /tmp/heldout --seed 7 --first 6 --count 1 \
        --size 320x240 --distance 1 3 --noise
    $SEG3D_REF_VENV/bin/python training/heldout_fixture.py --scene /tmp/heldout/scene_0006
    $SEG3D_REF_VENV/bin/python training/heldout_fixture.py --scene /tmp/heldout/scene_0006 \
        --model d2_synth_prn_r18n

and for the paper-setting PointRend, on a paper-setting scene (640x480: its masks are 38 KB
each, so only the 6 best detections' are stored, --max-masks 6, to keep the fixture small):

    $SEG3D_REF_VENV/bin/python training/heldout_fixture.py --scene SCENE --model d2_paper_prn_r18n \
        --max-masks 6

tv_synth_r18n is torchvision's MaskRCNN built as training/train_maskrcnn.py builds it (with
FrozenBatchNorm2d); the d2_* models are the detectron2 reference's PointRend
(tests/reference/detectron2_ref) built as training/train_pointrend.py exports it (its classes,
working size and anchors read from the file's seg3d config), run by its DefaultPredictor. Each
is loaded from models/MODEL.safetensors and runs at the config's own thresholds (score 0.05,
100 detections). The fixture holds every detection (``det.boxes`` [D, 4] original-image
pixels, ``det.scores``, ``det.labels``, ``det.mask_area``) and the binary masks
(``det.masks_bits``: numpy ``packbits`` rows of the H*W pasted mask > 0.5) of every detection,
or of the first ``--max-masks`` (they come in decreasing score), and the colour image's byte
sum and a sample of its pixels (``input.*``, so the test can check that the scene it
regenerates with seg3d-synth is the one PyTorch saw). Tests: tests/heldout_parity.rs.
It also prints the decision margins (scores nearest the 0.05 threshold, the largest IoU
among kept same-class boxes against NMS's 0.5) for the README.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import torchvision
from PIL import Image
from safetensors import safe_open
from safetensors.numpy import save_file

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "training"))
sys.path.insert(0, str(REPO / "tests" / "reference"))
import torchvision_reference as tvref  # noqa: E402
import train_maskrcnn as tm  # noqa: E402
import train_pointrend as tp  # noqa: E402
import detectron2_ref as d2  # noqa: E402
from sealed_safetensors import seal  # noqa: E402
from torchvision.ops import FrozenBatchNorm2d, box_iou  # noqa: E402


MODELS = ("tv_synth_r18n", "d2_synth_prn_r18n", "d2_paper_prn_r18n")
# The first two fixtures record the demo scene's options as written here (so that the script
# rewrites them byte for byte); the others record the scene folder's synth.json.
DEMO_SCENE_MODELS = ("tv_synth_r18n", "d2_synth_prn_r18n")


def read_weights(path: Path):
    sd = {}
    with safe_open(str(path), framework="pt") as f:
        cfg = json.loads(f.metadata()["seg3d_config"])
        for k in f.keys():
            sd[k] = f.get_tensor(k)
    return sd, cfg


def tv_detections(path: Path, scene: Path):
    """(config, boxes, scores, labels, binary masks [D, H, W], RGB uint8 pixels) of tv_synth_r18n."""
    model = tm.build(tm.SPEC, FrozenBatchNorm2d)
    sd, cfg = read_weights(path)
    model.load_state_dict(sd, strict=True)
    model.eval()
    assert cfg == tvref.model_config("tv_synth_r18n", tm.SPEC, model), "config and model disagree"
    image = tvref.load_image(scene / "color.png")
    with torch.no_grad():
        out = model([image])[0]
    pixels = (image * 255).round().to(torch.uint8).permute(1, 2, 0)
    return cfg, out["boxes"], out["scores"], out["labels"], out["masks"][:, 0] > 0.5, pixels


def d2_detections(path: Path, scene: Path):
    """The same for a d2_* PointRend (detectron2 labels: 0-based foreground classes)."""
    sd, cfg = read_weights(path)
    variant = tp.variant_from_config(cfg)
    fcfg = tp.model_cfg("FrozenBN", variant)
    model = d2.build_model(fcfg)
    model.load_state_dict(sd, strict=True)
    model.eval()
    assert cfg == tp.seg3d_config(fcfg, variant["class_names"]), "config and model disagree"
    rgb = np.asarray(Image.open(scene / "color.png").convert("RGB"))
    out = d2.DefaultPredictor(fcfg, model)(rgb[:, :, ::-1].copy())["instances"]
    return (cfg, out.pred_boxes.tensor, out.scores, out.pred_classes, out.pred_masks.bool(),
            torch.from_numpy(rgb.copy()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", type=Path, required=True)
    ap.add_argument("--model", choices=MODELS, default=MODELS[0])
    ap.add_argument("--weights", type=Path, help="default models/MODEL.safetensors")
    ap.add_argument("--out", type=Path, help="default tests/fixtures/MODEL_heldout.safetensors")
    ap.add_argument("--max-masks", type=int, default=None,
                    help="store the masks of only the first N detections (default all)")
    args = ap.parse_args()
    weights = args.weights or REPO / "models" / f"{args.model}.safetensors"
    args.out = args.out or REPO / "tests" / "fixtures" / f"{args.model}_heldout.safetensors"
    tvref.set_determinism()
    run = tv_detections if args.model == "tv_synth_r18n" else d2_detections
    cfg, boxes, scores, labels, masks, pixels = run(weights, args.scene)
    out = {"boxes": boxes, "scores": scores, "labels": labels}
    D, H, W = masks.shape
    K = D if args.max_masks is None else min(D, args.max_masks)
    pixels = pixels.reshape(-1).numpy()
    idx = np.sort(np.random.default_rng(0).choice(pixels.size, 2048, replace=False)).astype(np.int64)
    d = {
        "det.boxes": out["boxes"].numpy().astype(np.float32).reshape(D, 4),
        "det.scores": out["scores"].numpy().astype(np.float32),
        "det.labels": out["labels"].numpy().astype(np.int64),
        "det.mask_area": masks.reshape(D, -1).sum(1).numpy().astype(np.int64),
        "det.masks_bits": np.packbits(masks[:K].reshape(K, H * W).numpy().astype(np.uint8), axis=1).reshape(K, -1)
        if K
        else np.zeros((0, (H * W + 7) // 8), np.uint8),
        "input.size": np.asarray([H, W], np.int64),
        "input.byte_sum": np.asarray([pixels.astype(np.float64).sum()], np.float64),
        "input.sample_idx": idx,
        "input.sample": pixels[idx].astype(np.int64),
    }
    gt = json.loads((args.scene / "ground_truth.json").read_text())
    scene_meta = {"seed": gt["seed"], "index": gt["index"], "size": [W, H]}
    if args.model in DEMO_SCENE_MODELS:
        scene_meta.update(distance=[1, 3], noise=True)
    else:
        synth = json.loads((args.scene.parent / "synth.json").read_text())
        scene_meta.update(scene=synth["scene"], noise=synth["noise"])
    meta = {
        "model": args.model,
        "scene": scene_meta,
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
    }
    if K < D:
        meta["masks_stored"] = K
    save_file({k: np.ascontiguousarray(v) for k, v in d.items()}, str(args.out), metadata={"seg3d_fixture": json.dumps(meta, sort_keys=True)})
    seal(args.out)  # the SHA-256 of every tensor, as every committed safetensors file records
    names = cfg["class_names"]
    print(f"{D} detections on {args.scene} (seed {gt['seed']}, index {gt['index']}):")
    for i in range(D):
        b = out["boxes"][i].tolist()
        print(f"  {i:2d} {names[int(out['labels'][i])]:<7} {float(out['scores'][i]):.4f}  "
              f"[{b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}, {b[3]:.1f}]  mask {int(d['det.mask_area'][i])} px")
    s = out["scores"]
    print(f"smallest |score - {cfg['box_head']['score_thresh']}|: {float((s - cfg['box_head']['score_thresh']).abs().min()) if D else float('nan'):.4g}")
    worst = 0.0
    for c in out["labels"].unique():
        bx = out["boxes"][out["labels"] == c]
        if len(bx) > 1:
            iou = box_iou(bx, bx).fill_diagonal_(0)
            worst = max(worst, float(iou.max()))
    print(f"largest IoU between kept same-class boxes (NMS threshold {cfg['box_head']['nms_thresh']}): {worst:.4f}")
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes; masks of {K} of {D} detections)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
