#!/usr/bin/env python3
"""Train the small torchvision-flavour Mask R-CNN that seg3d ships (models/tv_synth_r18n.safetensors).

Run from the repository root with the reference venv (tests/reference/README.md):

    ./target/debug/seg3d synth --out ~/.cache/seg3d-train --seed 1000 --count 600 \
        --size 320x240 --distance 1 3 --noise
    $SEG3D_REF_VENV/bin/python training/train_maskrcnn.py --data ~/.cache/seg3d-train --force \
        --out models/tv_synth_r18n.safetensors

The model is torchvision's own ``MaskRCNN`` built from the same modules as the parity
fixtures (tests/reference/torchvision_reference.py: ``NarrowResNet`` with basic blocks
[2, 2, 2, 2], i.e. a ResNet-18 at a quarter of its width, FPN, RPN, two-fc box head,
four-conv mask head), at the scenes' own size (min_size 240, max_size 320: no resizing),
with anchors 8..128 px (the objects are 6-130 px at 1-3 m). The backbone trains with
ordinary ``BatchNorm2d`` (nothing pretrained can be downloaded, so it learns from scratch);
for export the batch-norm statistics are copied into torchvision's ``FrozenBatchNorm2d`` (same
state_dict names and arithmetic at inference), so the written file is exactly a torchvision
Mask R-CNN state dict with the seg3d config (docs/model-config.md) in its metadata.

Deterministic on the CPU: one thread, ``torch.use_deterministic_algorithms``, seeded
sampling and flips; the schedule is a fixed number of iterations (not a time budget).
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
from torchvision.models.detection import MaskRCNN
from torchvision.ops import FrozenBatchNorm2d

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "reference"))
import torchvision_reference as tvref  # noqa: E402  (NarrowResNet, block_class, model_config)
from sealed_safetensors import seal  # noqa: E402

sys.path.insert(0, str(REPO / "training"))
import schedule  # noqa: E402  (determinism, log, scenes, the training loop)

CLASS_NAMES = ["__background__", "box", "book", "cup", "bottle", "ball"]
SPEC = dict(
    block="basic",
    layers=[2, 2, 2, 2],
    stem=16,
    widths=[16, 32, 64, 128],
    fpn=64,
    fc_dim=256,
    mask_convs=[64, 64, 64, 64],
    class_names=CLASS_NAMES,
    min_size=240,
    max_size=320,
)
ANCHOR_SIZES = ((8,), (16,), (32,), (64,), (128,))
# test-time settings recorded in the config (seg3d reads them from there)
RPN_TEST = dict(rpn_pre_nms_top_n_test=500, rpn_post_nms_top_n_test=300)
RPN_TRAIN = dict(rpn_pre_nms_top_n_train=1000, rpn_post_nms_top_n_train=500)


def build(spec: dict, norm_layer) -> MaskRCNN:
    """The fixtures' builder (tests/reference/torchvision_reference.py) with this model's
    anchors and training options."""
    return tvref.build_model(spec, norm_layer, ANCHOR_SIZES, box_batch_size_per_image=128,
                             rpn_batch_size_per_image=256, **RPN_TEST, **RPN_TRAIN)


def load_scene(d: Path, class_names=CLASS_NAMES, size=None):
    """(image uint8 [H,W,3], (boxes, classes, masks)) of one `seg3d synth` scene folder;
    ``classes`` index ``class_names`` (objects of other classes are an error).

    ``size = (h, w)`` resizes the scene to the model's working size as detectron2's test-time
    ResizeShortestEdge does (PIL bilinear, the image the model will see at inference): the
    masks by their area average (fractional at the outline, as the full-resolution mask
    covers each working pixel) and the boxes by the scale."""
    color = np.asarray(Image.open(d / "color.png").convert("RGB"))
    labels = np.asarray(Image.open(d / "labels.png")).astype(np.int64)
    gt = json.loads((d / "ground_truth.json").read_text())
    H, W = labels.shape
    resize = size is not None and tuple(size) != (H, W)
    if resize:
        color = np.asarray(Image.fromarray(color).resize((size[1], size[0]), Image.BILINEAR))
    sx, sy = (size[1] / W, size[0] / H) if resize else (1.0, 1.0)
    boxes, classes, masks = [], [], []
    for o in gt["objects"]:
        m = labels == o["id"]
        if m.sum() < 4:
            continue
        if o["class"] not in class_names:
            raise ValueError(f"{d}: object {o['id']} is a {o['class']}, not one of the model's classes {class_names}")
        ys, xs = np.nonzero(m)
        boxes.append([xs.min() * sx, ys.min() * sy, (xs.max() + 1) * sx, (ys.max() + 1) * sy])
        classes.append(class_names.index(o["class"]))
        if resize:
            area = Image.fromarray(m.astype(np.float32)).resize((size[1], size[0]), Image.BOX)
            masks.append(np.asarray(area))
        else:
            masks.append(m)
    dtype = np.float32 if resize else np.uint8
    return color, (np.asarray(boxes, np.float32), np.asarray(classes, np.int64), np.asarray(masks, dtype))


def to_sample(color, tgt, flip: bool):
    boxes, classes, masks = tgt
    img = torch.from_numpy(color.copy()).permute(2, 0, 1).float() / 255.0
    b = torch.from_numpy(boxes.copy())
    m = torch.from_numpy(masks.copy())
    if flip:
        w = img.shape[-1]
        img = img.flip(-1)
        m = m.flip(-1)
        b = torch.stack([w - b[:, 2], b[:, 1], w - b[:, 0], b[:, 3]], dim=1)
    return img, {"boxes": b, "labels": torch.from_numpy(classes.copy()), "masks": m}


def frozen_export(model: MaskRCNN) -> tuple[MaskRCNN, dict]:
    """The trained weights in a FrozenBatchNorm2d model (inference arithmetic of BatchNorm2d.eval)."""
    frozen = build(SPEC, FrozenBatchNorm2d)
    sd = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    frozen.load_state_dict(sd, strict=True)
    frozen.eval()
    cfg = tvref.model_config("tv_synth_r18n", SPEC, frozen)
    return frozen, cfg


def main() -> int:
    args = schedule.parse_args(__doc__.split("\n")[0])

    schedule.deterministic(args.seed)
    rng = np.random.default_rng(args.seed)
    log = schedule.open_log(args.log or args.out.with_suffix(".log"))
    data = schedule.load_scenes(args.data, load_scene, args.seed, log)
    log(f"spec {json.dumps(SPEC)} anchors {[s[0] for s in ANCHOR_SIZES]}")
    log(f"schedule: {args.iters} iterations, batch {args.batch}, AdamW lr {args.lr} wd 1e-4, "
        "warmup 100, cosine to 0, horizontal flips p=0.5")

    model = build(SPEC, nn.BatchNorm2d)
    n_params = sum(p.numel() for p in model.parameters())
    log(f"parameters: {n_params}")

    def make_batch(scenes, flips):
        return [to_sample(*d, bool(f)) for d, f in zip(scenes, flips)]

    def losses_of(batch):
        return model([b[0] for b in batch], [b[1] for b in batch])

    schedule.train(model, data, make_batch, losses_of, iters=args.iters, batch=args.batch, lr=args.lr, rng=rng,
                   log=log)
    model.eval()
    frozen, cfg = frozen_export(model)
    sd = {k: v.detach().float().contiguous().clone() for k, v in frozen.state_dict().items()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_file(sd, str(args.out), metadata={"seg3d_config": json.dumps(cfg, sort_keys=True)})
    seal(args.out)  # the SHA-256 of every tensor, which seg3d checks when it loads the model
    log(f"wrote {args.out} ({args.out.stat().st_size} bytes, {len(sd)} tensors)")
    # quick sanity: the frozen model gives the same detections as the trained one in eval mode
    with torch.no_grad():
        img, _ = to_sample(*data[0], False)
        a = model([img])[0]
        b = frozen([img])[0]
    log(f"scene 0: {len(a['scores'])} detections (BatchNorm2d eval), {len(b['scores'])} (FrozenBatchNorm2d)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
