#!/usr/bin/env python3
"""World-frame clouds of the TUM desk frame made by Open3D 0.20, for crates/seg3d-io/tests/poses.rs.

CI never runs this; it commits what the Rust test compares against, in
crates/seg3d-io/tests/fixtures/poses_open3d/:

  trajectory.log   three camera-to-world poses written by Open3D's own
                   `io.write_pinhole_camera_trajectory` (its LOG format, 8 decimals).
  groundtruth.txt  the same three poses as a TUM RGB-D trajectory (`timestamp tx ty tz qx qy
                   qz qw`, full precision), with `#` comments and decoy poses 0.05 s on either
                   side of each matched one.
  world.json       per pose, Open3D's cloud of the whole frame (PointCloud.create_from_rgbd_image,
                   depth_trunc 1000, as lift_open3d_reference.py) made two ways:
                   "log": with extrinsic = the trajectory.log pose as Open3D reads it back
                          (`io.read_pinhole_camera_trajectory` stores inverse(pose) as extrinsic);
                   "tum": with extrinsic = inverse(pose) where pose's rotation is Open3D's
                          `geometry.get_rotation_matrix_from_quaternion` of the TUM quaternion;
                   each as the point count, the sum of the points, and the points at 400 sampled
                   pixels (the same pixels for every pose; their camera-frame points are stored
                   too). Also the frame timestamps the TUM poses are matched to, and one
                   timestamp with no pose within 0.02 s.

The poses are rotations of 0.7, 2.4 and 3.1 rad about skewed axes with translations of up
to 3 m, so the world points lie metres from the camera-frame ones. The expected points come from Open3D,
not from seg3d.

Setup: Open3D 0.20 in the reference venv (`$SEG3D_REF_VENV/bin/pip install open3d-cpu==0.20.0`,
the CPU build of the same library; it has a cp311 manylinux wheel).
Run from the repository root:
  $SEG3D_REF_VENV/bin/python tests/reference/poses_open3d_reference.py
It needs the TUM desk frame (data/rgbd/tum_desk of the repository, or $SEG3D_SAMPLE_DATA/tum_desk)
and rewrites the three files byte for byte (seeded).
"""

import json
import os
from pathlib import Path

import numpy as np
import open3d as o3d

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("SEG3D_SAMPLE_DATA", ROOT / "data" / "rgbd")) / "tum_desk"
OUT = ROOT / "crates" / "seg3d-io" / "tests" / "fixtures" / "poses_open3d"
N_SAMPLES = 400

# (axis, angle in rad, translation in m): camera to world.
POSES = [
    ((0.3, -0.8, 0.52), 0.7, (0.45, -1.2, 2.1)),
    ((1.0, 1.0, 0.0), 2.4, (-2.3, 0.6, 1.35)),
    ((0.1, 0.2, -1.0), 3.1, (1.1, 3.0, -0.7)),
]
# Frame capture times (s) and the offsets of their poses in groundtruth.txt (all within 0.02 s).
FRAME_TIMES = [1305031102.175304, 1305031102.675304, 1305031103.211304]
POSE_OFFSETS = [0.0042, -0.0071, 0.0155]
# A frame whose nearest pose is 0.03 s away (the decoy after the last pose sits at +0.05 s).
UNMATCHED_TIME = FRAME_TIMES[2] + POSE_OFFSETS[2] + 0.05 + 0.03


def quaternion_xyzw(axis, angle):
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    q = np.concatenate([a * np.sin(angle / 2.0), [np.cos(angle / 2.0)]])
    return q / np.linalg.norm(q)


def fmt(x):
    return repr(float(x))


def write_groundtruth(quats):
    lines = [
        "# ground truth trajectory",
        "# written by tests/reference/poses_open3d_reference.py for the TUM desk frame",
        "# timestamp tx ty tz qx qy qz qw",
    ]
    rows = []
    for k, (q, (_, _, t)) in enumerate(zip(quats, POSES)):
        ts = FRAME_TIMES[k] + POSE_OFFSETS[k]
        rows.append((ts, t, q))
        # Decoys 0.05 s either side: the identity, far from the true pose.
        for d in (-0.05, 0.05):
            rows.append((ts + d, (0.0, 0.0, 0.0), np.array([0.0, 0.0, 0.0, 1.0])))
    rows.sort(key=lambda r: r[0])
    for ts, t, q in rows:
        lines.append(" ".join([f"{ts:.6f}"] + [fmt(v) for v in t] + [fmt(v) for v in q]))
    (OUT / "groundtruth.txt").write_text("\n".join(lines) + "\n")


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    cam = json.loads((DATA / "camera.json").read_text())
    intr = o3d.camera.PinholeCameraIntrinsic(cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"])
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.io.read_image(str(DATA / "color.png")),
        o3d.io.read_image(str(DATA / "depth.png")),
        depth_scale=cam["depth_scale"],
        depth_trunc=1000.0,
        convert_rgb_to_intensity=False,
    )

    quats = [quaternion_xyzw(axis, angle) for axis, angle, _ in POSES]
    tum_poses = []
    for q, (_, _, t) in zip(quats, POSES):
        m = np.eye(4)
        # Open3D takes (w, x, y, z).
        m[:3, :3] = o3d.geometry.get_rotation_matrix_from_quaternion([q[3], q[0], q[1], q[2]])
        m[:3, 3] = t
        tum_poses.append(m)
    write_groundtruth(quats)

    traj = o3d.camera.PinholeCameraTrajectory()
    params = []
    for m in tum_poses:
        p = o3d.camera.PinholeCameraParameters()
        p.intrinsic = intr
        p.extrinsic = np.linalg.inv(m)
        params.append(p)
    traj.parameters = params
    o3d.io.write_pinhole_camera_trajectory(str(OUT / "trajectory.log"), traj)
    read_back = o3d.io.read_pinhole_camera_trajectory(str(OUT / "trajectory.log"))
    log_extrinsics = [np.asarray(p.extrinsic) for p in read_back.parameters]
    assert len(log_extrinsics) == len(POSES)

    camera = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intr)
    cam_pts = np.asarray(camera.points)
    # Open3D's points are the valid pixels in row-major order (checked in lift_open3d_reference.py).
    zimg = np.asarray(rgbd.depth)
    valid = np.flatnonzero(zimg.reshape(-1) > 0)
    assert len(valid) == len(cam_pts)
    v, u = np.divmod(valid, cam["width"])
    rng = np.random.default_rng(20260118)
    idx = np.sort(rng.choice(len(cam_pts), size=N_SAMPLES, replace=False))

    def cloud(extrinsic):
        pts = np.asarray(o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intr, extrinsic=extrinsic).points)
        assert len(pts) == len(cam_pts)
        return {
            "count": int(len(pts)),
            "sum_xyz": [float(s) for s in pts.sum(axis=0)],
            "samples_xyz": [[float(c) for c in pts[i]] for i in idx],
        }

    poses = []
    for k in range(len(POSES)):
        poses.append({
            "frame_timestamp": FRAME_TIMES[k],
            "log": cloud(log_extrinsics[k]),
            "tum": cloud(np.linalg.inv(tum_poses[k])),
        })
        world = np.asarray(poses[-1]["log"]["samples_xyz"])
        moved = np.linalg.norm(world - cam_pts[idx], axis=1)
        print(f"pose {k}: sampled points moved by {moved.min():.3f} to {moved.max():.3f} m")
    out = {
        "open3d_version": o3d.__version__,
        "frame": "tum_desk",
        "camera": cam,
        "sample_pixels": [[int(u[i]), int(v[i])] for i in idx],
        "camera_samples_xyz": [[float(c) for c in cam_pts[i]] for i in idx],
        "poses": poses,
        "unmatched_timestamp": UNMATCHED_TIME,
        "max_time_difference_s": 0.02,
    }
    (OUT / "world.json").write_text(json.dumps(out) + "\n")
    for name in ["trajectory.log", "groundtruth.txt", "world.json"]:
        print(f"{OUT / name}: {(OUT / name).stat().st_size} bytes")


if __name__ == "__main__":
    main()
