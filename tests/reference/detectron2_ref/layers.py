"""detectron2/layers: Conv2d wrapper, FrozenBatchNorm2d, ShapeSpec, ROIAlign, batched_nms."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import torch
from torch import nn
from torch.nn import functional as F
from torchvision.ops import boxes as box_ops
from torchvision.ops import roi_align


@dataclass
class ShapeSpec:
    """detectron2/layers/shape_spec.py"""

    channels: Optional[int] = None
    height: Optional[int] = None
    width: Optional[int] = None
    stride: Optional[int] = None


def cat(tensors: List[torch.Tensor], dim: int = 0) -> torch.Tensor:
    """detectron2/layers/wrappers.py: cat (no copy for a single tensor)."""
    if len(tensors) == 1:
        return tensors[0]
    return torch.cat(tensors, dim)


class FrozenBatchNorm2d(nn.Module):
    """detectron2/layers/batch_norm.py: FrozenBatchNorm2d.

    Buffers ``weight``, ``bias``, ``running_mean``, ``running_var`` (all four are in the
    state_dict); ``num_batches_tracked`` is registered as None and therefore not saved.
    Inference (no grad) is ``F.batch_norm(x, running_mean, running_var, weight, bias,
    training=False, eps=eps)``.
    """

    _version = 3

    def __init__(self, num_features: int, eps: float = 1e-5):
        super().__init__()
        self.num_features = num_features
        self.eps = eps
        self.register_buffer("weight", torch.ones(num_features))
        self.register_buffer("bias", torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features) - eps)
        self.register_buffer("num_batches_tracked", None)

    def forward(self, x):
        return F.batch_norm(
            x, self.running_mean, self.running_var, self.weight, self.bias, training=False, eps=self.eps
        )

    def __repr__(self):
        return f"FrozenBatchNorm2d(num_features={self.num_features}, eps={self.eps})"


def get_norm(norm: str, out_channels: int):
    """detectron2/layers/batch_norm.py: get_norm (only the cases the two configs use)."""
    if norm == "" or norm is None:
        return None
    if norm == "FrozenBN":
        return FrozenBatchNorm2d(out_channels)
    if norm == "BN":
        return nn.BatchNorm2d(out_channels)  # training (training/train_pointrend.py)
    raise NotImplementedError(norm)


class Conv2d(nn.Conv2d):
    """detectron2/layers/wrappers.py: Conv2d = nn.Conv2d + optional ``norm`` module and
    ``activation`` callable, applied as conv -> norm -> activation. The norm is a submodule
    called ``norm``, hence state_dict names like ``conv1.norm.running_mean``."""

    def __init__(self, *args, **kwargs):
        norm = kwargs.pop("norm", None)
        activation = kwargs.pop("activation", None)
        super().__init__(*args, **kwargs)
        self.norm = norm
        self.activation = activation

    def forward(self, x):
        x = F.conv2d(x, self.weight, self.bias, self.stride, self.padding, self.dilation, self.groups)
        if self.norm is not None:
            x = self.norm(x)
        if self.activation is not None:
            x = self.activation(x)
        return x


ConvTranspose2d = nn.ConvTranspose2d
interpolate = F.interpolate


class ROIAlign(nn.Module):
    """detectron2/layers/roi_align.py: ROIAlign -> torchvision.ops.roi_align(input, rois,
    output_size, spatial_scale, sampling_ratio, aligned)."""

    def __init__(self, output_size, spatial_scale, sampling_ratio, aligned=True):
        super().__init__()
        self.output_size = output_size
        self.spatial_scale = spatial_scale
        self.sampling_ratio = sampling_ratio
        self.aligned = aligned

    def forward(self, input, rois):
        assert rois.dim() == 2 and rois.size(1) == 5
        return roi_align(
            input, rois.to(dtype=input.dtype), self.output_size, self.spatial_scale, self.sampling_ratio, self.aligned
        )


def batched_nms(boxes, scores, idxs, iou_threshold):
    """detectron2/layers/nms.py: batched_nms = torchvision batched_nms on boxes.float()."""
    assert boxes.shape[-1] == 4
    return box_ops.batched_nms(boxes.float(), scores, idxs, iou_threshold)


def nonzero_tuple(x):
    return x.nonzero(as_tuple=True)
