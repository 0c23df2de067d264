//! Full-frame clouds of the shared real RGB-D frames against Open3D 0.20's
//! `PointCloud.create_from_rgbd_image` (committed by
//! `tests/reference/lift_open3d_reference.py`: counts, sums and 3000
//! sampled points with their pixels).

#[path = "../../seg3d-lift/tests/common/mod.rs"]
mod common;

use std::collections::HashMap;

use seg3d_core::PointCloud;
use seg3d_lift::{LiftConfig, lift_frame};
use serde::Deserialize;

#[derive(Deserialize)]
struct Reference {
    color_file: String,
    count: usize,
    sum_xyz: [f64; 3],
    sum_abs_xyz: [f64; 3],
    sum_rgb: [u64; 3],
    first_pixel: [u32; 2],
    last_pixel: [u32; 2],
    samples: Vec<[f64; 8]>,
}

/// Lifts the whole frame (no instances, raw config) and returns the
/// cloud with the reference.
fn lift(frame: &str) -> (PointCloud, Reference) {
    let data = common::sample_data().join(frame);
    let path = common::fixtures().join(format!("lift_reference/{frame}.json"));
    let r: Reference = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let camera = seg3d_io::read_camera(data.join("camera.json")).unwrap();
    let depth = seg3d_io::read_depth_png(data.join("depth.png"), camera.depth_scale.unwrap()).unwrap();
    let color = seg3d_io::read_color(data.join(&r.color_file)).unwrap();
    let f = lift_frame(&camera, &depth, Some(color.view()), &[], &LiftConfig::raw()).unwrap();
    (f.background, r)
}

/// Points equal Open3D's within 1e-6 m at every sample; returns colour
/// mismatches (count, largest channel difference).
fn compare(frame: &str, cloud: &PointCloud, r: &Reference) -> (usize, u8) {
    assert_eq!(cloud.len(), r.count, "{frame}: point count");
    assert_eq!(cloud.pixels()[0], r.first_pixel);
    assert_eq!(*cloud.pixels().last().unwrap(), r.last_pixel);
    let n = cloud.len() as f64;
    for k in 0..3 {
        let sum: f64 = cloud.points().iter().map(|p| p[k] as f64).sum();
        let abs: f64 = cloud.points().iter().map(|p| (p[k] as f64).abs()).sum();
        // A mean difference of at most 1e-6 m per point.
        assert!((sum - r.sum_xyz[k]).abs() <= 1e-6 * n, "{frame}: sum axis {k}: {sum} vs {}", r.sum_xyz[k]);
        assert!((abs - r.sum_abs_xyz[k]).abs() <= 1e-6 * n, "{frame}: |sum| axis {k}");
    }
    let index: HashMap<[u32; 2], usize> = cloud.pixels().iter().enumerate().map(|(i, p)| (*p, i)).collect();
    let colors = cloud.colors().unwrap();
    let (mut mismatches, mut worst_color, mut worst_xyz) = (0, 0u8, 0.0f64);
    for s in &r.samples {
        let px = [s[0] as u32, s[1] as u32];
        let i = *index.get(&px).unwrap_or_else(|| panic!("{frame}: no point at pixel {px:?}"));
        let p = cloud.points()[i];
        for k in 0..3 {
            worst_xyz = worst_xyz.max((p[k] as f64 - s[2 + k]).abs());
        }
        let want = [s[5] as u8, s[6] as u8, s[7] as u8];
        if colors[i] != want {
            mismatches += 1;
            for k in 0..3 {
                worst_color = worst_color.max(colors[i][k].abs_diff(want[k]));
            }
        }
    }
    eprintln!(
        "{frame}: {} points; worst sampled coordinate difference {worst_xyz:e} m; \
         {mismatches}/{} sampled colours differ (max {worst_color}/255)",
        cloud.len(),
        r.samples.len()
    );
    assert!(worst_xyz <= 1e-6, "{frame}: {worst_xyz}");
    (mismatches, worst_color)
}

#[test]
fn tum_desk_equals_open3d_point_for_point() {
    let (cloud, r) = lift("tum_desk");
    let (mismatches, _) = compare("tum_desk", &cloud, &r);
    // PNG decodes identically everywhere: colours must match exactly.
    assert_eq!(mismatches, 0);
    let sum: [u64; 3] = [0, 1, 2].map(|k| cloud.colors().unwrap().iter().map(|c| c[k] as u64).sum());
    assert_eq!(sum, r.sum_rgb);
}

#[test]
fn redwood_equals_open3d_point_for_point() {
    let (cloud, r) = lift("redwood_livingroom");
    let (mismatches, worst) = compare("redwood_livingroom", &cloud, &r);
    // Redwood's colour is a JPEG, and `image` (zune-jpeg) and Open3D
    // (libjpeg-turbo) decode it slightly differently (IDCT rounding, chroma
    // upsampling): measured, 24 of 3000 sampled pixels differ, by at most 2
    // levels on one channel. Geometry is exact; this bounds the decoders.
    assert!(worst <= 2, "JPEG colours differ by {worst}/255");
    assert!(mismatches * 100 <= r.samples.len(), "{mismatches} colour mismatches");
}

#[test]
fn open3d_camera_json_gives_the_same_intrinsics() {
    let data = common::sample_data();
    let ours = seg3d_io::read_camera(data.join("redwood_livingroom/camera.json")).unwrap();
    let o3d = seg3d_io::read_camera(data.join("redwood_livingroom/camera_open3d.json")).unwrap();
    assert_eq!(
        (o3d.width, o3d.height, o3d.fx, o3d.fy, o3d.cx, o3d.cy),
        (ours.width, ours.height, ours.fx, ours.fy, ours.cx, ours.cy)
    );
}
