#!/usr/bin/env python3
"""Cross-check of seg3d-eval's Boundary IoU and Boundary AP against the reference definition.

Boundary IoU is that of Cheng et al. 2021 ("Boundary IoU: Improving Object-Centric Image
Segmentation Evaluation") as their boundary-iou-api computes it
(boundary_iou/utils/boundary_utils.py, `mask_to_boundary`): dilation = max(1, round(0.02 *
image diagonal)); the mask padded with 1 px of zeros (cv2.copyMakeBorder, BORDER_CONSTANT),
eroded `dilation` times with a 3x3 kernel of ones (cv2.erode), the padding cropped, boundary =
mask - eroded. `mask_to_boundary` below follows those steps with the real OpenCV calls (it is
written here, not copied from the boundary-iou-api, which is not installed).

Boundary AP is COCO AP where the IoU of a detection and a non-crowd ground truth is
min(mask IoU, boundary IoU), the two IoUs being pycocotools' maskUtils.iou of the masks and of
their boundaries (RLE), as the boundary-iou-api's COCOeval with iouType="boundary" computes it
(`computeBoundaryIoU`); the rest of their COCOeval (evaluateImg, accumulate, summarize) is
pycocotools' unchanged. So here pycocotools 2.0.11's own COCOeval runs with `computeIoU`
replaced by that minimum (class BoundaryCOCOeval). The expected numbers come from OpenCV and
pycocotools, not from seg3d.

Inputs: the predictions of tests/reference/eval_pycocotools.py (crates/seg3d-eval/tests/fixtures/
predictions.json) on its eight scenes. Writes boundary_expected.json there with
- "boundary": the twelve COCOeval stats and the per-class AP of Boundary AP;
- "matched": ground-truth objects matched one-to-one to detections of the same class with score
  >= 0.5, image by image, greedily by mask IoU (largest first, >= 0.5; equal IoUs to the
  higher-scored detection, then the earlier in the file, then to the earlier object: seg3d-eval's
  match_objects), the count matched and the mean mask IoU and boundary IoU over the matched
  objects;
- "gt_boundary_px" / "dt_boundary_px": boundary pixel counts of every ground-truth object
  (scene order, object order) and prediction (file order);
- "synthetic": boundary pixel counts of hand-made rectangles in images of several sizes (on the
  image border, the whole image, diagonals whose 0.02 is a half: Python rounds 2.5 to 2).

Usage (from the repository root; pycocotools 2.0.11 and opencv-python-headless 5.1.0.95 in
$SEG3D_REF_VENV: `$SEG3D_REF_VENV/bin/pip install pycocotools==2.0.11
opencv-python-headless==5.1.0.95`):
    cargo build --workspace --all-targets
    ./target/debug/seg3d synth --out /tmp/eval_scenes --seed 7 --count 8 --size 320x240 --distance 0.5 1.5
    $SEG3D_REF_VENV/bin/python tests/reference/boundary_iou_reference.py /tmp/eval_scenes \
        crates/seg3d-eval/tests/fixtures
"""
import contextlib
import copy
import io
import json
import os
import sys

import cv2
import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_pycocotools import CLASSES, STATS, load_ground_truth  # noqa: E402  (the same ground truth)

DILATION_RATIO = 0.02
SMALL_DILATION_RATIO = 0.005  # a 2 px band at 320x240 (seg3d eval --boundary-dilation-ratio)
MIN_SCORE = 0.5
MIN_MASK_IOU = 0.5

# Rectangles [x0, y0, x1, y1) in images (width, height): inside, on each border, the whole
# image, thinner than the boundary band, and images whose 0.02 diagonal is 0.5 or 2.5.
SYNTHETIC = [
    (20, 20, [5, 5, 15, 15]),
    (20, 20, [0, 0, 20, 20]),
    (20, 20, [0, 3, 7, 20]),
    (320, 240, [100, 50, 130, 80]),
    (320, 240, [0, 0, 40, 30]),
    (320, 240, [300, 200, 320, 240]),
    (320, 240, [0, 100, 320, 140]),
    (320, 240, [0, 0, 320, 240]),
    (320, 240, [150, 10, 166, 200]),
    (320, 240, [150, 10, 167, 200]),
    (100, 75, [10, 10, 40, 30]),
    (100, 75, [0, 0, 100, 10]),
    (24, 7, [2, 1, 20, 7]),
    (640, 480, [0, 200, 100, 480]),
]


def mask_to_boundary(mask, dilation_ratio=DILATION_RATIO):
    """The boundary-iou-api's mask_to_boundary, step for step (uint8 mask in, uint8 out)."""
    h, w = mask.shape
    img_diag = np.sqrt(h ** 2 + w ** 2)
    dilation = int(round(dilation_ratio * img_diag))
    if dilation < 1:
        dilation = 1
    padded = cv2.copyMakeBorder(mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    eroded = cv2.erode(padded, np.ones((3, 3), dtype=np.uint8), iterations=dilation)
    return mask - eroded[1:h + 1, 1:w + 1]


def rle(m):
    r = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    r["counts"] = r["counts"].decode("ascii")
    return r


class BoundaryCOCOeval(COCOeval):
    """pycocotools' COCOeval with the IoU of the boundary-iou-api's computeBoundaryIoU:
    min(mask IoU, boundary IoU) for non-crowd ground truth (every ground truth here)."""

    def computeIoU(self, imgId, catId):
        gt = self._gts[imgId, catId]
        dt = self._dts[imgId, catId]
        if len(gt) == 0 and len(dt) == 0:
            return []
        inds = np.argsort([-d["score"] for d in dt], kind="mergesort")
        dt = [dt[i] for i in inds][: self.params.maxDets[-1]]
        iscrowd = [int(o["iscrowd"]) for o in gt]
        mask_ious = np.array(mask_utils.iou([d["segmentation"] for d in dt], [g["segmentation"] for g in gt], iscrowd))
        boundary_ious = np.array(mask_utils.iou([d["boundary"] for d in dt], [g["boundary"] for g in gt], iscrowd))
        if len(gt) and len(dt):
            crowd = np.array(iscrowd) == 1
            ious = mask_ious.copy()
            ious[:, ~crowd] = np.minimum(mask_ious[:, ~crowd], boundary_ious[:, ~crowd])
            return ious
        return np.minimum(mask_ious, boundary_ious)


def boundary_figures(images, gt_anns, results, dets, dt_masks, gt_masks, dilation_ratio):
    """Boundary AP, per-class boundary AP and the matched figure with every boundary at
    ``dilation_ratio``."""
    gt_anns, dets = copy.deepcopy(gt_anns), copy.deepcopy(dets)  # loadRes adds fields to dets
    for g in gt_anns:
        g["boundary"] = rle(mask_to_boundary(gt_masks[g["id"]], dilation_ratio))
    for d, m in zip(dets, dt_masks):
        d["boundary"] = rle(mask_to_boundary(m, dilation_ratio))
    coco_gt = COCO()
    coco_gt.dataset = {"images": images, "annotations": gt_anns,
                       "categories": [{"id": i + 1, "name": n} for i, n in enumerate(CLASSES)]}
    with contextlib.redirect_stdout(io.StringIO()) as log:
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(dets)
        ev = BoundaryCOCOeval(coco_gt, coco_dt, "segm")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    print("boundary:\n" + "\n".join(l for l in log.getvalue().splitlines() if "Average" in l))
    per_cat = {}
    for k, cat_id in enumerate(ev.params.catIds):
        s = ev.eval["precision"][:, :, k, 0, 2]
        per_cat[CLASSES[cat_id - 1]] = float(np.mean(s[s > -1])) if (s > -1).any() else -1.0

    # The matched figure, by seg3d's matching rule (seg3d_eval::match_objects), image by image:
    # the detections with score >= MIN_SCORE ranked by descending score (file order among equals),
    # the pairs of the same class with mask IoU >= MIN_MASK_IOU taken largest IoU first (then the
    # higher-ranked detection, then the earlier object), each detection and object at most once.
    match = {}  # ground-truth id -> (index in results, mask IoU)
    for image in images:
        objs = [g for g in gt_anns if g["image_id"] == image["id"]]
        cands = [i for i, r in enumerate(results) if r["image_id"] == image["id"] and r["score"] >= MIN_SCORE]
        rank = [cands[j] for j in np.argsort([-results[i]["score"] for i in cands], kind="mergesort")]
        pairs = []
        for r, i in enumerate(rank):
            for k, g in enumerate(objs):
                if results[i]["category_id"] == g["category_id"]:
                    v = float(mask_utils.iou([dets[i]["segmentation"]], [g["segmentation"]], [0])[0][0])
                    if v >= MIN_MASK_IOU:
                        pairs.append((-v, r, k))
        used = set()
        for neg_v, r, k in sorted(pairs):
            if objs[k]["id"] not in match and r not in used:
                match[objs[k]["id"]] = (rank[r], -neg_v)
                used.add(r)
    # Means over the objects in ground-truth order.
    matched_mask, matched_boundary = [], []
    for g in gt_anns:
        if g["id"] in match:
            i, v = match[g["id"]]
            matched_mask.append(v)
            matched_boundary.append(float(mask_utils.iou([dets[i]["boundary"]], [g["boundary"]], [0])[0][0]))
    print(f"matched {len(matched_mask)} of {len(gt_anns)}: mean mask IoU {np.mean(matched_mask):.4f}, "
          f"mean boundary IoU {np.mean(matched_boundary):.4f}")

    return ({"stats": [float(x) for x in ev.stats], "per_category_ap": per_cat},
            {"min_score": MIN_SCORE, "min_mask_iou": MIN_MASK_IOU, "objects": len(gt_anns),
             "matched_objects": len(matched_mask),
             "mean_mask_iou_of_matched": float(np.mean(matched_mask)),
             "mean_boundary_iou_of_matched": float(np.mean(matched_boundary))})


def main(scenes_dir, fixtures_dir):
    results = json.load(open(os.path.join(fixtures_dir, "predictions.json")))
    images, gt_anns, gt_masks = [], [], {}
    for image, objects in load_ground_truth(scenes_dir):
        images.append(image)
        for ann, m in objects:
            gt_anns.append(ann)
            gt_masks[ann["id"]] = m.astype(np.uint8)
    # Sort images by id as seg3d-eval does (the scene folders are named by index anyway).
    images.sort(key=lambda i: i["id"])

    dets, dt_masks = [], []
    for r in results:
        h, w = r["segmentation"]["size"]
        seg = mask_utils.frPyObjects(r["segmentation"], h, w)
        m = mask_utils.decode(seg)
        seg["counts"] = seg["counts"].decode("ascii")
        dt_masks.append(m)
        # No "bbox": loadRes then takes the area from the mask, as for segm (detectron2 drops it too).
        dets.append({"image_id": r["image_id"], "category_id": r["category_id"], "score": r["score"],
                     "segmentation": seg})

    boundary, matched = boundary_figures(images, gt_anns, results, dets, dt_masks, gt_masks, DILATION_RATIO)
    boundary_small, matched_small = boundary_figures(images, gt_anns, results, dets, dt_masks, gt_masks,
                                                     SMALL_DILATION_RATIO)

    synthetic = []
    for w, h, (x0, y0, x1, y1) in SYNTHETIC:
        m = np.zeros((h, w), np.uint8)
        m[y0:y1, x0:x1] = 1
        synthetic.append({"size": [w, h], "rect": [x0, y0, x1, y1], "boundary_px": int(mask_to_boundary(m).sum())})

    expected = {
        "reference": "cv2 " + cv2.__version__ + " (mask_to_boundary), pycocotools 2.0.11 COCOeval with "
                     "min(mask IoU, boundary IoU) as the boundary-iou-api's computeBoundaryIoU",
        "scenes": "seg3d synth --seed 7 --count 8 --size 320x240 --distance 0.5 1.5",
        "dilation_ratio": DILATION_RATIO,
        "images": len(images), "ground_truth": len(gt_anns), "predictions": len(results),
        "stat_names": STATS,
        "boundary": boundary,
        "matched": matched,
        # seg3d eval --boundary-dilation-ratio 0.005 (2 px at 320x240)
        "small_ratio": {"dilation_ratio": SMALL_DILATION_RATIO, "boundary": boundary_small, "matched": matched_small},
        "gt_boundary_px": [int(mask_to_boundary(gt_masks[g["id"]]).sum()) for g in gt_anns],
        "dt_boundary_px": [int(mask_to_boundary(m).sum()) for m in dt_masks],
        "synthetic": synthetic,
    }
    with open(os.path.join(fixtures_dir, "boundary_expected.json"), "w") as f:
        json.dump(expected, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
