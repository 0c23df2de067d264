//! World-frame clouds against Open3D 0.20: the TUM desk frame lifted whole (raw config, as
//! `tests/reference.rs`) and moved by each pose of `tests/fixtures/poses_open3d/` (made by
//! `tests/reference/poses_open3d_reference.py` at the repository root) equals Open3D's
//! `create_from_rgbd_image(..., extrinsic = inverse(pose))` within 1e-6 m at 400 sampled
//! pixels, with the poses read from Open3D's own `trajectory.log` and from a TUM
//! `groundtruth.txt` matched by timestamp. The expected points come from Open3D. Without the
//! shared frames these tests fail, saying where to get them.

#[path = "../../seg3d-lift/tests/common/mod.rs"]
mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use seg3d_core::{PointCloud, RigidTransform};
use seg3d_io::{CameraPoses, DEFAULT_MAX_TIME_DIFFERENCE_S, FramePosition, TumTrajectory};
use seg3d_lift::{LiftConfig, lift_frame};
use serde::Deserialize;

#[derive(Deserialize)]
struct Cloud {
    count: usize,
    sum_xyz: [f64; 3],
    samples_xyz: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
struct PoseRef {
    frame_timestamp: f64,
    log: Cloud,
    tum: Cloud,
}

#[derive(Deserialize)]
struct Reference {
    open3d_version: String,
    sample_pixels: Vec<[u32; 2]>,
    camera_samples_xyz: Vec<[f64; 3]>,
    poses: Vec<PoseRef>,
    unmatched_timestamp: f64,
    max_time_difference_s: f64,
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/poses_open3d").join(name)
}

fn reference() -> Reference {
    serde_json::from_str(&std::fs::read_to_string(fixture("world.json")).unwrap()).unwrap()
}

/// The TUM desk frame's whole cloud, camera frame.
fn camera_cloud() -> PointCloud {
    let data = common::sample_data().join("tum_desk");
    let camera = seg3d_io::read_camera(data.join("camera.json")).unwrap();
    let depth = seg3d_io::read_depth_png(data.join("depth.png"), camera.depth_scale.unwrap()).unwrap();
    let color = seg3d_io::read_color(data.join("color.png")).unwrap();
    lift_frame(&camera, &depth, Some(color.view()), &[], &LiftConfig::raw()).unwrap().background
}

/// Half the spacing of f32 values around `x`: the rounding error of storing `x` as f32.
fn half_ulp_f32(x: f64) -> f64 {
    let f = (x.abs() as f32).max(f32::MIN_POSITIVE);
    (f32::from_bits(f.to_bits() + 1) - f) as f64 / 2.0
}

/// Compares `pose` applied to our cloud with Open3D's cloud; returns the worst difference.
///
/// Tolerance, per sampled coordinate: our camera-frame point differs from Open3D's by a
/// vector `e` (f32 storage; measured here at the same pixel), which a rotation carries over
/// with its length, so at most `|e|₂` per world coordinate; storing the world point as f32
/// adds half an f32 ulp of that coordinate; the transform itself is evaluated in f64
/// (relative error ~1e-16 x 10 m, below 1e-13 m). The rotations the two sides use may
/// differ by `rotation_gap` per entry, which moves a point by at most `3 x gap x max|p|`.
/// That bound is asserted per coordinate, and the 1e-6 m over all of them.
fn compare(
    what: &str,
    cloud: &PointCloud,
    pose: &RigidTransform,
    theirs: &Cloud,
    r: &Reference,
    rotation_gap: f64,
) -> f64 {
    let world = pose.apply_cloud(cloud);
    assert_eq!(world.len(), theirs.count, "{what}: point count");
    let n = world.len() as f64;
    for k in 0..3 {
        let sum: f64 = world.points().iter().map(|p| p[k] as f64).sum();
        // A mean difference of at most 1e-6 m per point.
        assert!((sum - theirs.sum_xyz[k]).abs() <= 1e-6 * n, "{what}: sum axis {k}: {sum} vs {}", theirs.sum_xyz[k]);
    }
    let index: HashMap<[u32; 2], usize> = cloud.pixels().iter().enumerate().map(|(i, p)| (*p, i)).collect();
    let mut worst = 0.0f64;
    for (s, px) in r.sample_pixels.iter().enumerate() {
        let i = *index.get(px).unwrap_or_else(|| panic!("{what}: no point at pixel {px:?}"));
        let (ours_cam, theirs_cam) = (cloud.points()[i], r.camera_samples_xyz[s]);
        let e = (0..3).map(|k| (ours_cam[k] as f64 - theirs_cam[k]).powi(2)).sum::<f64>().sqrt();
        let p_max = theirs_cam.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        for k in 0..3 {
            let (ours, want) = (world.points()[i][k] as f64, theirs.samples_xyz[s][k]);
            let d = (ours - want).abs();
            let bound = e + half_ulp_f32(want) + 3.0 * rotation_gap * p_max + 1e-13;
            assert!(d <= bound, "{what}: pixel {px:?} axis {k}: ours {ours} Open3D {want}, {d:e} > bound {bound:e}");
            worst = worst.max(d);
        }
    }
    eprintln!("{what}: {} points; worst sampled coordinate difference from Open3D {worst:e} m", world.len());
    assert!(worst <= 1e-6, "{what}: {worst:e} m");
    worst
}

#[test]
fn trajectory_log_world_clouds_equal_open3d() {
    let r = reference();
    assert_eq!(r.open3d_version, "0.20.0");
    let cloud = camera_cloud();
    let poses = CameraPoses::from_file(fixture("trajectory.log")).unwrap();
    assert!(matches!(poses, CameraPoses::Open3dLog(_)));
    for (k, p) in r.poses.iter().enumerate() {
        let pose =
            poses.camera_to_world(&FramePosition { index: k, timestamp: None }, DEFAULT_MAX_TIME_DIFFERENCE_S).unwrap();
        // Both sides use the matrix parsed from the same file.
        compare(&format!("trajectory.log pose {k}"), &cloud, &pose, &p.log, &r, 0.0);
    }
    // One pose per frame: a fourth frame has none.
    let e =
        poses.camera_to_world(&FramePosition { index: 3, timestamp: None }, DEFAULT_MAX_TIME_DIFFERENCE_S).unwrap_err();
    assert!(matches!(&e, seg3d_io::IoError::NoPoseForFrame { .. }), "{e}");
    assert!(e.to_string().contains("holds 3 poses but frame 3"), "{e}");
}

#[test]
fn tum_groundtruth_world_clouds_equal_open3d() {
    let r = reference();
    let cloud = camera_cloud();
    let poses = CameraPoses::from_file(fixture("groundtruth.txt")).unwrap();
    let CameraPoses::Tum(tum) = &poses else { panic!("groundtruth.txt read as {poses:?}") };
    // Three poses and two decoys (the identity, 0.05 s away) around each.
    assert_eq!(tum.poses().len(), 9);
    let log = CameraPoses::from_file(fixture("trajectory.log")).unwrap();
    assert_eq!(r.max_time_difference_s, DEFAULT_MAX_TIME_DIFFERENCE_S);
    for (k, p) in r.poses.iter().enumerate() {
        let frame = FramePosition { index: k, timestamp: Some(p.frame_timestamp) };
        let pose = poses.camera_to_world(&frame, DEFAULT_MAX_TIME_DIFFERENCE_S).unwrap();
        assert_ne!(pose, RigidTransform::identity(), "pose {k}: matched a decoy");
        // Our quaternion-to-matrix and Open3D's get_rotation_matrix_from_quaternion: each entry
        // is a few products and sums of numbers <= 1 after normalising, so each side is within
        // ~8 ulp (2e-15) of the exact value: 1e-14 between them.
        compare(&format!("groundtruth.txt pose {k}"), &cloud, &pose, &p.tum, &r, 1e-14);
        // The same rotation as the log's, to its 8 printed decimals (5e-9 each), and the same
        // translation (printed exactly: 0.45 is written 0.45000000).
        let from_log = log.camera_to_world(&frame, DEFAULT_MAX_TIME_DIFFERENCE_S).unwrap().matrix();
        for (a, b) in pose.matrix().as_flattened().iter().zip(from_log.as_flattened()) {
            assert!((a - b).abs() <= 5e-9 + 1e-15, "pose {k}: {:?} vs {:?}", pose.matrix(), from_log);
        }
    }
}

#[test]
fn a_frame_with_no_pose_near_its_timestamp_is_named() {
    let r = reference();
    let tum = TumTrajectory::from_file(fixture("groundtruth.txt")).unwrap();
    let e = tum.nearest(r.unmatched_timestamp, DEFAULT_MAX_TIME_DIFFERENCE_S).unwrap_err();
    let seg3d_io::IoError::NoPoseNear { timestamp, nearest, nearest_line, difference, tolerance_s, .. } = e else {
        panic!("{e}")
    };
    assert_eq!(timestamp, r.unmatched_timestamp);
    // The last line of the file (the decoy 0.05 s after the last pose), 0.03 s away; the
    // timestamps are printed to the microsecond.
    assert_eq!(nearest_line, 12);
    assert!((difference - 0.03).abs() < 1e-6, "{difference}");
    assert!((nearest - (r.unmatched_timestamp - 0.03)).abs() < 1e-6);
    assert_eq!(tolerance_s, DEFAULT_MAX_TIME_DIFFERENCE_S);
    let msg = tum.nearest(r.unmatched_timestamp, 0.02).unwrap_err().to_string();
    assert!(msg.contains(&format!("{:.6}", r.unmatched_timestamp)) && msg.contains("1305031103.276804"), "{msg}");
    // With a looser tolerance the same frame gets that pose.
    assert_eq!(tum.nearest(r.unmatched_timestamp, 0.05).unwrap().line, 12);
    // A frame without a timestamp cannot be matched to TUM poses.
    let e = CameraPoses::Tum(tum).camera_to_world(&FramePosition { index: 0, timestamp: None }, 0.02).unwrap_err();
    assert!(e.to_string().contains("matched by timestamp"), "{e}");
}

fn parse_tum(text: &str) -> Result<TumTrajectory, seg3d_io::IoError> {
    TumTrajectory::parse(text, Path::new("groundtruth.txt"))
}

#[test]
fn malformed_pose_files_are_refused_with_the_line() {
    let e = parse_tum("# header\n1.0 0 0 0 0 0 0 2\n").unwrap_err();
    assert!(matches!(&e, seg3d_io::IoError::InvalidPose { location, .. } if location == "line 2"), "{e}");
    assert!(e.to_string().contains("norm 2"), "{e}");
    let e = parse_tum("1.0 0 0 0 nan 0 0 1\n").unwrap_err();
    assert!(matches!(&e, seg3d_io::IoError::InvalidPose { .. }), "{e}");
    let e = parse_tum("1.0 0 0 0 0 0 1\n").unwrap_err();
    assert!(e.to_string().contains("7 values"), "{e}");
    let e = parse_tum("1.0 0 0 0 0 0 0 x\n").unwrap_err();
    assert!(e.to_string().contains("\"x\" is not a number"), "{e}");
    assert!(parse_tum("# only comments\n\n").unwrap_err().to_string().contains("no pose lines"));
    let e = parse_tum("1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n").unwrap_err();
    assert!(e.to_string().contains("also appears on line 1"), "{e}");
    // TUM's 4-decimal quaternions (norm off by up to 2e-4) are accepted and normalised; commas too.
    let t = parse_tum("1305031098.6659,1.3563,0.6305,1.6380,0.6132,0.5962,-0.3311,-0.3986\n").unwrap();
    let q = t.poses()[0].camera_to_world.quaternion();
    assert!(((q.iter().map(|c| c * c).sum::<f64>()) - 1.0).abs() < 1e-15);

    let log = |text: &str| seg3d_io::TrajectoryLog::parse(text, Path::new("trajectory.log"));
    let scaled = "0 0 1\n2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n";
    let e = log(scaled).unwrap_err();
    assert!(matches!(&e, seg3d_io::IoError::InvalidPose { location, .. } if location.contains("line 1")), "{e}");
    assert!(e.to_string().contains("not a rotation"), "{e}");
    let e = log("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n").unwrap_err();
    assert!(e.to_string().contains("ends after 3 of the 4 matrix rows"), "{e}");
    let e = log("1 0 0 0\n").unwrap_err();
    assert!(e.to_string().contains("not a metadata line"), "{e}");
}
