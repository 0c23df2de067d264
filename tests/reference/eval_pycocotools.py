#!/usr/bin/env python3
"""Cross-check of seg3d-eval's COCO metrics against pycocotools.

Makes a fixture of predictions on `seg3d synth` scenes and the figures pycocotools' COCOeval
gives for them (mask AP and box AP); crates/seg3d-eval/tests/pycocotools.rs asserts that
seg3d-eval's figures match these to 1e-3. The expected numbers come from pycocotools, not from
seg3d.

The predictions are the scenes' true masks perturbed with a seeded NumPy generator: shifted
by up to 3 px, grown or shrunk by up to 2 px, some objects missed, some given the wrong class,
some detected twice, and a few false positives per scene; scores are rounded to 0.05 so that
ties across images occur (COCOeval breaks them by image order). Boxes are the predicted masks'
tight boxes jittered by up to 1.5 px.

Usage (from the repository root, pycocotools 2.0.11 in $SEG3D_REF_VENV):
    cargo build --workspace --all-targets
    ./target/debug/seg3d synth --out /tmp/eval_scenes --seed 7 --count 8 --size 320x240 --distance 0.5 1.5
    $SEG3D_REF_VENV/bin/python tests/reference/eval_pycocotools.py /tmp/eval_scenes \
        crates/seg3d-eval/tests/fixtures
Writes predictions.json (COCO results, uncompressed RLE) and pycocotools_expected.json there.
"""
import contextlib
import io
import json
import os
import sys

import numpy as np
import pycocotools
from PIL import Image
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

CLASSES = ["box", "book", "cup", "bottle", "ball"]  # category id = position + 1
STATS = ["AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10", "AR100", "ARs", "ARm", "ARl"]


def shift(m, dx, dy):
    out = np.zeros_like(m)
    h, w = m.shape
    ys, xs = np.nonzero(m)
    ys, xs = ys + dy, xs + dx
    keep = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    out[ys[keep], xs[keep]] = True
    return out


def grow(m, r):
    """Dilates (r > 0) or erodes (r < 0) |r| times with a 3x3 square (outside the image is out)."""
    for _ in range(abs(r)):
        acc = m.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                s = shift(m, dx, dy)
                acc = acc | s if r > 0 else acc & s
        m = acc
    return m


def uncompressed_rle(m):
    """COCO uncompressed RLE: runs over column-major pixels, starting with zeros."""
    flat = m.flatten(order="F").astype(np.uint8)
    counts, value, run = [], 0, 0
    for v in flat:
        if v == value:
            run += 1
        else:
            counts.append(run)
            value, run = v, 1
    counts.append(run)
    return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": [int(c) for c in counts]}


def tight_box(m):
    ys, xs = np.nonzero(m)
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1 - xs.min()), float(ys.max() + 1 - ys.min())]


def load_ground_truth(scenes_dir):
    """Every `seg3d synth` scene of the folder, in name order, as (COCO image entry,
    [(COCO annotation, boolean mask)]); annotation ids count from 1 over the folder."""
    scenes = []
    ann_id = 1
    for name in sorted(os.listdir(scenes_dir)):
        path = os.path.join(scenes_dir, name, "ground_truth.json")
        if not os.path.isfile(path):
            continue
        gt = json.load(open(path))
        labels = np.array(Image.open(os.path.join(scenes_dir, name, gt["files"]["labels"])))
        h, w = labels.shape
        image = {"id": gt["index"], "width": w, "height": h, "file_name": name}
        objects = []
        for o in gt["objects"]:
            m = labels == o["id"]
            assert int(m.sum()) == o["visible_px"]
            x0, y0, x1, y1 = o["bbox_px"]
            rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
            rle["counts"] = rle["counts"].decode("ascii")
            objects.append(({"id": ann_id, "image_id": gt["index"], "category_id": CLASSES.index(o["class"]) + 1,
                             "segmentation": rle, "area": float(o["visible_px"]),
                             "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)], "iscrowd": 0}, m))
            ann_id += 1
        scenes.append((image, objects))
    return scenes


def coco_ground_truth(images, annotations):
    """A COCO ground truth of these image entries and annotations, with the scenes' classes."""
    coco_gt = COCO()
    coco_gt.dataset = {"images": images, "annotations": annotations,
                       "categories": [{"id": i + 1, "name": n} for i, n in enumerate(CLASSES)]}
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt.createIndex()
    return coco_gt


def coco_eval(coco_gt, dets, iou_type):
    """COCOeval of `dets` (a results list, or a results file's path: what COCO.loadRes takes)
    against `coco_gt`; prints the AP lines and returns the twelve stats and each category's
    AP@[.5:.95]."""
    with contextlib.redirect_stdout(io.StringIO()) as log:
        coco_dt = coco_gt.loadRes(dets)
        ev = COCOeval(coco_gt, coco_dt, iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    print(f"{iou_type}:\n" + "\n".join(l for l in log.getvalue().splitlines() if "Average" in l))
    per_cat = {}
    for k, cat_id in enumerate(ev.params.catIds):
        s = ev.eval["precision"][:, :, k, 0, 2]
        per_cat[CLASSES[cat_id - 1]] = float(np.mean(s[s > -1])) if (s > -1).any() else -1.0
    return {"stats": [float(x) for x in ev.stats], "per_category_ap": per_cat}


def main(scenes_dir, out_dir):
    rng = np.random.default_rng(20261213)
    images, gt_anns, preds = [], [], []
    for image, objects in load_ground_truth(scenes_dir):
        images.append(image)
        image_id, h, w = image["id"], image["height"], image["width"]
        for ann, m in objects:
            gt_anns.append(ann)
            cat = ann["category_id"]
            if rng.random() < 0.15:
                continue  # missed
            copies = 2 if rng.random() < 0.2 else 1
            for c in range(copies):
                p = shift(m, int(rng.integers(-3, 4)), int(rng.integers(-3, 4)))
                p = grow(p, int(rng.integers(-2, 3)))
                if p.sum() == 0:
                    continue
                pc = cat if rng.random() > 0.1 else int(rng.integers(1, 6))
                score = round(float(rng.uniform(0.3, 1.0)) / 0.05) * 0.05 * (0.7 if c else 1.0)
                preds.append((image_id, pc, round(score, 4), p))
        for _ in range(int(rng.integers(1, 4))):
            # A false positive: a random rectangle.
            bw, bh = int(rng.integers(5, w // 3)), int(rng.integers(5, h // 3))
            x, y = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
            p = np.zeros((h, w), bool)
            p[y:y + bh, x:x + bw] = True
            preds.append((image_id, int(rng.integers(1, 6)), round(round(float(rng.uniform(0.05, 0.8)) / 0.05) * 0.05, 4), p))

    results = []
    for image_id, cat, score, p in preds:
        box = tight_box(p)
        jitter = rng.uniform(-1.5, 1.5, 4)
        box = [round(box[0] + jitter[0], 3), round(box[1] + jitter[1], 3),
               round(max(1.0, box[2] + jitter[2]), 3), round(max(1.0, box[3] + jitter[3]), 3)]
        results.append({"image_id": image_id, "category_id": cat, "score": score, "bbox": box,
                        "segmentation": uncompressed_rle(p)})

    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "predictions.json"), "w") as f:
        json.dump(results, f, separators=(",", ":"))
        f.write("\n")

    coco_gt = coco_ground_truth(images, gt_anns)
    expected = {"pycocotools": pycocotools.__version__ if hasattr(pycocotools, "__version__") else "2.0.11",
                "scenes": "seg3d synth --seed 7 --count 8 --size 320x240 --distance 0.5 1.5",
                "images": len(images), "ground_truth": len(gt_anns), "predictions": len(results),
                "stat_names": STATS}
    for iou_type in ["segm", "bbox"]:
        dets = []
        for r in results:
            d = {"image_id": r["image_id"], "category_id": r["category_id"], "score": r["score"]}
            if iou_type == "segm":
                h, w = r["segmentation"]["size"]
                rle = mask_utils.frPyObjects(r["segmentation"], h, w)
                rle["counts"] = rle["counts"].decode("ascii")
                d["segmentation"] = rle
            else:
                d["bbox"] = r["bbox"]
            dets.append(d)
        expected[iou_type] = coco_eval(coco_gt, dets, iou_type)
    with open(os.path.join(out_dir, "pycocotools_expected.json"), "w") as f:
        json.dump(expected, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
