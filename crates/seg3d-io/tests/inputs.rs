//! Input formats (camera files, depth files) and bad input: every case is a
//! clear error or a reported empty instance, never a panic.

#[path = "../../seg3d-lift/tests/common/mod.rs"]
mod common;

use seg3d_core::{Camera, DepthImage, DepthKind, Distortion, Instance, Mask, RgbView};
use seg3d_lift::{EmptyReason, LiftConfig, LiftError, OutlierFilter, lift_frame};

fn tmp_file(dir: &tempfile::TempDir, name: &str, content: &[u8]) -> std::path::PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, content).unwrap();
    p
}

// ---------------------------------------------------------------- cameras

#[test]
fn reads_our_json_with_distortion_in_either_layout() {
    let a = seg3d_io::camera_from_json(
        r#"{"width": 640, "height": 480, "fx": 500, "fy": 501, "cx": 320.5, "cy": 240.5,
            "distortion": [0.1, -0.05, 0.001, -0.002, 0.01], "depth_scale": 1000, "depth_kind": "ray"}"#,
    )
    .unwrap();
    let b = seg3d_io::camera_from_json(
        r#"{"width": 640, "height": 480, "fx": 500, "fy": 501, "cx": 320.5, "cy": 240.5,
            "distortion": {"k1": 0.1, "k2": -0.05, "p1": 0.001, "p2": -0.002, "k3": 0.01},
            "depth_scale": 1000, "depth_kind": "ray"}"#,
    )
    .unwrap();
    assert_eq!(a, b);
    assert_eq!(a.distortion, Some(Distortion::from_opencv([0.1, -0.05, 0.001, -0.002, 0.01])));
    assert_eq!((a.depth_scale, a.depth_kind), (Some(1000.0), Some(DepthKind::Ray)));
}

#[test]
fn reads_the_shared_camera_files() {
    let data = common::sample_data();
    let tum = seg3d_io::read_camera(data.join("tum_desk/camera.json")).unwrap();
    assert_eq!((tum.fx, tum.fy, tum.cx, tum.cy), (535.4, 539.2, 320.1, 247.6));
    assert_eq!((tum.depth_scale, tum.depth_kind), (Some(5000.0), Some(DepthKind::Z)));
}

#[test]
fn reads_ros_camera_info_in_both_layouts() {
    let dir = tempfile::tempdir().unwrap();
    let calib = tmp_file(
        &dir,
        "cam.yaml",
        b"image_width: 640
image_height: 480
camera_name: rgb_PS1080
camera_matrix:
  rows: 3
  cols: 3
  data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [525, 0, 319.5, 0, 0, 525, 239.5, 0, 0, 0, 1, 0]
",
    );
    let c = seg3d_io::read_camera(&calib).unwrap();
    assert_eq!((c.width, c.height, c.fx, c.fy, c.cx, c.cy), (640, 480, 525.0, 525.0, 319.5, 239.5));
    assert_eq!(c.distortion, Some(Distortion::from_opencv([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])));
    let msg = tmp_file(
        &dir,
        "msg.yml",
        b"header: {seq: 0, frame_id: camera}
height: 480
width: 640
distortion_model: plumb_bob
D: [0.0, 0.0, 0.0, 0.0, 0.0]
K: [570.3, 0.0, 314.5, 0.0, 570.3, 235.5, 0.0, 0.0, 1.0]
R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
P: [570.3, 0.0, 314.5, 0.0, 0.0, 570.3, 235.5, 0.0, 0.0, 0.0, 1.0, 0.0]
",
    );
    let m = seg3d_io::read_camera(&msg).unwrap();
    assert_eq!((m.fx, m.cx, m.cy, m.distortion), (570.3, 314.5, 235.5, None));
}

#[test]
fn camera_files_with_missing_fields_say_which() {
    let dir = tempfile::tempdir().unwrap();
    let p = tmp_file(&dir, "camera.json", br#"{"width": 640, "height": 480, "fy": 525, "cx": 319.5, "cy": 239.5}"#);
    let e = seg3d_io::read_camera(&p).unwrap_err().to_string();
    assert!(e.contains("camera.json") && e.contains("missing field `fx`"), "{e}");
    let p =
        tmp_file(&dir, "o3d.json", br#"{"width": 640, "intrinsic_matrix": [525, 0, 0, 0, 525, 0, 319.5, 239.5, 1]}"#);
    let e = seg3d_io::read_camera(&p).unwrap_err().to_string();
    assert!(e.contains("missing field `height`") && e.contains("Open3D"), "{e}");
    let p = tmp_file(&dir, "ros.yaml", b"image_width: 640\nimage_height: 480\n");
    let e = seg3d_io::read_camera(&p).unwrap_err().to_string();
    assert!(e.contains("ros.yaml") && e.contains("camera_matrix"), "{e}");
    let p = tmp_file(&dir, "typo.json", br#"{"width": 1, "height": 1, "fx": 1, "fy": 1, "cx": 0, "cy": 0, "k1": 0.1}"#);
    let e = seg3d_io::read_camera(&p).unwrap_err().to_string();
    assert!(e.contains("unknown field `k1`"), "{e}");
    let e = seg3d_io::read_camera(dir.path().join("absent.json")).unwrap_err();
    assert!(matches!(e, seg3d_io::IoError::Read { .. }) && e.to_string().contains("absent.json"), "{e}");
}

#[test]
fn unusable_intrinsics_are_rejected() {
    for (json, what) in [
        (r#"{"width": 640, "height": 480, "fx": 0, "fy": 525, "cx": 319.5, "cy": 239.5}"#, "fx"),
        (r#"{"width": 0, "height": 480, "fx": 1, "fy": 525, "cx": 319.5, "cy": 239.5}"#, "size"),
        (r#"{"width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1, "depth_scale": -1}"#, "depth_scale"),
        (r#"{"width": 640, "height": 480, "fx": 525, "fy": 525, "cx": 1e30, "cy": 239.5}"#, "cx = 1000000"),
        (r#"{"width": 640, "height": 480, "fx": 525, "fy": 525, "cx": 319.5, "cy": -481}"#, "cy = -481"),
        (r#"{"width": 640, "height": 480, "fx": 525, "fy": 525, "cx": 1281, "cy": 239.5}"#, "640 px wide"),
    ] {
        let e = seg3d_io::camera_from_json(json).unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
    // A crop of a larger image may put the principal point outside it, by up to its own size.
    let crop = r#"{"width": 640, "height": 480, "fx": 525, "fy": 525, "cx": -640, "cy": 960}"#;
    assert_eq!(seg3d_io::camera_from_json(crop).unwrap().cx, -640.0);
    let e = seg3d_io::camera_from_ros_yaml(
        "image_width: 4\nimage_height: 4\ncamera_matrix: {data: [1, 0, 2, 0, 1, 2, 0, 0, 1]}\n\
         distortion_model: equidistant\ndistortion_coefficients: {data: [0.1, 0, 0, 0]}\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("equidistant") && e.contains("not supported"), "{e}");
}

/// OpenCV's forward model, written out independently of the crate.
fn opencv_distort(k: [f64; 5], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = k;
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
}

#[test]
fn distorted_pixels_lift_onto_their_own_rays() {
    // A Kinect-like calibration with strong barrel distortion.
    let k = [0.2624, -0.9531, -0.0054, 0.0026, 1.1633];
    let mut camera = Camera::pinhole(64, 48, 52.5, 52.0, 31.7, 23.2);
    camera.distortion = Some(Distortion::from_opencv(k));
    let depth = DepthImage::from_metres(64, 48, vec![2.0; 64 * 48]).unwrap();
    let f = lift_frame(&camera, &depth, None, &[], &LiftConfig::raw()).unwrap();
    assert_eq!(f.background.len(), 64 * 48);
    let mut worst: f64 = 0.0;
    for (p, px) in f.background.points().iter().zip(f.background.pixels()) {
        assert_eq!(p[2], 2.0);
        let (xd, yd) = opencv_distort(k, p[0] as f64 / 2.0, p[1] as f64 / 2.0);
        let (u, v) = (camera.fx * xd + camera.cx, camera.fy * yd + camera.cy);
        worst = worst.max((u - px[0] as f64).abs()).max((v - px[1] as f64).abs());
    }
    // f32 coordinates at 2 m limit this to ~1e-5 px.
    assert!(worst < 1e-4, "reprojection error {worst} px");
    // And the distortion matters: the corner ray moves by more than a pixel.
    let corner = camera.normalized(0.0, 0.0).unwrap();
    let pinhole = (-31.7 / 52.5, -23.2 / 52.0);
    assert!((corner.0 - pinhole.0).abs() * 52.5 > 1.0, "{corner:?}");
}

// ------------------------------------------------------------ depth files

fn expected_small() -> Vec<u32> {
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(common::fixtures().join("lift_depth/small_expected.json")).unwrap(),
    )
    .unwrap();
    serde_json::from_value(v["bits"].clone()).unwrap()
}

fn assert_same_depth(d: &DepthImage, want: &[u32], what: &str) {
    assert_eq!((d.width(), d.height()), (5, 4), "{what}");
    for (a, &b) in d.as_slice().iter().zip(want) {
        let b = f32::from_bits(b);
        assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{what}: {a} vs {b}");
    }
}

#[test]
fn reads_float_depth_written_by_numpy_and_pillow() {
    let dir = common::fixtures().join("lift_depth");
    let want = expected_small();
    for f in ["small_f4.npy", "small_f8.npy", "small_hw1_f4.npy"] {
        assert_same_depth(&seg3d_io::read_depth_npy(dir.join(f)).unwrap(), &want, f);
    }
    assert_same_depth(&seg3d_io::read_depth_tiff(dir.join("small_f32.tiff")).unwrap(), &want, "tiff");
    assert_same_depth(&seg3d_io::read_depth(dir.join("small_f32.tiff"), None).unwrap(), &want, "by ext");
    let e = seg3d_io::read_depth_npy(dir.join("small_fortran_f4.npy")).unwrap_err().to_string();
    assert!(e.contains("Fortran") && e.contains("small_fortran_f4.npy"), "{e}");
    let e = seg3d_io::read_depth_npy(dir.join("small_u16.npy")).unwrap_err().to_string();
    assert!(e.contains("<u2") && e.contains("depth_scale"), "{e}");
}

#[test]
fn reads_16_bit_png_depth_with_its_scale() {
    let dir = tempfile::tempdir().unwrap();
    let raw: Vec<u16> = (0..12).map(|i| i * 1111).collect();
    let path = dir.path().join("d.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(4, 3, raw.clone()).unwrap().save(&path).unwrap();
    let d = seg3d_io::read_depth_png(&path, 5000.0).unwrap();
    for (m, r) in d.as_slice().iter().zip(&raw) {
        assert_eq!(*m, *r as f32 / 5000.0);
    }
    // Wrong kinds of file.
    let p8 = dir.path().join("vis.png");
    image::GrayImage::from_raw(4, 3, vec![7; 12]).unwrap().save(&p8).unwrap();
    let e = seg3d_io::read_depth_png(&p8, 1000.0).unwrap_err().to_string();
    assert!(e.contains("16-bit") && e.contains("vis.png"), "{e}");
    let bad = tmp_file(&dir, "corrupt.png", b"\x89PNG\r\n\x1a\n not really");
    let e = seg3d_io::read_depth_png(&bad, 1000.0).unwrap_err();
    assert!(matches!(e, seg3d_io::IoError::DepthFile { .. }), "{e}");
    let e = seg3d_io::read_depth_png(&path, 0.0).unwrap_err().to_string();
    assert!(e.contains("depth_scale"), "{e}");
    let e = seg3d_io::read_depth(&path, None).unwrap_err().to_string();
    assert!(e.contains("depth scale"), "{e}");
    let e = seg3d_io::read_depth_tiff(&bad).unwrap_err();
    assert!(matches!(e, seg3d_io::IoError::DepthFile { .. }), "{e}");
    let e = seg3d_io::read_color(&bad).unwrap_err();
    assert!(matches!(e, seg3d_io::IoError::ImageFile { .. }), "{e}");
}

// ------------------------------------------------------------- lifting

fn small_camera() -> Camera {
    Camera::pinhole(32, 24, 30.0, 30.0, 15.5, 11.5)
}

fn inst(mask: Mask) -> Instance {
    Instance { mask, class_name: "thing".into(), score: 0.5, bbox: None, label: None }
}

#[test]
fn size_mismatches_are_errors_that_name_both_sizes() {
    let camera = small_camera();
    let depth = DepthImage::from_metres(16, 12, vec![1.0; 16 * 12]).unwrap();
    let e = lift_frame(&camera, &depth, None, &[], &LiftConfig::default()).unwrap_err();
    assert!(matches!(e, LiftError::Core(seg3d_core::CoreError::SizeMismatch { .. })));
    assert!(e.to_string().contains("16x12") && e.to_string().contains("32x24"), "{e}");

    let depth = DepthImage::from_metres(32, 24, vec![1.0; 32 * 24]).unwrap();
    let rgb = vec![0u8; 16 * 12 * 3];
    let color = RgbView::new(16, 12, &rgb).unwrap();
    let e = lift_frame(&camera, &depth, Some(color), &[], &LiftConfig::default()).unwrap_err();
    assert!(e.to_string().contains("colour image is 16x12"), "{e}");

    let m = Mask::from_fn(16, 12, |_, _| true);
    let e = lift_frame(&camera, &depth, None, &[inst(m)], &LiftConfig::default()).unwrap_err();
    assert!(e.to_string().contains("mask of instance 0"), "{e}");

    assert!(RgbView::new(32, 24, &rgb).is_err());
    assert!(DepthImage::from_metres(32, 24, vec![1.0; 10]).is_err());
    assert!(Mask::new(4, 4, vec![true; 3]).is_err());
}

#[test]
fn empty_and_depthless_masks_are_reported_empty_instances() {
    let camera = small_camera();
    // Depth: left half 1 m, right half invalid in three ways.
    let depth: Vec<f32> = (0..24 * 32)
        .map(|i| match i % 32 {
            0..16 => 1.0,
            16..21 => 0.0,
            21..26 => f32::NAN,
            _ => 2000.0, // beyond the default 1000 m range
        })
        .collect();
    let depth = DepthImage::from_metres(32, 24, depth).unwrap();
    let instances = vec![
        inst(Mask::from_fn(32, 24, |_, _| false)),
        inst(Mask::from_fn(32, 24, |u, v| u >= 17 && (4..20).contains(&v))),
        inst(Mask::from_fn(32, 24, |u, _| u == 5)), // 1 px wide: eroded away
    ];
    let f = lift_frame(&camera, &depth, None, &instances, &LiftConfig::default()).unwrap();
    assert_eq!(f.instances[0].empty, Some(EmptyReason::EmptyMask));
    assert_eq!(f.instances[0].counts.mask_pixels, 0);
    let d = &f.instances[1];
    assert_eq!(d.empty, Some(EmptyReason::NoValidDepth));
    assert!(d.cloud.is_empty() && d.measurements.is_none() && d.band.is_none());
    assert_eq!(d.counts.invalid_depth, d.counts.mask_pixels - d.counts.eroded_pixels);
    assert!(d.counts.invalid_depth > 0);
    assert_eq!(f.instances[2].empty, Some(EmptyReason::ErodedAway));
    // Background: the valid left half outside the dilated masks.
    let c = f.background_counts;
    assert_eq!(c.points + c.invalid_depth + c.masked_pixels, c.image_pixels);
    assert!(f.background.points().iter().all(|p| p[2] == 1.0));
    // The report serialises them.
    let json = seg3d_io::FrameReport::of(&f).to_json().unwrap();
    assert!(json.contains("\"no_valid_depth\"") && json.contains("\"eroded_away\""));
}

#[test]
fn counts_add_up_and_holes_are_filled() {
    let camera = small_camera();
    // A wall at 2 m with an object at 1 m; the object's mask is a ring
    // (hole 4x4 inside), and the mask bleeds 1 px onto the wall.
    let obj = |u: u32, v: u32| (8..24).contains(&u) && (4..20).contains(&v);
    let depth: Vec<f32> = (0..24).flat_map(|v| (0..32).map(move |u| if obj(u, v) { 1.0 } else { 2.0 })).collect();
    let depth = DepthImage::from_metres(32, 24, depth).unwrap();
    let ring = Mask::from_fn(32, 24, |u, v| {
        (7..25).contains(&u) && (3..21).contains(&v) && !((14..18).contains(&u) && (10..14).contains(&v))
    });
    let config = LiftConfig { erosion_px: 0, ..LiftConfig::default() };
    let f = lift_frame(&camera, &depth, None, &[inst(ring)], &config).unwrap();
    let c = f.instances[0].counts;
    assert_eq!(c.mask_pixels, 18 * 18 - 16);
    assert_eq!(c.filled_pixels, 16);
    assert_eq!(c.outliers, 18 * 18 - 16 * 16, "the 1 px bleed onto the wall");
    assert_eq!(c.points, 16 * 16);
    assert_eq!(c.mask_pixels + c.filled_pixels - c.eroded_pixels - c.invalid_depth - c.outliers, c.points);
    assert!(f.instances[0].cloud.points().iter().all(|p| p[2] == 1.0));
    // Without hole filling the hole stays out.
    let nofill = LiftConfig { fill_holes: false, ..config.clone() };
    let ring = Mask::from_fn(32, 24, |u, v| (8..24).contains(&u) && (4..20).contains(&v) && !(u == 15 && v == 11));
    let g = lift_frame(&camera, &depth, None, &[inst(ring)], &nofill).unwrap();
    assert_eq!((g.instances[0].counts.filled_pixels, g.instances[0].counts.points), (0, 255));
    // Without background dilation, the unfilled hole pixel is background.
    let nodil = LiftConfig { background_dilation_px: 0, ..nofill };
    let ring = Mask::from_fn(32, 24, |u, v| (8..24).contains(&u) && (4..20).contains(&v) && !(u == 15 && v == 11));
    let h = lift_frame(&camera, &depth, None, &[inst(ring)], &nodil).unwrap();
    assert!(h.background.pixels().contains(&[15, 11]));
    assert_eq!(h.background.len(), 32 * 24 - 255);
}

#[test]
fn configs_are_json_with_defaults_and_reject_typos() {
    let c: LiftConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, LiftConfig::default());
    let c: LiftConfig =
        serde_json::from_str(r#"{"erosion_px": 1, "filter": {"kind": "mean_band", "half_width_m": 0.2}}"#).unwrap();
    assert_eq!(c.filter, OutlierFilter::MeanBand { half_width_m: 0.2 });
    let e = serde_json::from_str::<LiftConfig>(r#"{"erosion": 1}"#).unwrap_err().to_string();
    assert!(e.contains("unknown field `erosion`"), "{e}");
    let bad = LiftConfig { depth_range: seg3d_lift::DepthRange { min_m: 3.0, max_m: 1.0 }, ..LiftConfig::default() };
    let depth = DepthImage::from_metres(32, 24, vec![1.0; 32 * 24]).unwrap();
    let e = lift_frame(&small_camera(), &depth, None, &[], &bad).unwrap_err().to_string();
    assert!(e.contains("depth_range"), "{e}");
}
