#!/usr/bin/env python3
"""pycocotools' compressed RLE of seeded masks, for crates/seg3d-core/tests/rle.rs.

Writes crates/seg3d-core/tests/fixtures/rle_pycocotools.json: for each mask its size, the mask
itself as runs over its ROW-major pixels (alternating outside/inside, starting with outside:
an encoding independent of COCO's column-major one, made here with NumPy), and what
pycocotools 2.0.11 gives for it: `mask.encode` (the compressed `counts` string), `mask.area`
and `mask.toBbox`. The script checks that `mask.decode` of the string gives the mask back.
The Rust test encodes each mask and must produce exactly pycocotools' string, and decodes
pycocotools' string to exactly the mask. The expected strings come from pycocotools, not
from seg3d.

Masks: empty and full, zero-sized, single pixels (corners, middle), image edges, a border
frame, a checkerboard (a run per pixel), seeded noise, seeded blobs (unions of ellipses) on
odd sizes, and a 700x900 mask with runs past 2^16 (5-character numbers).

Usage, from the repository root (pycocotools in the reference venv):
    $SEG3D_REF_VENV/bin/python tests/reference/rle_pycocotools.py
It rewrites the fixture byte for byte (seeded, sorted keys).
"""
import json
import os
from importlib.metadata import version

import numpy as np
from pycocotools import mask as mask_utils

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "crates", "seg3d-core", "tests", "fixtures", "rle_pycocotools.json")


def row_major_runs(m):
    flat = m.reshape(-1).astype(np.uint8)
    if flat.size == 0:
        return [0]
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat[0] == 1:
        runs = [0] + runs
    return [int(r) for r in runs]


def blobs(rng, h, w, n):
    yy, xx = np.mgrid[0:h, 0:w]
    m = np.zeros((h, w), bool)
    for _ in range(n):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        ry, rx = rng.uniform(1, h / 3), rng.uniform(1, w / 3)
        m |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0
    return m


def cases():
    rng = np.random.default_rng(20260117)
    out = []

    def add(name, m):
        out.append((name, np.asarray(m, dtype=bool)))

    add("empty_4x5", np.zeros((4, 5)))
    add("full_4x5", np.ones((4, 5)))
    add("empty_1x1", np.zeros((1, 1)))
    add("full_1x1", np.ones((1, 1)))
    add("zero_height_0x5", np.zeros((0, 5)))
    add("zero_width_3x0", np.zeros((3, 0)))
    for name, (y, x) in {"top_left": (0, 0), "top_right": (0, 8), "bottom_left": (6, 0),
                         "bottom_right": (6, 8), "middle": (3, 4)}.items():
        m = np.zeros((7, 9))
        m[y, x] = 1
        add(f"pixel_{name}_7x9", m)
    for name, sl in {"top_row": np.s_[0, :], "bottom_row": np.s_[-1, :], "left_column": np.s_[:, 0],
                     "right_column": np.s_[:, -1]}.items():
        m = np.zeros((11, 13))
        m[sl] = 1
        add(f"edge_{name}_11x13", m)
    frame = np.ones((10, 12))
    frame[1:-1, 1:-1] = 0
    add("border_frame_10x12", frame)
    add("row_1x31", rng.random((1, 31)) < 0.5)
    add("column_29x1", rng.random((29, 1)) < 0.5)
    add("checkerboard_7x9", (np.add.outer(np.arange(7), np.arange(9)) % 2) == 1)
    add("noise_13x17", rng.random((13, 17)) < 0.5)
    add("sparse_noise_61x47", rng.random((61, 47)) < 0.03)
    for h, w, n in [(37, 53, 2), (101, 67, 4), (240, 320, 5), (333, 211, 3)]:
        add(f"blobs_{h}x{w}", blobs(rng, h, w, n))
    big = np.zeros((700, 900), bool)
    big[50:650, 100:800] = True  # 700 columns of 600: runs of 100 and 600, deltas of 0
    big[:, 0:150] = True  # 150 full columns: one inside run of 105,000 + 50
    big |= blobs(rng, 700, 900, 2)
    add("large_700x900", big)
    return out


def main():
    entries = []
    for name, m in cases():
        h, w = m.shape
        rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
        counts = rle["counts"].decode("ascii")
        assert list(rle["size"]) == [h, w]
        if h * w > 0:
            back = mask_utils.decode(rle)
            assert np.array_equal(back.astype(bool), m), name
        bbox = [float(v) for v in mask_utils.toBbox(rle)]
        entries.append({
            "name": name,
            "size": [int(h), int(w)],
            "row_major_runs": row_major_runs(m),
            "pycocotools_counts": counts,
            "pycocotools_area": int(mask_utils.area(rle)),
            "pycocotools_bbox": bbox,
        })
        print(f"{name:<26} {h:>4}x{w:<4} area {int(m.sum()):>7}  counts {len(counts):>5} chars")
    with open(OUT, "w") as f:
        json.dump({"pycocotools": version("pycocotools"), "masks": entries}, f, sort_keys=True, separators=(",", ":"))
        f.write("\n")
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes)")


if __name__ == "__main__":
    main()
