//! The outputs for tools downstream: the 16-bit instance-label image and per-instance mask
//! PNGs (read back by the `image` crate), `scene.ply` (read back by ply-rs-bw), world/robot
//! measurements and boxes, `detections3d.json` (checked against the field names of the
//! vision_msgs 4.x message definitions, copied into this test by hand) and extrinsics files;
//! and that none of the writers replaces a file unasked.

use std::collections::BTreeSet;
use std::path::Path;

use seg3d_core::nalgebra::Vector3;
use seg3d_core::{Camera, DepthImage, Instance, Mask, PointCloud, RigidTransform};
use seg3d_io::{Detection3DArray, Object3D, Time};
use seg3d_io::{Extrinsics, InstanceLabels, PlyFormat, write_mask_png, write_ply_in_frame, write_scene_ply};
use seg3d_lift::{LiftConfig, OrientedBox, lift_frame, measure, measure_in_frame};

fn instance(mask: Mask, score: f32, class: &str) -> Instance {
    Instance { mask, class_name: class.into(), score, bbox: None, label: None }
}

fn rect(w: u32, h: u32, x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> Mask {
    Mask::from_fn(w, h, |u, v| x.contains(&u) && y.contains(&v))
}

#[test]
fn instance_labels_give_overlaps_to_the_higher_score_then_the_earlier_instance() {
    let (w, h) = (9, 6);
    let instances = vec![
        instance(rect(w, h, 0..4, 0..4), 0.5, "a"),
        // Overlaps instance 0 in columns 2..4 with a higher score: it takes them.
        instance(rect(w, h, 2..6, 1..3), 0.9, "b"),
        // Same score as instance 0, overlapping it at (3, 3): the earlier one (0) keeps it.
        instance(rect(w, h, 3..8, 3..6), 0.5, "c"),
        // Entirely under instance 1 with a lower score: no pixel left.
        instance(rect(w, h, 3..5, 1..2), 0.1, "d"),
    ];
    let labels = InstanceLabels::from_instances(w, h, &instances).unwrap();
    let expected = |u: u32, v: u32| -> u16 {
        if (2..6).contains(&u) && (1..3).contains(&v) {
            2
        } else if u < 4 && v < 4 {
            1
        } else if (3..8).contains(&u) && (3..6).contains(&v) {
            3
        } else {
            0
        }
    };
    for v in 0..h {
        for u in 0..w {
            assert_eq!(labels.get(u, v), expected(u, v), "pixel ({u}, {v})");
        }
    }
    assert!(!labels.as_slice().contains(&4));

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("instances.png");
    labels.write_png(&path, false).unwrap();
    // An independent read: a 16-bit grey PNG with the labels.
    let img = image::open(&path).unwrap();
    assert_eq!(img.color(), image::ColorType::L16);
    assert_eq!(img.to_luma16().into_raw(), labels.as_slice());
    assert_eq!(InstanceLabels::from_png(&path).unwrap(), labels);
    // Not replaced unasked; replaced when asked.
    let before = std::fs::read(&path).unwrap();
    let other = InstanceLabels::from_instances(w, h, &instances[..1]).unwrap();
    assert!(matches!(other.write_png(&path, false), Err(seg3d_io::IoError::OutputExists { .. })));
    assert_eq!(std::fs::read(&path).unwrap(), before);
    other.write_png(&path, true).unwrap();
    assert_eq!(InstanceLabels::from_png(&path).unwrap(), other);

    let e = InstanceLabels::from_instances(w + 1, h, &instances).unwrap_err();
    assert!(e.to_string().contains("the mask of instance 0 is 9x6 but the label image is 10x6"), "{e}");
}

#[test]
fn mask_pngs_read_back_as_the_masks() {
    let dir = tempfile::tempdir().unwrap();
    let mask = Mask::from_fn(13, 7, |u, v| (u * 7 + v * 3) % 5 < 2);
    let path = dir.path().join("mask_000.png");
    write_mask_png(&path, &mask, false).unwrap();
    let img = image::open(&path).unwrap();
    assert_eq!(img.color(), image::ColorType::L8);
    assert!(img.to_luma8().pixels().all(|p| p.0[0] == 0 || p.0[0] == 255));
    assert_eq!(seg3d_io::read_mask_png(&path).unwrap(), mask);
    let e = write_mask_png(&path, &Mask::from_fn(13, 7, |_, _| true), false).unwrap_err();
    assert!(matches!(e, seg3d_io::IoError::OutputExists { .. }));
    assert_eq!(seg3d_io::read_mask_png(&path).unwrap(), mask, "left untouched");
}

/// A 48x32 frame: a wall 2 m away and two boxes 1.5 m away.
fn lifted() -> seg3d_lift::LiftedFrame {
    let camera = Camera::pinhole(48, 32, 40.0, 40.0, 23.5, 15.5);
    let a = |u: u32, v: u32| (6..18).contains(&u) && (8..22).contains(&v);
    let b = |u: u32, v: u32| (28..42).contains(&u) && (6..20).contains(&v);
    let depth: Vec<f32> =
        (0..32).flat_map(|v| (0..48).map(move |u| if a(u, v) || b(u, v) { 1.5 } else { 2.0 })).collect();
    let depth = DepthImage::from_metres(48, 32, depth).unwrap();
    let color: Vec<u8> = (0..48 * 32).flat_map(|i| [(i % 251) as u8, (i * 7 % 256) as u8, 200]).collect();
    let color = seg3d_core::ColorImage::from_rgb8(48, 32, color).unwrap();
    let instances =
        vec![instance(Mask::from_fn(48, 32, a), 0.9, "cup"), instance(Mask::from_fn(48, 32, b), 0.8, "book")];
    lift_frame(&camera, &depth, Some(color.view()), &instances, &LiftConfig::default()).unwrap()
}

/// One vertex of scene.ply: position, colour, instance, class.
type SceneRow = ([f32; 3], [u8; 3], i32, i32);

fn read_scene(path: &Path) -> (Vec<String>, Vec<SceneRow>) {
    use ply_rs_bw::ply::Property;
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut std::io::BufReader::new(std::fs::File::open(path).unwrap())).unwrap();
    let rows = ply.payload["vertex"]
        .iter()
        .map(|v| {
            let f = |k: &str| match v[k] {
                Property::Float(x) => x,
                ref o => panic!("{k} is {o:?}"),
            };
            let c = |k: &str| match v[k] {
                Property::UChar(x) => x,
                ref o => panic!("{k} is {o:?}"),
            };
            let i = |k: &str| match v[k] {
                Property::Int(x) => x,
                ref o => panic!("{k} is {o:?}"),
            };
            ([f("x"), f("y"), f("z")], [c("red"), c("green"), c("blue")], i("instance"), i("class"))
        })
        .collect();
    (ply.header.comments.clone(), rows)
}

#[test]
fn scene_ply_labels_every_point_and_says_its_frame() {
    let frame = lifted();
    let class_id = |name: &str| match name {
        "cup" => 47,
        "book" => 84,
        other => panic!("{other}"),
    };
    let parts = seg3d_io::scene_parts(&frame, class_id);
    let dir = tempfile::tempdir().unwrap();
    for format in [PlyFormat::BinaryLittleEndian, PlyFormat::Ascii] {
        let path = dir.path().join(format!("scene_{format:?}.ply"));
        write_scene_ply(&path, &parts, "camera", format, false).unwrap();
        let (comments, rows) = read_scene(&path);
        assert!(comments.iter().any(|c| c == "frame_id camera"), "{comments:?}");
        let mut expected = Vec::new();
        let clouds = std::iter::once((&frame.background, 0, 0))
            .chain(frame.instances.iter().map(|i| (&i.cloud, i.index as i32 + 1, class_id(&i.class_name))));
        for (cloud, inst, class) in clouds {
            assert!(!cloud.is_empty());
            for (p, c) in cloud.points().iter().zip(cloud.colors().unwrap()) {
                expected.push((*p, *c, inst, class));
            }
        }
        assert_eq!(rows, expected, "{format:?}");
        let labels: BTreeSet<(i32, i32)> = rows.iter().map(|r| (r.2, r.3)).collect();
        assert_eq!(labels, BTreeSet::from([(0, 0), (1, 47), (2, 84)]));
        let e = write_scene_ply(&path, &parts, "camera", format, false).unwrap_err();
        assert!(matches!(e, seg3d_io::IoError::OutputExists { .. }));
    }
    // Colours for some clouds only: refused.
    let bare = PointCloud::new(vec![[0.0, 0.0, 1.0]], None).unwrap();
    let mut mixed = parts.clone();
    mixed[0].cloud = &bare;
    let e = write_scene_ply(dir.path().join("mixed.ply"), &mixed, "camera", PlyFormat::Ascii, false).unwrap_err();
    assert!(e.to_string().contains("have colours"), "{e}");
    assert!(!dir.path().join("mixed.ply").exists());
}

/// 0.9 rad about (1, -2, 0.5)/|.|, then 0.3 m, -1.2 m, 2 m: every axis moves.
fn pose() -> RigidTransform {
    let (axis, angle) = ([1.0f64, -2.0, 0.5], 0.9f64);
    let n = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
    let s = (angle / 2.0).sin();
    RigidTransform::from_quaternion(
        Vector3::new(0.3, -1.2, 2.0),
        [axis[0] / n * s, axis[1] / n * s, axis[2] / n * s, (angle / 2.0).cos()],
    )
    .unwrap()
}

#[test]
fn measurements_and_boxes_move_with_the_frame() {
    let frame = lifted();
    let cloud = &frame.instances[0].cloud;
    let t = pose();
    let cam = measure(cloud).unwrap();
    let world = measure_in_frame(cloud, &t, "world").unwrap();
    assert_eq!(world.frame_id, "world");
    // Against the cloud transformed point by point (f32) and measured there: the centroid
    // agrees to the f32 storage of those points (half an ulp of 2.5 m = 1.2e-7), the PCA box
    // extents too (the same box: PCA commutes with a rigid motion), the AABB to the same f32
    // rounding of its extreme points.
    let moved_cloud = t.apply_cloud(cloud);
    let moved = measure(&moved_cloud).unwrap();
    // Against the cloud transformed point by point, stored as f32, and measured there: each
    // stored coordinate is off by at most `h`, half an f32 ulp of the largest one, so the
    // centroid and the AABB agree within h; the PCA extents (the same box: PCA commutes with
    // a rigid motion) within 2|e|₂ <= 2√3 h; 1e-12 covers the f64 sums and the eigenvectors'
    // own rounding.
    let largest = moved_cloud.points().iter().flatten().fold(0.0f32, |m, c| m.max(c.abs()));
    let h = (f32::from_bits(largest.to_bits() + 1) - largest) as f64 / 2.0;
    for k in 0..3 {
        assert!((world.centroid[k] - moved.centroid[k]).abs() <= h + 1e-12, "centroid {k}");
        assert!((world.obb.extents[k] - moved.obb.extents[k]).abs() <= 2.0 * 3f64.sqrt() * h + 1e-12, "extent {k}");
        assert_eq!(world.obb.extents[k], cam.obb.extents[k]);
        assert!((world.aabb.min[k] - moved.aabb.min[k]).abs() <= h, "aabb min {k}");
        assert!((world.aabb.max[k] - moved.aabb.max[k]).abs() <= h, "aabb max {k}");
    }
    // The box's own pose moves as a point and three directions do.
    let b = OrientedBox::from_obb(&cam.obb).unwrap();
    let wb = b.transformed(&t);
    let c = t.apply_point(cam.obb.center);
    for ((a, b), w) in wb.center().iter().zip(c.iter()).zip(world.obb.center.iter()) {
        assert!((a - b).abs() < 1e-12 && (a - w).abs() < 1e-12);
    }
    let r = wb.pose.rotation();
    for (i, axis) in world.obb.axes.iter().enumerate() {
        // Column i of the box's rotation is its axis i.
        for k in 0..3 {
            assert!((r[k][i] - axis[k]).abs() < 1e-12, "axis {i}");
        }
    }
    // Camera -> world -> back is the identity (to 1e-15 relative, on 2.5 m).
    let back = t.inverse().compose(&t).apply_point(cam.centroid);
    for (a, b) in back.iter().zip(cam.centroid.iter()) {
        assert!((a - b).abs() < 1e-14);
    }

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cup_world.ply");
    write_ply_in_frame(&path, &t.apply_cloud(cloud), PlyFormat::BinaryLittleEndian, "world", false).unwrap();
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut std::io::BufReader::new(std::fs::File::open(&path).unwrap())).unwrap();
    assert!(ply.header.comments.iter().any(|c| c == "frame_id world"));
    assert_eq!(ply.payload["vertex"].len(), cloud.len());
}

fn keys(v: &serde_json::Value) -> BTreeSet<&str> {
    v.as_object().unwrap().keys().map(|k| k.as_str()).collect()
}

#[test]
fn detections3d_has_the_vision_msgs_layout() {
    // A box rotated 90 degrees about z: its x axis along world y, y along -x.
    let b = OrientedBox::new(
        Vector3::new(1.0, 2.0, 0.5),
        [Vector3::y(), Vector3::new(-1.0, 0.0, 0.0), Vector3::z()],
        Vector3::new(0.3, 0.2, 0.1),
    )
    .unwrap();
    let stamp = Time::from_seconds(1305031102.175304).unwrap();
    let objects = vec![Object3D { id: "0".into(), class_id: "cup".into(), score: 0.875, bbox: b }];
    let array = Detection3DArray::new(stamp, "world", &objects);
    let v: serde_json::Value = serde_json::from_str(&array.to_json().unwrap()).unwrap();
    // Field names of vision_msgs/msg/Detection3DArray and what it holds (ROS 2, vision_msgs 4.x).
    let set = |names: &[&'static str]| names.iter().copied().collect::<BTreeSet<&str>>();
    assert_eq!(keys(&v), set(&["header", "detections"]));
    assert_eq!(keys(&v["header"]), set(&["stamp", "frame_id"]));
    assert_eq!(keys(&v["header"]["stamp"]), set(&["sec", "nanosec"]));
    let d = &v["detections"][0];
    assert_eq!(keys(d), set(&["header", "results", "bbox", "id"]));
    assert_eq!(keys(&d["results"][0]), set(&["hypothesis", "pose"]));
    assert_eq!(keys(&d["results"][0]["hypothesis"]), set(&["class_id", "score"]));
    assert_eq!(keys(&d["results"][0]["pose"]), set(&["pose", "covariance"]));
    assert_eq!(d["results"][0]["pose"]["covariance"].as_array().unwrap().len(), 36);
    assert_eq!(keys(&d["bbox"]), set(&["center", "size"]));
    assert_eq!(keys(&d["bbox"]["center"]), set(&["position", "orientation"]));
    assert_eq!(keys(&d["bbox"]["center"]["position"]), set(&["x", "y", "z"]));
    assert_eq!(keys(&d["bbox"]["center"]["orientation"]), set(&["x", "y", "z", "w"]));
    assert_eq!(keys(&d["bbox"]["size"]), set(&["x", "y", "z"]));
    // Values.
    assert_eq!(d["header"]["frame_id"], "world");
    assert_eq!(d["results"][0]["hypothesis"]["class_id"], "cup");
    assert_eq!(d["results"][0]["hypothesis"]["score"], 0.875);
    assert_eq!(d["id"], "0");
    assert_eq!(d["bbox"]["size"], serde_json::json!({"x": 0.3, "y": 0.2, "z": 0.1}));
    assert_eq!(d["bbox"]["center"]["position"], serde_json::json!({"x": 1.0, "y": 2.0, "z": 0.5}));
    // 90 degrees about z: (0, 0, sin 45, cos 45), to the rounding of the conversion.
    let o = &d["bbox"]["center"]["orientation"];
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (k, want) in [("x", 0.0), ("y", 0.0), ("z", h), ("w", h)] {
        assert!((o[k].as_f64().unwrap() - want).abs() < 1e-15, "{k}: {o}");
    }
    assert_eq!(d["results"][0]["pose"]["pose"], d["bbox"]["center"]);
    assert_eq!(serde_json::from_value::<Detection3DArray>(v).unwrap(), array);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("detections3d.json");
    array.write(&path, false).unwrap();
    assert!(matches!(array.write(&path, false), Err(seg3d_io::IoError::OutputExists { .. })));
}

#[test]
fn stamps_from_seconds() {
    // 1305031102.175304 is stored as the nearest f64, within half an ulp of 1.3e9
    // (2^-23 s = 119 ns): the nanoseconds are 175304000 to that.
    let t = Time::from_seconds(1305031102.175304).unwrap();
    assert_eq!(t.sec, 1305031102);
    assert!(t.nanosec.abs_diff(175_304_000) <= 119, "{t:?}");
    assert_eq!(Time::from_seconds(2.5).unwrap(), Time { sec: 2, nanosec: 500_000_000 });
    assert_eq!(Time::from_seconds(-0.25).unwrap(), Time { sec: -1, nanosec: 750_000_000 });
    // Rounds up into the next second.
    assert_eq!(Time::from_seconds(0.999_999_999_9).unwrap(), Time { sec: 1, nanosec: 0 });
    assert!(Time::from_seconds(3e9).unwrap_err().to_string().contains("does not fit"));
    assert!(Time::from_seconds(f64::NAN).is_err());
}

#[test]
fn extrinsics_files() {
    let p = Path::new("extrinsics.json");
    // The module docs' two examples: the same camera, looking along the robot's x axis.
    let q = Extrinsics::parse(
        r#"{ "frame_id": "base_link", "translation_m": [0.10, 0.0, 0.45], "quaternion_xyzw": [-0.5, 0.5, -0.5, 0.5] }"#,
        p,
    )
    .unwrap();
    let m = Extrinsics::parse(
        r#"{ "frame_id": "base_link", "matrix": [[0, 0, 1, 0.10], [-1, 0, 0, 0.0], [0, -1, 0, 0.45], [0, 0, 0, 1]] }"#,
        p,
    )
    .unwrap();
    assert_eq!(q.frame_id, "base_link");
    for (a, b) in q.camera_to_frame.matrix().as_flattened().iter().zip(m.camera_to_frame.matrix().as_flattened()) {
        // Entries of R are products of +-0.5: exact.
        assert_eq!(a, b);
    }
    // A point 1 m in front of the camera is 1.1 m ahead of the robot, at the camera's height.
    assert_eq!(m.camera_to_frame.apply_point(Vector3::z()), Vector3::new(1.1, 0.0, 0.45));
    // Right of the camera is the robot's -y; down is -z.
    assert_eq!(m.camera_to_frame.apply_vector(Vector3::x()), Vector3::new(0.0, -1.0, 0.0));
    assert_eq!(m.camera_to_frame.apply_vector(Vector3::y()), Vector3::new(0.0, 0.0, -1.0));

    let err = |text: &str| Extrinsics::parse(text, p).unwrap_err().to_string();
    assert!(err(r#"{"frame_id": "b", "translation_m": [0, 0, 0]}"#).contains("give either"));
    assert!(
        err(r#"{"frame_id": "b", "translation_m": [0,0,0], "quaternion_xyzw": [0,0,0,1], "matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#)
            .contains("give either")
    );
    assert!(
        err(r#"{"frame_id": "b", "translation": [0, 0, 0], "quaternion_xyzw": [0,0,0,1]}"#).contains("unknown field")
    );
    let e = err(r#"{"frame_id": "b", "translation_m": [0, 0, 0], "quaternion_xyzw": [0, 0, 0.5, 0.5]}"#);
    assert!(e.contains("field \"quaternion_xyzw\"") && e.contains("norm 0.707"), "{e}");
    assert!(err(r#"{"frame_id": " ", "matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#).contains("is empty"));
    let e = err(r#"{"frame_id": "b", "matrix": [[1,0,0,0],[0,1,0,0],[0,0,-1,0],[0,0,0,1]]}"#);
    assert!(e.contains("not a rotation"), "{e}");
}
