#!/usr/bin/env python3
"""detectron2 reference for seg3d: writes the committed ``tests/fixtures/d2_*`` fixtures.

Run from the repository root with the reference venv (see tests/reference/README.md):

    $SEG3D_REF_VENV/bin/python tests/reference/d2_reference.py

detectron2 itself is not installable here, so ``tests/reference/detectron2_ref/`` is a
re-implementation of detectron2's inference path (module structure, attribute names and
therefore state_dict names, and forward semantics follow detectron2's source; see that
package's docstrings for the file / function each piece follows). This script builds two
small seeded models with it, runs detectron2's ``DefaultPredictor`` flow on two images and
dumps the weights and the stage-by-stage tensors.

Models (narrowed R-50-FPN; detectron2 config knobs in brackets):

* ``d2_prn``: PointRend (``pointrend_rcnn_R_50_FPN_3x_coco``) with stem 8
  [RESNETS.STEM_OUT_CHANNELS], bottleneck widths 4/8/16/32 [RESNETS.WIDTH_PER_GROUP=4],
  outputs 16/32/64/128 [RESNETS.RES2_OUT_CHANNELS=16], FPN 16, box FC 16, coarse head
  conv 16 [ROI_MASK_HEAD.CONV_DIM] / fc 32 [ROI_MASK_HEAD.FC_DIM], point head fc 16
  [POINT_HEAD.FC_DIM], 3 classes; MIN_SIZE_TEST 800, MAX_SIZE_TEST 1333.
* ``d2_mrcnn``: Mask R-CNN (``mask_rcnn_R_50_FPN_3x``), same backbone / FPN / box head,
  standard mask head with CONV_DIM 16, 3 classes; MIN_SIZE_TEST 320, MAX_SIZE_TEST 400.

Conditioning check (printed and asserted, see ``conditioning``): the final RPN proposals
are perturbed by seeded uniform noise of +-1e-3 px (the float rounding difference of a
port's RPN) and the box head, box inference, mask head / PointRend and postprocessing are
rerun; the detections must stay the same (same proposals and labels, box IoU >= 0.9999,
scores within 2e-5, coordinates within 0.01 px, mask probabilities within 1e-3). The
seeded weights are calibrated for this (smooth convs, shift-insensitive box head fc1, small
box deltas, proposals much larger than the anchors; constants below).

Files written (tests/fixtures/):

* ``d2_<M>.safetensors``: float32 state_dict of model M, metadata
  ``{"seg3d_config": json.dumps(cfg, sort_keys=True)}`` (docs/model-config.md).
* ``d2_<M>_<I>.safetensors`` for I in {tum, synth}: stage tensors (README section
  "detectron2 reference" lists every key).
* ``d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json`` and
  ``d2_mask_rcnn_R_50_FPN_3x_state_dict.json``: names / shapes of the full-size models.

Sampled form (same rule as torchvision_reference.py): a tensor with more than 65536
elements is stored as ``<name>.shape`` int64, ``<name>.idx`` int32 (2048 sorted flat
indices ``np.random.default_rng(0).choice(numel, 2048, replace=False)``), ``<name>.val``
float32, ``<name>.absmax`` float32 [1], ``<name>.sum`` float64 [1]; ``det.masks_bits``
is always stored whole and holds the first K = min(D, 8) masks.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
import torchvision
from PIL import Image
from safetensors.numpy import save_file as np_save_file
from safetensors.torch import save_file as torch_save_file

from sealed_safetensors import seal
from torch import nn
from torch.nn import functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

import detectron2_ref as d2  # noqa: E402
from fixture_calibration import (  # noqa: E402  (shared with the other reference)
    COND_DRAWS, COND_MAX_COORD_DIFF, COND_MAX_SCORE_DIFF, COND_MIN_IOU, COND_NOISE, COND_SEED, _box_iou_pairs,
    _generalized_top, _project_out_image_mean, assert_conditioned, class_bias_shifts, perturb_boxes,
    set_determinism, smooth_kernel, thin_fraction,
)
from detectron2_ref.layers import FrozenBatchNorm2d  # noqa: E402
from detectron2_ref.meta_arch import GeneralizedRCNN  # noqa: E402
from detectron2_ref.point_rend import HEAD_COARSE_FC_PREFIX, PUBLISHED_COARSE_FC_PREFIX  # noqa: E402
from detectron2_ref.structures import Boxes, Instances  # noqa: E402
from detectron2_ref.trace import Trace  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures"
TUM_COLOR = REPO / "data" / "rgbd" / "tum_desk" / "color.png"
SYNTH_PNG = FIXTURES / "synthetic.png"

SAMPLE_LIMIT = 65536
SAMPLE_COUNT = 2048  # 4096 until the fixture budget cut (README "Fixture size budget")
MASK_BITS_MAX = 8  # det.masks_bits holds the first min(D, 8) masks (16 before the budget cut)

D2_COMMIT = "02b5c4e295e990042a714712c21dc79b731e8833"

# COCO's 80 thing classes in detectron2's contiguous-id order
# (detectron2/data/datasets/builtin_meta.py: COCO_CATEGORIES with isthing=1, in order).
COCO_THING_CLASSES = [
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat",
    "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack",
    "umbrella", "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball",
    "kite", "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket",
    "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair",
    "couch", "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse",
    "remote", "keyboard", "cell phone", "microwave", "oven", "toaster", "sink",
    "refrigerator", "book", "clock", "vase", "scissors", "teddy bear", "hair drier",
    "toothbrush",
]

MODELS = {
    # box_bg_offset: added to the background logit (the LAST column in detectron2) after the
    # class logits are rescaled to box_logit_std; box_candidates: see class_bias_shifts;
    # box_delta_std: (dx / dy, dw / dh) std of the raw box deltas; rpn_delta: (std of dx / dy,
    # std of dw / dh, mean of dw / dh) of the anchor deltas. Chosen so that the conditioning
    # check passes with margin and the decision margins (README) stay clear of float noise.
    "prn": dict(seed=7101, kind="point_rend", class_names=["cup", "bottle", "book"], min_size=800, max_size=1333,
                box_bg_offset=5.5, box_candidates=80, box_logit_std=1.0, box_delta_std=(0.4, 0.18),
                rpn_delta=(0.08, 0.27, 1.0)),
    "mrcnn": dict(seed=7201, kind="standard", class_names=["cup", "bottle", "book"], min_size=320, max_size=400,
                  box_bg_offset=6.0, box_candidates=65, box_logit_std=1.0, box_delta_std=(0.4, 0.18),
                  rpn_delta=(0.055, 0.13, 1.2)),
}

# Seeded weights and their calibration (init_weights, calibrate_frozen_bn,
# calibrate_fpn_outputs, calibrate_predictors; every step uses both images). The constants
# keep the fixture models well conditioned: their detections must not move when the RPN
# proposals move by float rounding (see "conditioning" below and the README), while scores
# stay well separated so that the score threshold, NMS and top-k really act. Same scheme as
# torchvision_reference.py.
INIT_SMOOTH = 0.9  # share of the weight variance of every k x k conv (k >= 3; mask head and RPN
#                    excepted) in a smooth part: random channel mixing x binomial low-pass
#                    kernel (smooth features: small gradients w.r.t. box coordinates)
FPN_LEVEL_STD = {2: 1.0, 3: 1.2, 4: 1.4, 5: 1.7}  # larger on coarse levels: more big proposals
RPN_CONV_ACTIVE = 1.0  # rpn conv pre-activation mean = +1 std per unit (no all-ReLUs-off plateau)
RPN_PAD_DROP = 5.0  # objectness of anchors centred in the zero padding lowered by this many stds
RPN_LOGIT_MEAN = -2.0
RPN_LOGIT_STD = 2.5
RPN_DELTA_STD_XY = 0.05  # anchor deltas dx, dy (weights 1, 1, 1, 1); defaults, MODELS rpn_delta overrides
RPN_DELTA_STD_WH = 0.15  # anchor deltas dw, dh
RPN_DELTA_SIZE_MEAN = 1.2  # mean of the dw / dh deltas (proposals 2.7-3.3x the anchors: no slivers)
BOX_FC_SUBSPACE = 8  # box head fc1 rows span the top-8 shift-insensitive pooled-feature directions
BOX_FC_ALPHA = 0.25  # weight lam^-alpha of generalized eigenvector k in the random fc1 rows
BOX_FC_EPS = 0.01  # px, finite-difference step of the pooled features' shift sensitivity
BOX_FC_BIAS = 0.5  # fc1 / fc2 biases: -mean + BOX_FC_BIAS * std * N(0, 1) of the pre-activation
BOX_LOGIT_STD = 1.0  # class logits (per column; geometric mean over the images), unless MODELS says
BOX_CANDIDATES = 40  # per foreground class and image: pairs with score > 0.05, unless MODELS says
BOX_DELTA_STD_XY = 0.4  # box deltas dx, dy (raw, before the weights 10, 10): |dx / 10| <~ 0.3
#                        (defaults; MODELS box_delta_std overrides)
BOX_DELTA_STD_WH = 0.18  # box deltas dw, dh (raw, before the weights 5, 5): |dw / 5| <~ 0.2
MASK_LOGIT_STD = 3.0
COARSE_LOGIT_STD = 3.0
POINT_LOGIT_STD = 3.0


# ------------------------------------------------------------------------------ determinism


# ------------------------------------------------------------------------------ models


def model_cfg(spec) -> d2.config.CfgNode:
    if spec["kind"] == "point_rend":
        cfg = d2.pointrend_rcnn_R_50_FPN_3x_coco_cfg()
    else:
        cfg = d2.mask_rcnn_R_50_FPN_3x_cfg()
    M = cfg.MODEL
    M.RESNETS.STEM_OUT_CHANNELS = 8
    M.RESNETS.WIDTH_PER_GROUP = 4  # bottleneck 4, 8, 16, 32
    M.RESNETS.RES2_OUT_CHANNELS = 16  # out 16, 32, 64, 128
    M.FPN.OUT_CHANNELS = 16
    M.ROI_BOX_HEAD.FC_DIM = 16
    M.ROI_HEADS.NUM_CLASSES = len(spec["class_names"])
    M.ROI_MASK_HEAD.CONV_DIM = 16
    if spec["kind"] == "point_rend":
        M.ROI_MASK_HEAD.FC_DIM = 32
        M.POINT_HEAD.FC_DIM = 16
        M.POINT_HEAD.NUM_CLASSES = len(spec["class_names"])
    cfg.INPUT.MIN_SIZE_TEST = spec["min_size"]
    cfg.INPUT.MAX_SIZE_TEST = spec["max_size"]
    return cfg


def seg3d_config(spec, cfg) -> dict:
    """docs/model-config.md, flavour detectron2, read from the detectron2 cfg."""
    M = cfg.MODEL
    R = M.RESNETS
    widths = [R.WIDTH_PER_GROUP * R.NUM_GROUPS * 2 ** i for i in range(4)]
    outs = [R.RES2_OUT_CHANNELS * 2 ** i for i in range(4)]
    point_rend = None
    if spec["kind"] == "point_rend":
        point_rend = {
            "coarse_in_features": list(M.ROI_MASK_HEAD.IN_FEATURES),
            "coarse_pooler_resolution": M.ROI_MASK_HEAD.POOLER_RESOLUTION,
            "coarse_conv_dim": M.ROI_MASK_HEAD.CONV_DIM,
            "coarse_fc_dim": M.ROI_MASK_HEAD.FC_DIM,
            "coarse_num_fc": M.ROI_MASK_HEAD.NUM_FC,
            "coarse_output_side": M.ROI_MASK_HEAD.OUTPUT_SIDE_RESOLUTION,
            "point_in_features": list(M.POINT_HEAD.IN_FEATURES),
            "point_fc_dim": M.POINT_HEAD.FC_DIM,
            "point_num_fc": M.POINT_HEAD.NUM_FC,
            "point_coarse_pred_each_layer": bool(M.POINT_HEAD.COARSE_PRED_EACH_LAYER),
            "subdivision_steps": M.POINT_HEAD.SUBDIVISION_STEPS,
            "subdivision_num_points": M.POINT_HEAD.SUBDIVISION_NUM_POINTS,
        }
    return {
        "flavour": "detectron2",
        "num_classes": M.ROI_HEADS.NUM_CLASSES + 1,
        "class_names": list(spec["class_names"]),
        "input": {
            "channel_order": "bgr",
            "value_range": 255.0,
            "pixel_mean": list(M.PIXEL_MEAN),
            "pixel_std": list(M.PIXEL_STD),
            "min_size": cfg.INPUT.MIN_SIZE_TEST,
            "max_size": cfg.INPUT.MAX_SIZE_TEST,
            "size_divisibility": 32,
        },
        "backbone": {
            "block": "bottleneck",
            "layers": [3, 4, 6, 3],
            "stem_channels": R.STEM_OUT_CHANNELS,
            "bottleneck_channels": widths,
            "out_channels": outs,
            "stride_in_1x1": bool(R.STRIDE_IN_1X1),
            "frozen_bn_eps": 1e-5,
        },
        "fpn": {"out_channels": M.FPN.OUT_CHANNELS, "top_block": "max_pool"},
        "anchors": {
            "sizes": [float(s[0]) for s in M.ANCHOR_GENERATOR.SIZES],
            "aspect_ratios": list(M.ANCHOR_GENERATOR.ASPECT_RATIOS[0]),
            "round": False,
            "offset": float(M.ANCHOR_GENERATOR.OFFSET),
        },
        "rpn": {
            "pre_nms_top_n": M.RPN.PRE_NMS_TOPK_TEST,
            "post_nms_top_n": M.RPN.POST_NMS_TOPK_TEST,
            "nms_thresh": M.RPN.NMS_THRESH,
            "min_size": float(M.PROPOSAL_GENERATOR.MIN_SIZE),
            "score_thresh": 0.0,
            "bbox_reg_weights": list(M.RPN.BBOX_REG_WEIGHTS),
        },
        "box_head": {
            "pooler_resolution": M.ROI_BOX_HEAD.POOLER_RESOLUTION,
            "sampling_ratio": M.ROI_BOX_HEAD.POOLER_SAMPLING_RATIO,
            "aligned": M.ROI_BOX_HEAD.POOLER_TYPE == "ROIAlignV2",
            "num_fc": M.ROI_BOX_HEAD.NUM_FC,
            "fc_dim": M.ROI_BOX_HEAD.FC_DIM,
            "score_thresh": M.ROI_HEADS.SCORE_THRESH_TEST,
            "nms_thresh": M.ROI_HEADS.NMS_THRESH_TEST,
            "detections_per_img": cfg.TEST.DETECTIONS_PER_IMAGE,
            "bbox_reg_weights": list(M.ROI_BOX_HEAD.BBOX_REG_WEIGHTS),
        },
        "mask_head": {
            "kind": spec["kind"],
            "pooler_resolution": M.ROI_MASK_HEAD.POOLER_RESOLUTION,
            "sampling_ratio": M.ROI_MASK_HEAD.POOLER_SAMPLING_RATIO,
            # PointRend samples with point_sample (grid_sample, align_corners=False), which
            # is the aligned (half-pixel) convention
            "aligned": True,
            "conv_dims": [M.ROI_MASK_HEAD.CONV_DIM] * M.ROI_MASK_HEAD.NUM_CONV if spec["kind"] == "standard" else [],
            "mask_threshold": 0.5,
        },
        "point_rend": point_rend,
    }


def init_weights(model: nn.Module, seed: int) -> None:
    """He-normal weights (fan-in) and small random biases, in state_dict name order.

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
                if isinstance(_module_of(model, name), nn.ConvTranspose2d):
                    fan_in = p.shape[0]  # 2x2/2 transposed conv: each output sees in_channels taps
                else:
                    fan_in = p[0].numel()
                w = torch.randn(p.shape, generator=g) * math.sqrt(2.0 / fan_in)
                if name.startswith("proposal_generator.rpn_head.conv"):
                    w = w - w.mean(dim=(2, 3), keepdim=True)  # zero-mean (high-pass) 3x3 kernels
                elif p.dim() == 4 and p.shape[-1] > 2 and not name.startswith("roi_heads.mask_head"):
                    a = torch.randn(p.shape[:2], generator=g) * math.sqrt(2.0 / p.shape[1])
                    w = math.sqrt(1 - INIT_SMOOTH) * w + math.sqrt(INIT_SMOOTH) * a[:, :, None, None] * smooth_kernel(
                        p.shape[-1])
                p.copy_(w)
            else:
                p.copy_(torch.randn(p.shape, generator=g) * 0.05)


def _module_of(model: nn.Module, param_name: str) -> nn.Module:
    return model.get_submodule(param_name.rsplit(".", 1)[0])


def calibrate_frozen_bn(model, predictor_inputs, seed: int) -> None:
    """Each FrozenBatchNorm2d (in execution order) takes running_mean / running_var from the
    per-channel statistics of its actual input over the calibration images (one batched
    pass, padding excluded), perturbed, and a random affine weight / bias: activations stay
    O(1) and the BN is really exercised."""
    g = torch.Generator().manual_seed(seed + 7)
    handles = []
    with torch.no_grad():
        ims = [model.preprocess_image([x]) for x in predictor_inputs]
    hmax = max(im.tensor.shape[-2] for im in ims)
    wmax = max(im.tensor.shape[-1] for im in ims)
    x0 = torch.zeros(len(ims), 3, hmax, wmax)
    valid = torch.zeros(len(ims), 1, hmax, wmax)
    for i, im in enumerate(ims):
        h, w = im.image_sizes[0]
        x0[i, :, : im.tensor.shape[-2], : im.tensor.shape[-1]] = im.tensor[0]
        valid[i, :, :h, :w] = 1

    def pre_hook(mod, inputs):
        x = inputs[0]
        m = F.interpolate(valid, size=x.shape[-2:], mode="nearest")
        n = m.sum()
        mean = (x * m).sum(dim=(0, 2, 3)) / n
        var = (((x - mean[None, :, None, None]) ** 2) * m).sum(dim=(0, 2, 3)) / n
        c = mean.numel()
        std = var.clamp_min(1e-6).sqrt()
        mod.running_mean.copy_(mean + 0.3 * std * torch.randn(c, generator=g))
        mod.running_var.copy_(var.clamp_min(1e-4) * torch.exp(0.4 * torch.randn(c, generator=g)))
        mod.weight.copy_(0.5 + torch.rand(c, generator=g))
        mod.bias.copy_(0.2 * torch.randn(c, generator=g))

    for m in model.backbone.bottom_up.modules():
        if isinstance(m, FrozenBatchNorm2d):
            handles.append(m.register_forward_pre_hook(pre_hook))
    with torch.no_grad():
        model.backbone.bottom_up(x0)
    for h in handles:
        h.remove()


def _output_stats(model, module: nn.Module, predictor_inputs, pick=None) -> torch.Tensor:
    """(rows, channels) float64 matrix of ``module``'s outputs over inference on each input."""
    outs = []

    def hook(mod, inp, out):
        o = out if pick is None else pick(out)
        if o.dim() == 2:
            o = o[:, :, None]
        outs.append(o.detach().reshape(o.shape[0], o.shape[1], -1).transpose(1, 2).reshape(-1, o.shape[1]))

    h = module.register_forward_hook(hook)
    with torch.no_grad():
        for x in predictor_inputs:
            model([x])
    h.remove()
    return torch.cat(outs, 0).double()


def _rescale(layer: nn.Module, cur_std, target_std: float, target_mean=None, cur_mean=None) -> None:
    """Affinely rescale a conv / linear layer so its outputs get the target std (and mean)."""
    with torch.no_grad():
        s = (target_std / cur_std.clamp_min(1e-12)).float()
        shape = (-1,) + (1,) * (layer.weight.dim() - 1)
        layer.weight.mul_(s.reshape(shape) if s.numel() > 1 else s)
        layer.bias.mul_(s)
        if target_mean is not None:
            layer.bias.add_(torch.as_tensor(target_mean, dtype=torch.float64).float() - cur_mean.float() * s)


def calibrate_fpn_outputs(model, predictor_inputs) -> None:
    """Rescale every fpn_output{s} conv so that level's output channels have mean 0 and std
    FPN_LEVEL_STD[s] on the calibration image: the shared RPN / box heads then see
    comparable inputs on every level, so proposals and RoIs spread over the levels."""
    fpn = model.backbone
    for s, gain in FPN_LEVEL_STD.items():
        conv = getattr(fpn, f"fpn_output{s}")
        o = _output_stats(model, conv, predictor_inputs)
        _rescale(conv, o.std(0), gain, torch.zeros(o.shape[1]), o.mean(0))


def suppress_padding_objectness(model, predictor_inputs) -> None:
    """Move the objectness weights along -(mean RPN hidden feature of the anchor positions
    centred outside the resized image (in the zero padding) - mean of those inside), so that
    the mean logit outside drops by RPN_PAD_DROP standard deviations: their proposals would
    be clipped to slivers."""
    head = model.proposal_generator.rpn_head
    hin, hout = [], []
    for x in predictor_inputs:
        hs = []
        hk = head.conv.register_forward_hook(lambda mod, inp, out: hs.append(out.detach().double()))
        with torch.no_grad():
            images = model.preprocess_image([x])
            model.proposal_generator(images, model.backbone(images.tensor))
        hk.remove()
        hgt, wid = images.image_sizes[0]
        Hp, Wp = images.tensor.shape[-2:]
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
    w = head.objectness_logits.weight.detach().double()[:, :, 0, 0]
    z = torch.cat([hin, hout]) @ w.T
    drop = RPN_PAD_DROP * z.std(0)
    with torch.no_grad():
        head.objectness_logits.weight.sub_((drop[:, None] * d[None, :] / float(d @ d)).float()[:, :, None, None])


def calibrate_box_fc(model, predictor_inputs, seed: int) -> None:
    """Box head fc1 from the pooled-feature directions that vary most across proposals
    relative to their sensitivity to sub-pixel proposal shifts, fc1 / fc2 biases centred.

    S = covariance of the flattened box.pooled over the calibration proposals (each image
    normalised, every (image, level) weighted equally), G = sum over the 4 coordinates of
    the Gram matrix of d pooled / d coordinate (finite differences, BOX_FC_EPS px). The top
    BOX_FC_SUBSPACE solutions v_k of S v = lam G v are the directions whose variance per
    unit shift sensitivity is largest; fc1 rows are seeded random combinations
    sum_k r_k lam_k^-BOX_FC_ALPHA v_k (dense and asymmetric, but shift-insensitive), scaled
    to unit output std; the fc1 / fc2 biases put every unit's pre-activation at
    -mean + BOX_FC_BIAS * std * N(0, 1) so that no ReLU is dead or always on."""
    rh = model.roi_heads
    fc1 = rh.box_head.fc1
    X, J, LV, IM = [], [[], [], [], []], [], []
    for i, x in enumerate(predictor_inputs):
        with Trace() as tr:
            with torch.no_grad():
                model([x])
        t = tr.values
        feats = [t[f"fpn.{f}"] for f in rh.box_in_features]
        props = t["rpn.proposals"]
        with torch.no_grad():
            x0 = rh.box_pooler(feats, [Boxes(props)]).flatten(1).double()
            LV.append(rh.box_pooler.last_level_assignments.clone())
            X.append(x0)
            IM.append(torch.full((len(x0),), i, dtype=torch.int64))
            for k in range(4):
                pk = props.clone()
                pk[:, k] += BOX_FC_EPS
                J[k].append((rh.box_pooler(feats, [Boxes(pk)]).flatten(1).double() - x0) / BOX_FC_EPS)
    X, LV, IM = torch.cat(X), torch.cat(LV), torch.cat(IM)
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
    for i in torch.unique(IM):
        m = IM == i
        Si = (Xc[m] * wts[m, None]).T @ Xc[m]
        S = S + Si / float(torch.linalg.solve(Greg, Si).trace())
    lam, V = _generalized_top(S, G, BOX_FC_SUBSPACE)
    g = torch.Generator().manual_seed(seed + 11)
    R = torch.randn(fc1.out_features, BOX_FC_SUBSPACE, generator=g, dtype=torch.float64)
    W = (R * lam.clamp_min(1e-30) ** (-BOX_FC_ALPHA)) @ V.T
    W = W / ((Xc @ W.T).pow(2) * wts[:, None]).sum(0).sqrt()[:, None]
    b = -(mu @ W.T) + BOX_FC_BIAS * torch.randn(fc1.out_features, generator=g, dtype=torch.float64)
    with torch.no_grad():
        fc1.weight.copy_(W.float())
        fc1.bias.copy_(b.float())
    fc2 = rh.box_head.fc2
    o = _output_stats(model, fc2, predictor_inputs)
    r = torch.randn(fc2.out_features, generator=g, dtype=torch.float64)
    with torch.no_grad():
        fc2.bias.add_((-o.mean(0) + BOX_FC_BIAS * o.std(0) * r).float())


def calibrate_predictors(model, spec, predictor_inputs) -> None:
    """RPN (padding objectness, objectness logits, anchor deltas), box head fc1 / fc2, box
    predictor (class logits and biases, deltas) and mask / coarse / point predictors."""
    head = model.proposal_generator.rpn_head
    # RPN conv: every unit mostly active (pre-activation mean = RPN_CONV_ACTIVE std), so the
    # objectness has no plateau of exactly equal logits where all ReLUs are off
    pre = []
    hk = head.conv.register_forward_hook(lambda mod, inp, out: pre.append(
        F.conv2d(inp[0], mod.weight, mod.bias, mod.stride, mod.padding).detach().double().transpose(0, 1).flatten(1).T))
    with torch.no_grad():
        for x in predictor_inputs:
            model([x])
    hk.remove()
    o = torch.cat(pre)
    with torch.no_grad():
        head.conv.bias.add_((-o.mean(0) + RPN_CONV_ACTIVE * o.std(0)).float())
    suppress_padding_objectness(model, predictor_inputs)
    o = _output_stats(model, head.objectness_logits, predictor_inputs)
    _rescale(head.objectness_logits, o.std(), RPN_LOGIT_STD, RPN_LOGIT_MEAN, o.mean())
    o = _output_stats(model, head.anchor_deltas, predictor_inputs)
    a = o.shape[1] // 4
    sxy, swh, mwh = spec.get("rpn_delta", (RPN_DELTA_STD_XY, RPN_DELTA_STD_WH, RPN_DELTA_SIZE_MEAN))
    std = torch.tensor([sxy, sxy, swh, swh] * a, dtype=torch.float64)
    _rescale(head.anchor_deltas, o.std(0) / std, 1.0, torch.tensor([0.0, 0.0, mwh, mwh] * a), o.mean(0))
    calibrate_box_fc(model, predictor_inputs, spec["seed"])
    bp = model.roi_heads.box_predictor
    _project_out_image_mean(bp.cls_score, [_output_stats(model, model.roi_heads.box_head, [x])
                                           for x in predictor_inputs])
    os_ = [_output_stats(model, bp.cls_score, [x]) for x in predictor_inputs]
    o = torch.cat(os_)
    gstd = torch.stack([x.std(0) for x in os_]).log().mean(0).exp()  # geometric mean over the images
    _rescale(bp.cls_score, gstd, spec.get("box_logit_std", BOX_LOGIT_STD), torch.zeros(o.shape[1]), o.mean(0))
    # background (LAST column) pushed up by box_bg_offset, then each foreground bias shifted so
    # that every class has at least about box_candidates (proposal, class) pairs with score
    # > 0.05 on each calibration image (class_bias_shifts)
    zs = [_output_stats(model, bp.cls_score, [x]) for x in predictor_inputs]
    thr = math.log(0.05 / 0.95)
    C = zs[0].shape[1]
    shift = torch.zeros(C, dtype=torch.float64)
    shift[C - 1] = spec["box_bg_offset"]
    shift = class_bias_shifts(zs, shift, list(range(C - 1)), thr, spec.get("box_candidates", BOX_CANDIDATES))
    with torch.no_grad():
        bp.cls_score.bias += shift.float()
    o = _output_stats(model, bp.bbox_pred, predictor_inputs)
    sxy, swh = spec.get("box_delta_std", (BOX_DELTA_STD_XY, BOX_DELTA_STD_WH))
    std = torch.tensor([sxy, sxy, swh, swh] * (o.shape[1] // 4), dtype=torch.float64)
    _rescale(bp.bbox_pred, o.std(0) / std, 1.0, torch.zeros(o.shape[1]), o.mean(0))
    mh = model.roi_heads.mask_head
    if spec["kind"] == "standard":
        o = _output_stats(model, mh.predictor, predictor_inputs)
        _rescale(mh.predictor, o.std(0), MASK_LOGIT_STD, torch.zeros(o.shape[1]), o.mean(0))
    else:
        o = _output_stats(model, mh.coarse_head.prediction, predictor_inputs)
        _rescale(mh.coarse_head.prediction, o.std(), COARSE_LOGIT_STD, 0.0, o.mean())
        o = _output_stats(model, mh.point_head.predictor, predictor_inputs)
        _rescale(mh.point_head.predictor, o.std(0), POINT_LOGIT_STD, torch.zeros(o.shape[1]), o.mean(0))


def make_model(name: str, calib_bgrs):
    """Seeded weights, then calibration on all calibration images: FrozenBN statistics, FPN
    output levels, RPN, box head fc1 / fc2 and predictor layers (in this order)."""
    spec = MODELS[name]
    torch.manual_seed(spec["seed"])
    cfg = model_cfg(spec)
    model = d2.build_model(cfg)
    init_weights(model, spec["seed"])
    predictor = d2.DefaultPredictor(cfg, model)
    calib_inputs = [predictor_input(predictor, bgr) for bgr in calib_bgrs]
    calibrate_frozen_bn(model, calib_inputs, spec["seed"])
    calibrate_fpn_outputs(model, calib_inputs)
    calibrate_predictors(model, spec, calib_inputs)
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(sd)
    return model, cfg, predictor, seg3d_config(spec, cfg)


def predictor_input(predictor, bgr: np.ndarray) -> dict:
    """The dict DefaultPredictor.__call__ hands to the model (resize + HWC->CHW float32)."""
    height, width = bgr.shape[:2]
    image = predictor.aug.get_transform(bgr).apply_image(bgr)
    image = torch.as_tensor(image.astype("float32").transpose(2, 0, 1))
    return {"image": image, "height": height, "width": width}


# ------------------------------------------------------------------------------ images


def load_bgr(path: Path) -> np.ndarray:
    """PIL RGB uint8 -> BGR (what cv2.imread would give DefaultPredictor)."""
    with Image.open(path) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    return rgb[:, :, ::-1]


# ------------------------------------------------------------------------------ fixtures


def sample_indices(numel: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    # int32 halves the index bytes (the Rust reader accepts int32 and int64)
    assert numel < 2**31
    return np.sort(rng.choice(numel, SAMPLE_COUNT, replace=False)).astype(np.int32)


def put(d: dict, name: str, value, force_whole: bool = False) -> None:
    a = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
    a = np.ascontiguousarray(a)
    assert name not in d and f"{name}.shape" not in d, name
    if a.size > SAMPLE_LIMIT and not force_whole:
        idx = sample_indices(a.size)
        d[f"{name}.shape"] = np.asarray(a.shape, dtype=np.int64)
        d[f"{name}.idx"] = idx
        d[f"{name}.val"] = a.reshape(-1)[idx].astype(np.float32)
        d[f"{name}.absmax"] = np.asarray([np.abs(a).max()], dtype=np.float32)
        d[f"{name}.sum"] = np.asarray([a.astype(np.float64).sum()], dtype=np.float64)
    else:
        d[name] = a


def run(predictor, bgr: np.ndarray):
    with Trace() as tr:
        out = predictor(bgr)
    return out["instances"], tr.values


def stage_tensors(spec, bgr: np.ndarray, inst, t: dict) -> dict:
    d: dict = {}
    keep = t["det.postprocess_keep"]
    assert bool(keep.all()), "a detection was dropped as empty by detector_postprocess"
    put(d, "orig_size", np.asarray(bgr.shape[:2], dtype=np.int64))
    put(d, "resized_size", t["resized_size"])
    put(d, "resized_image", t["resized_image"])  # (H, W, 3) BGR, uint8 values as float32
    put(d, "preprocessed", t["preprocessed"])
    for k in ("p2", "p3", "p4", "p5", "p6"):
        put(d, f"fpn.{k}", t[f"fpn.{k}"])
    put(d, "rpn.pre_nms_count", t["rpn.pre_nms_count"])
    put(d, "rpn.proposals", t["rpn.proposals"])
    put(d, "rpn.scores", t["rpn.scores"])
    put(d, "rpn.levels", t["rpn.levels"])
    put(d, "box.pooled", t["box.pooled"])
    put(d, "box.levels", t["box.levels"])
    put(d, "box.features", t["box.features"])
    put(d, "box.class_logits", t["box.class_logits"])
    put(d, "box.box_regression", t["box.box_regression"])
    put(d, "box.candidates", t["box.candidates"])
    put(d, "det.proposal_index", t["det.proposal_index"])
    put(d, "det.boxes", inst.pred_boxes.tensor)
    put(d, "det.boxes_resized", t["det.boxes_resized"])
    put(d, "det.scores", inst.scores)
    put(d, "det.labels", inst.pred_classes.to(torch.int64))
    binm = inst.pred_masks
    soft = t["det.pasted_soft"]
    D, H, W = binm.shape
    put(d, "det.mask_area", binm.reshape(D, -1).sum(1).to(torch.int64))
    put(d, "det.mask_prob_sum", soft.reshape(D, -1).to(torch.float64).sum(1))
    k = min(D, MASK_BITS_MAX)
    bits = np.packbits(binm[:k].reshape(k, H * W).numpy().astype(np.uint8), axis=1)
    if k == 0:
        bits = np.zeros((0, (H * W + 7) // 8), np.uint8)
    put(d, "det.masks_bits", bits, force_whole=True)
    if spec["kind"] == "standard":
        put(d, "mask.pooled", t["mask.pooled"])
        put(d, "mask.levels", t["mask.levels"])
        put(d, "mask.probs", t["det.mask_probs"])
    else:
        put(d, "point_rend.coarse_features", t["point_rend.coarse_features"])
        put(d, "point_rend.coarse_logits", t["point_rend.coarse_logits"])
        s = 0
        while f"point_rend.step{s}.logits" in t:
            for part in ("point_indices", "point_coords", "point_logits", "logits"):
                put(d, f"point_rend.step{s}.{part}", t[f"point_rend.step{s}.{part}"])
            # order-free check of the selected set (topk orders tied values arbitrarily)
            idx = t[f"point_rend.step{s}.point_indices"].to(torch.int64)
            put(d, f"point_rend.step{s}.point_indices_set", torch.stack([idx.sum(1), (idx * idx).sum(1)], 1))
            s += 1
        put(d, "point_rend.final_probs", t["det.mask_probs"])
    return d


def save_fixture(d: dict, path: Path, meta: dict) -> None:
    """Sealed (sealed_safetensors.py): the digests of every tensor, and the header laid out
    deterministically, so the file is regenerated bit for bit."""
    np_save_file({k: np.ascontiguousarray(v) for k, v in d.items()}, str(path),
                 metadata={"seg3d_fixture": json.dumps(meta, sort_keys=True)})
    seal(path)


def save_state_dict(model, cfg_json: dict, path: Path) -> None:
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    assert not any(k.endswith("num_batches_tracked") for k in sd)
    torch_save_file(sd, str(path), metadata={"seg3d_config": json.dumps(cfg_json, sort_keys=True)})
    seal(path)


def full_size_state_dict_json(kind: str, path: Path) -> int:
    if kind == "point_rend":
        cfg = d2.pointrend_rcnn_R_50_FPN_3x_coco_cfg()
        name = "pointrend_rcnn_R_50_FPN_3x_coco"
    else:
        cfg = d2.mask_rcnn_R_50_FPN_3x_cfg()
        name = "mask_rcnn_R_50_FPN_3x"
    assert cfg.MODEL.ROI_HEADS.NUM_CLASSES == 80 == len(COCO_THING_CLASSES)
    sd = d2.build_model(cfg).state_dict()
    doc = {
        "model": name,
        "detectron2_commit": D2_COMMIT,
        "names": {k: list(v.shape) for k, v in sorted(sd.items())},
        "class_names": list(COCO_THING_CLASSES),
    }
    if kind == "point_rend":
        # detectron2 HEAD's ConvFCHead names the coarse FCs fc{k}; the published
        # model_final_edd263.pkl (and these names) use coarse_mask_fc{k}.
        pre = "roi_heads.mask_head.coarse_head."
        doc["detectron2_head_names"] = {
            k: pre + HEAD_COARSE_FC_PREFIX + k[len(pre + PUBLISHED_COARSE_FC_PREFIX):]
            for k in sorted(sd) if k.startswith(pre + PUBLISHED_COARSE_FC_PREFIX)
        }
    path.write_text(json.dumps(doc, sort_keys=True, indent=1) + "\n")
    return len(sd)


def summarize(tag: str, d: dict, t: dict) -> str:
    sc = d["det.scores"]
    lv = d["box.levels"]
    area = d["det.mask_area"]
    npix = int(d["orig_size"][0] * d["orig_size"][1])
    labels = d["det.labels"].tolist()
    lines = [
        f"[{tag}] orig {tuple(d['orig_size'].tolist())} resized {tuple(d['resized_size'].tolist())} "
        f"padded {tuple(t['preprocessed'].shape[-2:])}",
        f"  rpn: {int(t['rpn.pre_nms_count'][0])} boxes into NMS, {d['rpn.scores'].size} proposals "
        f"(logits {float(d['rpn.scores'].min()):.4f}..{float(d['rpn.scores'].max()):.4f}), "
        f"box RoI levels p2..p5 {[int((lv == i).sum()) for i in range(4)]}",
        f"  box: {int(t['box.candidates'][0])} candidates > score_thresh, detections {sc.size}"
        + (f", scores {float(sc.min()):.4f}..{float(sc.max()):.4f}" if sc.size else "")
        + f", labels {{{', '.join(f'{c}: {labels.count(c)}' for c in sorted(set(labels)))}}}",
        f"  mask area px: min {int(area.min()) if area.size else 0} max {int(area.max()) if area.size else 0}"
        f" (empty {int((area == 0).sum())}, full-image {int((area == npix).sum())})",
    ]
    if "mask.levels" in d:
        ml = d["mask.levels"]
        lines.append(f"  mask RoI levels p2..p5 {[int((ml == i).sum()) for i in range(4)]}")
    return "\n".join(lines)


def _nms_iou_margin(boxes, scores, groups, keep, thresh, top=None) -> float:
    """min |IoU - thresh| over the comparisons the greedy NMS actually makes: every kept box
    against each lower-scored box of its group that no earlier kept box has suppressed
    (IoU in float64; the kept set is checked against ``keep``). With ``top``, only boxes that
    score at least as high as the top-th kept box count (the others cannot reach the output)."""
    from torchvision.ops import box_iou

    best = math.inf
    kept_all = torch.zeros(len(scores), dtype=torch.bool)
    kept_all[keep] = True
    floor = scores[keep[top - 1]] if top is not None and len(keep) > top else -math.inf
    for gid in torch.unique(groups):
        idx = torch.nonzero(groups == gid).flatten()
        order = idx[scores[idx].sort(descending=True, stable=True).indices]
        iou = box_iou(boxes[order].double(), boxes[order].double())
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


def _grid_margin(boxes: torch.Tensor, levels: torch.Tensor, res: int) -> float:
    """ROIAlignV2 with sampling_ratio 0 samples ceil(roi_size / res) points per bin (roi_size
    in feature-map units): smallest distance of roi_size / res to an integer (where the grid
    changes), over both sides of all boxes."""
    if len(boxes) == 0:
        return math.inf
    scale = 1.0 / (2.0 ** (levels.double() + 2))
    sides = torch.stack([boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]], 1).double() * scale[:, None]
    v = sides / res
    return float((v - v.round()).abs().min())


def margins(spec, t: dict) -> str:
    """How close the reference is to its discrete decisions (for choosing test tolerances)."""
    out = []
    gaps = []
    for f in ("p2", "p3", "p4", "p5", "p6"):
        o = t[f"rpn.objectness.{f}"]
        if o.numel() > 1000:
            v = o.sort(descending=True).values
            gaps.append(float(v[999] - v[1000]))
    out.append(f"rpn pre-NMS top-1000 gap per level {min(gaps):.2e}" if gaps else "rpn pre-NMS: all anchors kept")
    out.append("rpn NMS |IoU-0.7| %.2e" % _nms_iou_margin(
        t["rpn.pre_nms_boxes"], t["rpn.pre_nms_scores"], t["rpn.pre_nms_levels"], t["rpn.nms_keep"], 0.7, 1000))
    ks = t["rpn.pre_nms_scores"][t["rpn.nms_keep"]]
    if len(ks) > 1000:
        out.append(f"rpn post-NMS 1000th-1001st gap {float(ks[999] - ks[1000]):.2e}")
    rs = t["rpn.scores"]
    out.append(f"rpn.scores exact ties {int((rs[:-1] == rs[1:]).sum())}")
    pb = t["rpn.proposals"]
    out.append(f"rpn.proposals exact duplicates {len(pb) - len(torch.unique(pb, dim=0))}")
    out.append("box pooler sampling grid |roi/7 - integer| %.2e" % _grid_margin(pb, t["box.levels"], 7))
    sizes = torch.sqrt((lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]))(t["rpn.proposals"]))
    lv = 4 + torch.log2(sizes / 224 + 1e-8)
    inner = (lv > 2) & (lv < 6)
    out.append(f"box level |lvl - integer| {float((lv[inner] - lv[inner].round()).abs().min()):.2e}")
    sc = t["box.all_scores"]
    out.append(f"box |score-0.05| {float((sc - 0.05).abs().min()):.2e}")
    out.append("box NMS |IoU-0.5| %.2e" % _nms_iou_margin(
        t["box.cand_boxes"], t["box.cand_scores"], t["box.cand_classes"], t["box.nms_keep"], 0.5, 100))
    kept = t["box.cand_scores"][t["box.nms_keep"]]
    if len(kept) > 100:
        out.append(f"box 100th-101st gap {float(kept[99] - kept[100]):.2e}")
    if spec["kind"] == "standard":
        out.append("mask pooler sampling grid |roi/14 - integer| %.2e" % _grid_margin(
            t["det.boxes_resized"], t["mask.levels"], 14))
        b = t["det.boxes_resized"]
        lv = 4 + torch.log2(torch.sqrt((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])) / 224 + 1e-8)
        inner = (lv > 2) & (lv < 6)
        if inner.any():
            out.append(f"mask level |lvl - integer| {float((lv[inner] - lv[inner].round()).abs().min()):.2e}")
    else:
        cls = t["det.labels"]
        s = 1
        g = []
        while f"point_rend.step{s}.logits" in t:
            up = torch.nn.functional.interpolate(t[f"point_rend.step{s - 1}.logits"], scale_factor=2,
                                                 mode="bilinear", align_corners=False)
            unc = -up[torch.arange(len(cls)), cls].abs().flatten(1)
            v = unc.sort(dim=1, descending=True).values
            n = t[f"point_rend.step{s}.point_indices"].shape[1]
            g.append(float((v[:, n - 1] - v[:, n]).min()))
            s += 1
        out.append("point_rend top-784 uncertainty gap per step " + ", ".join(f"{x:.2e}" for x in g))
    soft = t["det.pasted_soft"]
    out.append(f"pasted pixels within 1e-4 of 0.5: {int(((soft - 0.5).abs() < 1e-4).sum())}")
    return "  margins: " + "; ".join(out)


# ------------------------------------------------------------------------------ conditioning

# A port that matches every stage on the reference's own stage inputs still computes its own
# RPN proposals, which differ from the reference's by float rounding (~1e-3 px). The check
# perturbs the final RPN proposals by that much and reruns the box head, the box inference
# and the mask head (standard or PointRend) and the postprocessing: a well-conditioned
# fixture model gives the same detections (COND_* bounds).
COND_MAX_MASK_PROB_DIFF = 1e-3  # standard head: mask probs (28x28); PointRend: coarse logits and
#                                the final probs at the cells whose point selection did not change


def heads_on_proposals(model, t: dict, proposals: torch.Tensor, orig_hw) -> dict:
    """roi_heads (box head, fast_rcnn_inference, mask head) and the postprocessing on the
    given proposals, with the features of the traced run ``t``."""
    rh = model.roi_heads
    image_size = tuple(int(v) for v in t["resized_size"])
    feats = {f: t[f"fpn.{f}"] for f in ("p2", "p3", "p4", "p5", "p6")}
    inst = Instances(image_size)
    inst.proposal_boxes = Boxes(proposals.clone())
    inst.objectness_logits = t["rpn.scores"].clone()
    with Trace() as tr:
        with torch.no_grad():
            results, _ = rh(None, feats, [inst])
            r = results[0]
            boxes_resized = r.pred_boxes.tensor.clone()
            probs = r.pred_masks.clone()
            post = GeneralizedRCNN._postprocess(results, [{"height": orig_hw[0], "width": orig_hw[1]}], [image_size])
    v = tr.values
    out = post[0]["instances"]
    res = {
        "boxes_resized": boxes_resized,
        "boxes": out.pred_boxes.tensor,
        "scores": out.scores,
        "labels": out.pred_classes,
        "proposal": v["det.proposal_index"],
        "mask_probs": probs,
        "masks": out.pred_masks,
        "deltas": v["box.box_regression"],
    }
    if "point_rend.step0.logits" in v:
        lab = out.pred_classes
        ar = torch.arange(len(lab))
        res["step0_probs"] = v["point_rend.step0.logits"][ar, lab].sigmoid()
        res["point_sets"] = []
        s = 1
        while f"point_rend.step{s}.point_indices" in v:
            res["point_sets"].append(v[f"point_rend.step{s}.point_indices"])
            s += 1
    return res


def compare_detections(ref: dict, per: dict) -> dict:
    """Match detections by (proposal row, label) and measure the differences."""
    key = lambda d: [(int(p), int(l)) for p, l in zip(d["proposal"], d["labels"])]  # noqa: E731
    kr, kp = key(ref), key(per)
    res = {"n_ref": len(kr), "n_per": len(kp), "same_order": kr == kp}
    pos = {k: i for i, k in enumerate(kp)}
    ir = [i for i, k in enumerate(kr) if k in pos]
    ip = [pos[kr[i]] for i in ir]
    res["unmatched"] = len(kr) - len(ir) + len(kp) - len(ip)
    res["diff"] = ([(k, round(float(ref["scores"][kr.index(k)]), 5)) for k in sorted(set(kr) - set(kp))]
                   + [(k, round(float(per["scores"][kp.index(k)]), 5)) for k in sorted(set(kp) - set(kr))])
    res.update(iou=1.0, score=0.0, coord=0.0, coord_orig=0.0, mask_prob=0.0, mask_prob_all=0.0, mask_iou=1.0,
               mask_iou_k=1.0, point_changed=0)
    if not ir:
        return res
    ir, ip = torch.tensor(ir), torch.tensor(ip)
    res["iou"] = float(_box_iou_pairs(ref["boxes_resized"][ir], per["boxes_resized"][ip]).min())
    res["score"] = float((ref["scores"][ir].double() - per["scores"][ip].double()).abs().max())
    res["coord"] = float((ref["boxes_resized"][ir].double() - per["boxes_resized"][ip].double()).abs().max())
    res["coord_orig"] = float((ref["boxes"][ir].double() - per["boxes"][ip].double()).abs().max())
    dp = (ref["mask_probs"][ir].double() - per["mask_probs"][ip].double()).abs()
    res["mask_prob_all"] = float(dp.max())
    if "step0_probs" in ref:
        # PointRend: the subdivision steps choose their points by top-k, so a perturbation can
        # swap a point whose uncertainty is within ~1e-6 of the 784th; there the final value
        # comes from the point head instead of the upsampling. Bound the continuous part
        # (the 28x28 step-0 probabilities) and count the swapped points.
        res["mask_prob"] = float((ref["step0_probs"][ir].double() - per["step0_probs"][ip].double()).abs().max())
        res["point_changed"] = sum(len(set(a.tolist()) - set(b.tolist()))
                                   for sr, sp in zip(ref["point_sets"], per["point_sets"])
                                   for a, b in zip(sr[ir], sp[ip]))
    else:
        res["mask_prob"] = res["mask_prob_all"]
    mr, mp = ref["masks"][ir], per["masks"][ip]
    inter = (mr & mp).flatten(1).sum(1).double()
    union = (mr | mp).flatten(1).sum(1).double()
    miou = torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))
    res["mask_iou"] = float(miou.min())
    first = ir < MASK_BITS_MAX  # the masks stored bit for bit (det.masks_bits)
    res["mask_iou_k"] = float(miou[first].min()) if bool(first.any()) else 1.0
    return res


def conditioning(model, bgr: np.ndarray, t: dict) -> tuple[str, dict]:
    """Perturb the final RPN proposals (COND_DRAWS seeded draws), rerun the heads, compare
    with the unperturbed run; returns the report line and the worst values."""
    props = t["rpn.proposals"]
    image_size = tuple(int(v) for v in t["resized_size"])
    orig_hw = bgr.shape[:2]
    ref = heads_on_proposals(model, t, props, orig_hw)
    # rerunning the heads on the unperturbed proposals reproduces the traced run
    assert torch.equal(ref["boxes_resized"], t["det.boxes_resized"]) and torch.equal(ref["scores"], t["det.scores"])
    worst = dict(iou=1.0, score=0.0, coord=0.0, coord_orig=0.0, mask_prob=0.0, mask_prob_all=0.0, mask_iou=1.0,
                 mask_iou_k=1.0, unmatched=0, point_changed=0, same_order=True, same_count=True)
    for k in range(COND_DRAWS):
        per = heads_on_proposals(model, t, perturb_boxes(props, image_size, k), orig_hw)
        r = compare_detections(ref, per)
        for f in ("iou", "mask_iou", "mask_iou_k"):
            worst[f] = min(worst[f], r[f])
        for f in ("score", "coord", "coord_orig", "mask_prob", "mask_prob_all", "unmatched", "point_changed"):
            worst[f] = max(worst[f], r[f])
        worst["same_order"] &= r["same_order"]
        worst["same_count"] &= r["n_ref"] == r["n_per"]
        if r["diff"]:
            worst.setdefault("diff", []).append(r["diff"])
    dets = ref["boxes_resized"]
    side = torch.minimum(dets[:, 2] - dets[:, 0], dets[:, 3] - dets[:, 1]) if len(dets) else torch.zeros(1)
    w = torch.tensor(model.roi_heads.box_predictor.box2box_transform.weights, dtype=torch.float64)
    ad = (ref["deltas"].double().reshape(len(props), -1, 4) / w).abs()
    dd = ad[ref["proposal"], ref["labels"]] if len(dets) else torch.zeros(1, 4, dtype=torch.float64)
    worst.update(thin_props=thin_fraction(props), thin_dets=thin_fraction(dets), min_side=float(side.min()))
    # detections whose proposal box also occurs as another proposal (e.g. the full image,
    # clipped from anchors of two levels): their candidates tie exactly with the twin's, so
    # NMS keeps whichever the score sort puts first
    _, inv, cnt = torch.unique(props, dim=0, return_inverse=True, return_counts=True)
    worst["dup_dets"] = int((cnt[inv][ref["proposal"]] > 1).sum()) if len(dets) else 0
    pr = ("" if "step0_probs" not in ref else
          f" (PointRend: step-0 28x28 probs; final 224x224 probs {worst['mask_prob_all']:.2e}, "
          f"{worst['point_changed']} swapped points)")
    line = (f"  conditioning (+-{COND_NOISE:g} px on the proposals, {COND_DRAWS} draws): same detections "
            f"{worst['same_count'] and worst['unmatched'] == 0} (order {worst['same_order']}), worst box IoU "
            f"{worst['iou']:.7f}, score diff {worst['score']:.2e}, coord diff {worst['coord']:.2e} px "
            f"(original {worst['coord_orig']:.2e}), mask prob diff {worst['mask_prob']:.2e}{pr}, pasted mask IoU "
            f"{worst['mask_iou']:.4f} (first {MASK_BITS_MAX}: {worst['mask_iou_k']:.4f}); thinner than 1 px: proposals {worst['thin_props']:.3f}, detections "
            f"{worst['thin_dets']:.3f} (smallest detection side {worst['min_side']:.1f} px); detections from a "
            f"duplicated proposal {worst['dup_dets']}; box deltas after "
            f"the coder weights: detections |dx,dy| <= {float(dd[:, :2].max()):.3f}, "
            f"|dw,dh| <= {float(dd[:, 2:].max()):.3f}; all |dx,dy| <= {float(ad[..., :2].max()):.3f}, "
            f"|dw,dh| <= {float(ad[..., 2:].max()):.3f}")
    return line, worst


def main() -> int:
    set_determinism()
    FIXTURES.mkdir(parents=True, exist_ok=True)
    for p in (TUM_COLOR, SYNTH_PNG):
        if not p.exists():
            print(f"missing input image {p}", file=sys.stderr)
            return 1
    inputs = {"tum": load_bgr(TUM_COLOR), "synth": load_bgr(SYNTH_PNG)}
    input_sha = {"tum": hashlib.sha256(TUM_COLOR.read_bytes()).hexdigest(),
                 "synth": hashlib.sha256(SYNTH_PNG.read_bytes()).hexdigest()}
    versions = {"torch": torch.__version__, "torchvision": torchvision.__version__,
                "pillow": Image.__version__, "detectron2_commit": D2_COMMIT}
    report = []
    cond = []
    written = []
    for name, spec in MODELS.items():
        model, cfg, predictor, cfg_json = make_model(name, [inputs["synth"], inputs["tum"]])
        path = FIXTURES / f"d2_{name}.safetensors"
        save_state_dict(model, cfg_json, path)
        written.append(path)
        for iname, bgr in inputs.items():
            inst, t = run(predictor, bgr)
            d = stage_tensors(spec, bgr, inst, t)
            path = FIXTURES / f"d2_{name}_{iname}.safetensors"
            save_fixture(d, path, {"model": f"d2_{name}", "input": iname, "input_sha256": input_sha[iname],
                                   **versions})
            written.append(path)
            report.append(summarize(f"d2_{name}/{iname}", d, t))
            report.append(margins(spec, t))
            line, worst = conditioning(model, bgr, t)
            report.append(line)
            cond.append((f"d2_{name}/{iname}", worst))
    for kind, fname in (("point_rend", "d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json"),
                        ("standard", "d2_mask_rcnn_R_50_FPN_3x_state_dict.json")):
        n = full_size_state_dict_json(kind, FIXTURES / fname)
        written.append(FIXTURES / fname)
        report.append(f"[{fname}] {n} names")
    print("\n".join(report))
    total = 0
    for p in written:
        size = p.stat().st_size
        total += size
        print(f"{hashlib.sha256(p.read_bytes()).hexdigest()}  {size:>9}  {p.relative_to(REPO)}")
    print(f"total {total} bytes")
    for tag, worst in cond:
        assert_conditioned(tag, worst, COND_MAX_MASK_PROB_DIFF)
    return 0


if __name__ == "__main__":
    sys.exit(main())
