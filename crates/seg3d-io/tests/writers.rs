//! PLY / PCD / report writers: round trips through independent readers
//! (ply-rs-bw, pcd-rs, and Open3D via the committed reference readback),
//! and never replacing a file unasked.
//!
//! `tests/fixtures/lift_io/cloud_*` are the files this crate writes for the
//! cloud built in `sample_cloud`; Open3D's reading of them is committed in
//! `open3d_read.json` by `tests/reference/lift_open3d_reference.py`. The
//! fixture test checks that today's writer still produces those exact
//! bytes, so Open3D's verdict applies to it. Regenerate with
//! `SEG3D_LIFT_WRITE_FIXTURES=1 cargo test -p seg3d-lift --test writers`.

#[path = "../../seg3d-lift/tests/common/mod.rs"]
mod common;

use std::path::Path;

use seg3d_core::{Camera, DepthImage, Instance, Mask, PointCloud};
use seg3d_io::{FrameReport, PcdFormat, PlyFormat, write_pcd, write_ply};
use seg3d_lift::{LiftConfig, lift_frame};

/// 257 points covering signs, magnitudes from 1e-7 to 1e3, and every
/// colour byte value on some channel.
fn sample_cloud() -> PointCloud {
    let mut rng = common::Rng::new(42);
    let mut points = Vec::new();
    let mut colors = Vec::new();
    for i in 0..257u32 {
        let scale = 10f64.powi((i % 11) as i32 - 7);
        let p = [0, 1, 2].map(|_| ((rng.uniform() * 2.0 - 1.0) * scale) as f32);
        points.push(p);
        colors.push([(i % 256) as u8, (255 - i % 256) as u8, (rng.next_u64() % 256) as u8]);
    }
    PointCloud::new(points, Some(colors)).unwrap()
}

const FILES: [(&str, Option<PlyFormat>, Option<PcdFormat>); 4] = [
    ("cloud_binary.ply", Some(PlyFormat::BinaryLittleEndian), None),
    ("cloud_ascii.ply", Some(PlyFormat::Ascii), None),
    ("cloud_binary.pcd", None, Some(PcdFormat::Binary)),
    ("cloud_ascii.pcd", None, Some(PcdFormat::Ascii)),
];

fn write(path: &Path, cloud: &PointCloud, ply: Option<PlyFormat>, pcd: Option<PcdFormat>, overwrite: bool) {
    match (ply, pcd) {
        (Some(f), _) => write_ply(path, cloud, f, overwrite).unwrap(),
        (_, Some(f)) => write_pcd(path, cloud, f, overwrite).unwrap(),
        _ => unreachable!(),
    }
}

fn read_ply(path: &Path) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    use ply_rs_bw::ply::Property;
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let mut f = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let ply = parser.read_ply(&mut f).unwrap();
    let mut pts = Vec::new();
    let mut cols = Vec::new();
    for v in &ply.payload["vertex"] {
        let fl = |k: &str| match v[k] {
            Property::Float(x) => x,
            ref other => panic!("{k} is {other:?}"),
        };
        let uc = |k: &str| match v.get(k) {
            Some(Property::UChar(x)) => Some(*x),
            None => None,
            other => panic!("{k} is {other:?}"),
        };
        pts.push([fl("x"), fl("y"), fl("z")]);
        if let (Some(r), Some(g), Some(b)) = (uc("red"), uc("green"), uc("blue")) {
            cols.push([r, g, b]);
        }
    }
    (pts, cols)
}

fn read_pcd(path: &Path) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    use pcd_rs::Field;
    let reader = pcd_rs::DynReader::open(path).unwrap();
    let mut pts = Vec::new();
    let mut cols = Vec::new();
    for rec in reader {
        let rec = rec.unwrap();
        let f = |i: usize| match &rec.0[i] {
            Field::F32(v) => v[0],
            other => panic!("field {i} is {other:?}"),
        };
        pts.push([f(0), f(1), f(2)]);
        if let Some(field) = rec.0.get(3) {
            let packed = match field {
                Field::F32(v) => v[0].to_bits(),
                Field::U32(v) => v[0],
                other => panic!("rgb is {other:?}"),
            };
            cols.push([(packed >> 16) as u8, (packed >> 8) as u8, packed as u8]);
        }
    }
    (pts, cols)
}

fn read_back(name: &str, path: &Path) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    if name.ends_with(".ply") { read_ply(path) } else { read_pcd(path) }
}

#[test]
fn round_trip_through_independent_readers() {
    let cloud = sample_cloud();
    let dir = tempfile::tempdir().unwrap();
    for (name, ply, pcd) in FILES {
        let path = dir.path().join(name);
        write(&path, &cloud, ply, pcd, false);
        let (pts, cols) = read_back(name, &path);
        assert_eq!(pts.as_slice(), cloud.points(), "{name}: points differ");
        assert_eq!(Some(cols.as_slice()), cloud.colors(), "{name}: colours differ");
    }
}

#[test]
fn clouds_without_colour_round_trip() {
    let cloud = PointCloud::new(vec![[1.0, -2.5, 3.25], [0.0, 1e-7, 1e3]], None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (name, ply, pcd) in FILES {
        let path = dir.path().join(name);
        write(&path, &cloud, ply, pcd, false);
        let (pts, cols) = read_back(name, &path);
        assert_eq!(pts.as_slice(), cloud.points(), "{name}");
        assert!(cols.is_empty(), "{name}: colours appeared");
    }
}

#[test]
fn writer_output_matches_the_files_open3d_read() {
    let cloud = sample_cloud();
    let io = common::fixtures().join("lift_io");
    let regenerate = std::env::var_os("SEG3D_LIFT_WRITE_FIXTURES").is_some();
    if regenerate {
        std::fs::create_dir_all(&io).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let o3d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(io.join("open3d_read.json")).unwrap_or_else(|_| {
            assert!(regenerate, "tests/fixtures/lift_io/open3d_read.json is missing");
            "{}".into()
        }))
        .unwrap();
    for (name, ply, pcd) in FILES {
        if regenerate {
            write(&io.join(name), &cloud, ply, pcd, true);
            eprintln!("wrote {}", io.join(name).display());
            continue;
        }
        let path = dir.path().join(name);
        write(&path, &cloud, ply, pcd, false);
        let ours = std::fs::read(&path).unwrap();
        let committed = std::fs::read(io.join(name)).unwrap();
        assert!(ours == committed, "{name}: writer output differs from the committed fixture");
        // What Open3D 0.20 read from that file.
        let entry = &o3d[name];
        let pts: Vec<[f64; 3]> = serde_json::from_value(entry["points"].clone()).unwrap();
        let cols: Vec<[u8; 3]> = serde_json::from_value(entry["colors"].clone()).unwrap();
        assert_eq!(pts.len(), cloud.len(), "{name}: Open3D read {} points", pts.len());
        for (a, b) in pts.iter().zip(cloud.points()) {
            assert_eq!(a.map(|c| c as f32), *b, "{name}: Open3D read a different point");
        }
        assert_eq!(Some(cols.as_slice()), cloud.colors(), "{name}: Open3D read different colours");
    }
}

#[test]
fn writers_never_replace_a_file_unasked() {
    let cloud = sample_cloud();
    let dir = tempfile::tempdir().unwrap();
    for (name, ply, pcd) in FILES {
        let path = dir.path().join(name);
        std::fs::write(&path, b"precious").unwrap();
        let err = match (ply, pcd) {
            (Some(f), _) => write_ply(&path, &cloud, f, false),
            (_, Some(f)) => write_pcd(&path, &cloud, f, false),
            _ => unreachable!(),
        }
        .unwrap_err();
        assert!(matches!(err, seg3d_io::IoError::OutputExists { .. }), "{err}");
        assert!(err.to_string().contains("overwrite"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"precious");
        write(&path, &cloud, ply, pcd, true);
        assert_eq!(read_back(name, &path).0.len(), cloud.len());
    }
}

#[test]
fn report_round_trips_and_names_every_count() {
    let camera = Camera::pinhole(40, 30, 40.0, 40.0, 19.5, 14.5);
    let depth: Vec<f32> = (0..30 * 40).map(|i| if (10..20).contains(&(i % 40)) { 1.0 } else { 2.0 }).collect();
    let depth = DepthImage::from_metres(40, 30, depth).unwrap();
    let instances = vec![
        Instance {
            mask: Mask::from_fn(40, 30, |u, v| (10..20).contains(&u) && (5..25).contains(&v)),
            class_name: "post".into(),
            score: 0.75,
            bbox: Some([10.0, 5.0, 20.0, 25.0]),
            label: None,
        },
        Instance {
            mask: Mask::from_fn(40, 30, |_, _| false),
            class_name: "ghost".into(),
            score: 0.5,
            bbox: None,
            label: None,
        },
    ];
    let frame = lift_frame(&camera, &depth, None, &instances, &LiftConfig::default()).unwrap();
    let report = FrameReport::of(&frame);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("report.json");
    report.write(&path, false).unwrap();
    assert!(matches!(report.write(&path, false), Err(seg3d_io::IoError::OutputExists { .. })));
    let text = std::fs::read_to_string(&path).unwrap();
    let back: FrameReport = serde_json::from_str(&text).unwrap();
    assert_eq!(back, report);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let post = &v["instances"][0];
    assert_eq!(post["class_name"], "post");
    assert_eq!(post["bbox"], serde_json::json!([10.0, 5.0, 20.0, 25.0]));
    // 10x20 mask, eroded 2 px: 6x16 points.
    assert_eq!(post["counts"]["mask_pixels"], 200);
    assert_eq!(post["counts"]["eroded_pixels"], 200 - 96);
    assert_eq!(post["counts"]["points"], 96);
    assert_eq!(post["measurements"]["point_count"], 96);
    assert_eq!(v["instances"][1]["empty"], "empty_mask");
    assert!(v["instances"][1]["measurements"].is_null());
    assert_eq!(v["background"]["counts"]["points"], 40 * 30 - 16 * 26);
    assert_eq!(v["config"]["filter"]["kind"], "mad");
}
