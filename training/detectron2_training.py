"""detectron2's training losses for the reference model of tests/reference/detectron2_ref.

detectron2_ref is inference only (it is the parity reference). This module adds what
detectron2 does in training mode, written against detectron2's source (commit 02b5c4e2) and
naming the file and function each piece follows:

* modeling/matcher.py ``Matcher`` and modeling/sampling.py ``subsample_labels``;
* modeling/box_regression.py ``Box2BoxTransform.get_deltas`` and ``_dense_box_regression_loss``
  (smooth L1 with beta 0, i.e. L1, detectron2's default for the RPN and the box head);
* proposal_generator/rpn.py ``RPN.label_and_sample_anchors`` / ``RPN.losses`` and the
  training path of ``find_top_rpn_proposals`` (proposals detached);
* roi_heads/roi_heads.py ``label_and_sample_proposals`` (ground truth appended to the
  proposals), ``select_foreground_proposals``; roi_heads/fast_rcnn.py
  ``FastRCNNOutputLayers.losses``;
* roi_heads/mask_head.py ``mask_rcnn_loss`` (on PointRend's coarse 7x7 prediction, with
  ``BitMasks.crop_and_resize``), and projects/PointRend ``PointRendMaskHead._sample_train_points``,
  ``get_uncertain_point_coords_with_randomness``, ``sample_point_labels`` and
  ``roi_mask_point_loss``.

Weight initialisation follows detectron2's (c2_msra_fill, c2_xavier_fill, normal 0.01 /
0.001 predictors). Derived from detectron2 (Apache License 2.0), like detectron2_ref.
"""

from __future__ import annotations

from typing import Dict, List

import torch
from torch import nn
from torch.nn import functional as F
from torchvision.ops import roi_align

import detectron2_ref as d2  # noqa: F401  (sys.path set by the caller)
from detectron2_ref.layers import cat
from detectron2_ref.point_rend import (
    calculate_uncertainty,
    point_sample,
)
from detectron2_ref.rpn import find_top_rpn_proposals
from detectron2_ref.structures import Boxes, Instances


# ------------------------------------------------------------------------------ init


def c2_msra_fill(m: nn.Module) -> None:
    """fvcore weight_init.c2_msra_fill: kaiming_normal_(fan_out, relu), bias 0."""
    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
    if m.bias is not None:
        nn.init.constant_(m.bias, 0)


def c2_xavier_fill(m: nn.Module) -> None:
    """fvcore weight_init.c2_xavier_fill: kaiming_uniform_(a=1), bias 0."""
    nn.init.kaiming_uniform_(m.weight, a=1)
    if m.bias is not None:
        nn.init.constant_(m.bias, 0)


def init_like_detectron2(model: nn.Module) -> None:
    """The initialisers detectron2's modules apply in their constructors."""
    bb = model.backbone
    for m in bb.bottom_up.modules():  # resnet.py: c2_msra_fill on every conv
        if isinstance(m, nn.Conv2d):
            c2_msra_fill(m)
    for m in list(bb.lateral_convs) + list(bb.output_convs):  # fpn.py
        c2_xavier_fill(m)
    head = model.proposal_generator.rpn_head  # rpn.py: normal 0.01, bias 0
    for layer in (head.conv, head.objectness_logits, head.anchor_deltas):
        nn.init.normal_(layer.weight, std=0.01)
        nn.init.constant_(layer.bias, 0)
    rh = model.roi_heads
    for m in rh.box_head.modules():  # box_head.py: c2_xavier_fill on fc
        if isinstance(m, nn.Linear):
            c2_xavier_fill(m)
    nn.init.normal_(rh.box_predictor.cls_score.weight, std=0.01)  # fast_rcnn.py
    nn.init.normal_(rh.box_predictor.bbox_pred.weight, std=0.001)
    for layer in (rh.box_predictor.cls_score, rh.box_predictor.bbox_pred):
        nn.init.constant_(layer.bias, 0)
    coarse = rh.mask_head.coarse_head  # point_rend mask_head.py ConvFCHead
    for layer in coarse.conv_layers:
        c2_msra_fill(layer)
    for layer in coarse.fcs:
        c2_xavier_fill(layer)
    nn.init.normal_(coarse.prediction.weight, std=0.001)
    nn.init.constant_(coarse.prediction.bias, 0)
    point = rh.mask_head.point_head  # point_head.py StandardPointHead
    for layer in point.fc_layers:
        c2_msra_fill(layer)
    nn.init.normal_(point.predictor.weight, std=0.001)
    nn.init.constant_(point.predictor.bias, 0)


# ------------------------------------------------------------------------------ matching


def pairwise_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """structures/boxes.py: pairwise_iou (0 where the boxes do not intersect)."""
    area1 = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area2 = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    wh = (torch.min(a[:, None, 2:], b[:, 2:]) - torch.max(a[:, None, :2], b[:, :2])).clamp(min=0)
    inter = wh.prod(dim=2)
    return torch.where(inter > 0, inter / (area1[:, None] + area2 - inter), torch.zeros(1, dtype=inter.dtype))


class Matcher:
    """matcher.py: Matcher (labels per threshold interval; low-quality matches: every
    ground truth keeps the predictions of its highest IoU, ties included)."""

    def __init__(self, thresholds: List[float], labels: List[int], allow_low_quality_matches: bool = False):
        self.thresholds = [-float("inf")] + list(thresholds) + [float("inf")]
        self.labels = labels
        self.allow_low_quality_matches = allow_low_quality_matches

    def __call__(self, match_quality_matrix: torch.Tensor):
        if match_quality_matrix.numel() == 0:
            n = match_quality_matrix.size(1)
            return (match_quality_matrix.new_full((n,), 0, dtype=torch.int64),
                    match_quality_matrix.new_full((n,), self.labels[0], dtype=torch.int8))
        matched_vals, matches = match_quality_matrix.max(dim=0)
        match_labels = matches.new_full(matches.size(), 1, dtype=torch.int8)
        for label, low, high in zip(self.labels, self.thresholds[:-1], self.thresholds[1:]):
            low_high = (matched_vals >= low) & (matched_vals < high)
            match_labels[low_high] = label
        if self.allow_low_quality_matches:
            highest, _ = match_quality_matrix.max(dim=1)
            _, pred_inds = (match_quality_matrix == highest[:, None]).nonzero(as_tuple=True)
            match_labels[pred_inds] = 1
        return matches, match_labels


def subsample_labels(labels: torch.Tensor, num_samples: int, positive_fraction: float, bg_label: int,
                     generator: torch.Generator):
    """sampling.py: subsample_labels (random subsets by randperm; seeded generator here)."""
    positive = ((labels != -1) & (labels != bg_label)).nonzero(as_tuple=True)[0]
    negative = (labels == bg_label).nonzero(as_tuple=True)[0]
    num_pos = min(positive.numel(), int(num_samples * positive_fraction))
    num_neg = min(negative.numel(), num_samples - num_pos)
    perm1 = torch.randperm(positive.numel(), generator=generator)[:num_pos]
    perm2 = torch.randperm(negative.numel(), generator=generator)[:num_neg]
    return positive[perm1], negative[perm2]


def get_deltas(weights, src_boxes: torch.Tensor, target_boxes: torch.Tensor) -> torch.Tensor:
    """box_regression.py: Box2BoxTransform.get_deltas."""
    src_w = src_boxes[:, 2] - src_boxes[:, 0]
    src_h = src_boxes[:, 3] - src_boxes[:, 1]
    src_x = src_boxes[:, 0] + 0.5 * src_w
    src_y = src_boxes[:, 1] + 0.5 * src_h
    tgt_w = target_boxes[:, 2] - target_boxes[:, 0]
    tgt_h = target_boxes[:, 3] - target_boxes[:, 1]
    tgt_x = target_boxes[:, 0] + 0.5 * tgt_w
    tgt_y = target_boxes[:, 1] + 0.5 * tgt_h
    wx, wy, ww, wh = weights
    dx = wx * (tgt_x - src_x) / src_w
    dy = wy * (tgt_y - src_y) / src_h
    dw = ww * torch.log(tgt_w / src_w)
    dh = wh * torch.log(tgt_h / src_h)
    return torch.stack((dx, dy, dw, dh), dim=1)


def l1_sum(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """fvcore smooth_l1_loss with beta 0 (< 1e-5: plain L1), reduction sum."""
    return (pred - target).abs().sum()


# ------------------------------------------------------------------------------ RPN


def rpn_losses(model, images, features, gt: List[Instances], settings: dict, generator: torch.Generator):
    """rpn.py: RPN.forward in training: losses and the (detached) training proposals."""
    rpn = model.proposal_generator
    feats = [features[f] for f in rpn.in_features]
    anchors = rpn.anchor_generator(feats)
    logits, deltas = rpn.rpn_head(feats)
    logits = [s.permute(0, 2, 3, 1).flatten(1) for s in logits]
    deltas = [x.view(x.shape[0], -1, 4, x.shape[-2], x.shape[-1]).permute(0, 3, 4, 1, 2).flatten(1, -2)
              for x in deltas]
    all_anchors = Boxes.cat(anchors).tensor
    matcher = Matcher([0.3, 0.7], [0, -1, 1], allow_low_quality_matches=True)
    gt_labels, gt_deltas = [], []
    for g in gt:
        iou = pairwise_iou(g.gt_boxes.tensor, all_anchors)
        matched_idxs, labels = matcher(iou)
        labels = labels.to(torch.int64)
        pos, neg = subsample_labels(labels, settings["rpn_batch"], 0.5, 0, generator)
        labels.fill_(-1)
        labels.scatter_(0, pos, 1)
        labels.scatter_(0, neg, 0)
        matched = g.gt_boxes.tensor[matched_idxs] if len(g) else torch.zeros_like(all_anchors)
        gt_labels.append(labels)
        gt_deltas.append(get_deltas(rpn.box2box_transform.weights, all_anchors, matched))
    gt_labels = torch.stack(gt_labels)
    gt_deltas = torch.stack(gt_deltas)
    pos_mask = gt_labels == 1
    valid = gt_labels >= 0
    loc = l1_sum(cat(deltas, dim=1)[pos_mask], gt_deltas[pos_mask])
    obj = F.binary_cross_entropy_with_logits(cat(logits, dim=1)[valid], gt_labels[valid].to(torch.float32),
                                             reduction="sum")
    norm = settings["rpn_batch"] * len(gt)
    with torch.no_grad():
        props = rpn._decode_proposals(anchors, [d.detach() for d in deltas])
        proposals = find_top_rpn_proposals(props, [s.detach() for s in logits], images.image_sizes, rpn.nms_thresh,
                                           settings["rpn_pre_nms_train"], settings["rpn_post_nms_train"],
                                           rpn.min_box_size, True)
    return proposals, {"loss_rpn_cls": obj / norm, "loss_rpn_loc": loc / norm}


# ------------------------------------------------------------------------------ ROI heads


def label_and_sample_proposals(proposals: List[Instances], gt: List[Instances], num_classes: int, settings: dict,
                               generator: torch.Generator) -> List[Instances]:
    """roi_heads.py: ROIHeads.label_and_sample_proposals (PROPOSAL_APPEND_GT, IoU 0.5)."""
    matcher = Matcher([0.5], [0, 1], allow_low_quality_matches=False)
    out = []
    for p, g in zip(proposals, gt):
        boxes = cat([p.proposal_boxes.tensor, g.gt_boxes.tensor])  # add_ground_truth_to_proposals
        iou = pairwise_iou(g.gt_boxes.tensor, boxes)
        matched_idxs, matched_labels = matcher(iou)
        if len(g):
            classes = g.gt_classes[matched_idxs].clone()
            classes[matched_labels == 0] = num_classes
            classes[matched_labels == -1] = -1
        else:
            classes = torch.zeros_like(matched_idxs) + num_classes
        fg, bg = subsample_labels(classes, settings["roi_batch"], 0.25, num_classes, generator)
        idx = torch.cat([fg, bg])
        s = Instances(p.image_size)
        s.proposal_boxes = Boxes(boxes[idx])
        s.gt_classes = classes[idx]
        if len(g):
            t = matched_idxs[idx]
            s.gt_boxes = Boxes(g.gt_boxes.tensor[t])
            s.gt_masks = g.gt_masks[t]
        else:
            s.gt_boxes = Boxes(boxes[idx])
            s.gt_masks = torch.zeros((len(idx),) + tuple(p.image_size), dtype=torch.uint8)
        out.append(s)
    return out


def box_losses(model, features, sampled: List[Instances]) -> Dict[str, torch.Tensor]:
    """fast_rcnn.py: FastRCNNOutputLayers.losses (cross entropy, L1 box loss over the
    foreground divided by the number of sampled proposals)."""
    rh = model.roi_heads
    feats = [features[f] for f in rh.box_in_features]
    x = rh.box_head(rh.box_pooler(feats, [s.proposal_boxes for s in sampled]))
    scores, deltas = rh.box_predictor(x)
    gt_classes = cat([s.gt_classes for s in sampled])
    proposal_boxes = cat([s.proposal_boxes.tensor for s in sampled])
    gt_boxes = cat([s.gt_boxes.tensor for s in sampled])
    loss_cls = F.cross_entropy(scores, gt_classes, reduction="mean")
    K = rh.num_classes
    fg = ((gt_classes >= 0) & (gt_classes < K)).nonzero(as_tuple=True)[0]
    fg_deltas = deltas.view(-1, K, 4)[fg, gt_classes[fg]]
    target = get_deltas(rh.box_predictor.box2box_transform.weights, proposal_boxes[fg], gt_boxes[fg])
    loss_box = l1_sum(fg_deltas, target) / max(gt_classes.numel(), 1.0)
    return {"loss_cls": loss_cls, "loss_box_reg": loss_box}


def select_foreground_proposals(sampled: List[Instances], bg_label: int) -> List[Instances]:
    """roi_heads.py: select_foreground_proposals."""
    out = []
    for s in sampled:
        keep = ((s.gt_classes != -1) & (s.gt_classes != bg_label)).nonzero(as_tuple=True)[0]
        f = Instances(s.image_size)
        f.proposal_boxes = s.proposal_boxes[keep]
        f.gt_classes = s.gt_classes[keep]
        f.gt_boxes = s.gt_boxes[keep]
        f.gt_masks = s.gt_masks[keep]
        out.append(f)
    return out


def crop_and_resize(bit_masks: torch.Tensor, boxes: torch.Tensor, mask_size: int) -> torch.Tensor:
    """structures/masks.py: BitMasks.crop_and_resize (ROIAlign aligned, sampling ratio 0, >= 0.5)."""
    batch_inds = torch.arange(len(boxes), dtype=boxes.dtype)[:, None]
    rois = torch.cat([batch_inds, boxes], dim=1)
    out = roi_align(bit_masks.to(torch.float32)[:, None], rois, (mask_size, mask_size), 1.0, 0, True)
    return out.squeeze(1) >= 0.5


def uncertain_point_coords_with_randomness(coarse_logits, classes, num_points: int, oversample_ratio: float,
                                           importance_sample_ratio: float, generator: torch.Generator):
    """point_features.py: get_uncertain_point_coords_with_randomness (uncertainty of the
    ground-truth class, mask_head.py calculate_uncertainty)."""
    num_boxes = coarse_logits.shape[0]
    num_sampled = int(num_points * oversample_ratio)
    point_coords = torch.rand(num_boxes, num_sampled, 2, generator=generator)
    point_logits = point_sample(coarse_logits, point_coords, align_corners=False)
    point_uncertainties = calculate_uncertainty(point_logits, classes)
    num_uncertain = int(importance_sample_ratio * num_points)
    num_random = num_points - num_uncertain
    idx = torch.topk(point_uncertainties[:, 0, :], k=num_uncertain, dim=1)[1]
    idx = idx + num_sampled * torch.arange(num_boxes, dtype=torch.long)[:, None]
    point_coords = point_coords.view(-1, 2)[idx.view(-1), :].view(num_boxes, num_uncertain, 2)
    if num_random > 0:
        point_coords = cat([point_coords, torch.rand(num_boxes, num_random, 2, generator=generator)], dim=1)
    return point_coords


def point_rend_mask_losses(model, features, fg: List[Instances], settings: dict,
                           generator: torch.Generator) -> Dict[str, torch.Tensor]:
    """point_rend mask_head.py: PointRendMaskHead.forward in training: mask_rcnn_loss on the
    coarse prediction, then the point loss at TRAIN_NUM_POINTS points chosen by
    importance sampling on the coarse prediction."""
    head = model.roi_heads.mask_head
    boxes = [f.proposal_boxes for f in fg]
    if sum(len(b) for b in boxes) == 0:
        zero = sum(p.sum() for p in head.parameters()) * 0.0
        return {"loss_mask": zero, "loss_mask_point": zero}
    coarse = head.coarse_head(head._roi_pooler(features, boxes))
    # mask_rcnn_loss
    side = coarse.size(2)
    gt_classes = cat([f.gt_classes for f in fg])
    gt_masks = cat([crop_and_resize(f.gt_masks, f.proposal_boxes.tensor, side) for f in fg if len(f)])
    idx = torch.arange(coarse.shape[0])
    loss_mask = F.binary_cross_entropy_with_logits(coarse[idx, gt_classes], gt_masks.to(torch.float32),
                                                   reduction="mean")
    # _sample_train_points
    with torch.no_grad():
        point_coords = uncertain_point_coords_with_randomness(
            coarse, gt_classes, settings["train_num_points"], settings["oversample_ratio"],
            settings["importance_sample_ratio"], generator)
        cat_boxes = Boxes.cat(boxes).tensor
        wrt_image = point_coords.clone()
        wrt_image[:, :, 0] = wrt_image[:, :, 0] * (cat_boxes[:, None, 2] - cat_boxes[:, None, 0]) + cat_boxes[:, None, 0]
        wrt_image[:, :, 1] = wrt_image[:, :, 1] * (cat_boxes[:, None, 3] - cat_boxes[:, None, 1]) + cat_boxes[:, None, 1]
        # sample_point_labels: bilinear sample of the image-size ground-truth bit masks
        labels = []
        for f, coords in zip(fg, torch.split(wrt_image, [len(f) for f in fg])):
            if len(f) == 0:
                continue
            h, w = f.gt_masks.shape[-2:]
            scale = torch.tensor([w, h], dtype=torch.float)
            labels.append(point_sample(f.gt_masks.to(torch.float32).unsqueeze(1), coords / scale,
                                       align_corners=False).squeeze(1))
        point_labels = cat(labels)
    fine = head._point_pooler(features, boxes, point_coords)
    point_logits = head._get_point_logits(fine, point_coords, coarse)
    # roi_mask_point_loss
    point_logits = point_logits[idx, gt_classes]
    loss_point = F.binary_cross_entropy_with_logits(point_logits, point_labels, reduction="mean")
    return {"loss_mask": loss_mask, "loss_mask_point": loss_point}


def training_losses(model, batched_inputs: List[dict], settings: dict,
                    generator: torch.Generator) -> Dict[str, torch.Tensor]:
    """rcnn.py: GeneralizedRCNN.forward in training mode. Each input: ``image`` (3, H, W)
    float BGR 0..255, ``instances`` with gt_boxes (Boxes), gt_classes (int64, 0..K-1) and
    gt_masks (uint8 (n, H, W))."""
    images = model.preprocess_image(batched_inputs)
    gt = [x["instances"] for x in batched_inputs]
    features = model.backbone(images.tensor)
    proposals, losses = rpn_losses(model, images, features, gt, settings, generator)
    K = model.roi_heads.num_classes
    sampled = label_and_sample_proposals(proposals, gt, K, settings, generator)
    losses.update(box_losses(model, features, sampled))
    fg = select_foreground_proposals(sampled, K)
    losses.update(point_rend_mask_losses(model, features, fg, settings, generator))
    return losses


__all__ = ["training_losses", "init_like_detectron2", "Matcher", "subsample_labels", "get_deltas"]
