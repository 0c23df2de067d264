//! What `seg3d run` and `seg3d detect` write for the tools downstream: masks as COCO RLE in
//! the JSON files and one COCO results file per set (read back by seg3d-eval and `seg3d
//! eval`), `instances.png` and the mask PNGs, `scene.ply` and `detections3d.json`, several
//! images with one model load, and the world and robot frames of `--poses` / `--extrinsics`
//! with their errors.

#[path = "common/cli.rs"]
mod cli;

use std::path::{Path, PathBuf};

use cli::{fails_with, json, ok, s, seg3d, text};
use seg3d_core::nalgebra::Vector3;
use seg3d_core::{CocoRle, RigidTransform};
use serde_json::Value;

/// The shipped synthetic-scene model.
fn model() -> String {
    seg3d_testkit::repo_root().join("models/d2_synth_prn_r18n.safetensors").display().to_string()
}

/// Two synthetic scenes (640x480, the shipped model's classes) in `dir`.
fn scenes(dir: &Path) -> [PathBuf; 2] {
    ok(&seg3d(&["synth", "--out", &s(dir), "--count", "2"]));
    [dir.join("scene_0000"), dir.join("scene_0001")]
}

/// A PLY's header lines and its vertices, each property as f64 (binary little endian or ASCII;
/// float, uchar and int properties).
fn read_ply(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").expect("PLY header ends") + 11;
    let header: Vec<String> = std::str::from_utf8(&bytes[..end]).unwrap().lines().map(str::to_string).collect();
    let n: usize = header.iter().find_map(|l| l.strip_prefix("element vertex ")).unwrap().parse().unwrap();
    let props: Vec<&str> =
        header.iter().filter_map(|l| l.strip_prefix("property ")).map(|p| p.split(' ').next().unwrap()).collect();
    let mut body = &bytes[end..];
    let mut rows = Vec::with_capacity(n);
    if header.iter().any(|l| l == "format ascii 1.0") {
        for line in std::str::from_utf8(body).unwrap().lines().take(n) {
            rows.push(line.split_whitespace().map(|v| v.parse().unwrap()).collect());
        }
    } else {
        for _ in 0..n {
            let mut row = Vec::with_capacity(props.len());
            for p in &props {
                let (v, size) = match *p {
                    "float" => (f32::from_le_bytes(body[..4].try_into().unwrap()) as f64, 4),
                    "uchar" => (body[0] as f64, 1),
                    "int" => (i32::from_le_bytes(body[..4].try_into().unwrap()) as f64, 4),
                    other => panic!("{}: unexpected property type {other}", path.display()),
                };
                row.push(v);
                body = &body[size..];
            }
            rows.push(row);
        }
        assert!(body.is_empty(), "{}: {} bytes after the vertices", path.display(), body.len());
    }
    (header, rows)
}

fn rle(v: &Value) -> CocoRle {
    serde_json::from_value(v.clone()).expect("a COCO RLE object")
}

fn labels(path: &Path) -> (u32, u32, Vec<u16>) {
    let img = image::open(path).unwrap();
    assert_eq!(img.color(), image::ColorType::L16, "{}: 16-bit grey", path.display());
    (img.width(), img.height(), img.to_luma16().into_raw())
}

// Long on purpose (issue 27): one run of the binary over several frames, then each of its
// outputs read back in turn (masks, scene, boxes, the results file eval reads); split up, every
// part would rerun the model or pass the whole folder around.
#[test]
fn run_on_several_frames_writes_masks_scene_boxes_and_one_results_file_that_eval_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let [a, b] = scenes(&tmp.path().join("set"));
    let out = tmp.path().join("out");
    let o = seg3d(&[
        "run",
        "--color",
        &s(&a.join("color.png")),
        &s(&b.join("color.png")),
        "--depth",
        &s(&a.join("depth.png")),
        &s(&b.join("depth.png")),
        "--camera",
        &s(&a.join("camera.json")),
        "--weights",
        &model(),
        "--out",
        &s(&out),
        "--results",
        "coco",
        "--mask-pngs",
    ]);
    ok(&o);
    let t = text(&o);
    assert_eq!(t.matches("loaded ").count(), 1, "one model load:\n{t}");
    assert!(t.contains("2/2 frames") && t.contains("2 of 2 frames written"), "progress line:\n{t}");

    let results = seg3d_eval::read_results(&out.join("results.json")).unwrap();
    let mut total = 0;
    // The colour files are both `color.png`: the folders are named `<scene>_color`.
    for (image_id, scene) in [a, b].iter().enumerate() {
        let dir = out.join(format!("{}_color", scene.file_name().unwrap().to_string_lossy()));
        let report = json(&dir.join("report.json"));
        let dets = report["detections"].as_array().unwrap();
        let lifted = report["lift"]["instances"].as_array().unwrap();
        assert!(!dets.is_empty(), "the shipped model finds the synthetic objects");
        let mine: Vec<_> = results.iter().filter(|r| r.image_id == image_id as u64).collect();
        assert_eq!(mine.len(), dets.len(), "one result per detection of image {image_id}");
        let (w, h, label) = labels(&dir.join("instances.png"));
        assert_eq!((w, h), (640, 480));
        let mut masks = Vec::new();
        for (i, (d, r)) in dets.iter().zip(&mine).enumerate() {
            // The RLE is in the original image's pixels and holds exactly mask_area pixels.
            let m = rle(&d["segmentation"]);
            assert_eq!((m.height(), m.width()), (480, 640));
            assert_eq!(m.area(), d["mask_area"].as_u64().unwrap(), "detection {i}");
            // The results file carries the same mask, class, score and the box as x, y, w, h.
            let seg = r.segmentation.as_ref().unwrap();
            assert_eq!(seg.counts(), m.counts(), "detection {i}");
            assert_eq!(r.category_id as u64, d["category_id"].as_u64().unwrap());
            // report.json writes the f32 score and corners in their shortest form; parsed back to
            // f32 they are the values the results file widened to f64.
            assert_eq!(r.score, d["score"].as_f64().unwrap() as f32 as f64);
            let bb: Vec<f32> = d["bbox"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
            let xywh = [bb[0], bb[1], bb[2] - bb[0], bb[3] - bb[1]].map(f64::from);
            assert_eq!(r.bbox.unwrap(), xywh, "detection {i}: box as x, y, w, h");
            // The mask PNG decodes to the same mask.
            let class = d["class_name"].as_str().unwrap();
            let png = seg3d_io::read_mask_png(dir.join(format!("mask_{i:02}_{class}.png"))).unwrap();
            assert_eq!(png, m.decode(), "mask_{i:02}_{class}.png");
            masks.push(m.decode());
        }
        // instances.png: a pixel labelled i + 1 is in mask i, and every masked pixel is labelled
        // with its highest-scored mask (the detections are in score order).
        for (k, &l) in label.iter().enumerate() {
            let first = masks.iter().position(|m| m.as_slice()[k]);
            assert_eq!(l as usize, first.map_or(0, |i| i + 1), "label of pixel {k}");
        }
        // scene.ply: every cloud, each point labelled with its instance and category.
        let (header, rows) = read_ply(&dir.join("scene.ply"));
        assert!(header.iter().any(|l| l == "comment frame_id camera"), "{header:?}");
        assert!(
            header.iter().any(|l| l == "property int instance") && header.iter().any(|l| l == "property int class")
        );
        let (ci, cc) = (rows[0].len() - 2, rows[0].len() - 1);
        let bg = rows.iter().filter(|r| r[ci] == 0.0).count() as u64;
        assert_eq!(bg, report["lift"]["background"]["counts"]["points"].as_u64().unwrap());
        for (i, (inst, d)) in lifted.iter().zip(dets).enumerate() {
            let pts: Vec<_> = rows.iter().filter(|r| r[ci] == (i + 1) as f64).collect();
            assert_eq!(pts.len() as u64, inst["counts"]["points"].as_u64().unwrap(), "instance {i}");
            assert!(pts.iter().all(|r| r[cc] == d["category_id"].as_f64().unwrap()), "class of instance {i}");
        }
        // detections3d.json: vision_msgs layout, camera frame, the support-plane box where the
        // size was measured (its z side is the measured height).
        let d3 = json(&dir.join("detections3d.json"));
        assert_eq!(d3["header"]["frame_id"], "camera");
        let boxes = d3["detections"].as_array().unwrap();
        assert_eq!(boxes.len(), lifted.iter().filter(|l| !l["measurements"].is_null()).count());
        for bx in boxes {
            let i: usize = bx["id"].as_str().unwrap().parse().unwrap();
            assert_eq!(bx["results"][0]["hypothesis"]["class_id"], lifted[i]["class_name"]);
            let q = &bx["bbox"]["center"]["orientation"];
            let norm: f64 = ["x", "y", "z", "w"].iter().map(|k| q[k].as_f64().unwrap().powi(2)).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9, "unit quaternion: {norm}");
            if let Some(hmm) = lifted[i]["size"]["height"]["value_mm"].as_f64() {
                assert!((bx["bbox"]["size"]["z"].as_f64().unwrap() - hmm * 1e-3).abs() < 1e-12, "box {i} height");
            }
        }
        assert!(std::fs::read_to_string(dir.join("viewer.html")).unwrap().contains("<html"));
        total += dets.len();
    }
    assert_eq!(results.len(), total);

    // `seg3d eval` scores the results file against the scenes' ground truth.
    let eval_out = tmp.path().join("eval.json");
    ok(&seg3d(&[
        "eval",
        "--scenes",
        &s(&tmp.path().join("set")),
        "--predictions",
        &s(&out.join("results.json")),
        "--out",
        &s(&eval_out),
    ]));
    let e = json(&eval_out);
    assert_eq!(e["predictions"].as_u64().unwrap() as usize, total);
    assert!(e["segm"]["stats"][1].as_f64().unwrap() > 0.0, "AP50 of the shipped model on its own kind of scene");
}

#[test]
fn detect_takes_a_folder_of_images_with_one_results_file_and_refuses_an_empty_one() {
    let tmp = tempfile::tempdir().unwrap();
    let [a, b] = scenes(&tmp.path().join("set"));
    let images = tmp.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::copy(a.join("color.png"), images.join("first.png")).unwrap();
    std::fs::copy(b.join("color.png"), images.join("second.png")).unwrap();
    std::fs::write(images.join("notes.txt"), b"not an image").unwrap();
    let out = tmp.path().join("det");
    let o = seg3d(&["detect", "--images", &s(&images), "--weights", &model(), "--out", &s(&out), "--results", "coco"]);
    ok(&o);
    assert_eq!(text(&o).matches("loaded ").count(), 1);
    let results = seg3d_eval::read_results(&out.join("results.json")).unwrap();
    for (id, name) in ["first", "second"].iter().enumerate() {
        let report = json(&out.join(name).join("detections.json"));
        let dets = report["detections"].as_array().unwrap();
        assert_eq!(results.iter().filter(|r| r.image_id == id as u64).count(), dets.len(), "{name}");
        for d in dets {
            assert_eq!(rle(&d["segmentation"]).area(), d["mask_area"].as_u64().unwrap());
        }
        let (w, h, _) = labels(&out.join(name).join("instances.png"));
        assert_eq!((w, h), (640, 480));
        assert!(out.join(name).join("overlay.png").is_file());
    }

    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    fails_with(
        &["detect", "--images", &s(&empty), "--weights", &model(), "--out", &s(&tmp.path().join("e"))],
        2,
        "holds no images",
    );
}

/// A sequence folder of the two scenes (color/0000.png, ...), for pose files by frame index.
fn sequence(dir: &Path, scenes: &[PathBuf; 2], names: [&str; 2]) {
    std::fs::create_dir_all(dir.join("color")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    for (scene, name) in scenes.iter().zip(names) {
        std::fs::copy(scene.join("color.png"), dir.join("color").join(format!("{name}.png"))).unwrap();
        std::fs::copy(scene.join("depth.png"), dir.join("depth").join(format!("{name}.png"))).unwrap();
    }
}

/// Points of a cloud file (x, y, z).
fn points(path: &Path) -> Vec<[f64; 3]> {
    read_ply(path).1.iter().map(|r| [r[0], r[1], r[2]]).collect()
}

// Long on purpose (issue 27): one run in the world and robot frames checked output by output
// against the camera frame's, then the bad pose files, each against the same inputs.
#[test]
fn poses_and_extrinsics_write_world_and_robot_frames_and_bad_pose_files_fail_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = scenes(&tmp.path().join("set"));
    let seq = tmp.path().join("seq");
    sequence(&seq, &sc, ["0000", "0001"]);
    // trajectory.log: frame 0 turned 90 degrees about z and moved; frame 1 only moved.
    let log = tmp.path().join("trajectory.log");
    std::fs::write(
        &log,
        "0 0 1\n0 -1 0 1.5\n1 0 0 -2\n0 0 1 0.25\n0 0 0 1\n1 1 2\n1 0 0 0.1\n0 1 0 0.2\n0 0 1 0.3\n0 0 0 1\n",
    )
    .unwrap();
    let extrinsics = tmp.path().join("extrinsics.json");
    std::fs::write(
        &extrinsics,
        r#"{"frame_id": "base_link", "translation_m": [0.10, 0.0, 0.45], "quaternion_xyzw": [-0.5, 0.5, -0.5, 0.5]}"#,
    )
    .unwrap();
    let out = tmp.path().join("out");
    let cam = s(&sc[0].join("camera.json"));
    let o = seg3d(&[
        "run",
        "--sequence",
        &s(&seq),
        "--camera",
        &cam,
        "--weights",
        &model(),
        "--out",
        &s(&out),
        "--poses",
        &s(&log),
        "--extrinsics",
        &s(&extrinsics),
    ]);
    ok(&o);
    let worlds = [
        RigidTransform::from_matrix([
            [0.0, -1.0, 0.0, 1.5],
            [1.0, 0.0, 0.0, -2.0],
            [0.0, 0.0, 1.0, 0.25],
            [0.0, 0.0, 0.0, 1.0],
        ]),
        RigidTransform::from_matrix([
            [1.0, 0.0, 0.0, 0.1],
            [0.0, 1.0, 0.0, 0.2],
            [0.0, 0.0, 1.0, 0.3],
            [0.0, 0.0, 0.0, 1.0],
        ]),
    ];
    let robot = RigidTransform::from_quaternion(Vector3::new(0.10, 0.0, 0.45), [-0.5, 0.5, -0.5, 0.5]).unwrap();
    for (frame, world) in ["0000", "0001"].iter().zip(worlds) {
        let world = world.unwrap();
        let dir = out.join(frame);
        let report = json(&dir.join("report.json"));
        let frames = report["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0]["frame_id"], "world");
        assert_eq!(frames[1]["frame_id"], "base_link");
        for (f, t, id) in [(&frames[0], world, "world"), (&frames[1], robot, "base_link")] {
            let cam_files = report["instance_files"].as_array().unwrap();
            let files = f["instance_files"].as_array().unwrap();
            assert_eq!(files.len(), cam_files.len());
            for (k, (cf, ff)) in cam_files.iter().zip(files).enumerate() {
                let ff = ff.as_str().unwrap();
                assert!(ff.ends_with(&format!(".{id}.ply")), "{ff}");
                let (header, _) = read_ply(&dir.join(ff));
                assert!(header.contains(&format!("comment frame_id {id}")), "{ff}: {header:?}");
                let (cp, fp) = (points(&dir.join(cf.as_str().unwrap())), points(&dir.join(ff)));
                assert_eq!(cp.len(), fp.len());
                // Each point is moved in f64 from its f32 camera coordinates and stored as f32:
                // off by at most half an f32 ulp, 2.4e-7 m for coordinates below 4 m (the
                // scenes are within 4 m of the camera, the transforms move them by < 3 m:
                // below 8 m, 4.8e-7 m), so 1e-6 m bounds it.
                for (p, q) in cp.iter().zip(&fp) {
                    let want = t.apply_point(Vector3::from(*p));
                    for k in 0..3 {
                        assert!((want[k] - q[k]).abs() < 1e-6, "{ff}: {q:?} vs {want:?}");
                    }
                }
                // The centroid in this frame is the camera centroid moved (rigid motions
                // commute with the mean), to f64 rounding of metre-sized sums (1e-9).
                let c = report["lift"]["instances"][k]["measurements"]["centroid"]
                    .as_array()
                    .map(|c| [0, 1, 2].map(|j| c[j].as_f64().unwrap()));
                if let Some(c) = c {
                    let got = &f["instances"][k]["centroid"];
                    let want = t.apply_point(Vector3::from(c));
                    for j in 0..3 {
                        assert!((got[j].as_f64().unwrap() - want[j]).abs() < 1e-9, "centroid {k} in {id}");
                    }
                }
            }
            let d3 = json(&dir.join(f["detections3d_file"].as_str().unwrap()));
            assert_eq!(d3["header"]["frame_id"], id);
            let cam_boxes = json(&dir.join("detections3d.json"));
            for (bw, bc) in d3["detections"].as_array().unwrap().iter().zip(cam_boxes["detections"].as_array().unwrap())
            {
                let p = |b: &Value| ["x", "y", "z"].map(|k| b["bbox"]["center"]["position"][k].as_f64().unwrap());
                let want = t.apply_point(Vector3::from(p(bc)));
                let got = p(bw);
                for j in 0..3 {
                    assert!((got[j] - want[j]).abs() < 1e-9, "box centre in {id}");
                }
                assert_eq!(bw["bbox"]["size"], bc["bbox"]["size"], "a rigid motion keeps the box's size");
            }
            let (header, rows) = read_ply(&dir.join(f["scene_file"].as_str().unwrap()));
            assert!(header.contains(&format!("comment frame_id {id}")));
            assert_eq!(rows.len(), read_ply(&dir.join("scene.ply")).1.len());
        }
    }

    // TUM poses matched by timestamp: frames named by their capture time; no pose near one.
    let tum_seq = tmp.path().join("tum");
    sequence(&tum_seq, &sc, ["1305031102.175304", "1305031102.211214"]);
    let gt = tmp.path().join("groundtruth.txt");
    std::fs::write(&gt, "# timestamp tx ty tz qx qy qz qw\n1305031102.1753 1 2 3 0 0 0 1\n").unwrap();
    let color = s(&tum_seq.join("color/1305031102.211214.png"));
    let depth = s(&tum_seq.join("depth/1305031102.211214.png"));
    let weights = model();
    let base = ["run", "--color", &color, "--depth", &depth, "--camera", &cam, "--weights", &weights];
    let run = |extra: &[&str], out: &str| {
        let mut v: Vec<String> = base.iter().map(|a| a.to_string()).collect();
        v.extend(["--out".to_string(), s(&tmp.path().join(out))]);
        v.extend(extra.iter().map(|a| a.to_string()));
        v
    };
    let args = run(&["--poses", &s(&gt)], "tum_far");
    fails_with(&args.iter().map(String::as_str).collect::<Vec<_>>(), 2, "--max-time-difference-s");
    // The same frame with a tolerance that reaches the pose (0.0359 s away) is written in the world frame.
    let args = run(&["--poses", &s(&gt), "--max-time-difference-s", "0.05"], "tum_near");
    ok(&seg3d(&args.iter().map(String::as_str).collect::<Vec<_>>()));
    let report = json(&tmp.path().join("tum_near/report.json"));
    assert_eq!(report["frames"][0]["camera_to_frame"]["translation"], serde_json::json!([1.0, 2.0, 3.0]));
    let d3 = json(&tmp.path().join("tum_near/detections3d.world.json"));
    assert_eq!(d3["header"]["stamp"]["sec"], 1305031102);

    // A quaternion that is not a unit one.
    let bad = tmp.path().join("bad_groundtruth.txt");
    std::fs::write(&bad, "1305031102.2112 1 2 3 0 0 0 2\n").unwrap();
    let args = run(&["--poses", &s(&bad)], "bad_q");
    fails_with(&args.iter().map(String::as_str).collect::<Vec<_>>(), 2, "has norm 2");
}
