#!/usr/bin/env python3
"""Reference outputs for crates/seg3d-lift, made with Open3D 0.20 and numpy.

CI never runs this; it commits what the Rust tests compare against:

  tests/fixtures/lift_reference/<frame>.json
      Open3D's full-frame cloud of each frame in data/rgbd/
      (PointCloud.create_from_rgbd_image, depth_trunc 1000, colours kept):
      point count, sums, and ~3000 sampled points with their pixel (u, v).
  tests/fixtures/lift_io/open3d_read.json
      What Open3D reads back from the PLY/PCD files that the Rust writers
      produced (tests/fixtures/lift_io/cloud.*, made by
      `SEG3D_LIFT_WRITE_FIXTURES=1 cargo test --workspace --test writers`).
  tests/fixtures/lift_depth/*
      Small float depth files written by numpy and Pillow for the readers.

Setup ($SEG3D_LIFT_REF_VENV: a venv of your choice, outside the repo):
  python3 -m venv $SEG3D_LIFT_REF_VENV
  $SEG3D_LIFT_REF_VENV/bin/pip install "open3d==0.20.*" numpy pillow
Run from the repository root:
  $SEG3D_LIFT_REF_VENV/bin/python tests/reference/lift_open3d_reference.py
"""

import json
import os
import sys
from pathlib import Path

import numpy as np
import open3d as o3d

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("SEG3D_SAMPLE_DATA", ROOT / "data" / "rgbd"))
FIX = ROOT / "tests" / "fixtures"

FRAMES = {
    "tum_desk": "color.png",
    "redwood_livingroom": "color.jpg",
}
N_SAMPLES = 3000


def full_frame(name: str, color_file: str) -> dict:
    folder = DATA / name
    cam = json.loads((folder / "camera.json").read_text())
    color = o3d.io.read_image(str(folder / color_file))
    depth = o3d.io.read_image(str(folder / "depth.png"))
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        color,
        depth,
        depth_scale=cam["depth_scale"],
        depth_trunc=1000.0,
        convert_rgb_to_intensity=False,
    )
    intr = o3d.camera.PinholeCameraIntrinsic(
        cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    )
    pcd = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intr)
    pts = np.asarray(pcd.points)
    cols = np.rint(np.asarray(pcd.colors) * 255.0).astype(np.int64)

    # Open3D walks the image row-major and skips depth <= 0, so point i is
    # the i-th valid pixel. Check that against numpy before relying on it.
    zimg = np.asarray(rgbd.depth)
    valid = np.flatnonzero(zimg.reshape(-1) > 0)
    assert len(valid) == len(pts), (len(valid), len(pts))
    v, u = np.divmod(valid, cam["width"])
    z = zimg.reshape(-1)[valid].astype(np.float64)
    x = (u - cam["cx"]) * z / cam["fx"]
    y = (v - cam["cy"]) * z / cam["fy"]
    assert np.array_equal(pts, np.stack([x, y, z], axis=1)), "pixel order assumption"
    rgb = np.asarray(rgbd.color).reshape(-1, 3)[valid].astype(np.int64)
    assert np.array_equal(cols, rgb)

    rng = np.random.default_rng(20240607)
    idx = np.sort(rng.choice(len(pts), size=N_SAMPLES, replace=False))
    samples = [
        [int(u[i]), int(v[i]), float(pts[i, 0]), float(pts[i, 1]), float(pts[i, 2])]
        + [int(c) for c in cols[i]]
        for i in idx
    ]
    return {
        "frame": name,
        "color_file": color_file,
        "open3d_version": o3d.__version__,
        "camera": cam,
        "count": int(len(pts)),
        "sum_xyz": [float(s) for s in pts.sum(axis=0)],
        "sum_abs_xyz": [float(s) for s in np.abs(pts).sum(axis=0)],
        "sum_rgb": [int(s) for s in cols.sum(axis=0)],
        "first_pixel": [int(u[0]), int(v[0])],
        "last_pixel": [int(u[-1]), int(v[-1])],
        "samples_columns": ["u", "v", "x", "y", "z", "r", "g", "b"],
        "samples": samples,
    }


def writer_readback() -> dict:
    io = FIX / "lift_io"
    out = {}
    for name in ["cloud_binary.ply", "cloud_ascii.ply", "cloud_binary.pcd", "cloud_ascii.pcd"]:
        path = io / name
        if not path.exists():
            sys.exit(f"{path} missing: run SEG3D_LIFT_WRITE_FIXTURES=1 cargo test --workspace --test writers first")
        pcd = o3d.io.read_point_cloud(str(path))
        pts = np.asarray(pcd.points)
        assert len(pts) > 0, f"Open3D read no points from {name}"
        out[name] = {
            "points": [[float(c) for c in p] for p in pts],
            "colors": [[int(c) for c in np.rint(col * 255.0)] for col in np.asarray(pcd.colors)],
        }
    return out


def depth_files() -> None:
    from PIL import Image

    d = FIX / "lift_depth"
    d.mkdir(parents=True, exist_ok=True)
    # 5 wide, 4 high, metres, with the invalid values a real file has.
    a = np.array(
        [
            [0.5, 1.25, 2.0, 0.0, 3.75],
            [np.nan, 0.001, 10.5, 4.0, 1.0 / 3.0],
            [1.5, 1.5, np.inf, 2.5, 0.75],
            [7.0, 0.25, 6.5, 8.125, 1e-3],
        ],
        dtype=np.float32,
    )
    np.save(d / "small_f4.npy", a)
    np.save(d / "small_f8.npy", a.astype(np.float64))
    np.save(d / "small_hw1_f4.npy", a[:, :, None])
    np.save(d / "small_fortran_f4.npy", np.asfortranarray(a))
    np.save(d / "small_u16.npy", (np.nan_to_num(a, posinf=0) * 1000).astype(np.uint16))
    Image.fromarray(a, mode="F").save(d / "small_f32.tiff")
    # What the readers must return, as the f32 bit patterns (NaN-safe).
    (d / "small_expected.json").write_text(
        json.dumps({"width": 5, "height": 4, "bits": [int(b) for b in a.view(np.uint32).reshape(-1)]}, indent=1)
        + "\n"
    )


def main() -> None:
    (FIX / "lift_reference").mkdir(parents=True, exist_ok=True)
    for name, color in FRAMES.items():
        ref = full_frame(name, color)
        (FIX / "lift_reference" / f"{name}.json").write_text(json.dumps(ref) + "\n")
        print(f"{name}: {ref['count']} points")
    depth_files()
    if (FIX / "lift_io").exists():
        (FIX / "lift_io" / "open3d_read.json").write_text(json.dumps(writer_readback()) + "\n")
        print("lift_io/open3d_read.json written")


if __name__ == "__main__":
    main()
