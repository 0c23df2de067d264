"""Full-size seeded weights for benches/compare_peers.py (imported by it; not run alone).

Two models, each built from the modules the test references use (so every state_dict name is
the real model's) and seeded + calibrated the way those references seed their narrow fixture
models, but at full size:

* ``tv_r50_fpn_coco``: torchvision ``maskrcnn_resnet50_fpn`` with the COCO layout (91
  classes incl. background and the N/A slots, FrozenBatchNorm2d), built by
  ``tests/reference/torchvision_reference.py::build_model`` with the full widths; its seg3d
  config (``model_config``) must equal seg3d's preset
  ``ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco`` (checked against TV_PRESET below).
* ``d2_pointrend_r50_fpn_3x_coco``: detectron2 ``pointrend_rcnn_R_50_FPN_3x_coco`` (80
  classes) built with ``tests/reference/detectron2_ref`` from its full config; config via
  ``d2_reference.seg3d_config`` checked against D2_PRN_PRESET
  (``ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco``).

Seeding: the references' ``init_weights`` (smooth k x k convs, zero-mean RPN conv) and
``calibrate_frozen_bn`` (non-trivial BN statistics from the real activations), then a
cheaper version of their predictor calibration (FPN output levels, RPN conv / objectness /
anchor deltas, box head biases, class logits with a background offset and per-class bias
shifts from ``class_bias_shifts``, box deltas, mask / coarse / point logits), with the
stages cached between the steps instead of a full forward pass per statistic. The fixture
scripts' shift-insensitive box fc6 (a 12544 x 12544 generalised eigenproblem) is replaced by
seeded fc rows smoothed over the 7x7 grid. The result on the TUM desk frame: 306 detections
above torchvision's 0.05 threshold after NMS, scores up to 0.44 (torchvision; 91 classes, so
1/C = 0.011), and 408 up to 0.88 (PointRend), so that a cap of N = 10 / 50 / 100 with a score
threshold in the gap below the N-th score gives every side the same N detections. Moving the
RPN proposals by +-1e-3 px (a port's float rounding) moves those detections by IoU >= 0.9999
and scores by <= 2.4e-5 (peer_sides.py prepare records this per N), well inside the check's
IoU 0.99 / score 1e-3.

Files (in the cache folder): ``<name>.safetensors`` (float32 state_dict, metadata
``{"seg3d_config": json.dumps(cfg, sort_keys=True)}``, exactly as the references write their
fixtures) and ``<name>.json`` (seed, sha256, per image: the uncapped detection scores and, per
N, the score threshold and the gap around it).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn
from torch.nn import functional as F

REPO = Path(__file__).resolve().parents[1]
REF = REPO / "tests" / "reference"
sys.path.insert(0, str(REF))

import torchvision_reference as tvr  # noqa: E402
import d2_reference as d2r  # noqa: E402
import detectron2_ref as d2  # noqa: E402
from detectron2_ref.structures import Boxes  # noqa: E402
from torchvision.models._meta import _COCO_CATEGORIES  # noqa: E402

TV_NAME = "tv_r50_fpn_coco"
PRN_NAME = "d2_pointrend_r50_fpn_3x_coco"
WEIGHTS_VERSION = 1  # bump when the seeding below changes (the cache is keyed on it)

TV_SPEC = dict(
    seed=8001,
    block="bottleneck",
    layers=[3, 4, 6, 3],
    stem=64,
    widths=[64, 128, 256, 512],
    fpn=256,
    fc_dim=1024,
    mask_convs=[256, 256, 256, 256],
    class_names=list(_COCO_CATEGORIES),
    min_size=800,
    max_size=1333,
    box_bg_offset=4.0,
    box_logit_std=1.5,
    box_candidates=4,
    rpn_delta=(0.08, 0.2, 1.2),
    box_delta_std=(0.35, 0.14),
)
PRN_SPEC = dict(
    seed=8101,
    kind="point_rend",
    class_names=list(d2r.COCO_THING_CLASSES),
    min_size=800,
    max_size=1333,
    box_bg_offset=4.0,
    box_logit_std=1.5,
    box_candidates=4,
    rpn_delta=(0.08, 0.27, 1.0),
    box_delta_std=(0.4, 0.18),
)
BOX_FC_SMOOTH = 0.9  # share of the fc6 / box fc1 weight variance that is smooth over the 7x7 grid

# seg3d's presets (crates/seg3d-model/src/config.rs), less class_names (checked by count)
_TV_BACKBONE = {"block": "bottleneck", "layers": [3, 4, 6, 3], "stem_channels": 64,
                "bottleneck_channels": [64, 128, 256, 512], "out_channels": [256, 512, 1024, 2048],
                "stride_in_1x1": False, "frozen_bn_eps": 1e-5}
TV_PRESET = {
    "flavour": "torchvision", "num_classes": 91,
    "input": {"channel_order": "rgb", "value_range": 1.0, "pixel_mean": [0.485, 0.456, 0.406],
              "pixel_std": [0.229, 0.224, 0.225], "min_size": 800, "max_size": 1333, "size_divisibility": 32},
    "backbone": _TV_BACKBONE,
    "fpn": {"out_channels": 256, "top_block": "max_pool"},
    "anchors": {"sizes": [32, 64, 128, 256, 512], "aspect_ratios": [0.5, 1.0, 2.0], "round": True, "offset": 0.0},
    "rpn": {"pre_nms_top_n": 1000, "post_nms_top_n": 1000, "nms_thresh": 0.7, "min_size": 1e-3,
            "score_thresh": 0.0, "bbox_reg_weights": [1.0, 1.0, 1.0, 1.0]},
    "box_head": {"pooler_resolution": 7, "sampling_ratio": 2, "aligned": False, "num_fc": 2, "fc_dim": 1024,
                 "score_thresh": 0.05, "nms_thresh": 0.5, "detections_per_img": 100,
                 "bbox_reg_weights": [10.0, 10.0, 5.0, 5.0]},
    "mask_head": {"kind": "standard", "pooler_resolution": 14, "sampling_ratio": 2, "aligned": False,
                  "conv_dims": [256, 256, 256, 256], "mask_threshold": 0.5},
    "point_rend": None,
}
D2_PRN_PRESET = {
    "flavour": "detectron2", "num_classes": 81,
    "input": {"channel_order": "bgr", "value_range": 255.0, "pixel_mean": [103.53, 116.28, 123.675],
              "pixel_std": [1.0, 1.0, 1.0], "min_size": 800, "max_size": 1333, "size_divisibility": 32},
    "backbone": dict(_TV_BACKBONE, stride_in_1x1=True),
    "fpn": {"out_channels": 256, "top_block": "max_pool"},
    "anchors": {"sizes": [32.0, 64.0, 128.0, 256.0, 512.0], "aspect_ratios": [0.5, 1.0, 2.0], "round": False,
                "offset": 0.0},
    "rpn": {"pre_nms_top_n": 1000, "post_nms_top_n": 1000, "nms_thresh": 0.7, "min_size": 0.0,
            "score_thresh": 0.0, "bbox_reg_weights": [1.0, 1.0, 1.0, 1.0]},
    "box_head": {"pooler_resolution": 7, "sampling_ratio": 0, "aligned": True, "num_fc": 2, "fc_dim": 1024,
                 "score_thresh": 0.05, "nms_thresh": 0.5, "detections_per_img": 100,
                 "bbox_reg_weights": [10.0, 10.0, 5.0, 5.0]},
    "mask_head": {"kind": "point_rend", "pooler_resolution": 14, "sampling_ratio": 0, "aligned": True,
                  "conv_dims": [], "mask_threshold": 0.5},
    "point_rend": {"coarse_in_features": ["p2"], "coarse_pooler_resolution": 14, "coarse_conv_dim": 256,
                   "coarse_fc_dim": 1024, "coarse_num_fc": 2, "coarse_output_side": 7,
                   "point_in_features": ["p2"], "point_fc_dim": 256, "point_num_fc": 3,
                   "point_coarse_pred_each_layer": True, "subdivision_steps": 5, "subdivision_num_points": 784},
}


def check_preset(cfg: dict, preset: dict, what: str) -> None:
    got = {k: v for k, v in cfg.items() if k != "class_names"}
    if json.loads(json.dumps(got)) != json.loads(json.dumps(preset)):
        diff = {k: (got.get(k), preset.get(k)) for k in set(got) | set(preset) if got.get(k) != preset.get(k)}
        raise SystemExit(f"{what}: config differs from seg3d's preset: {diff}")
    want = preset["num_classes"] - (0 if preset["flavour"] == "torchvision" else 1)
    assert len(cfg["class_names"]) == want, (what, len(cfg["class_names"]))


def _stats(rows: list) -> torch.Tensor:
    """(rows, channels) float64 from a list of (N, C, ...) tensors (channels second)."""
    out = []
    for o in rows:
        if o.dim() == 2:
            o = o[:, :, None]
        out.append(o.detach().reshape(o.shape[0], o.shape[1], -1).transpose(1, 2).reshape(-1, o.shape[1]))
    return torch.cat(out, 0).double()


def _smooth_fc_rows(fc: nn.Linear, channels: int, side: int, seed: int) -> None:
    """fc rows = sqrt(1 - s) * He + sqrt(s) * (random per channel) x (unit-norm binomial over
    the side x side grid): pooled features vary with sub-pixel box shifts mostly in their
    high spatial frequencies, which these rows mostly ignore (the fixture scripts' cheaper
    cousin of calibrate_box_fc)."""
    g = torch.Generator().manual_seed(seed)
    fan_in = fc.in_features
    assert fan_in == channels * side * side
    b = torch.tensor([math.comb(side - 1, i) for i in range(side)], dtype=torch.float32)
    k = (b[:, None] * b[None, :]).flatten()
    k = k / k.norm()
    w = torch.randn(fc.out_features, fan_in, generator=g) * math.sqrt(2.0 / fan_in)
    a = torch.randn(fc.out_features, channels, generator=g) * math.sqrt(2.0 / channels)
    smooth = (a[:, :, None] * k[None, None, :]).reshape(fc.out_features, fan_in)
    with torch.no_grad():
        fc.weight.copy_(math.sqrt(1 - BOX_FC_SMOOTH) * w + math.sqrt(BOX_FC_SMOOTH) * smooth)


def _center_bias(fc: nn.Linear, pre: torch.Tensor, g: torch.Generator) -> None:
    """Pre-activation of every unit at -mean + BOX_FC_BIAS * std * N(0, 1): no dead ReLU."""
    r = torch.randn(fc.out_features, generator=g, dtype=torch.float64)
    with torch.no_grad():
        fc.bias.add_((-pre.mean(0) + tvr.BOX_FC_BIAS * pre.std(0) * r).float())


def _class_logits(cls: nn.Linear, feats: list, spec: dict, bg: int, thr: float) -> None:
    """Class logits: image-mean direction removed, per-column std box_logit_std, background
    pushed up by box_bg_offset, foreground biases from class_bias_shifts."""
    if len(feats) >= 2:
        tvr._project_out_image_mean(cls, [f.double() for f in feats])
    with torch.no_grad():
        zs = [cls(f).double() for f in feats]
    o = torch.cat(zs)
    gstd = torch.stack([z.std(0) for z in zs]).log().mean(0).exp()
    tvr._rescale(cls, gstd, spec["box_logit_std"], torch.zeros(o.shape[1]), o.mean(0))
    with torch.no_grad():
        zs = [cls(f).double() for f in feats]
    C = zs[0].shape[1]
    shift = torch.zeros(C, dtype=torch.float64)
    shift[bg] = spec["box_bg_offset"]
    fg = [c for c in range(C) if c != bg]
    shift = tvr.class_bias_shifts(zs, shift, fg, thr, spec["box_candidates"])
    with torch.no_grad():
        cls.bias += shift.float()


def _rescale_deltas(layer: nn.Linear, x: torch.Tensor, sxy: float, swh: float, mean_wh: float = 0.0) -> None:
    with torch.no_grad():
        o = _stats([layer(x)])
    a = o.shape[1] // 4
    std = torch.tensor([sxy, sxy, swh, swh] * a, dtype=torch.float64)
    tvr._rescale(layer, o.std(0) / std, 1.0, torch.tensor([0.0, 0.0, mean_wh, mean_wh] * a), o.mean(0))


def _suppress_padding(conv_out: list, cls_weight: torch.Tensor, sizes: list) -> torch.Tensor:
    """The reference's suppress_padding_objectness on cached RPN-conv outputs: returns the
    weight delta that lowers the mean objectness of anchors centred in the padding."""
    hin, hout = [], []
    for hs, (hgt, wid, Hp, Wp) in zip(conv_out, sizes):
        for h in hs:
            sy, sx = Hp // h.shape[-2], Wp // h.shape[-1]
            ys = torch.arange(h.shape[-2])[:, None] * sy
            xs = torch.arange(h.shape[-1])[None, :] * sx
            out = ((ys >= hgt) | (xs >= wid)).flatten()
            v = h[0].double().flatten(1).T
            hin.append(v[~out])
            hout.append(v[out])
    hin, hout = torch.cat(hin), torch.cat(hout)
    if len(hout) == 0:
        return torch.zeros_like(cls_weight)
    d = hout.mean(0) - hin.mean(0)
    w = cls_weight.double()[:, :, 0, 0]
    z = torch.cat([hin, hout]) @ w.T
    drop = tvr.RPN_PAD_DROP * z.std(0)
    return (drop[:, None] * d[None, :] / float(d @ d)).float()[:, :, None, None]


# ------------------------------------------------------------------------------ torchvision


@torch.no_grad()
def make_tv(images: list) -> tuple[nn.Module, dict]:
    """images: float CHW 0..1 tensors (calibration frames)."""
    spec = TV_SPEC
    torch.manual_seed(spec["seed"])
    model = tvr.build_model(spec)
    tvr.init_weights(model, spec["seed"])
    _smooth_fc_rows(model.roi_heads.box_head.fc6, 256, 7, spec["seed"] + 3)
    tvr.calibrate_frozen_bn(model, images, spec["seed"])
    g = torch.Generator().manual_seed(spec["seed"] + 11)
    ils = [model.transform([im])[0] for im in images]
    fpn = model.backbone.fpn
    # FPN outputs: mean 0, std FPN_LEVEL_STD per level (one backbone pass per image)
    outs = {i: [] for i in range(len(fpn.layer_blocks))}
    hs = [blk.register_forward_hook(lambda m, i, o, k=k: outs[k].append(o)) for k, blk in enumerate(fpn.layer_blocks)]
    for il in ils:
        model.backbone(il.tensors)
    for h in hs:
        h.remove()
    for k, blk in enumerate(fpn.layer_blocks):
        o = _stats(outs[k])
        tvr._rescale(blk[0], o.std(0), tvr.FPN_LEVEL_STD[k], torch.zeros(o.shape[1]), o.mean(0))
    del outs
    feats = [model.backbone(il.tensors) for il in ils]
    # RPN conv: every unit mostly active
    head = model.rpn.head
    conv = head.conv[0][0]
    o = _stats([conv(f) for fs in feats for f in fs.values()])
    conv.bias.add_((-o.mean(0) + tvr.RPN_CONV_ACTIVE * o.std(0)).float())
    conv_out = [[head.conv(f) for f in fs.values()] for fs in feats]
    sizes = [(*il.image_sizes[0], *il.tensors.shape[-2:]) for il in ils]
    head.cls_logits.weight.sub_(_suppress_padding(conv_out, head.cls_logits.weight, sizes))
    # objectness: top logit RPN_LOGIT_TOP, RPN_LOGIT_ZERO_RANK-th largest 0 (mean over images)
    b0 = head.cls_logits.bias.double()
    tops, mids = [], []
    for co in conv_out:
        u = torch.cat([(head.cls_logits(h).double() - b0[None, :, None, None]).flatten() for h in co])
        tops.append(float(u.max()))
        mids.append(float(torch.topk(u, tvr.RPN_LOGIT_ZERO_RANK).values[-1]))
    top, mid = sum(tops) / len(tops), sum(mids) / len(mids)
    k = tvr.RPN_LOGIT_TOP / (top - mid)
    head.cls_logits.weight.mul_(k)
    head.cls_logits.bias.copy_(torch.full_like(head.cls_logits.bias, -k * mid))
    o = _stats([head.bbox_pred(h) for co in conv_out for h in co])
    a = o.shape[1] // 4
    sxy, swh, mwh = spec["rpn_delta"]
    std = torch.tensor([sxy, sxy, swh, swh] * a, dtype=torch.float64)
    tvr._rescale(head.bbox_pred, o.std(0) / std, 1.0, torch.tensor([0.0, 0.0, mwh, mwh] * a), o.mean(0))
    del conv_out
    # proposals, pooled features, box head biases
    rh = model.roi_heads
    props = [model.rpn(il, fs)[0][0] for il, fs in zip(ils, feats)]
    pooled = [rh.box_roi_pool(fs, [p], il.image_sizes).flatten(1) for fs, p, il in zip(feats, props, ils)]
    x = torch.cat(pooled)
    _center_bias(rh.box_head.fc6, rh.box_head.fc6(x).double(), g)
    _center_bias(rh.box_head.fc7, rh.box_head.fc7(F.relu(rh.box_head.fc6(x))).double(), g)
    bfeat = [rh.box_head(p) for p in pooled]
    bp = rh.box_predictor
    thr = math.log(rh.score_thresh / (1.0 - rh.score_thresh))
    _class_logits(bp.cls_score, bfeat, spec, 0, thr)
    _rescale_deltas(bp.bbox_pred, torch.cat(bfeat), *spec["box_delta_std"])
    # mask logits on the detections
    mo = []
    hk = rh.mask_predictor.mask_fcn_logits.register_forward_hook(lambda m, i, o: mo.append(o))
    for il, fs, p in zip(ils, feats, props):
        rh(fs, [p], il.image_sizes)
    hk.remove()
    o = _stats(mo)
    tvr._rescale(rh.mask_predictor.mask_fcn_logits, o.std(0), tvr.MASK_LOGIT_STD, torch.zeros(o.shape[1]), o.mean(0))
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(sd)
    cfg = tvr.model_config(TV_NAME, spec, model)
    check_preset(cfg, TV_PRESET, TV_NAME)
    names = json.loads((REPO / "tests/fixtures/maskrcnn_resnet50_fpn_coco_state_dict.json").read_text())["names"]
    got = {k: list(v.shape) for k, v in sd.items()}
    assert got == names, "state_dict names / shapes differ from the full-size COCO maskrcnn_resnet50_fpn"
    return model, cfg


def load_tv(path: Path) -> nn.Module:
    from safetensors.torch import load_file
    model = tvr.build_model(TV_SPEC)
    model.load_state_dict(load_file(str(path)))
    model.eval()
    return model


# ------------------------------------------------------------------------------ PointRend


def prn_cfg():
    cfg = d2.pointrend_rcnn_R_50_FPN_3x_coco_cfg()
    assert cfg.MODEL.ROI_HEADS.NUM_CLASSES == 80
    return cfg


@torch.no_grad()
def make_prn(bgrs: list) -> tuple[nn.Module, dict]:
    """bgrs: (H, W, 3) uint8 BGR arrays (calibration frames)."""
    spec = PRN_SPEC
    torch.manual_seed(spec["seed"])
    cfg = prn_cfg()
    model = d2.build_model(cfg)
    d2r.init_weights(model, spec["seed"])
    _smooth_fc_rows(model.roi_heads.box_head.fc1, 256, 7, spec["seed"] + 3)
    predictor = d2.DefaultPredictor(cfg, model)
    inputs = [d2r.predictor_input(predictor, bgr) for bgr in bgrs]
    d2r.calibrate_frozen_bn(model, inputs, spec["seed"])
    g = torch.Generator().manual_seed(spec["seed"] + 11)
    ims = [model.preprocess_image([x]) for x in inputs]
    fpn = model.backbone
    levels = list(d2r.FPN_LEVEL_STD)
    outs = {s: [] for s in levels}
    hs = [getattr(fpn, f"fpn_output{s}").register_forward_hook(lambda m, i, o, s=s: outs[s].append(o)) for s in levels]
    for im in ims:
        fpn(im.tensor)
    for h in hs:
        h.remove()
    for s in levels:
        o = _stats(outs[s])
        conv = getattr(fpn, f"fpn_output{s}")
        d2r._rescale(conv, o.std(0), d2r.FPN_LEVEL_STD[s], torch.zeros(o.shape[1]), o.mean(0))
    del outs
    feats = [fpn(im.tensor) for im in ims]
    pg = model.proposal_generator
    head = pg.rpn_head
    lv = pg.in_features
    o = _stats([F.conv2d(fs[k], head.conv.weight, head.conv.bias, head.conv.stride, head.conv.padding)
                for fs in feats for k in lv])
    head.conv.bias.add_((-o.mean(0) + d2r.RPN_CONV_ACTIVE * o.std(0)).float())
    conv_out = [[head.conv(fs[k]) for k in lv] for fs in feats]
    sizes = [(*im.image_sizes[0], *im.tensor.shape[-2:]) for im in ims]
    head.objectness_logits.weight.sub_(_suppress_padding(conv_out, head.objectness_logits.weight, sizes))
    o = _stats([head.objectness_logits(h) for co in conv_out for h in co])
    d2r._rescale(head.objectness_logits, o.std(), d2r.RPN_LOGIT_STD, d2r.RPN_LOGIT_MEAN, o.mean())
    o = _stats([head.anchor_deltas(h) for co in conv_out for h in co])
    a = o.shape[1] // 4
    sxy, swh, mwh = spec["rpn_delta"]
    std = torch.tensor([sxy, sxy, swh, swh] * a, dtype=torch.float64)
    d2r._rescale(head.anchor_deltas, o.std(0) / std, 1.0, torch.tensor([0.0, 0.0, mwh, mwh] * a), o.mean(0))
    del conv_out
    rh = model.roi_heads
    props = [pg(im, fs)[0][0] for im, fs in zip(ims, feats)]
    pooled = [rh.box_pooler([fs[f] for f in rh.box_in_features], [p.proposal_boxes]).flatten(1)
              for fs, p in zip(feats, props)]
    x = torch.cat(pooled)
    bh = rh.box_head
    _center_bias(bh.fc1, bh.fc1(x).double(), g)
    _center_bias(bh.fc2, bh.fc2(F.relu(bh.fc1(x))).double(), g)
    bfeat = [bh(p) for p in pooled]
    bp = rh.box_predictor
    C = bp.cls_score.out_features
    _class_logits(bp.cls_score, bfeat, spec, C - 1, math.log(0.05 / 0.95))
    _rescale_deltas(bp.bbox_pred, torch.cat(bfeat), *spec["box_delta_std"])
    mh = rh.mask_head
    co, po = [], []
    h1 = mh.coarse_head.prediction.register_forward_hook(lambda m, i, o: co.append(o))
    for im, fs, p in zip(ims, feats, props):
        inst = rh._forward_box(fs, [p])
        coarse = mh.coarse_head(mh._roi_pooler(fs, [inst[0].pred_boxes]))
    h1.remove()
    o = _stats(co)
    d2r._rescale(mh.coarse_head.prediction, o.std(), d2r.COARSE_LOGIT_STD, 0.0, o.mean())
    h2 = mh.point_head.predictor.register_forward_hook(lambda m, i, o: po.append(o))
    for im, fs, p in zip(ims, feats, props):
        inst = rh._forward_box(fs, [p])
        rh.forward_with_given_boxes(fs, inst)
    h2.remove()
    o = _stats(po)
    d2r._rescale(mh.point_head.predictor, o.std(0), d2r.POINT_LOGIT_STD, torch.zeros(o.shape[1]), o.mean(0))
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(sd)
    cfg_json = d2r.seg3d_config(spec, cfg)
    check_preset(cfg_json, D2_PRN_PRESET, PRN_NAME)
    names = json.loads((REPO / "tests/fixtures/d2_pointrend_rcnn_R_50_FPN_3x_coco_state_dict.json").read_text())["names"]
    got = {k: list(v.shape) for k, v in sd.items()}
    assert got == names, "state_dict names / shapes differ from the full-size pointrend_rcnn_R_50_FPN_3x_coco"
    return model, cfg_json


def load_prn(path: Path):
    from safetensors.torch import load_file
    cfg = prn_cfg()
    model = d2.build_model(cfg)
    model.load_state_dict(load_file(str(path)))
    model.eval()
    return model, cfg


# ------------------------------------------------------------------------------ files


def save(model: nn.Module, cfg: dict, path: Path) -> str:
    sd = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in model.state_dict().items()}
    assert not any(k.endswith("num_batches_tracked") for k in sd)
    tmp = path.with_suffix(".tmp")
    save_file(sd, str(tmp), metadata={"seg3d_config": json.dumps(cfg, sort_keys=True)})
    tmp.replace(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def thresholds(scores: list, ns: list) -> dict:
    """Per N: a score threshold midway between the N-th and (N+1)-th uncapped detection
    scores, and the gap (how far both are from it)."""
    s = sorted(scores, reverse=True)
    out = {}
    for n in ns:
        if len(s) <= n:
            raise SystemExit(f"only {len(s)} detections above the default threshold: cannot keep {n + 1}")
        out[str(n)] = {"score_thresh": 0.5 * (s[n - 1] + s[n]), "gap": s[n - 1] - s[n]}
    return out


def log(msg: str) -> None:
    print(f"[weights {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)
