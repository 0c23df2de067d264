"""What both fixture references (d2_reference.py, torchvision_reference.py) use unchanged:
determinism, the smooth initial kernels, the class-bias calibration of the box predictor, and
the conditioning check (perturbed proposals must give the same detections; COND_* bounds).
Each reference keeps its own COND_MAX_MASK_PROB_DIFF (what its mask check compares differs)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

# A port that matches every stage on the reference's own stage inputs still computes its own
# RPN proposals, which differ from the reference's by float rounding (~1e-3 px). The check
# perturbs the final RPN proposals by that much and reruns the box head, the box inference
# and the mask head and the postprocessing: a well-conditioned fixture model gives the same
# detections (COND_* bounds).
COND_NOISE = 1e-3  # px, uniform in [-COND_NOISE, COND_NOISE] on every proposal coordinate
COND_DRAWS = 3  # independent seeded draws per (model, input)
COND_SEED = 31337
COND_MIN_IOU = 0.9999
COND_MAX_SCORE_DIFF = 2e-5
COND_MAX_COORD_DIFF = 0.01  # px, resized and original coordinates


def set_determinism() -> None:
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)


def smooth_kernel(k: int) -> torch.Tensor:
    """k x k binomial low-pass kernel with unit L2 norm."""
    b = torch.tensor([math.comb(k - 1, i) for i in range(k)], dtype=torch.float32)
    kk = b[:, None] * b[None, :]
    return kk / kk.norm()


def _generalized_top(S: torch.Tensor, G: torch.Tensor, k: int):
    """Top-k solutions of S v = lam G v (G regularised), v normalised to v^T G v = 1."""
    d = S.shape[0]
    G = G + 1e-6 * torch.eye(d, dtype=G.dtype) * G.trace() / d
    L = torch.linalg.cholesky(G)
    Li = torch.linalg.solve_triangular(L, torch.eye(d, dtype=G.dtype), upper=False)
    lam, U = torch.linalg.eigh(Li @ S @ Li.T)
    lam, U = lam.flip(0)[:k], U.flip(1)[:, :k]
    return lam, Li.T @ U


def class_bias_shifts(zs: list, shift: torch.Tensor, fg: list, thr: float, t: int) -> torch.Tensor:
    """Foreground bias shifts so that each class has at least about ``t`` (proposal, class)
    pairs with score > the threshold (logit ``thr``) on every calibration image.

    Score of class c = sigmoid(z_c + s_c - logsumexp_{j != c}(z_j + s_j)) =: sigmoid(m + s_c).
    Per image the shift that puts the threshold midway between the t-th and the next margin
    m; the largest of them over the images; then the threshold is moved to the middle of the
    widest gap between consecutive margins (pooled over the images) within 3 ranks of there,
    so that no score is close to the threshold. A few rounds: the classes are coupled through
    the logsumexp. ``shift`` holds the background shift on entry."""
    shift = shift.clone()
    for _ in range(6):
        for c in fg:
            ms = []
            for z in zs:
                y = z + shift
                other = torch.logsumexp(torch.cat([y[:, :c], y[:, c + 1:]], 1), 1)
                ms.append((z[:, c] - other).sort(descending=True).values)
            target = max(thr - 0.5 * float(m[t - 1] + m[t]) for m in ms)
            pooled = torch.cat(ms).sort(descending=True).values
            j0 = int((pooled > thr - target).sum())
            best = None
            for j in range(max(1, j0 - 3), min(len(pooled) - 1, j0 + 3) + 1):
                gap = float(pooled[j - 1] - pooled[j])
                if best is None or gap > best[0]:
                    best = (gap, j)
            j = best[1]
            shift[c] = thr - 0.5 * float(pooled[j - 1] + pooled[j])
    return shift


def _project_out_image_mean(layer: nn.Linear, feats: list) -> None:
    """Remove from every row of ``layer`` its component along the difference of the mean
    input features of the calibration images, so that no class logit shifts with the image
    (balanced labels on both images)."""
    d = feats[1].mean(0) - feats[0].mean(0)
    d = d / d.norm()
    with torch.no_grad():
        w = layer.weight.double()
        layer.weight.copy_((w - (w @ d)[:, None] * d[None, :]).float())


def perturb_boxes(boxes: torch.Tensor, image_size, draw: int) -> torch.Tensor:
    """Seeded uniform noise of +-COND_NOISE px on every coordinate that the RPN did not clip
    (a coordinate clipped to exactly 0 / w / h is exact in any port and stays), then clipped
    to the image again; boxes keep x2 >= x1 + 1e-6, y2 >= y1 + 1e-6."""
    g = torch.Generator().manual_seed(COND_SEED + draw)
    noise = (torch.rand(boxes.shape, generator=g, dtype=torch.float64) * 2 - 1) * COND_NOISE
    h, w = image_size
    bound = torch.tensor([w, h, w, h], dtype=boxes.dtype)
    clipped = (boxes == 0) | (boxes == bound)
    b = boxes.double() + torch.where(clipped, torch.zeros_like(noise), noise)
    b[:, 0::2] = b[:, 0::2].clamp(0, w)
    b[:, 1::2] = b[:, 1::2].clamp(0, h)
    b[:, 2] = torch.maximum(b[:, 2], b[:, 0] + 1e-6)
    b[:, 3] = torch.maximum(b[:, 3], b[:, 1] + 1e-6)
    return b.float()


def thin_fraction(boxes: torch.Tensor) -> float:
    """Fraction of boxes thinner than 1 px in either side."""
    if boxes.numel() == 0:
        return 0.0
    side = torch.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    return float((side < 1.0).double().mean())


def _box_iou_pairs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = a.double(), b.double()
    lt = torch.maximum(a[:, :2], b[:, :2])
    rb = torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp_min(0).prod(1)
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def assert_conditioned(tag: str, w: dict, max_mask_prob_diff: float) -> None:
    ok = (w["same_count"] and w["unmatched"] == 0 and w["iou"] >= COND_MIN_IOU and w["score"] <= COND_MAX_SCORE_DIFF
          and w["coord"] <= COND_MAX_COORD_DIFF and w["coord_orig"] <= COND_MAX_COORD_DIFF
          and w["mask_prob"] <= max_mask_prob_diff)
    assert ok, f"{tag}: conditioning check failed: {w}"
