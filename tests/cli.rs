//! The `seg3d` binary end to end: every output of `run` written and valid, the same instances
//! on flex and wgpu, the other subcommands, sequences, and each bad input giving its message
//! and documented exit code.

#[path = "common/cli.rs"]
mod cli;

use std::path::{Path, PathBuf};

use cli::{fails_with, json, ok, s, seg3d, text};
use serde_json::Value;

fn sample(name: &str) -> String {
    seg3d_testkit::repo_root().join("data/sample").join(name).display().to_string()
}

fn fixture(name: &str) -> String {
    seg3d_testkit::fixture_path(name).display().to_string()
}

/// The vertex count of a PLY file, after checking that the header is well formed and the body
/// has exactly the bytes it announces (binary, xyz float + rgb uchar = 15 bytes a vertex).
fn ply_vertices(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").expect("PLY header ends") + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"), "{}: {header}", path.display());
    let n: usize =
        header.lines().find_map(|l| l.strip_prefix("element vertex ")).expect("vertex element").trim().parse().unwrap();
    for p in ["property float x", "property float y", "property float z", "property uchar red"] {
        assert!(header.contains(p), "{}: header lacks `{p}`", path.display());
    }
    assert_eq!(bytes.len() - end, n * 15, "{}: body size", path.display());
    n
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display()));
    (img.width(), img.height())
}

/// Checks every file of a `run` output folder against `report.json`; returns the report.
fn check_run_outputs(dir: &Path, size: (u32, u32)) -> Value {
    let report = json(&dir.join("report.json"));
    let dets = report["detections"].as_array().expect("detections");
    let lifted = report["lift"]["instances"].as_array().expect("lift.instances");
    let files = report["instance_files"].as_array().expect("instance_files");
    assert_eq!(dets.len(), lifted.len());
    assert_eq!(files.len(), lifted.len());
    for (i, (inst, file)) in lifted.iter().zip(files).enumerate() {
        let name = file.as_str().unwrap();
        let class = inst["class_name"].as_str().unwrap();
        assert_eq!(name, format!("object_{i:02}_{class}.ply"));
        assert_eq!(ply_vertices(&dir.join(name)), inst["counts"]["points"].as_u64().unwrap() as usize, "{name}");
    }
    let bg = ply_vertices(&dir.join("background.ply"));
    assert_eq!(bg, report["lift"]["background"]["counts"]["points"].as_u64().unwrap() as usize);
    assert!(bg > 0, "the background has points");
    for img in ["overlay.png", "depth.png", "instances.png"] {
        assert_eq!(png_size(&dir.join(img)), size, "{img}");
    }
    assert_eq!(png_size(&dir.join("view.png")), (2 * size.0, 2 * size.1), "view.png is twice the image's size");
    for file in ["scene.ply", "detections3d.json", "viewer.html"] {
        assert!(dir.join(file).is_file(), "{file} written");
    }
    for stage in ["read_ms", "detect_ms", "lift_ms", "write_ms"] {
        assert!(report["timings_ms"][stage].is_number(), "timing {stage}");
    }
    report
}

#[test]
fn run_on_the_tum_frame_writes_every_output() {
    let tum = seg3d_testkit::frame_dir("tum_desk");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = seg3d(&[
        "run",
        "--color",
        &s(&tum.join("color.png")),
        "--depth",
        &s(&tum.join("depth.png")),
        "--camera",
        &s(&tum.join("camera.json")),
        "--weights",
        &fixture("tv_r18n.safetensors"),
        "--out",
        &s(&out),
        "--max-detections",
        "6",
    ]);
    ok(&o);
    let report = check_run_outputs(&out, (640, 480));
    let n = report["detections"].as_array().unwrap().len();
    assert!(n > 0 && n <= 6, "{n} detections");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("size W x H x D (mm) on the support plane") && stdout.contains("timings:"), "{stdout}");
    // Exactly the files the report names, plus the background, scene, boxes, report, viewer
    // and the four images.
    let count = std::fs::read_dir(&out).unwrap().count();
    assert_eq!(count, n + 9);
}

/// The sample frame at its own size (`--min-size 240`: no upscaling to 800), so that the
/// software Vulkan run stays short.
fn run_sample(backend: &str, out: &Path) -> Value {
    let o = seg3d(&[
        "run",
        "--color",
        &sample("color.png"),
        "--depth",
        &sample("depth.png"),
        "--camera",
        &sample("camera.json"),
        "--weights",
        &fixture("d2_prn.safetensors"),
        "--out",
        &s(out),
        "--backend",
        backend,
        // In the gap between the 14th (0.131) and 15th (0.118) score: the same set on both.
        "--score-thresh",
        "0.125",
        "--min-size",
        "240",
        "--format",
        "ply",
    ]);
    ok(&o);
    check_run_outputs(out, (320, 240))
}

#[test]
fn flex_and_wgpu_find_the_same_instances_on_the_sample_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let flex = run_sample("flex", &tmp.path().join("flex"));
    let wgpu = run_sample("wgpu", &tmp.path().join("wgpu"));
    let (a, b) = (flex["detections"].as_array().unwrap(), wgpu["detections"].as_array().unwrap());
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len(), "detection count");
    let (la, lb) = (flex["lift"]["instances"].as_array().unwrap(), wgpu["lift"]["instances"].as_array().unwrap());
    for i in 0..a.len() {
        assert_eq!(a[i]["class_name"], b[i]["class_name"], "class of {i}");
        let sa = a[i]["score"].as_f64().unwrap();
        let sb = b[i]["score"].as_f64().unwrap();
        assert!((sa - sb).abs() < 1e-3, "score of {i}: {sa} vs {sb}");
        for k in 0..4 {
            let (x, y) = (a[i]["bbox"][k].as_f64().unwrap(), b[i]["bbox"][k].as_f64().unwrap());
            assert!((x - y).abs() < 0.5, "box of {i}: {} vs {}", a[i]["bbox"], b[i]["bbox"]);
        }
        let (ma, mb) = (a[i]["mask_area"].as_f64().unwrap(), b[i]["mask_area"].as_f64().unwrap());
        assert!((ma - mb).abs() <= 0.02 * ma.max(mb) + 2.0, "mask area of {i}: {ma} vs {mb}");
        let (pa, pb) = (la[i]["counts"]["points"].as_f64().unwrap(), lb[i]["counts"]["points"].as_f64().unwrap());
        assert!((pa - pb).abs() <= 0.02 * pa.max(pb) + 2.0, "points of {i}: {pa} vs {pb}");
    }
}

#[test]
fn detect_writes_json_and_overlay() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("det");
    let o = seg3d(&[
        "detect",
        "--color",
        &sample("color.png"),
        "--weights",
        &fixture("d2_prn.safetensors"),
        "--out",
        &s(&out),
        "--max-detections",
        "3",
        "--classes",
        "cup,bottle",
    ]);
    ok(&o);
    let report = json(&out.join("detections.json"));
    let dets = report["detections"].as_array().unwrap();
    assert!(!dets.is_empty() && dets.len() <= 3);
    assert!(dets.iter().all(|d| d["class_name"] == "cup" || d["class_name"] == "bottle"));
    assert_eq!(png_size(&out.join("overlay.png")), (320, 240));
}

// Long on purpose (issue 27): the same instances given as a label image and as mask files, run
// and compared in turn; split up, the comparison would need both runs passed around.
#[test]
fn lift_takes_a_label_image_or_mask_files() {
    let tmp = tempfile::tempdir().unwrap();
    // Two rectangles: the red box and the yellow cylinder of the sample scene.
    let mut labels = image::GrayImage::new(320, 240);
    for (x, y, p) in labels.enumerate_pixels_mut() {
        p.0[0] = if (30..100).contains(&x) && (95..150).contains(&y) {
            1
        } else if (128..158).contains(&x) && (95..150).contains(&y) {
            2
        } else {
            0
        };
    }
    let label_png = tmp.path().join("labels.png");
    labels.save(&label_png).unwrap();
    let out = tmp.path().join("lift");
    let o = seg3d(&[
        "lift",
        "--color",
        &sample("color.png"),
        "--depth",
        &sample("depth.png"),
        "--camera",
        &sample("camera.json"),
        "--labels",
        &s(&label_png),
        "--class-names",
        "box,can",
        "--format",
        "pcd",
    ]);
    assert_eq!(o.status.code(), Some(2), "--out is required: {}", text(&o));
    let o = seg3d(&[
        "lift",
        "--color",
        &sample("color.png"),
        "--depth",
        &sample("depth.png"),
        "--camera",
        &sample("camera.json"),
        "--labels",
        &s(&label_png),
        "--class-names",
        "box,can",
        "--format",
        "pcd",
        "--out",
        &s(&out),
    ]);
    ok(&o);
    let report = json(&out.join("report.json"));
    assert!(report["detections"].is_null());
    let inst = report["lift"]["instances"].as_array().unwrap();
    assert_eq!(inst.len(), 2);
    assert_eq!(inst[0]["class_name"], "box");
    assert!(inst[0]["counts"]["points"].as_u64().unwrap() > 1000);
    let pcd = std::fs::read(out.join("object_00_box.pcd")).unwrap();
    assert!(pcd.starts_with(b"# .PCD v0.7"), "PCD header");
    assert!(out.join("object_01_can.pcd").is_file() && out.join("background.pcd").is_file());

    // One PNG per instance; the class comes from the file name.
    let mask = image::GrayImage::from_fn(320, 240, |x, y| image::Luma([((x < 100 && y > 95 && y < 150) as u8) * 255]));
    let mask_png = tmp.path().join("red_box.png");
    mask.save(&mask_png).unwrap();
    let out2 = tmp.path().join("lift2");
    let o = seg3d(&[
        "lift",
        "--color",
        &sample("color.png"),
        "--depth",
        &sample("depth.png"),
        "--camera",
        &sample("camera.json"),
        "--mask",
        &s(&mask_png),
        "--out",
        &s(&out2),
        "--filter",
        "mean-band",
        "--band",
        "0.2",
    ]);
    ok(&o);
    assert!(ply_vertices(&out2.join("object_00_red_box.ply")) > 1000);
}

#[test]
fn inspect_summarises_weights() {
    let o = seg3d(&["inspect", &fixture("d2_prn.safetensors")]);
    ok(&o);
    let t = text(&o);
    for want in ["tensors:     311", "parameters:", "F32", "PointRend", "Detectron2"] {
        assert!(t.contains(want), "inspect output lacks `{want}`:\n{t}");
    }
}

fn sample_sequence(dir: &Path, frames: usize, broken: bool) {
    std::fs::create_dir_all(dir.join("color")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    for i in 0..frames {
        std::fs::copy(sample("color.png"), dir.join(format!("color/{i:04}.png"))).unwrap();
        std::fs::copy(sample("depth.png"), dir.join(format!("depth/{i:04}.png"))).unwrap();
    }
    if broken {
        std::fs::write(dir.join(format!("color/{frames:04}.png")), b"not a png").unwrap();
        std::fs::copy(sample("depth.png"), dir.join(format!("depth/{frames:04}.png"))).unwrap();
    }
}

#[test]
fn a_sequence_writes_a_folder_per_frame_and_skips_a_broken_one() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    sample_sequence(&seq, 2, true);
    let out = tmp.path().join("out");
    let args = |out: &Path| {
        vec![
            "run".to_string(),
            "--sequence".into(),
            s(&seq),
            "--camera".into(),
            sample("camera.json"),
            "--weights".into(),
            fixture("d2_prn.safetensors"),
            "--out".into(),
            s(out),
            "--score-thresh".into(),
            "0.2".into(),
        ]
    };
    let a = args(&out);
    let o = seg3d(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("frame 0002 FAILED") && t.contains("2 of 3 frames written"), "{t}");
    for f in ["0000", "0001"] {
        check_run_outputs(&out.join(f), (320, 240));
    }

    // The same frames through a TUM associations file.
    let assoc = seq.join("associations.txt");
    std::fs::write(
        &assoc,
        "# t_rgb rgb t_depth depth\n1.0 color/0000.png 1.01 depth/0000.png\n2.0 color/0001.png 2.01 depth/0001.png\n",
    )
    .unwrap();
    let out2 = tmp.path().join("out2");
    let mut a = args(&out2);
    a[1] = "--associations".into();
    a[2] = s(&assoc);
    let o = seg3d(&a.iter().map(String::as_str).collect::<Vec<_>>());
    ok(&o);
    for f in ["1.0", "2.0"] {
        check_run_outputs(&out2.join(f), (320, 240));
    }
}

fn run_args<'a>(color: &'a str, depth: &'a str, camera: &'a str, weights: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["run", "--color", color, "--depth", depth, "--camera", camera, "--weights", weights, "--out", out]
}

#[test]
fn bad_inputs_give_one_clear_line_and_their_exit_code() {
    let tmp = tempfile::tempdir().unwrap();
    let out = s(&tmp.path().join("never"));
    let (c, d, cam, w) =
        (sample("color.png"), sample("depth.png"), sample("camera.json"), fixture("d2_prn.safetensors"));
    let missing = s(&tmp.path().join("missing.png"));
    fails_with(&run_args(&missing, &d, &cam, &w, &out), 2, "does not exist");
    fails_with(&run_args(&c, &missing, &cam, &w, &out), 2, "does not exist");
    fails_with(&run_args(&c, &d, &cam, &s(&tmp.path().join("none.safetensors")), &out), 2, "does not exist");

    let corrupt = tmp.path().join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG but not really").unwrap();
    fails_with(&run_args(&s(&corrupt), &d, &cam, &w, &out), 2, "corrupt.png");

    let truncated = tmp.path().join("truncated.safetensors");
    std::fs::write(&truncated, &std::fs::read(seg3d_testkit::fixture_path("d2_prn.safetensors")).unwrap()[..1000])
        .unwrap();
    fails_with(&run_args(&c, &d, &cam, &s(&truncated), &out), 2, "not a valid safetensors weights file");

    // A depth image of another size than the colour image and the intrinsics.
    let small = tmp.path().join("small_depth.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(160, 120, image::Luma([1000])).save(&small).unwrap();
    fails_with(&run_args(&c, &s(&small), &cam, &w, &out), 2, "is 160x120 but the camera intrinsics is 320x240");

    // Intrinsics of another resolution.
    let cam640 = tmp.path().join("camera640.json");
    std::fs::write(
        &cam640,
        r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240, "depth_scale": 1000}"#,
    )
    .unwrap();
    fails_with(&run_args(&c, &d, &s(&cam640), &w, &out), 2, "is 320x240 but the camera intrinsics is 640x480");

    let mut bad_option = run_args(&c, &d, &cam, &w, &out);
    bad_option.extend(["--classes", "person"]);
    fails_with(&bad_option, 2, "has no class `person`");
    // Library errors name option fields; the command names the flags.
    let mut bad_score = run_args(&c, &d, &cam, &w, &out);
    bad_score.extend(["--score-thresh", "1.5"]);
    fails_with(&bad_score, 2, "--score-thresh 1.5 must be between 0 and 1");
    // A lifting option's typed field is named by the flags that set it.
    let mut bad_range = run_args(&c, &d, &cam, &w, &out);
    bad_range.extend(["--depth-min", "2", "--depth-max", "1"]);
    fails_with(&bad_range, 2, "--depth-min/--depth-max (`depth_range`) = [2, 1] m must satisfy 0 <= min_m <= max_m");
    let mut cpu_device = run_args(&c, &d, &cam, &w, &out);
    cpu_device.extend(["--device", "3"]);
    fails_with(&cpu_device, 2, "--device is for --backend wgpu");

    assert!(!Path::new(&out).exists(), "no output folder after failures");

    // An existing output folder is refused, and left as it was.
    let existing = tmp.path().join("existing");
    std::fs::create_dir(&existing).unwrap();
    std::fs::write(existing.join("keep.txt"), b"mine").unwrap();
    fails_with(&run_args(&c, &d, &cam, &w, &s(&existing)), 3, "already exists; pass --force");
    assert_eq!(std::fs::read_dir(&existing).unwrap().count(), 1);

    // A wgpu device that does not exist.
    let mut no_gpu = run_args(&c, &d, &cam, &w, &out);
    no_gpu.extend(["--backend", "wgpu", "--device", "discrete:7"]);
    fails_with(&no_gpu, 4, "the wgpu backend cannot start");
}

#[test]
fn force_replaces_a_previous_run_without_stale_files() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (c, d, cam, w) =
        (sample("color.png"), sample("depth.png"), sample("camera.json"), fixture("d2_prn.safetensors"));
    let mut a = run_args(&c, &d, &cam, &w, out.to_str().unwrap());
    a.extend(["--score-thresh", "0.18"]);
    ok(&seg3d(&a));
    let first = std::fs::read_dir(&out).unwrap().count();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    let mut b = run_args(&c, &d, &cam, &w, out.to_str().unwrap());
    b.extend(["--score-thresh", "0.22", "--force", "--ascii"]);
    ok(&seg3d(&b));
    let report = json(&out.join("report.json"));
    let n = report["detections"].as_array().unwrap().len();
    let files: Vec<PathBuf> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).collect();
    // Per detection one cloud, plus 9 files per run (see run_on_the_tum_frame_writes_every_output).
    assert!(n + 9 < first, "fewer detections at 0.22 ({n}) than at 0.18 ({})", first - 9);
    assert_eq!(files.len(), n + 10, "our files plus notes.txt: {files:?}");
    assert!(std::fs::read_to_string(out.join("background.ply")).unwrap().contains("format ascii 1.0"));
}

/// `seg3d demo --tabletop` on a fresh output folder: generates its scene (seed 7, scene 6) with
/// seg3d-synth, runs the shipped PointRend model, writes every file `run` writes plus demo.json, and
/// prints one table row per ground-truth object with its true size from ground_truth.json.
#[test]
fn demo_tabletop_generates_a_scene_runs_the_shipped_model_and_prints_true_sizes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = seg3d(&["demo", "--tabletop", "--out", &s(&out)]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let scene = out.join("scenes/scene_0006");
    for f in ["color.png", "depth.png", "labels.png", "camera.json", "ground_truth.json"] {
        assert!(scene.join(f).is_file(), "{f} missing from {}", scene.display());
    }
    let report = check_run_outputs(&out, (320, 240));
    assert!(report["weights"].as_str().unwrap().ends_with("models/d2_synth_prn_r18n.safetensors"));
    let gt = json(&scene.join("ground_truth.json"));
    let demo = json(&out.join("demo.json"));
    let objects = gt["objects"].as_array().unwrap();
    let rows = demo["objects"].as_array().unwrap();
    assert_eq!(rows.len(), objects.len());
    assert!(stdout.contains("true WxHxD (mm)") && stdout.contains("error (px)"), "{stdout}");
    for (o, r) in objects.iter().zip(rows) {
        let d = &o["dimensions_m"];
        let mm = |k: &str| d[k].as_f64().unwrap() * 1e3;
        let true_size = format!("{:.0} x {:.0} x {:.0}", mm("width"), mm("height"), mm("depth"));
        let class = o["class"].as_str().unwrap();
        assert!(
            stdout.lines().any(|l| l.contains(class) && l.contains(&true_size)),
            "no row for {class} with its true size {true_size}:\n{stdout}"
        );
        assert_eq!(r["id"], o["id"]);
        if let Some(i) = r["instance"].as_u64() {
            // a matched detection: IoU at least the matching threshold, measured and errors given
            assert!(r["mask_iou"].as_f64().unwrap() >= 0.5);
            let det = &report["detections"][i as usize];
            assert!(det["score"].as_f64().unwrap() >= 0.5, "demo's default score threshold is 0.5");
            let (m, e) = (r["measured_mm"].as_array().unwrap(), r["error_mm"].as_array().unwrap());
            for k in 0..3 {
                let want = m[k].as_f64().unwrap() - r["true_mm"][k].as_f64().unwrap();
                assert!((e[k].as_f64().unwrap() - want).abs() < 1e-6);
            }
        }
    }
    assert!(rows.iter().any(|r| r["instance"].is_u64()), "the shipped model matched no object:\n{stdout}");

    // The folder exists now: refused without --force (exit 3), replaced with it.
    let again = seg3d(&["demo", "--tabletop", "--out", &s(&out)]);
    assert_eq!(again.status.code(), Some(3), "{}", text(&again));
    ok(&seg3d(&["demo", "--tabletop", "--out", &s(&out), "--force"]));

    // With the true masks every object is found at IoU 1 and no model runs.
    let gt_out = tmp.path().join("demo_gt");
    let o = seg3d(&["demo", "--tabletop", "--out", &s(&gt_out), "--scene", &s(&scene), "--true-masks"]);
    ok(&o);
    let demo = json(&gt_out.join("demo.json"));
    assert_eq!(demo["masks"], "ground truth");
    for r in demo["objects"].as_array().unwrap() {
        assert_eq!(r["mask_iou"].as_f64(), Some(1.0), "{r}");
    }
}

/// `seg3d demo --paper`: scenes of the paper's setting (640x480) through the paper-setting
/// model, the paper's Table 2 rows printed beside seg3d's, demo.json with every scene's rows
/// and the summaries, and sizes.png. With the true masks and no noise, every width and height
/// is within the uncertainty seg3d-lift states for it (the bound it claims: outline
/// localisation plus depth noise), and the summary counts agree with the rows.
#[test]
fn demo_paper_prints_the_papers_table_beside_ours_and_states_honest_uncertainties() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("paper");
    let o = seg3d(&["demo", "--paper", "--scenes", "2", "--out", &s(&out)]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(report_has_the_papers_rows(&stdout), "{stdout}");
    let report = check_run_outputs(&out, (640, 480));
    assert!(report["weights"].as_str().unwrap().ends_with("models/d2_paper_prn_r18n.safetensors"));
    assert_eq!(png_size(&out.join("sizes.png")), (640, 480));
    let demo = json(&out.join("demo.json"));
    assert_eq!(demo["scenes"].as_array().unwrap().len(), 2);
    let rows = demo["objects"].as_array().unwrap();
    assert!(rows.iter().any(|r| r["measured_mm"].is_array()), "no object measured:\n{stdout}");
    for r in rows.iter().filter(|r| r["measured_mm"].is_array()) {
        for k in 0..3 {
            let want = r["measured_mm"][k].as_f64().unwrap() - r["true_mm"][k].as_f64().unwrap();
            assert!((r["error_mm"][k].as_f64().unwrap() - want).abs() < 1e-9, "{r}");
        }
    }

    let clean = tmp.path().join("clean");
    let o = seg3d(&["demo", "--paper", "--scenes", "2", "--true-masks", "--no-noise", "--out", &s(&clean)]);
    ok(&o);
    let demo = json(&clean.join("demo.json"));
    let rows = demo["objects"].as_array().unwrap();
    let unoccluded: Vec<&Value> = rows
        .iter()
        .filter(|r| {
            r["occlusion"].as_f64().unwrap() <= demo["unoccluded_share"].as_f64().unwrap() && r["truncated"] == false
        })
        .collect();
    assert!(!unoccluded.is_empty());
    for r in &unoccluded {
        assert_eq!(r["mask_iou"].as_f64(), Some(1.0), "{r}");
        for k in 0..2 {
            let (e, u) = (r["error_mm"][k].as_f64().unwrap(), r["uncertainty_mm"][k].as_f64().unwrap());
            assert!(
                e.abs() <= u,
                "{} dimension {k}: error {e:.2} mm beyond its stated uncertainty {u:.2} mm",
                r["class"]
            );
        }
    }
    assert_eq!(demo["unoccluded"]["objects"].as_u64(), Some(unoccluded.len() as u64));
    assert_eq!(demo["unoccluded"]["within_uncertainty"], demo["unoccluded"]["errors"]);
}

/// The paper's four rows (object, dimension, true size, its measurement) in the printed table.
fn report_has_the_papers_rows(stdout: &str) -> bool {
    [
        ("book", "width", "203", "200"),
        ("bottle", "height", "126", "124"),
        ("clock", "diameter", "228", "227"),
        ("cup", "width", "76", "74"),
    ]
    .iter()
    .all(|(object, dim, truth, paper)| {
        stdout.lines().any(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.len() >= 5 && f[0] == *object && f[1] == *dim && f[2] == *truth && f[3] == *paper
        })
    })
}

/// An installed binary finds the shipped models next to itself (here: a copy of the binary in a
/// folder with `models/` beside it, run from elsewhere, without `SEG3D_MODELS`), and without
/// them says where it looked and how to point it at them.
#[test]
fn demo_finds_the_shipped_model_next_to_an_installed_binary() {
    let tmp = tempfile::tempdir().unwrap();
    let install = tmp.path().join("opt/seg3d");
    std::fs::create_dir_all(install.join("models")).unwrap();
    let exe = install.join("seg3d");
    std::fs::copy(cli::bin(), &exe).unwrap();
    let elsewhere = tmp.path().join("work");
    std::fs::create_dir(&elsewhere).unwrap();
    let run = |out: &str| {
        std::process::Command::new(&exe)
            .args(["demo", "--scenes", "1", "--out", out])
            .current_dir(&elsewhere)
            .env_remove("SEG3D_MODELS")
            .output()
            .unwrap()
    };
    let o = run("without");
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("d2_paper_prn_r18n.safetensors is not in any of")
            && err.contains(&install.join("models").display().to_string())
            && err.contains("set SEG3D_MODELS")
            && err.contains("--weights"),
        "{err}"
    );
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/d2_paper_prn_r18n.safetensors");
    std::fs::copy(&shipped, install.join("models/d2_paper_prn_r18n.safetensors")).unwrap();
    let o = run("with");
    ok(&o);
    let report = json(&elsewhere.join("with/report.json"));
    assert_eq!(
        report["weights"].as_str().unwrap(),
        install.join("models/d2_paper_prn_r18n.safetensors").display().to_string()
    );
}
