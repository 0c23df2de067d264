#!/usr/bin/env python3
"""Train the small detectron2-flavour PointRend model that seg3d ships (models/d2_synth_prn_r18n.safetensors).

Run from the repository root with the reference venv (tests/reference/README.md), on the
same scenes as training/train_maskrcnn.py:

    ./target/debug/seg3d synth --out /root/.cache/seg3d-train --seed 1000 --count 600 \
        --size 320x240 --distance 1 3 --noise
    /root/venvs/seg3d-ref/bin/python training/train_pointrend.py --data /root/.cache/seg3d-train --force \
        --out models/d2_synth_prn_r18n.safetensors

The model is tests/reference/detectron2_ref's GeneralizedRCNN (the parity reference of
detectron2's PointRend: StandardROIHeads + PointRendMaskHead with ConvFCHead and
StandardPointHead) at the width of the shipped Mask R-CNN: a ResNet-18 (BasicBlock
[2, 2, 2, 2]) at a quarter of its width (stem 16, stages 16..128), FPN 64, box head 2 x 256,
coarse head (2x2/2 conv 64, 2 fc of 128, 7x7 prediction), point head 3 x 64 with the coarse
prediction re-concatenated at every layer, anchors 8..128 px, scenes at their own 320x240.
The losses are detectron2's (training/detectron2_training.py): RPN (IoU 0.3 / 0.7, 256
anchors per image, L1), box head (IoU 0.5, ground truth appended, 128 proposals per image, a
quarter foreground, cross entropy + L1), the coarse mask loss and PointRend's point loss
(196 points per instance: 3x oversampling, 75 % importance sampled, bilinear labels, BCE).
From scratch with BatchNorm2d (nothing pretrained can be downloaded); for export the
statistics go into FrozenBatchNorm2d (same state_dict names as detectron2), and the
seg3d config (docs/model-config.md, flavour detectron2) goes into the file's metadata.

Deterministic on the CPU: one thread, ``torch.use_deterministic_algorithms``, one seeded
generator for every random choice (scene order, flips, anchor / proposal sampling, point
sampling); the schedule is a fixed number of iterations (not a time budget).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "training"))
sys.path.insert(0, str(REPO / "tests" / "reference"))
import detectron2_ref as d2  # noqa: E402
import d2_reference as d2ref  # noqa: E402  (seg3d_config)
import schedule  # noqa: E402  (determinism, log, scenes, the training loop: as train_maskrcnn.py)
import train_maskrcnn as tm  # noqa: E402  (load_scene, to_sample: the same data as the Mask R-CNN)
from detectron2_ref.structures import Boxes, Instances  # noqa: E402
from detectron2_training import init_like_detectron2, training_losses  # noqa: E402

NAME = "d2_synth_prn_r18n"
CLASS_NAMES = tm.CLASS_NAMES[1:]  # detectron2: foreground classes only, background is the last logit
SETTINGS = dict(
    rpn_batch=256,
    rpn_pre_nms_train=1000,
    rpn_post_nms_train=500,
    roi_batch=128,
    train_num_points=14 * 14,
    oversample_ratio=3.0,
    importance_sample_ratio=0.75,
)


def model_cfg(norm: str):
    """pointrend_rcnn_R_50_FPN_3x_coco with the small model's sizes (see the docstring)."""
    cfg = d2.pointrend_rcnn_R_50_FPN_3x_coco_cfg()
    M = cfg.MODEL
    M.PIXEL_STD = [57.375, 57.120, 58.395]  # detectron2's std for models trained without caffe2 weights
    M.RESNETS.DEPTH = 18
    M.RESNETS.NORM = norm
    M.RESNETS.STEM_OUT_CHANNELS = 16
    M.RESNETS.RES2_OUT_CHANNELS = 16
    M.FPN.OUT_CHANNELS = 64
    M.ANCHOR_GENERATOR.SIZES = [[8], [16], [32], [64], [128]]
    M.RPN.PRE_NMS_TOPK_TEST = 500
    M.RPN.POST_NMS_TOPK_TEST = 300
    M.ROI_HEADS.NUM_CLASSES = len(CLASS_NAMES)
    M.ROI_BOX_HEAD.FC_DIM = 256
    M.ROI_MASK_HEAD.CONV_DIM = 64
    M.ROI_MASK_HEAD.FC_DIM = 128
    M.POINT_HEAD.NUM_CLASSES = len(CLASS_NAMES)
    M.POINT_HEAD.FC_DIM = 64
    cfg.INPUT.MIN_SIZE_TEST = 240
    cfg.INPUT.MAX_SIZE_TEST = 320
    return cfg


def seg3d_config(cfg) -> dict:
    """docs/model-config.md for the model: d2_reference's writer, with the basic-block backbone."""
    c = d2ref.seg3d_config({"kind": "point_rend", "class_names": CLASS_NAMES}, cfg)
    R = cfg.MODEL.RESNETS
    outs = [R.RES2_OUT_CHANNELS * 2 ** i for i in range(4)]
    c["backbone"].update(block="basic", layers=[2, 2, 2, 2], bottleneck_channels=outs, out_channels=outs,
                         stride_in_1x1=False)
    return c


def to_input(color: np.ndarray, tgt, flip: bool) -> dict:
    """One training input as detectron2's mapper makes it: BGR float 0..255, Instances."""
    _, t = tm.to_sample(color, tgt, flip)
    bgr = color[:, :, ::-1]
    if flip:
        bgr = bgr[:, ::-1]
    image = torch.from_numpy(np.ascontiguousarray(bgr)).permute(2, 0, 1).float()
    inst = Instances(tuple(image.shape[-2:]))
    inst.gt_boxes = Boxes(t["boxes"])
    inst.gt_classes = t["labels"] - 1
    inst.gt_masks = t["masks"]
    return {"image": image, "instances": inst}


def export(model) -> tuple[nn.Module, dict]:
    """The trained weights in the FrozenBatchNorm2d model (BatchNorm2d.eval arithmetic)."""
    cfg = model_cfg("FrozenBN")
    frozen = d2.build_model(cfg)
    sd = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    frozen.load_state_dict(sd, strict=True)
    frozen.eval()
    return frozen, cfg


def main() -> int:
    args = schedule.parse_args(__doc__.split("\n")[0])

    schedule.deterministic(args.seed)
    rng = np.random.default_rng(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    log = schedule.open_log(args.log or args.out.with_suffix(".log"))
    data = schedule.load_scenes(args.data, tm.load_scene, args.seed, log)
    cfg = model_cfg("BN")
    log(f"config {json.dumps(seg3d_config(cfg), sort_keys=True)}")
    log(f"training settings {json.dumps(SETTINGS, sort_keys=True)}")
    log(f"schedule: {args.iters} iterations, batch {args.batch}, AdamW lr {args.lr} wd 1e-4, "
        "warmup 100, cosine to 0, horizontal flips p=0.5, gradient norm clipped at 10")

    model = d2.build_model(cfg)
    init_like_detectron2(model)
    n_params = sum(p.numel() for p in model.parameters())
    log(f"parameters: {n_params}")

    def make_batch(scenes, flips):
        return [to_input(*d, bool(f)) for d, f in zip(scenes, flips)]

    schedule.train(model, data, make_batch, lambda batch: training_losses(model, batch, SETTINGS, gen),
                   iters=args.iters, batch=args.batch, lr=args.lr, rng=rng, log=log)
    model.eval()
    frozen, fcfg = export(model)
    sd = {k: v.detach().float().contiguous().clone() for k, v in frozen.state_dict().items()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    save_file(sd, str(tmp), metadata={"seg3d_config": json.dumps(seg3d_config(fcfg), sort_keys=True)})
    tmp.replace(args.out)
    log(f"wrote {args.out} ({args.out.stat().st_size} bytes, {len(sd)} tensors)")
    # sanity: the frozen model detects on a training scene
    pred = d2.DefaultPredictor(fcfg, frozen)
    out = pred(data[0][0][:, :, ::-1].copy())["instances"]
    log(f"scene 0: {len(out.scores)} detections, {int((out.scores >= 0.5).sum())} with score >= 0.5 "
        f"({len(data[0][1][1])} objects)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
