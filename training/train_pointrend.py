#!/usr/bin/env python3
"""Train the small detectron2-flavour PointRend model that seg3d ships (models/d2_synth_prn_r18n.safetensors).

Run from the repository root with the reference venv (tests/reference/README.md), on the
same scenes as training/train_maskrcnn.py:

    ./target/debug/seg3d synth --out ~/.cache/seg3d-train --seed 1000 --count 600 \
        --size 320x240 --distance 1 3 --noise
    $SEG3D_REF_VENV/bin/python training/train_pointrend.py --data ~/.cache/seg3d-train --force \
        --out models/d2_synth_prn_r18n.safetensors

Options make other variants of the same recipe (the README's "The shipped models" gives the
commands of each shipped one): ``--classes`` (the model's classes, in label order; every
object of the scenes must be one of them), ``--min-size`` / ``--max-size`` (the working size:
detectron2's test-time resize, recorded in the config; scenes of another size are resized to
it for training, the image as at inference and the masks by their area average) and
``--anchor-sizes`` (one per FPN level). Several ``--data`` folders are used together.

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
from PIL import Image
from safetensors.torch import save_file
from torch import nn

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "training"))
sys.path.insert(0, str(REPO / "tests" / "reference"))
import detectron2_ref as d2  # noqa: E402
import d2_reference as d2ref  # noqa: E402  (seg3d_config)
from sealed_safetensors import seal  # noqa: E402
import schedule  # noqa: E402  (determinism, log, scenes, the training loop: as train_maskrcnn.py)
import train_maskrcnn as tm  # noqa: E402  (load_scene, to_sample: the same data as the Mask R-CNN)
from detectron2_ref.structures import Boxes, Instances  # noqa: E402
from detectron2_ref.transforms import ResizeShortestEdge  # noqa: E402
from detectron2_training import init_like_detectron2, training_losses  # noqa: E402

NAME = "d2_synth_prn_r18n"
# The defaults of the variant options: the shipped d2_synth_prn_r18n.
# detectron2: foreground classes only, background is the last logit.
CLASS_NAMES = tm.CLASS_NAMES[1:]
MIN_SIZE, MAX_SIZE = 240, 320
ANCHOR_SIZES = [8, 16, 32, 64, 128]
SETTINGS = dict(
    rpn_batch=256,
    rpn_pre_nms_train=1000,
    rpn_post_nms_train=500,
    roi_batch=128,
    train_num_points=14 * 14,
    oversample_ratio=3.0,
    importance_sample_ratio=0.75,
)


def add_options(ap) -> None:
    """The variant options (see the docstring)."""
    ap.add_argument("--classes", default=",".join(CLASS_NAMES),
                    help="the model's classes in label order, comma-separated (default %(default)s)")
    ap.add_argument("--min-size", type=int, default=MIN_SIZE, help="working size: short side (default %(default)s)")
    ap.add_argument("--max-size", type=int, default=MAX_SIZE, help="working size: long side at most (default %(default)s)")
    ap.add_argument("--anchor-sizes", type=int, nargs=5, default=ANCHOR_SIZES,
                    help="anchor size per FPN level p2..p6, pixels (default %(default)s)")


def variant_of(args) -> dict:
    """The variant options as model_cfg takes them."""
    return dict(class_names=args.classes.split(","), min_size=args.min_size, max_size=args.max_size,
                anchor_sizes=list(args.anchor_sizes))


def variant_from_config(c: dict) -> dict:
    """The variant of a written model, from its seg3d config (the inverse of seg3d_config)."""
    return dict(class_names=c["class_names"], min_size=c["input"]["min_size"], max_size=c["input"]["max_size"],
                anchor_sizes=[int(a) for a in c["anchors"]["sizes"]])


DEFAULT_VARIANT = dict(class_names=CLASS_NAMES, min_size=MIN_SIZE, max_size=MAX_SIZE, anchor_sizes=ANCHOR_SIZES)


def model_cfg(norm: str, variant: dict = DEFAULT_VARIANT):
    """pointrend_rcnn_R_50_FPN_3x_coco with the small model's sizes (see the docstring)."""
    cfg = d2.pointrend_rcnn_R_50_FPN_3x_coco_cfg()
    M = cfg.MODEL
    M.PIXEL_STD = [57.375, 57.120, 58.395]  # detectron2's std for models trained without caffe2 weights
    M.RESNETS.DEPTH = 18
    M.RESNETS.NORM = norm
    M.RESNETS.STEM_OUT_CHANNELS = 16
    M.RESNETS.RES2_OUT_CHANNELS = 16
    M.FPN.OUT_CHANNELS = 64
    M.ANCHOR_GENERATOR.SIZES = [[a] for a in variant["anchor_sizes"]]
    M.RPN.PRE_NMS_TOPK_TEST = 500
    M.RPN.POST_NMS_TOPK_TEST = 300
    M.ROI_HEADS.NUM_CLASSES = len(variant["class_names"])
    M.ROI_BOX_HEAD.FC_DIM = 256
    M.ROI_MASK_HEAD.CONV_DIM = 64
    M.ROI_MASK_HEAD.FC_DIM = 128
    M.POINT_HEAD.NUM_CLASSES = len(variant["class_names"])
    M.POINT_HEAD.FC_DIM = 64
    cfg.INPUT.MIN_SIZE_TEST = variant["min_size"]
    cfg.INPUT.MAX_SIZE_TEST = variant["max_size"]
    return cfg


def seg3d_config(cfg, class_names=CLASS_NAMES) -> dict:
    """docs/model-config.md for the model: d2_reference's writer, with the basic-block backbone."""
    c = d2ref.seg3d_config({"kind": "point_rend", "class_names": list(class_names)}, cfg)
    R = cfg.MODEL.RESNETS
    outs = [R.RES2_OUT_CHANNELS * 2 ** i for i in range(4)]
    c["backbone"].update(block="basic", layers=[2, 2, 2, 2], bottleneck_channels=outs, out_channels=outs,
                         stride_in_1x1=False)
    return c


def working_size(cfg, h: int, w: int) -> tuple:
    """(h, w) the model sees a scene of h x w at: detectron2's ResizeShortestEdge."""
    return ResizeShortestEdge.get_output_shape(h, w, cfg.INPUT.MIN_SIZE_TEST, cfg.INPUT.MAX_SIZE_TEST)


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


def export(model, variant: dict) -> tuple[nn.Module, dict]:
    """The trained weights in the FrozenBatchNorm2d model (BatchNorm2d.eval arithmetic)."""
    cfg = model_cfg("FrozenBN", variant)
    frozen = d2.build_model(cfg)
    sd = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    frozen.load_state_dict(sd, strict=True)
    frozen.eval()
    return frozen, cfg


def main() -> int:
    args = schedule.parse_args(__doc__.split("\n")[0], add_options)
    variant = variant_of(args)
    names = variant["class_names"]

    schedule.deterministic(args.seed)
    rng = np.random.default_rng(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    log = schedule.open_log(args.log or args.out.with_suffix(".log"))
    cfg = model_cfg("BN", variant)

    def load(d: Path):
        gt = json.loads((d / "ground_truth.json").read_text())
        size = working_size(cfg, gt["camera"]["height"], gt["camera"]["width"])
        return tm.load_scene(d, ["__background__", *names], size)

    data = schedule.load_scenes(args.data, load, args.seed, log)
    log(f"config {json.dumps(seg3d_config(cfg, names), sort_keys=True)}")
    log(f"training settings {json.dumps(SETTINGS, sort_keys=True)}")
    shapes = sorted({d[0].shape[:2] for d in data})
    log(f"working size (h, w): {', '.join(map(str, shapes))}")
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
    frozen, fcfg = export(model, variant)
    sd = {k: v.detach().float().contiguous().clone() for k, v in frozen.state_dict().items()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    save_file(sd, str(tmp), metadata={"seg3d_config": json.dumps(seg3d_config(fcfg, names), sort_keys=True)})
    seal(tmp)  # the SHA-256 of every tensor, which seg3d checks when it loads the model
    tmp.replace(args.out)
    log(f"wrote {args.out} ({args.out.stat().st_size} bytes, {len(sd)} tensors)")
    # sanity: the frozen model detects on a training scene (at its own size: the predictor resizes)
    first = sorted(p for p in args.data[0].iterdir() if (p / "ground_truth.json").exists())[0]
    rgb = np.asarray(Image.open(first / "color.png").convert("RGB"))
    out = d2.DefaultPredictor(fcfg, frozen)(rgb[:, :, ::-1].copy())["instances"]
    n_true = len(json.loads((first / "ground_truth.json").read_text())["objects"])
    log(f"{first.name}: {len(out.scores)} detections, {int((out.scores >= 0.5).sum())} with score >= 0.5 "
        f"({n_true} objects)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
