#!/usr/bin/env python3
"""Torchvision Mask R-CNN reference for seg3d: writes the committed test fixtures.

Run from the repository root with the reference venv (see tests/reference/README.md):

    $SEG3D_REF_VENV/bin/python tests/reference/torchvision_reference.py

It builds two small, seeded torchvision ``MaskRCNN`` models (``r50n``: narrowed
ResNet-50-FPN, ``r18n``: narrowed ResNet-18-FPN) out of torchvision's own modules
(``ResNet._make_layer`` with ``Bottleneck``/``BasicBlock``, ``BackboneWithFPN``,
``LastLevelMaxPool``, ``AnchorGenerator``, ``RPNHead``, ``MultiScaleRoIAlign``,
``TwoMLPHead``, ``FastRCNNPredictor``, ``MaskRCNNHeads``, ``MaskRCNNPredictor``,
``FrozenBatchNorm2d``), so the state_dict names are exactly those of
``maskrcnn_resnet50_fpn``, runs them on two images and dumps the weights and every
intermediate stage with forward hooks (the values are what the model's own code paths
computed; nothing is recomputed outside torchvision).

Conditioning check (printed and asserted, see ``conditioning``): the final RPN proposals
are perturbed by seeded uniform noise of +-1e-3 px (the float rounding difference of a
port's RPN) and the box head, box post-processing, mask head and postprocess are rerun; the
detections must stay the same (same proposals and labels, box IoU >= 0.9999, scores within
2e-5, coordinates within 0.01 px, mask probabilities within 1e-3). The seeded weights are
calibrated for this (smooth convs, shift-insensitive box head fc6, small box deltas,
proposals much larger than the anchors; constants below).

Files written (all under tests/fixtures/):

* ``synthetic.png``: a seeded 300x200 RGB test image (drawn with numpy).
* ``tv_<M>.safetensors``: the float32 state_dict of model M with safetensors metadata
  ``{"seg3d_config": json.dumps(cfg, sort_keys=True)}`` (schema: docs/model-config.md).
* ``tv_r18n_f16.safetensors`` / ``tv_r18n_bf16.safetensors``: the same r18n weights
  stored as float16 / bfloat16, and ``tv_r18n_f16_synth.safetensors`` /
  ``tv_r18n_bf16_synth.safetensors``: the detections (det.*) of r18n run on the
  synthetic image with the f16- / bf16-rounded weights cast back to float32.
* ``tv_<M>_<I>.safetensors`` for input I in {tum, synth}: the stage-by-stage tensors.
* ``maskrcnn_resnet50_fpn_coco_state_dict.json``: names and shapes of the full-size COCO
  ``maskrcnn_resnet50_fpn`` state dict (FrozenBatchNorm2d backbone) and the 91 COCO
  categories torchvision uses.

Sampled-form rule: any tensor with more than 65536 elements is not stored whole.
Instead, for a tensor called ``<name>``, the file holds

* ``<name>.shape``  int64   its shape,
* ``<name>.idx``    int32   (2048,) flat row-major indices:
  ``np.sort(np.random.default_rng(0).choice(numel, 2048, replace=False))``
  (a fresh generator for every tensor, so the indices depend only on numel; int32 and
  2048 samples keep the fixtures within their size budget, see the README),
* ``<name>.val``    float32 (2048,) the tensor's values at those indices,
* ``<name>.absmax`` float32 (1,) the largest absolute value of the whole tensor,
* ``<name>.sum``    float64 (1,) the sum of all elements (accumulated in float64).

Tensors with at most 65536 elements are stored whole under ``<name>``. The one
exception is ``det.masks_bits``, which is always stored whole (it is already a
compact bit-packed encoding; it holds the first K = min(D, 8) masks only, while
``det.mask_area`` / ``det.mask_prob_sum`` cover all D detections).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
import torchvision
from PIL import Image
from safetensors.numpy import save_file as np_save_file
from safetensors.torch import save_file as torch_save_file

from sealed_safetensors import seal
from torch import nn
from torchvision.models import resnet as tv_resnet
from torchvision.models._meta import _COCO_CATEGORIES
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN, _resnet_fpn_extractor
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.detection.rpn import RPNHead
from torchvision.ops import FrozenBatchNorm2d, MultiScaleRoIAlign
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fixture_calibration import (  # noqa: E402  (shared with the other reference)
    COND_DRAWS, COND_MAX_COORD_DIFF, COND_MAX_SCORE_DIFF, COND_MIN_IOU, COND_NOISE, COND_SEED, _box_iou_pairs,
    _generalized_top, _project_out_image_mean, assert_conditioned, class_bias_shifts, perturb_boxes,
    set_determinism, smooth_kernel, thin_fraction,
)

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures"
TUM_COLOR = REPO / "data" / "rgbd" / "tum_desk" / "color.png"
SYNTH_PNG = FIXTURES / "synthetic.png"

SAMPLE_LIMIT = 65536
SAMPLE_COUNT = 2048  # 4096 until the fixture budget cut (README "Fixture size budget")
MASK_BITS_MAX = 8  # det.masks_bits holds the first min(D, 8) masks (16 before the budget cut)

IMAGE_MEAN = [0.485, 0.456, 0.406]
IMAGE_STD = [0.229, 0.224, 0.225]
ANCHOR_SIZES = ((32,), (64,), (128,), (256,), (512,))
ASPECT_RATIOS = ((0.5, 1.0, 2.0),) * len(ANCHOR_SIZES)

# Per-model calibration (see calibrate_predictors): box_bg_offset is added to the background
# logit; box_logit_std: class-logit std; box_candidates: see class_bias_shifts; rpn_delta:
# (std of dx / dy, std of dw / dh, mean of dw / dh) of the rpn deltas; box_delta_std: (dx / dy,
# dw / dh) std of the raw box deltas. Chosen so that the conditioning check passes with margin
# and the decision margins (README) stay clear of float noise.
MODELS = {
    "r50n": dict(
        seed=5001,
        block="bottleneck",
        layers=[3, 4, 6, 3],
        stem=8,
        widths=[4, 8, 16, 32],
        fpn=16,
        fc_dim=16,
        mask_convs=[16, 16, 16, 16],
        class_names=["__background__", "cup", "bottle", "book"],
        min_size=800,
        max_size=1333,
        box_bg_offset=7.0,
        box_logit_std=2.1,
        box_candidates=45,
        rpn_delta=(0.08, 0.2, 1.2),
        box_delta_std=(0.35, 0.14),
    ),
    "r18n": dict(
        seed=1806,
        block="basic",
        layers=[2, 2, 2, 2],
        stem=8,
        widths=[4, 8, 16, 32],
        fpn=16,
        fc_dim=16,
        mask_convs=[16, 16, 16, 16],
        class_names=["__background__", "cup", "bottle", "book", "keyboard"],
        min_size=320,
        max_size=400,
        box_bg_offset=8.0,
        box_logit_std=0.85,
        box_candidates=85,
        rpn_delta=(0.06, 0.15, 1.2),
        box_delta_std=(0.38, 0.16),
    ),
}

# Seeded weights and their calibration (init_weights, calibrate_frozen_bn,
# calibrate_predictors; every calibration step uses both images). The constants keep the
# fixture models well conditioned: their detections must not move when the RPN proposals
# move by float rounding (see "conditioning check" below and the README), while scores stay
# well separated so that the score threshold, NMS and top-k really act.
INIT_SMOOTH = 0.9  # share of the weight variance of every k x k conv (k >= 3; mask head and RPN
#                    excepted) in a smooth part: random channel mixing x binomial low-pass
#                    kernel (smooth features: small gradients w.r.t. box coordinates)
FPN_LEVEL_STD = [1.0, 1.2, 1.4, 1.7]  # FPN output std per level '0'..'3' ('pool' follows '3')
RPN_CONV_ACTIVE = 1.0  # rpn conv pre-activation mean = +1 std per unit (no all-ReLUs-off plateau)
RPN_PAD_DROP = 5.0  # objectness of anchors centred in the zero padding lowered by this many stds
RPN_LOGIT_TOP = 4.5  # largest objectness logit (probability 0.989)
RPN_LOGIT_ZERO_RANK = 1500  # the 1500th-largest objectness logit is 0 (probability 0.5)
RPN_DELTA_STD_XY = 0.05  # rpn box deltas dx, dy (weights 1,1,1,1); defaults, MODELS rpn_delta overrides
RPN_DELTA_STD_WH = 0.15  # rpn box deltas dw, dh
RPN_DELTA_SIZE_MEAN = 1.2  # mean of the rpn dw / dh (proposals 2.7-3.3x the anchors: no slivers)
BOX_FC_SUBSPACE = 8  # box head fc6 rows span the top-8 shift-insensitive pooled-feature directions
BOX_FC_ALPHA = 0.25  # weight lam^-alpha of generalized eigenvector k in the random fc6 rows
BOX_FC_EPS = 0.01  # px, finite-difference step of the pooled features' shift sensitivity
BOX_FC_BIAS = 0.5  # fc6 / fc7 biases: -mean + BOX_FC_BIAS * std * N(0, 1) of the pre-activation
BOX_LOGIT_STD = 1.0  # class logits (per column; geometric mean over the images), unless MODELS says
BOX_CANDIDATES = 40  # per foreground class and calibration image: pairs with score > 0.05, unless MODELS says
BOX_DELTA_STD_XY = 0.7  # box deltas dx, dy (raw, before the coder weights 10, 10): |dx / 10| <~ 0.3
#                        (defaults; MODELS box_delta_std overrides)
BOX_DELTA_STD_WH = 0.25  # box deltas dw, dh (raw, before the coder weights 5, 5): |dw / 5| <~ 0.2
MASK_LOGIT_STD = 3.0


# --------------------------------------------------------------------------------------
# determinism
# --------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------
# model construction
# --------------------------------------------------------------------------------------


class NarrowResNet(tv_resnet.ResNet):
    """torchvision ResNet with configurable stem / stage widths.

    Uses torchvision's own ``ResNet._make_layer`` / ``_forward_impl`` and its
    ``Bottleneck`` / ``BasicBlock``, so module names (conv1, bn1, layerN.M.convK,
    layerN.0.downsample.{0,1}) and the stride placement (the 3x3 conv in Bottleneck) are
    torchvision's. ``planes`` is the bottleneck width (out = planes * block.expansion).
    """

    def __init__(self, block, layers, stem, widths, norm_layer):
        nn.Module.__init__(self)
        self._norm_layer = norm_layer
        self.inplanes = stem
        self.dilation = 1
        self.groups = 1
        self.base_width = 64
        self.conv1 = nn.Conv2d(3, self.inplanes, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = norm_layer(self.inplanes)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(block, widths[0], layers[0])
        self.layer2 = self._make_layer(block, widths[1], layers[1], stride=2)
        self.layer3 = self._make_layer(block, widths[2], layers[2], stride=2)
        self.layer4 = self._make_layer(block, widths[3], layers[3], stride=2)


def block_class(kind):
    return {"bottleneck": tv_resnet.Bottleneck, "basic": tv_resnet.BasicBlock}[kind]


def build_model(spec, norm_layer=FrozenBatchNorm2d, anchor_sizes=ANCHOR_SIZES, **mask_rcnn_options) -> MaskRCNN:
    """torchvision's MaskRCNN of ``spec`` (in eval mode); training/train_maskrcnn.py passes
    BatchNorm2d, its anchors and its training options (``mask_rcnn_options`` go to MaskRCNN)."""
    block = block_class(spec["block"])
    body = NarrowResNet(block, spec["layers"], spec["stem"], spec["widths"], norm_layer)
    out_channels = [w * block.expansion for w in spec["widths"]]
    backbone = BackboneWithFPN(
        body,
        return_layers={"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"},
        in_channels_list=out_channels,
        out_channels=spec["fpn"],
        extra_blocks=LastLevelMaxPool(),
    )
    num_classes = len(spec["class_names"])
    anchor_gen = AnchorGenerator(anchor_sizes, (ASPECT_RATIOS[0],) * len(anchor_sizes))
    rpn_head = RPNHead(spec["fpn"], anchor_gen.num_anchors_per_location()[0])
    box_roi_pool = MultiScaleRoIAlign(featmap_names=["0", "1", "2", "3"], output_size=7, sampling_ratio=2)
    box_head = TwoMLPHead(spec["fpn"] * 7 * 7, spec["fc_dim"])
    box_predictor = FastRCNNPredictor(spec["fc_dim"], num_classes)
    mask_roi_pool = MultiScaleRoIAlign(featmap_names=["0", "1", "2", "3"], output_size=14, sampling_ratio=2)
    mask_head = MaskRCNNHeads(spec["fpn"], spec["mask_convs"], 1)
    mask_predictor = MaskRCNNPredictor(spec["mask_convs"][-1], spec["mask_convs"][-1], num_classes)
    model = MaskRCNN(
        backbone,
        num_classes=None,
        min_size=spec["min_size"],
        max_size=spec["max_size"],
        image_mean=IMAGE_MEAN,
        image_std=IMAGE_STD,
        rpn_anchor_generator=anchor_gen,
        rpn_head=rpn_head,
        box_roi_pool=box_roi_pool,
        box_head=box_head,
        box_predictor=box_predictor,
        mask_roi_pool=mask_roi_pool,
        mask_head=mask_head,
        mask_predictor=mask_predictor,
        **mask_rcnn_options,
    )
    model.eval()
    return model


def model_config(name, spec, model: MaskRCNN) -> dict:
    """The seg3d config (docs/model-config.md), read back from the model where possible."""
    block = block_class(spec["block"])
    rpn = model.rpn
    rh = model.roi_heads
    t = model.transform
    bn_eps = {m.eps for m in model.backbone.body.modules() if isinstance(m, FrozenBatchNorm2d)}
    assert len(bn_eps) == 1
    return {
        "flavour": "torchvision",
        "num_classes": len(spec["class_names"]),
        "class_names": list(spec["class_names"]),
        "input": {
            "channel_order": "rgb",
            "value_range": 1.0,
            "pixel_mean": list(t.image_mean),
            "pixel_std": list(t.image_std),
            "min_size": int(t.min_size[-1]),
            "max_size": int(t.max_size),
            "size_divisibility": int(t.size_divisible),
        },
        "backbone": {
            "block": spec["block"],
            "layers": list(spec["layers"]),
            "stem_channels": spec["stem"],
            "bottleneck_channels": list(spec["widths"]),
            "out_channels": [w * block.expansion for w in spec["widths"]],
            "stride_in_1x1": False,
            "frozen_bn_eps": float(bn_eps.pop()),
        },
        "fpn": {"out_channels": int(model.backbone.out_channels), "top_block": "max_pool"},
        "anchors": {
            "sizes": [s[0] for s in rpn.anchor_generator.sizes],
            "aspect_ratios": list(rpn.anchor_generator.aspect_ratios[0]),
            "round": True,
            "offset": 0.0,
        },
        "rpn": {
            "pre_nms_top_n": int(rpn._pre_nms_top_n["testing"]),
            "post_nms_top_n": int(rpn._post_nms_top_n["testing"]),
            "nms_thresh": float(rpn.nms_thresh),
            "min_size": float(rpn.min_size),
            "score_thresh": float(rpn.score_thresh),
            "bbox_reg_weights": [float(w) for w in rpn.box_coder.weights],
        },
        "box_head": {
            "pooler_resolution": int(rh.box_roi_pool.output_size[0]),
            "sampling_ratio": int(rh.box_roi_pool.sampling_ratio),
            "aligned": False,
            "num_fc": 2,
            "fc_dim": int(spec["fc_dim"]),
            "score_thresh": float(rh.score_thresh),
            "nms_thresh": float(rh.nms_thresh),
            "detections_per_img": int(rh.detections_per_img),
            "bbox_reg_weights": [float(w) for w in rh.box_coder.weights],
        },
        "mask_head": {
            "kind": "standard",
            "pooler_resolution": int(rh.mask_roi_pool.output_size[0]),
            "sampling_ratio": int(rh.mask_roi_pool.sampling_ratio),
            "aligned": False,
            "conv_dims": list(spec["mask_convs"]),
            "mask_threshold": 0.5,
        },
        "point_rend": None,
    }


# --------------------------------------------------------------------------------------
# seeded weights
# --------------------------------------------------------------------------------------


def init_weights(model: MaskRCNN, seed: int) -> None:
    """He-normal weights and small random biases for every parameter, in name order.

    Every k x k conv with k >= 3 outside the mask head and the RPN (stem, backbone 3x3, FPN
    outputs) is sqrt(1 - INIT_SMOOTH) * He-normal + sqrt(INIT_SMOOTH) * a[o, i] * B, with
    a ~ N(0, 2 / in_channels) and B the unit-norm binomial kernel: the features become smooth
    (small gradients w.r.t. box coordinates) while the kernels stay asymmetric. The RPN conv
    is He-normal minus its per-(out, in) mean (zero-mean, high-pass): the objectness then has
    many local maxima, so the proposals spread over the image instead of clustering (and NMS
    leaves more of them)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if p.dim() > 1:
                if name.endswith("conv5_mask.weight"):
                    # ConvTranspose2d(k=2, s=2): each output pixel sees in_channels taps
                    fan_in = p.shape[0]
                else:
                    fan_in = p[0].numel()
                w = torch.randn(p.shape, generator=g) * math.sqrt(2.0 / fan_in)
                if name.startswith("rpn.head.conv"):
                    w = w - w.mean(dim=(2, 3), keepdim=True)  # zero-mean (high-pass) 3x3 kernels
                elif p.dim() == 4 and p.shape[-1] > 2 and not name.startswith("roi_heads.mask"):
                    a = torch.randn(p.shape[:2], generator=g) * math.sqrt(2.0 / p.shape[1])
                    w = math.sqrt(1 - INIT_SMOOTH) * w + math.sqrt(INIT_SMOOTH) * a[:, :, None, None] * smooth_kernel(
                        p.shape[-1])
                p.copy_(w)
            else:
                p.copy_(torch.randn(p.shape, generator=g) * 0.05)


def calibrate_frozen_bn(model: MaskRCNN, images: list, seed: int) -> None:
    """Give every FrozenBatchNorm2d non-trivial statistics.

    In one forward pass over all calibration images (batched, zero-padded to a common size)
    each FrozenBatchNorm2d (in execution order) sets its running_mean / running_var from the
    per-channel statistics of its actual input (padding excluded), then perturbs them, and
    draws a random affine weight / bias, so activations stay O(1) on both images but the BN
    folding is really exercised (running_mean != 0, running_var != 1, weight != 1, bias != 0).
    """
    g = torch.Generator().manual_seed(seed + 7)
    handles = []
    with torch.no_grad():
        batches = [model.transform([im])[0] for im in images]
    hmax = max(b.tensors.shape[-2] for b in batches)
    wmax = max(b.tensors.shape[-1] for b in batches)
    x0 = torch.zeros(len(batches), 3, hmax, wmax)
    valid = torch.zeros(len(batches), 1, hmax, wmax)
    for i, b in enumerate(batches):
        h, w = b.image_sizes[0]
        x0[i, :, : b.tensors.shape[-2], : b.tensors.shape[-1]] = b.tensors[0]
        valid[i, :, :h, :w] = 1

    def pre_hook(mod, inputs):
        x = inputs[0]
        m = torch.nn.functional.interpolate(valid, size=x.shape[-2:], mode="nearest")
        n = m.sum()
        mean = (x * m).sum(dim=(0, 2, 3)) / n
        var = (((x - mean[None, :, None, None]) ** 2) * m).sum(dim=(0, 2, 3)) / n
        c = mean.numel()
        std = var.clamp_min(1e-6).sqrt()
        mod.running_mean.copy_(mean + 0.3 * std * torch.randn(c, generator=g))
        mod.running_var.copy_(var.clamp_min(1e-4) * torch.exp(0.4 * torch.randn(c, generator=g)))
        mod.weight.copy_(0.5 + torch.rand(c, generator=g))
        mod.bias.copy_(0.2 * torch.randn(c, generator=g))

    for m in model.backbone.body.modules():
        if isinstance(m, FrozenBatchNorm2d):
            handles.append(m.register_forward_pre_hook(pre_hook))
    with torch.no_grad():
        model.backbone.body(x0)
    for h in handles:
        h.remove()


def _output_stats(model: MaskRCNN, module: nn.Module, images, pick=None):
    """(rows, channels) float64 matrix of ``module``'s outputs over inference on each image."""
    images = [images] if isinstance(images, torch.Tensor) else list(images)
    outs = []

    def hook(mod, inp, out):
        o = out if pick is None else pick(out)
        outs.append(o.detach().reshape(o.shape[0], o.shape[1], -1).transpose(1, 2).reshape(-1, o.shape[1]))

    h = module.register_forward_hook(hook)
    with torch.no_grad():
        for image in images:
            model([image])
    h.remove()
    return torch.cat(outs, 0).double()


def _rescale(layer: nn.Module, cur_std: torch.Tensor, target_std: float, target_mean=None, cur_mean=None):
    """Affinely rescale a conv/linear layer so its outputs get the target std (and mean)."""
    with torch.no_grad():
        s = (target_std / cur_std.clamp_min(1e-12)).float()
        shape = (-1,) + (1,) * (layer.weight.dim() - 1)
        layer.weight.mul_(s.reshape(shape) if s.numel() > 1 else s)
        layer.bias.mul_(s)
        if target_mean is not None:
            layer.bias.add_((target_mean - cur_mean.float() * s))


def _rpn_level_logits(model: MaskRCNN, image: torch.Tensor) -> list[torch.Tensor]:
    outs = []
    h = model.rpn.head.register_forward_hook(lambda mod, inp, out: outs.append([o.detach().double() for o in out[0]]))
    with torch.no_grad():
        model([image])
    h.remove()
    return outs[0]


def suppress_padding_objectness(model: MaskRCNN, images: list) -> None:
    """Move the objectness weights along -(mean hidden feature of the anchor positions
    centred outside the resized image - mean of those inside), so that the mean logit
    outside drops by RPN_PAD_DROP standard deviations of the logits."""
    head = model.rpn.head
    hin, hout = [], []
    for image in images:
        hs = []
        hk = head.conv.register_forward_hook(lambda mod, inp, out: hs.append(out.detach().double()))
        with torch.no_grad():
            il, _ = model.transform([image])
            model.rpn(il, model.backbone(il.tensors))
        hk.remove()
        hgt, wid = il.image_sizes[0]
        Hp, Wp = il.tensors.shape[-2:]
        for h in hs:
            sy, sx = Hp // h.shape[-2], Wp // h.shape[-1]
            ys = torch.arange(h.shape[-2])[:, None] * sy
            xs = torch.arange(h.shape[-1])[None, :] * sx
            out = ((ys >= hgt) | (xs >= wid)).flatten()
            v = h[0].flatten(1).T
            hin.append(v[~out])
            hout.append(v[out])
    hin, hout = torch.cat(hin), torch.cat(hout)
    if len(hout) == 0:
        return
    d = hout.mean(0) - hin.mean(0)
    w = head.cls_logits.weight.detach().double()[:, :, 0, 0]
    z = torch.cat([hin, hout]) @ w.T
    drop = RPN_PAD_DROP * z.std(0)
    with torch.no_grad():
        head.cls_logits.weight.sub_((drop[:, None] * d[None, :] / float(d @ d)).float()[:, :, None, None])


def calibrate_predictors(model: MaskRCNN, images: list, spec: dict) -> None:
    """Rescale FPN outputs and predictor layers so their outputs have the target statistics
    over the calibration images (every step uses all of them)."""
    head = model.rpn.head
    fpn = model.backbone.fpn
    # 0. FPN outputs: per channel mean 0 and std FPN_LEVEL_STD[level] (larger on coarse
    #    levels, so that the RPN (shared by all levels) proposes boxes of all sizes; keeps
    #    every later activation O(1))
    for i, blk in enumerate(fpn.layer_blocks):
        o = _output_stats(model, blk, images)
        _rescale(blk[0], o.std(0), FPN_LEVEL_STD[i], torch.zeros(o.shape[1]), o.mean(0))
    # 1. RPN conv: every unit mostly active (pre-activation mean = RPN_CONV_ACTIVE std), so
    #    the objectness has no plateau of exactly equal logits where all ReLUs are off
    conv = head.conv[0][0]
    o = _output_stats(model, conv, images)
    with torch.no_grad():
        conv.bias.add_((-o.mean(0) + RPN_CONV_ACTIVE * o.std(0)).float())
    b0 = head.cls_logits.bias.detach().double()
    #    objectness of anchors centred in the zero padding (right / bottom of the resized
    #    image) lowered: their proposals would be clipped to slivers
    suppress_padding_objectness(model, images)
    # 2. objectness: one affine map of the logits (weight scale k, new bias) so that on the
    #    calibration images the largest logit is RPN_LOGIT_TOP and the RPN_LOGIT_ZERO_RANK-th
    #    largest (over all levels) is 0 (probability 0.5), both averaged over the images.
    tops, mids = [], []
    for image in images:
        lv = _rpn_level_logits(model, image)
        u = torch.cat([(x - b0[None, :, None, None]).flatten() for x in lv])
        tops.append(float(u.max()))
        mids.append(float(torch.topk(u, RPN_LOGIT_ZERO_RANK).values[-1]))
    top, mid = sum(tops) / len(tops), sum(mids) / len(mids)
    k = RPN_LOGIT_TOP / (top - mid)
    with torch.no_grad():
        head.cls_logits.weight.mul_(k)
        head.cls_logits.bias.copy_(torch.full_like(head.cls_logits.bias, -k * mid))
    #    anchor deltas (channel a * 4 + (dx, dy, dw, dh)): per channel std RPN_DELTA_STD_XY /
    #    RPN_DELTA_STD_WH, mean 0 for dx / dy and RPN_DELTA_SIZE_MEAN for dw / dh (proposals
    #    larger than the anchors and hardly shifted, so that none is a sliver)
    o = _output_stats(model, head.bbox_pred, images)
    a = o.shape[1] // 4
    sxy, swh, mwh = spec.get("rpn_delta", (RPN_DELTA_STD_XY, RPN_DELTA_STD_WH, RPN_DELTA_SIZE_MEAN))
    std = torch.tensor([sxy, sxy, swh, swh] * a, dtype=torch.float64)
    _rescale(head.bbox_pred, o.std(0) / std, 1.0, torch.tensor([0.0, 0.0, mwh, mwh] * a), o.mean(0))
    # 3. box head fc6 from the shift-insensitive subspace of the pooled features
    calibrate_box_fc(model, images, spec["seed"])
    # 4. box predictor: class logits free of the image-level mean feature difference, per
    #    column std box_logit_std (geometric mean over the images), background logit pushed up
    bp = model.roi_heads.box_predictor
    _project_out_image_mean(bp.cls_score, [_output_stats(model, model.roi_heads.box_head, image) for image in images])
    os_ = [_output_stats(model, bp, image, pick=lambda out: out[0][:, :, None]) for image in images]
    o = torch.cat(os_)
    gstd = torch.stack([x.std(0) for x in os_]).log().mean(0).exp()  # geometric mean over the images
    _rescale(bp.cls_score, gstd, spec.get("box_logit_std", BOX_LOGIT_STD), torch.zeros(o.shape[1]), o.mean(0))
    #    then push the background logit up by box_bg_offset and shift each foreground bias
    #    so that every class has at least about box_candidates (proposal, class) pairs with
    #    softmax score > score_thresh on each calibration image (balanced labels, a
    #    controlled number of detection candidates; class_bias_shifts)
    zs = [_output_stats(model, bp, image, pick=lambda out: out[0][:, :, None]) for image in images]
    thr = math.log(model.roi_heads.score_thresh / (1.0 - model.roi_heads.score_thresh))
    C = zs[0].shape[1]
    shift = torch.zeros(C, dtype=torch.float64)
    shift[0] = spec["box_bg_offset"]
    shift = class_bias_shifts(zs, shift, list(range(1, C)), thr, spec.get("box_candidates", BOX_CANDIDATES))
    with torch.no_grad():
        bp.cls_score.bias += shift.float()
    #    box deltas (raw, before the box coder weights 10, 10, 5, 5): per column mean 0 and
    #    std BOX_DELTA_STD_XY (dx, dy) / BOX_DELTA_STD_WH (dw, dh)
    o = _output_stats(model, bp, images, pick=lambda out: out[1][:, :, None])
    sxy, swh = spec.get("box_delta_std", (BOX_DELTA_STD_XY, BOX_DELTA_STD_WH))
    std = torch.tensor([sxy, sxy, swh, swh] * C, dtype=torch.float64)
    _rescale(bp.bbox_pred, o.std(0) / std, 1.0, torch.zeros(o.shape[1]), o.mean(0))
    # 5. mask logits
    mp = model.roi_heads.mask_predictor.mask_fcn_logits
    o = _output_stats(model, mp, images)
    _rescale(mp, o.std(0), MASK_LOGIT_STD, torch.zeros(o.shape[1]), o.mean(0))


def calibrate_box_fc(model: MaskRCNN, images: list, seed: int) -> None:
    """Box head fc6 from the pooled-feature directions that vary most across proposals
    relative to their sensitivity to sub-pixel proposal shifts, fc6 / fc7 biases centred.

    S = covariance of the flattened box.pooled over the calibration proposals (each image
    normalised, every (image, level) weighted equally), G = sum over the 4 coordinates of
    the Gram matrix of d pooled / d coordinate (finite differences, BOX_FC_EPS px). The top
    BOX_FC_SUBSPACE solutions v_k of S v = lam G v are the directions whose variance per
    unit shift sensitivity is largest; fc6 rows are seeded random combinations
    sum_k r_k lam_k^-BOX_FC_ALPHA v_k (dense and asymmetric, but shift-insensitive), scaled
    to unit output std; the fc6 / fc7 biases put every unit's pre-activation at
    -mean + BOX_FC_BIAS * std * N(0, 1) so that no ReLU is dead or always on."""
    rh = model.roi_heads
    fc6 = rh.box_head.fc6
    X, J, LV = [], [[], [], [], []], []
    for image in images:
        cap = run_with_capture(model, image)
        feats, props, isz = cap["fpn"], cap["rpn"][0], tuple(cap["transform"][1][0])
        with torch.no_grad():
            x0 = rh.box_roi_pool(feats, [props], [isz]).flatten(1).double()
            X.append(x0)
            LV.append(fpn_level_counts(rh.box_roi_pool, props))
            for k in range(4):
                pk = props.clone()
                pk[:, k] += BOX_FC_EPS
                J[k].append((rh.box_roi_pool(feats, [pk], [isz]).flatten(1).double() - x0) / BOX_FC_EPS)
    IM = torch.cat([torch.full((len(x),), i, dtype=torch.int64) for i, x in enumerate(X)])
    X = torch.cat(X)
    LV = torch.cat(LV)
    wts = torch.ones(len(X), dtype=torch.float64)
    for i in torch.unique(IM):  # every populated (image, level) counts equally
        for lvl in torch.unique(LV[IM == i]):
            m = (LV == lvl) & (IM == i)
            wts[m] = 1.0 / int(m.sum())
    wts /= wts.sum()
    mu = (wts[:, None] * X).sum(0)
    Xc = X - mu
    G = sum((torch.cat(Jk) * wts[:, None]).T @ torch.cat(Jk) for Jk in J)
    Greg = G + 1e-6 * torch.eye(len(G), dtype=G.dtype) * G.trace() / len(G)
    S = 0
    for i in torch.unique(IM):  # each image's covariance normalised by its total variance / sensitivity
        m = IM == i
        Si = (Xc[m] * wts[m, None]).T @ Xc[m]
        S = S + Si / float(torch.linalg.solve(Greg, Si).trace())
    lam, V = _generalized_top(S, G, BOX_FC_SUBSPACE)
    g = torch.Generator().manual_seed(seed + 11)
    R = torch.randn(fc6.out_features, BOX_FC_SUBSPACE, generator=g, dtype=torch.float64)
    W = (R * lam.clamp_min(1e-30) ** (-BOX_FC_ALPHA)) @ V.T
    W = W / ((Xc @ W.T).pow(2) * wts[:, None]).sum(0).sqrt()[:, None]
    b = -(mu @ W.T) + BOX_FC_BIAS * torch.randn(fc6.out_features, generator=g, dtype=torch.float64)
    with torch.no_grad():
        fc6.weight.copy_(W.float())
        fc6.bias.copy_(b.float())
    fc7 = rh.box_head.fc7
    o = _output_stats(model, fc7, images)
    r = torch.randn(fc7.out_features, generator=g, dtype=torch.float64)
    with torch.no_grad():
        fc7.bias.add_((-o.mean(0) + BOX_FC_BIAS * o.std(0) * r).float())


def make_model(name: str, calib_images: list) -> tuple[MaskRCNN, dict]:
    """Seeded weights, then calibration on all of ``calib_images``: FrozenBN statistics,
    FPN output scales, RPN, box head fc6 / fc7, box and mask predictors (in this order)."""
    spec = MODELS[name]
    torch.manual_seed(spec["seed"])
    model = build_model(spec)
    init_weights(model, spec["seed"])
    calibrate_frozen_bn(model, calib_images, spec["seed"])
    calibrate_predictors(model, calib_images, spec)
    # round-trip through float32 contiguous copies so that what is saved is what is run
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(sd)
    return model, model_config(name, spec, model)


# --------------------------------------------------------------------------------------
# images
# --------------------------------------------------------------------------------------


def make_synthetic_png(path: Path) -> None:
    """300 wide x 200 high RGB: gradients, a faint texture, filled shapes, a noise patch."""
    rng = np.random.default_rng(20240601)
    h, w = 200, 300
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w, 3), np.float64)
    img[..., 0] = 40 + 120 * xx / (w - 1)
    img[..., 1] = 60 + 100 * yy / (h - 1)
    img[..., 2] = 150 - 80 * (xx + yy) / (w + h - 2)
    # rectangles
    img[30:90, 20:110] = [220, 40, 40]
    img[120:185, 150:280] = [30, 170, 60]
    img[10:60, 200:290] = [240, 220, 50]
    # disc
    disc = (xx - 90) ** 2 + (yy - 140) ** 2 < 38**2
    img[disc] = [40, 60, 210]
    # ring
    r = np.sqrt((xx - 230) ** 2 + (yy - 90) ** 2)
    img[(r > 18) & (r < 28)] = [250, 250, 250]
    # triangle
    tri = (yy > 20) & (yy < 100) & (np.abs(xx - 150) < (yy - 20) * 0.45)
    img[tri] = [120, 30, 160]
    # stripes
    stripes = (xx > 10) & (xx < 60) & (yy > 170) & (yy < 195) & ((xx // 5) % 2 == 0)
    img[stripes] = [10, 10, 10]
    # seeded noise, only in one 64x64 patch (noise does not compress: it keeps the PNG small)
    img[130:194, 226:290] += rng.normal(0.0, 12.0, size=(64, 64, 3))
    # a faint deterministic texture everywhere, so no region is perfectly flat
    img += 3.0 * (np.sin(xx * 0.7) * np.cos(yy * 0.45))[..., None]
    arr = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr, mode="RGB").save(path, format="PNG", optimize=False, compress_level=9)


def calibration_images(inputs: dict) -> list:
    """The calibration images (every calibration step uses both): the synthetic one, then
    the TUM frame."""
    return [inputs["synth"], inputs["tum"]]


def load_image(path: Path) -> torch.Tensor:
    with Image.open(path) as im:
        arr = np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    assert arr.ndim == 3 and arr.shape[2] == 3
    return torch.from_numpy(arr).permute(2, 0, 1).float() / 255


# --------------------------------------------------------------------------------------
# running the model with capture hooks
# --------------------------------------------------------------------------------------


def run_with_capture(model: MaskRCNN, image: torch.Tensor) -> dict:
    cap: dict = {}
    handles = []

    def fwd(name, fn):
        def hook(mod, inp, out):
            cap[name] = fn(out)

        return hook

    m = model
    rh = m.roi_heads
    handles.append(
        m.transform.register_forward_hook(
            fwd("transform", lambda o: (o[0].tensors.detach().clone(), list(o[0].image_sizes)))
        )
    )
    handles.append(
        m.backbone.register_forward_hook(fwd("fpn", lambda o: OrderedDict((k, v.detach().clone()) for k, v in o.items())))
    )
    handles.append(m.rpn.register_forward_hook(fwd("rpn", lambda o: [b.detach().clone() for b in o[0]])))
    handles.append(rh.box_roi_pool.register_forward_hook(fwd("box.pooled", lambda o: o.detach().clone())))
    handles.append(rh.box_head.register_forward_hook(fwd("box.features", lambda o: o.detach().clone())))
    handles.append(
        rh.box_predictor.register_forward_hook(fwd("box.pred", lambda o: (o[0].detach().clone(), o[1].detach().clone())))
    )
    handles.append(rh.mask_roi_pool.register_forward_hook(fwd("mask.pooled", lambda o: o.detach().clone())))
    handles.append(
        rh.register_forward_hook(
            fwd("roi_heads", lambda o: [{k: v.detach().clone() for k, v in r.items()} for r in o[0]])
        )
    )

    # filter_proposals is a plain method: wrap it on the instance to see its scores
    orig_filter = m.rpn.filter_proposals

    def filter_wrapper(proposals, objectness, image_shapes, num_anchors_per_level):
        boxes, scores = orig_filter(proposals, objectness, image_shapes, num_anchors_per_level)
        cap["rpn.filter"] = ([b.detach().clone() for b in boxes], [s.detach().clone() for s in scores])
        # the inputs, for the margin report only (never stored)
        cap["rpn.filter_in"] = (proposals.detach().clone(), objectness.detach().clone(), list(image_shapes),
                                list(num_anchors_per_level))
        return boxes, scores

    # likewise the box postprocessing, to see its inputs (for the margin report only)
    orig_post = rh.postprocess_detections

    def post_wrapper(class_logits, box_regression, proposals, image_shapes):
        cap["box.post_in"] = (class_logits.detach().clone(), box_regression.detach().clone(),
                              [p.detach().clone() for p in proposals], list(image_shapes))
        return orig_post(class_logits, box_regression, proposals, image_shapes)

    m.rpn.filter_proposals = filter_wrapper
    rh.postprocess_detections = post_wrapper
    try:
        with torch.no_grad():
            out = m([image])[0]
    finally:
        del m.rpn.filter_proposals
        del rh.postprocess_detections
        for h in handles:
            h.remove()
    cap["out"] = {k: v.detach().clone() for k, v in out.items()}
    return cap


def fpn_level_counts(pool: MultiScaleRoIAlign, boxes: torch.Tensor) -> torch.Tensor:
    """The level (0 = '0' ... 3 = '3') MultiScaleRoIAlign's own LevelMapper gives each box."""
    assert pool.map_levels is not None
    return pool.map_levels([boxes]).to(torch.int64)


# --------------------------------------------------------------------------------------
# fixture writing
# --------------------------------------------------------------------------------------


def sample_indices(numel: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    # int32 halves the index bytes (the Rust reader accepts int32 and int64); every sampled
    # tensor here has far fewer than 2^31 elements
    assert numel < 2**31
    return np.sort(rng.choice(numel, SAMPLE_COUNT, replace=False)).astype(np.int32)


def put(d: dict, name: str, value, force_whole: bool = False) -> None:
    a = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
    a = np.ascontiguousarray(a)
    if a.size > SAMPLE_LIMIT and not force_whole:
        idx = sample_indices(a.size)
        d[f"{name}.shape"] = np.asarray(a.shape, dtype=np.int64)
        d[f"{name}.idx"] = idx
        d[f"{name}.val"] = a.reshape(-1)[idx].astype(np.float32)
        d[f"{name}.absmax"] = np.asarray([np.abs(a).max()], dtype=np.float32)
        d[f"{name}.sum"] = np.asarray([a.astype(np.float64).sum()], dtype=np.float64)
    else:
        d[name] = a


def det_tensors(d: dict, cap: dict) -> None:
    out = cap["out"]
    rh = cap["roi_heads"][0]
    masks = out["masks"][:, 0]  # (D, H, W) pasted probabilities
    D, H, W = masks.shape
    binm = masks > 0.5
    put(d, "det.boxes", out["boxes"])
    put(d, "det.boxes_resized", rh["boxes"])
    put(d, "det.scores", out["scores"])
    put(d, "det.labels", out["labels"].to(torch.int64))
    put(d, "det.mask_area", binm.reshape(D, -1).sum(1).to(torch.int64))
    put(d, "det.mask_prob_sum", masks.reshape(D, -1).to(torch.float64).sum(1))
    k = min(D, MASK_BITS_MAX)
    bits = np.packbits(binm[:k].reshape(k, H * W).numpy().astype(np.uint8), axis=1)
    if k == 0:
        bits = np.zeros((0, (H * W + 7) // 8), np.uint8)
    put(d, "det.masks_bits", bits, force_whole=True)


def stage_tensors(model: MaskRCNN, image: torch.Tensor, cap: dict) -> dict:
    d: dict = {}
    padded, sizes = cap["transform"]
    h, w = sizes[0]
    put(d, "orig_size", np.asarray(image.shape[-2:], dtype=np.int64))
    put(d, "resized_size", np.asarray([h, w], dtype=np.int64))
    put(d, "preprocessed", padded)
    for k, v in cap["fpn"].items():
        put(d, f"fpn.{k}", v)
    props = cap["rpn"][0]
    fb, fs = cap["rpn.filter"]
    assert torch.equal(props, fb[0])
    put(d, "rpn.proposals", props)
    put(d, "rpn.scores", fs[0])
    put(d, "box.pooled", cap["box.pooled"])
    put(d, "box.levels", fpn_level_counts(model.roi_heads.box_roi_pool, props))
    put(d, "box.features", cap["box.features"])
    put(d, "box.class_logits", cap["box.pred"][0])
    put(d, "box.box_regression", cap["box.pred"][1])
    det_tensors(d, cap)
    put(d, "mask.pooled", cap["mask.pooled"])
    rh = cap["roi_heads"][0]
    put(d, "mask.levels", fpn_level_counts(model.roi_heads.mask_roi_pool, rh["boxes"]))
    put(d, "mask.probs", rh["masks"])
    return d


def save_fixture(d: dict, path: Path, meta: dict) -> None:
    # sealed (sealed_safetensors.py): the digests of every tensor, and a deterministic header
    metadata = {"seg3d_fixture": json.dumps(meta, sort_keys=True)}
    np_save_file({k: np.ascontiguousarray(v) for k, v in d.items()}, str(path), metadata=metadata)
    seal(path)


def save_state_dict(model: MaskRCNN, cfg: dict, path: Path, dtype=torch.float32) -> dict:
    sd = {k: v.detach().to(dtype).contiguous().clone() for k, v in model.state_dict().items()}
    assert not any(k.endswith("num_batches_tracked") for k in sd)
    torch_save_file(sd, str(path), metadata={"seg3d_config": json.dumps(cfg, sort_keys=True)})
    seal(path)
    return sd


def coco_state_dict_json(path: Path) -> None:
    body = tv_resnet.resnet50(weights=None, norm_layer=FrozenBatchNorm2d)
    backbone = _resnet_fpn_extractor(body, 3)
    model = MaskRCNN(backbone, num_classes=91)
    sd = model.state_dict()
    assert not any(k.endswith("num_batches_tracked") for k in sd)
    assert len(_COCO_CATEGORIES) == 91
    doc = {
        "torchvision": torchvision.__version__.split("+")[0],
        "builder": "MaskRCNN(_resnet_fpn_extractor(resnet50(norm_layer=FrozenBatchNorm2d), 3), num_classes=91)",
        "categories": list(_COCO_CATEGORIES),
        "names": {k: list(v.shape) for k, v in sd.items()},
    }
    path.write_text(json.dumps(doc, sort_keys=True, indent=1) + "\n")


def summarize(tag: str, d: dict, cap: dict, model: MaskRCNN, class_names) -> str:
    props = cap["rpn"][0]
    out = cap["out"]
    lv = fpn_level_counts(model.roi_heads.box_roi_pool, props).numpy()
    lv_counts = {f"'{i}'": int((lv == i).sum()) for i in range(4)}
    mlv = fpn_level_counts(model.roi_heads.mask_roi_pool, cap["roi_heads"][0]["boxes"]).numpy()
    mlv_counts = {f"'{i}'": int((mlv == i).sum()) for i in range(4)}
    labels = out["labels"].tolist()
    hist = {class_names[i]: labels.count(i) for i in sorted(set(labels))}
    sc = out["scores"]
    area = d["det.mask_area"]
    npix = int(d["orig_size"][0] * d["orig_size"][1])
    lines = [
        f"[{tag}] orig {tuple(d['orig_size'].tolist())} resized {tuple(d['resized_size'].tolist())} "
        f"padded {tuple(cap['transform'][0].shape[-2:])}",
        f"  proposals {props.shape[0]} (rpn score {float(cap['rpn.filter'][1][0].min()):.4f}..{float(cap['rpn.filter'][1][0].max()):.4f})"
        f", box RoI levels {lv_counts}",
        f"  detections {sc.numel()}"
        + (f", scores {float(sc.min()):.4f}..{float(sc.max()):.4f}" if sc.numel() else "")
        + f", labels {hist}, mask RoI levels {mlv_counts}",
        f"  mask area px: min {int(area.min()) if area.size else 0} max {int(area.max()) if area.size else 0}"
        f" (empty {int((area == 0).sum())}, full-image {int((area == npix).sum())})",
    ]
    return "\n".join(lines)


def _nms_iou_margin(boxes, scores, groups, keep, thresh, top=None) -> float:
    """min |IoU - thresh| over the comparisons the greedy NMS actually makes: every kept box
    against each lower-scored box of its group that no earlier kept box has suppressed
    (IoU in float64; the kept set is checked against ``keep``). With ``top``, only boxes that
    score at least as high as the top-th kept box count (the others cannot reach the output)."""
    best = math.inf
    kept_all = torch.zeros(len(scores), dtype=torch.bool)
    kept_all[keep] = True
    floor = scores[keep[top - 1]] if top is not None and len(keep) > top else -math.inf
    for gid in torch.unique(groups):
        idx = torch.nonzero(groups == gid).flatten()
        order = idx[scores[idx].sort(descending=True, stable=True).indices]
        iou = torchvision.ops.box_iou(boxes[order].double(), boxes[order].double())
        alive = torch.ones(len(order), dtype=torch.bool)
        for r in range(len(order)):
            if not alive[r]:
                continue
            assert bool(kept_all[order[r]]), "NMS replay disagrees with keep"
            later = torch.arange(len(order)) > r
            cmp = later & alive & (scores[order] >= floor)
            if cmp.any():
                best = min(best, float((iou[r, cmp] - thresh).abs().min()))
            alive &= ~(later & (iou[r] > thresh))
    return best


def _level_margin(pool: MultiScaleRoIAlign, boxes: torch.Tensor) -> float:
    """Smallest distance of torchvision's LevelMapper value (before floor) to a level boundary
    that matters (3, 4, 5: the levels are clamped to 2..5)."""
    m = pool.map_levels
    s = torch.sqrt(torchvision.ops.box_area(boxes))
    lv = m.lvl0 + torch.log2(s / m.s0) + torch.tensor(m.eps, dtype=s.dtype)
    return min(float((lv - b).abs().min()) for b in (3.0, 4.0, 5.0)) if lv.numel() else math.inf


def margins(model: MaskRCNN, cap: dict) -> str:
    """How close the reference is to its discrete decisions (for choosing test tolerances).

    Re-runs torchvision's RegionProposalNetwork.filter_proposals and
    RoIHeads.postprocess_detections step by step on their captured inputs (with the same
    torchvision ops) to see the intermediate sets, and checks that this reproduces the
    model's own outputs."""
    from torchvision.ops import boxes as box_ops

    rpn = model.rpn
    rh = model.roi_heads
    out = []
    # RPN: per-level pre-NMS top-n on the logits
    proposals, objectness, shapes, per_level = cap["rpn.filter_in"]
    obj = objectness.reshape(-1)
    gaps = []
    start = 0
    for n in per_level:
        v = obj[start:start + n].sort(descending=True).values
        if n > rpn.pre_nms_top_n():
            gaps.append(float(v[rpn.pre_nms_top_n() - 1] - v[rpn.pre_nms_top_n()]))
        start += n
    out.append(f"rpn pre-NMS top-{rpn.pre_nms_top_n()} logit gap per level {min(gaps):.2e}" if gaps else
               "rpn pre-NMS: all anchors kept")
    levels = torch.cat([torch.full((n,), i, dtype=torch.int64) for i, n in enumerate(per_level)])
    top = rpn._get_top_n_idx(obj[None], per_level)[0]

    def select(top):  # filter_proposals after the per-level top-n
        b = box_ops.clip_boxes_to_image(proposals[0][top], shapes[0])
        s = torch.sigmoid(obj[top])
        lv = levels[top]
        k = box_ops.remove_small_boxes(b, rpn.min_size)
        b, s, lv = b[k], s[k], lv[k]
        k = torch.where(s >= rpn.score_thresh)[0]
        b, s, lv = b[k], s[k], lv[k]
        return b[box_ops.batched_nms(b, s, lv, rpn.nms_thresh)[: rpn.post_nms_top_n()]]

    # swapping the n-th and (n+1)-th anchor of each level at the top-n cut: does the output change?
    swaps = []
    start = 0
    for li, n in enumerate(per_level):
        if n > rpn.pre_nms_top_n():
            order = obj[start:start + n].sort(descending=True).indices
            t2 = top.clone()
            t2[t2 == start + order[rpn.pre_nms_top_n() - 1]] = start + order[rpn.pre_nms_top_n()]
            alt = select(t2)
            swaps.append(len(alt) == len(cap["rpn"][0]) and torch.equal(alt, cap["rpn"][0]))
        start += n
    out.append("rpn top-n cut swap changes the proposals: " + ("never" if all(swaps) else
                                                              f"{swaps.count(False)} of {len(swaps)} levels"))
    boxes = box_ops.clip_boxes_to_image(proposals[0][top], shapes[0])
    scores = torch.sigmoid(obj[top])
    lvl = levels[top]
    keep = box_ops.remove_small_boxes(boxes, rpn.min_size)
    boxes, scores, lvl = boxes[keep], scores[keep], lvl[keep]
    keep = torch.where(scores >= rpn.score_thresh)[0]
    boxes, scores, lvl = boxes[keep], scores[keep], lvl[keep]
    keep = box_ops.batched_nms(boxes, scores, lvl, rpn.nms_thresh)
    assert torch.equal(boxes[keep[: rpn.post_nms_top_n()]], cap["rpn"][0])
    m = _nms_iou_margin(boxes, scores, lvl, keep, rpn.nms_thresh, rpn.post_nms_top_n())
    out.append(f"rpn NMS |IoU-{rpn.nms_thresh}| {m:.2e}")
    ks = scores[keep]
    if len(ks) > rpn.post_nms_top_n():
        n = rpn.post_nms_top_n()
        out.append(f"rpn post-NMS {n}th-{n + 1}st score gap {float(ks[n - 1] - ks[n]):.2e}")
    rs = cap["rpn.filter"][1][0]
    out.append(f"rpn.scores exact ties {int((rs[:-1] == rs[1:]).sum())}")
    pb = cap["rpn"][0]
    out.append(f"rpn.proposals exact duplicates {len(pb) - len(torch.unique(pb, dim=0))}")
    out.append(f"box level |lvl - boundary| {_level_margin(rh.box_roi_pool, cap['rpn'][0]):.2e}")
    # box head postprocessing
    class_logits, box_regression, props, shapes = cap["box.post_in"]
    pred_boxes = rh.box_coder.decode(box_regression, props)
    pred_scores = torch.softmax(class_logits, -1)
    c = class_logits.shape[-1]
    b = box_ops.clip_boxes_to_image(pred_boxes.reshape(-1, c, 4), shapes[0])[:, 1:].reshape(-1, 4)
    sc = pred_scores[:, 1:].reshape(-1)
    lab = torch.arange(c).view(1, -1).expand_as(pred_scores)[:, 1:].reshape(-1)
    out.append(f"box |score-{rh.score_thresh}| {float((sc - rh.score_thresh).abs().min()):.2e}")
    inds = torch.where(sc > rh.score_thresh)[0]
    b, sc, lab = b[inds], sc[inds], lab[inds]
    keep = box_ops.remove_small_boxes(b, min_size=1e-2)
    b, sc, lab = b[keep], sc[keep], lab[keep]
    keep = box_ops.batched_nms(b, sc, lab, rh.nms_thresh)
    final = cap["roi_heads"][0]
    assert torch.equal(b[keep[: rh.detections_per_img]], final["boxes"])
    out.append(f"box: {len(inds)} candidates > score_thresh")
    m = _nms_iou_margin(b, sc, lab, keep, rh.nms_thresh, rh.detections_per_img)
    out.append(f"box NMS |IoU-{rh.nms_thresh}| {m:.2e}")
    kept = sc[keep]
    if len(kept) > rh.detections_per_img:
        n = rh.detections_per_img
        out.append(f"box {n}th-{n + 1}st score gap {float(kept[n - 1] - kept[n]):.2e}")
    out.append(f"mask level |lvl - boundary| {_level_margin(rh.mask_roi_pool, final['boxes']):.2e}")
    soft = cap["out"]["masks"]
    out.append(f"pasted pixels within 1e-4 of 0.5: {int(((soft - 0.5).abs() < 1e-4).sum())}")
    return "  margins: " + "; ".join(out)


# --------------------------------------------------------------------------------------
# conditioning check
# --------------------------------------------------------------------------------------

# A port that matches every stage on the reference's own stage inputs still computes its own
# RPN proposals, which differ from the reference's by float rounding (~1e-3 px). The check
# perturbs the final RPN proposals by that much and reruns the box head, the box
# post-processing and the mask head: a well-conditioned fixture model gives the same
# detections (COND_* bounds); an ill-conditioned one (large high-frequency features, large
# box deltas, sliver boxes) amplifies the perturbation.
COND_MAX_MASK_PROB_DIFF = 1e-3  # mask.probs (28x28, before pasting)


def heads_on_proposals(model: MaskRCNN, features, proposals: torch.Tensor, image_size, orig_size) -> dict:
    """The roi_heads (box head, postprocess_detections, mask head) and transform.postprocess
    on the given proposals, plus each detection's proposal row (for matching)."""
    from torchvision.ops import boxes as box_ops

    rh = model.roi_heads
    with torch.no_grad():
        result, _ = rh(features, [proposals], [image_size])
        r = result[0]
        bf = rh.box_head(rh.box_roi_pool(features, [proposals], [image_size]))
        logits, reg = rh.box_predictor(bf)
        # postprocess_detections step by step, keeping the flat (proposal, class) index
        c = logits.shape[-1]
        deltas = reg.reshape(-1, c, 4) / torch.tensor(rh.box_coder.weights)
        pb = box_ops.clip_boxes_to_image(rh.box_coder.decode(reg, [proposals]).reshape(-1, c, 4), image_size)
        b = pb[:, 1:].reshape(-1, 4)
        sc = torch.softmax(logits, -1)[:, 1:].reshape(-1)
        lab = torch.arange(c).view(1, -1).expand(len(proposals), c)[:, 1:].reshape(-1)
        flat = torch.arange(len(sc))
        inds = torch.where(sc > rh.score_thresh)[0]
        b, sc, lab, flat = b[inds], sc[inds], lab[inds], flat[inds]
        keep = box_ops.remove_small_boxes(b, min_size=1e-2)
        b, sc, lab, flat = b[keep], sc[keep], lab[keep], flat[keep]
        keep = box_ops.batched_nms(b, sc, lab, rh.nms_thresh)[: rh.detections_per_img]
        assert torch.equal(b[keep], r["boxes"]) and torch.equal(lab[keep], r["labels"])
        post = model.transform.postprocess([dict(r)], [image_size], [orig_size])[0]
    return {
        "boxes_resized": r["boxes"],
        "boxes": post["boxes"],
        "scores": r["scores"],
        "labels": r["labels"],
        "proposal": flat[keep] // (c - 1),
        "mask_probs": r["masks"],
        "masks": post["masks"][:, 0] > 0.5,
        "det_deltas": deltas[flat[keep] // (c - 1), r["labels"]],
        "all_deltas": deltas[:, 1:].reshape(-1, 4),
    }


def compare_detections(ref: dict, per: dict) -> dict:
    """Match detections by (proposal row, label) and measure the differences."""
    key = lambda d: [(int(p), int(l)) for p, l in zip(d["proposal"], d["labels"])]  # noqa: E731
    kr, kp = key(ref), key(per)
    res = {"n_ref": len(kr), "n_per": len(kp), "same_set": sorted(kr) == sorted(kp), "same_order": kr == kp}
    pos = {k: i for i, k in enumerate(kp)}
    ir = [i for i, k in enumerate(kr) if k in pos]
    ip = [pos[kr[i]] for i in ir]
    res["unmatched"] = len(kr) - len(ir) + len(kp) - len(ip)
    sr = set(kr) - set(kp)
    sp = set(kp) - set(kr)
    res["diff"] = ([(k, round(float(ref["scores"][kr.index(k)]), 5)) for k in sorted(sr)]
                   + [(k, round(float(per["scores"][kp.index(k)]), 5)) for k in sorted(sp)])
    if not ir:
        res.update(iou=1.0, score=0.0, coord=0.0, coord_orig=0.0, mask_prob=0.0, mask_iou=1.0, mask_iou_k=1.0)
        return res
    ir, ip = torch.tensor(ir), torch.tensor(ip)
    res["iou"] = float(_box_iou_pairs(ref["boxes_resized"][ir], per["boxes_resized"][ip]).min())
    res["score"] = float((ref["scores"][ir].double() - per["scores"][ip].double()).abs().max())
    res["coord"] = float((ref["boxes_resized"][ir].double() - per["boxes_resized"][ip].double()).abs().max())
    res["coord_orig"] = float((ref["boxes"][ir].double() - per["boxes"][ip].double()).abs().max())
    res["mask_prob"] = float((ref["mask_probs"][ir].double() - per["mask_probs"][ip].double()).abs().max())
    mr, mp = ref["masks"][ir], per["masks"][ip]
    inter = (mr & mp).flatten(1).sum(1).double()
    union = (mr | mp).flatten(1).sum(1).double()
    miou = torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))
    res["mask_iou"] = float(miou.min())
    first = ir < MASK_BITS_MAX  # the masks stored bit for bit (det.masks_bits)
    res["mask_iou_k"] = float(miou[first].min()) if bool(first.any()) else 1.0
    return res


def conditioning(model: MaskRCNN, image: torch.Tensor, cap: dict) -> tuple[str, dict]:
    """Perturb the final RPN proposals (COND_DRAWS seeded draws), rerun the heads, compare
    with the unperturbed run; returns the report line and the worst values."""
    feats = cap["fpn"]
    props = cap["rpn"][0]
    image_size = tuple(cap["transform"][1][0])
    orig_size = tuple(image.shape[-2:])
    ref = heads_on_proposals(model, feats, props, image_size, orig_size)
    # the heads rerun on the unperturbed proposals reproduce the model's own output
    assert torch.equal(ref["boxes"], cap["out"]["boxes"]) and torch.equal(ref["scores"], cap["out"]["scores"])
    worst = dict(iou=1.0, score=0.0, coord=0.0, coord_orig=0.0, mask_prob=0.0, mask_iou=1.0, mask_iou_k=1.0, unmatched=0,
                 same_order=True, same_count=True)
    for k in range(COND_DRAWS):
        per = heads_on_proposals(model, feats, perturb_boxes(props, image_size, k), image_size, orig_size)
        r = compare_detections(ref, per)
        for f in ("iou", "mask_iou", "mask_iou_k"):
            worst[f] = min(worst[f], r[f])
        for f in ("score", "coord", "coord_orig", "mask_prob", "unmatched"):
            worst[f] = max(worst[f], r[f])
        worst["same_order"] &= r["same_order"]
        if r["diff"]:
            worst.setdefault("diff", []).append(r["diff"])
        worst["same_count"] &= r["n_ref"] == r["n_per"]
    dets = ref["boxes_resized"]
    side = torch.minimum(dets[:, 2] - dets[:, 0], dets[:, 3] - dets[:, 1]) if len(dets) else torch.zeros(1)
    dd, ad = ref["det_deltas"].abs(), ref["all_deltas"].abs()
    worst.update(thin_props=thin_fraction(props), thin_dets=thin_fraction(dets), min_side=float(side.min()))
    # detections whose proposal box also occurs as another proposal (e.g. the full image,
    # clipped from anchors of two levels): their candidates tie exactly with the twin's, so
    # NMS keeps whichever the score sort puts first
    _, inv, cnt = torch.unique(props, dim=0, return_inverse=True, return_counts=True)
    worst["dup_dets"] = int((cnt[inv][ref["proposal"]] > 1).sum()) if len(dets) else 0
    line = (f"  conditioning (+-{COND_NOISE:g} px on the proposals, {COND_DRAWS} draws): same detections "
            f"{worst['same_count'] and worst['unmatched'] == 0} (order {worst['same_order']}), worst box IoU "
            f"{worst['iou']:.7f}, score diff {worst['score']:.2e}, coord diff {worst['coord']:.2e} px "
            f"(original {worst['coord_orig']:.2e}), mask prob diff {worst['mask_prob']:.2e}, pasted mask IoU "
            f"{worst['mask_iou']:.4f} (first {MASK_BITS_MAX}: {worst['mask_iou_k']:.4f}); thinner than 1 px: proposals {worst['thin_props']:.3f}, detections "
            f"{worst['thin_dets']:.3f} (smallest detection side {worst['min_side']:.1f} px); detections from a "
            f"duplicated proposal {worst['dup_dets']}; box deltas after "
            f"the coder weights: detections |dx,dy| <= {float(dd[:, :2].max()) if len(dd) else 0:.3f}, "
            f"|dw,dh| <= {float(dd[:, 2:].max()) if len(dd) else 0:.3f}; all |dx,dy| <= {float(ad[:, :2].max()):.3f}, "
            f"|dw,dh| <= {float(ad[:, 2:].max()):.3f}")
    return line, worst


def detections_only(model, image) -> dict:
    cap = run_with_capture(model, image)
    d: dict = {}
    put(d, "orig_size", np.asarray(image.shape[-2:], dtype=np.int64))
    put(d, "resized_size", np.asarray(cap["transform"][1][0], dtype=np.int64))
    det_tensors(d, cap)
    return d, cap


def main() -> int:
    set_determinism()
    FIXTURES.mkdir(parents=True, exist_ok=True)
    make_synthetic_png(SYNTH_PNG)
    if not TUM_COLOR.exists():
        print(f"missing input image {TUM_COLOR}", file=sys.stderr)
        return 1
    inputs = {"tum": load_image(TUM_COLOR), "synth": load_image(SYNTH_PNG)}
    versions = {"torch": torch.__version__, "torchvision": torchvision.__version__}
    report = []
    cond = []
    for name in MODELS:
        model, cfg = make_model(name, calibration_images(inputs))
        save_state_dict(model, cfg, FIXTURES / f"tv_{name}.safetensors")
        for iname, image in inputs.items():
            cap = run_with_capture(model, image)
            d = stage_tensors(model, image, cap)
            meta = {"model": name, "input": iname, **versions}
            save_fixture(d, FIXTURES / f"tv_{name}_{iname}.safetensors", meta)
            report.append(summarize(f"{name}/{iname}", d, cap, model, cfg["class_names"]))
            report.append(margins(model, cap))
            line, worst = conditioning(model, image, cap)
            report.append(line)
            cond.append((f"{name}/{iname}", worst))
        if name == "r18n":
            for tag, dt in (("f16", torch.float16), ("bf16", torch.bfloat16)):
                sd = save_state_dict(model, cfg, FIXTURES / f"tv_{name}_{tag}.safetensors", dtype=dt)
                rmodel, _ = make_model(name, calibration_images(inputs))
                rmodel.load_state_dict({k: v.to(torch.float32) for k, v in sd.items()})
                d, cap = detections_only(rmodel, inputs["synth"])
                meta = {"model": name, "input": "synth", "weights": tag, **versions}
                save_fixture(d, FIXTURES / f"tv_{name}_{tag}_synth.safetensors", meta)
                report.append(summarize(f"{name}-{tag}/synth", d, cap, rmodel, cfg["class_names"]))
                report.append(margins(rmodel, cap))
                line, worst = conditioning(rmodel, inputs["synth"], cap)
                report.append(line)
                cond.append((f"{name}-{tag}/synth", worst))
    coco_state_dict_json(FIXTURES / "maskrcnn_resnet50_fpn_coco_state_dict.json")
    print("\n".join(report))
    total = 0
    for p in [SYNTH_PNG, *sorted(FIXTURES.glob("tv_*.safetensors")), FIXTURES / "maskrcnn_resnet50_fpn_coco_state_dict.json"]:
        size = p.stat().st_size
        total += size
        print(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {size:>9}  {p.relative_to(REPO)}")
    print(f"total {total} bytes")
    for tag, worst in cond:
        assert_conditioned(tag, worst, COND_MAX_MASK_PROB_DIFF)
    return 0


if __name__ == "__main__":
    sys.exit(main())
