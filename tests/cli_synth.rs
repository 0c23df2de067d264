//! `seg3d synth` end to end: one folder per scene with every file, scenes that `seg3d lift`
//! takes as they are (labels, camera, depth) and that lift to exactly the ground truth's pixel
//! counts, same seed same bytes, and each bad option with its message and exit code.

use std::path::Path;
use std::process::Output;

#[path = "common/cli.rs"]
mod cli;

use cli::{fails_with, json, ok, s, seg3d, text};

const FILES: [&str; 5] = ["color.png", "depth.png", "labels.png", "camera.json", "ground_truth.json"];

fn synth(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["synth", "--out", out.to_str().unwrap(), "--seed", "3", "--count", "2", "--size", "160x120"];
    args.extend_from_slice(&["--objects", "2..4", "--distance", "1", "2"]);
    args.extend_from_slice(extra);
    seg3d(&args)
}

#[test]
fn synth_writes_a_folder_per_scene_that_lift_takes_as_it_is() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("scenes");
    let o = synth(&out, &[]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("scene_0000: ") && stdout.contains("scene_0001: "), "{stdout}");
    let record = json(&out.join("synth.json"));
    assert_eq!(record["seed"], 3);
    assert_eq!(record["scenes"], serde_json::json!(["scene_0000", "scene_0001"]));
    for scene in ["scene_0000", "scene_0001"] {
        let dir = out.join(scene);
        for f in FILES {
            assert!(dir.join(f).is_file(), "{scene}/{f} missing");
        }
        for img in ["color.png", "depth.png", "labels.png"] {
            let i = image::open(dir.join(img)).unwrap();
            assert_eq!((i.width(), i.height()), (160, 120), "{scene}/{img}");
        }
        let gt = json(&dir.join("ground_truth.json"));
        let objects = gt["objects"].as_array().unwrap();
        assert!((2..=4).contains(&objects.len()), "{scene}: {} objects", objects.len());
        let d = gt["camera_pose"]["distance_m"].as_f64().unwrap();
        assert!((1.0..=2.0).contains(&d), "{scene}: distance {d}");
        assert_eq!(gt["camera"], json(&dir.join("camera.json")));

        // The scene as `seg3d lift` input, exact masks: each instance keeps exactly its
        // ground-truth pixel count (noise off: every labelled pixel has depth).
        let names: Vec<&str> = gt["class_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
        let lifted = tmp.path().join(format!("lifted_{scene}"));
        let o = seg3d(&[
            "lift",
            "--color",
            &s(&dir.join("color.png")),
            "--depth",
            &s(&dir.join("depth.png")),
            "--camera",
            &s(&dir.join("camera.json")),
            "--labels",
            &s(&dir.join("labels.png")),
            "--class-names",
            &names.join(","),
            "--erode",
            "0",
            "--no-fill-holes",
            "--filter",
            "none",
            "--out",
            &s(&lifted),
        ]);
        ok(&o);
        let report = json(&lifted.join("report.json"));
        let instances = report["lift"]["instances"].as_array().unwrap();
        assert_eq!(instances.len(), objects.len(), "{scene}: one instance per object");
        for (inst, obj) in instances.iter().zip(objects) {
            assert_eq!(inst["class_name"], obj["class"], "{scene}");
            assert_eq!(inst["counts"]["points"], obj["visible_px"], "{scene} object {}", obj["id"]);
            // The lifted centroid lies within the object's bounding sphere.
            let c = &inst["measurements"]["centroid"];
            let t = &obj["pose"]["center_camera_m"];
            let dist: f64 =
                (0..3).map(|k| (c[k].as_f64().unwrap() - t[k].as_f64().unwrap()).powi(2)).sum::<f64>().sqrt();
            let e = &obj["extents_sorted_m"];
            let radius: f64 = (0..3).map(|k| e[k].as_f64().unwrap().powi(2)).sum::<f64>().sqrt() / 2.0;
            assert!(dist <= radius, "{scene} object {}: centroid {dist} m from the true centre", obj["id"]);
        }
    }
}

#[test]
fn same_seed_same_bytes_and_noise_changes_depth_only() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, n) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("n"));
    ok(&synth(&a, &[]));
    ok(&synth(&b, &[]));
    ok(&synth(&n, &["--noise"]));
    for scene in ["scene_0000", "scene_0001"] {
        for f in FILES {
            let x = std::fs::read(a.join(scene).join(f)).unwrap();
            assert!(x == std::fs::read(b.join(scene).join(f)).unwrap(), "{scene}/{f} differs for the same seed");
            let y = std::fs::read(n.join(scene).join(f)).unwrap();
            match f {
                "depth.png" | "color.png" | "ground_truth.json" => {
                    assert!(x != y, "{scene}/{f}: noise changed nothing")
                }
                _ => assert!(x == y, "{scene}/{f}: noise must not change it"),
            }
        }
        let (ga, gn) = (json(&a.join(scene).join("ground_truth.json")), json(&n.join(scene).join("ground_truth.json")));
        assert_eq!(ga["objects"], gn["objects"], "noise does not move the objects");
        assert!(ga["noise"].is_null() && gn["noise"]["sigma_1m_m"].is_number());
    }
}

#[test]
fn synth_refuses_an_existing_folder_and_bad_options() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("scenes");
    ok(&synth(&out, &[]));
    let before = std::fs::read(out.join("scene_0000/depth.png")).unwrap();
    let o = synth(&out, &[]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("already exists") && text(&o).contains("--force"), "{}", text(&o));
    // --force rewrites the same scenes (same seed: same bytes); another seed replaces them.
    ok(&synth(&out, &["--force"]));
    assert_eq!(std::fs::read(out.join("scene_0000/depth.png")).unwrap(), before);
    ok(&seg3d(&["synth", "--out", out.to_str().unwrap(), "--seed", "4", "--size", "160x120", "--force"]));
    assert_ne!(std::fs::read(out.join("scene_0000/depth.png")).unwrap(), before);

    let o2 = tmp.path().join("x");
    let o2 = o2.to_str().unwrap();
    fails_with(&["synth", "--out", o2, "--size", "640"], 2, "not an image size");
    fails_with(&["synth", "--out", o2, "--objects", "a..b"], 2, "not an object count");
    fails_with(&["synth", "--out", o2, "--objects", "0..3"], 2, "object count range");
    fails_with(&["synth", "--out", o2, "--distance", "3", "1"], 2, "distance range");
    fails_with(&["synth", "--out", o2, "--classes", "cup,chair"], 2, "unknown class `chair`");
    fails_with(&["synth", "--out", o2, "--count", "0"], 2, "at least one scene");
    assert!(!Path::new(o2).exists(), "a refused command writes nothing");
}

/// `seg3d synth --sequence` on the paper's preset at 160x120: `n` frames per sequence.
fn synth_sequence(out: &Path, path: &str, frames: &str, extra: &[&str]) -> Output {
    let mut args = vec!["synth", "--out", out.to_str().unwrap(), "--preset", "paper", "--seed", "2"];
    args.extend_from_slice(&["--size", "160x120", "--focal", "131.25", "--sequence", path, "--frames", frames]);
    args.extend_from_slice(extra);
    seg3d(&args)
}

#[test]
fn synth_sequence_writes_frames_and_poses_that_run_pairs_by_time() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("seqs");
    ok(&synth_sequence(&out, "orbit", "3", &[]));
    let dir = out.join("sequence_0000");
    for f in ["camera.json", "poses.txt", "ground_truth.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert!(!dir.join("poses_true.txt").exists(), "no pose error, no second trajectory");
    for sub in ["color", "depth", "labels"] {
        let mut names: Vec<String> =
            std::fs::read_dir(dir.join(sub)).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        assert_eq!(names, ["000000.png", "000001.png", "000002.png"], "{sub}/");
    }
    let record = json(&out.join("synth.json"));
    assert_eq!(record["sequences"], serde_json::json!(["sequence_0000"]));
    assert_eq!((record["sequence"]["path"].as_str(), record["sequence"]["frames"].as_u64()), (Some("orbit"), Some(3)));
    let gt = json(&dir.join("ground_truth.json"));
    assert_eq!(gt["camera"], json(&dir.join("camera.json")));
    assert_eq!(gt["path"]["kind"], "orbit");

    // `seg3d run` pairs each frame with its pose by the timestamp its file name stands for.
    let run_out = tmp.path().join("run");
    let d = s(&dir);
    let o = seg3d(&[
        "run",
        "--sequence",
        &d,
        "--camera",
        &format!("{d}/camera.json"),
        "--poses",
        &format!("{d}/poses.txt"),
        "--weights",
        &seg3d_testkit::repo_root().join("models/d2_paper_prn_r18n.safetensors").display().to_string(),
        "--out",
        &s(&run_out),
    ]);
    ok(&o);
    for (k, frame) in gt["frames"].as_array().unwrap().iter().enumerate() {
        // Each frame's outputs go to a folder named by its file's stem.
        let stem = frame["file_name"].as_str().unwrap().strip_suffix(".png").unwrap();
        let report = json(&run_out.join(stem).join("report.json"));
        let world = &report["frames"][0];
        assert_eq!(world["frame_id"], "world");
        let (t, r) = (&world["camera_to_frame"]["translation"], &world["camera_to_frame"]["rotation"]);
        let (tt, tr) =
            (&frame["camera_to_world"]["position_world_m"], &frame["camera_to_world"]["rotation_camera_to_world"]);
        for i in 0..3 {
            assert!((t[i].as_f64().unwrap() - tt[i].as_f64().unwrap()).abs() < 1e-12, "frame {k}: {t} vs {tt}");
            for j in 0..3 {
                let (a, b) = (r[i][j].as_f64().unwrap(), tr[i][j].as_f64().unwrap());
                assert!((a - b).abs() < 1e-12, "frame {k}: rotation {r} vs {tr}");
            }
        }
    }
}

#[test]
fn synth_sequence_same_seed_same_bytes_and_pose_error_keeps_the_true_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let extra = ["--count", "2", "--noise", "--pose-noise", "0.01", "0.5", "--pose-drift", "0.002", "0.1"];
    ok(&synth_sequence(&a, "handheld", "2", &extra));
    ok(&synth_sequence(&b, "handheld", "2", &extra));
    for seq in ["sequence_0000", "sequence_0001"] {
        let files =
            ["poses.txt", "poses_true.txt", "ground_truth.json", "camera.json", "color/000001.png", "depth/000001.png"];
        for f in files {
            let x = std::fs::read(a.join(seq).join(f)).unwrap();
            assert!(x == std::fs::read(b.join(seq).join(f)).unwrap(), "{seq}/{f} differs for the same seed");
        }
        let gt = json(&a.join(seq).join("ground_truth.json"));
        assert_eq!(gt["pose_error"]["noise_m"], 0.01);
        assert_eq!(gt["path"]["kind"], "handheld");
        assert!(gt["noise"]["disparity"].is_object(), "the paper preset's sensor noise");
        // poses_true.txt holds the poses the frames were rendered from; poses.txt other ones.
        let lines = |f: &str| std::fs::read_to_string(a.join(seq).join(f)).unwrap();
        let true_line = lines("poses_true.txt").lines().nth(3).unwrap().to_string();
        let p = &gt["frames"][1]["camera_to_world"]["position_world_m"];
        assert!(true_line.starts_with(&format!("1 {} {} {} ", p[0], p[1], p[2])), "{true_line} vs {p}");
        assert_ne!(lines("poses.txt"), lines("poses_true.txt"));
    }
    // --force over the same sequences rewrites the same bytes.
    let before = std::fs::read(a.join("sequence_0000/labels/000001.png")).unwrap();
    let o = synth_sequence(&a, "handheld", "2", &extra);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    ok(&synth_sequence(&a, "handheld", "2", &[&extra[..], &["--force"]].concat()));
    assert_eq!(std::fs::read(a.join("sequence_0000/labels/000001.png")).unwrap(), before);
}

#[test]
fn synth_sequence_options_are_refused_by_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let o = tmp.path().join("x");
    let o = o.to_str().unwrap();
    let bad = |extra: &[&str], message: &str| {
        let mut args = vec!["synth", "--out", o, "--size", "96x72", "--sequence", "orbit"];
        args.extend_from_slice(extra);
        fails_with(&args, 2, message);
    };
    bad(&["--frames", "0"], "--frames (`frames`) = 0 must be between 1 and 1000000");
    bad(&["--pose-noise", "-0.01", "1"], "--pose-noise (`pose_error.noise_m`) = -0.01 must be finite, >= 0");
    bad(&["--pose-noise", "0.01", "-1"], "--pose-noise (`pose_error.noise_deg`) = -1");
    bad(&["--pose-drift", "0.001", "NaN"], "--pose-drift (`pose_error.drift_deg_per_frame`) = NaN");
    fails_with(&["synth", "--out", o, "--sequence", "spiral"], 2, "invalid value 'spiral'");
    fails_with(
        &["synth", "--out", o, "--pose-noise", "0.01", "1"],
        2,
        "--pose-noise applies to sequences only; add --sequence",
    );
    fails_with(&["synth", "--out", o, "--frames", "10"], 2, "--frames applies to sequences only; add --sequence");
    fails_with(&["synth", "--out", o, "--pose-drift", "0.01", "1"], 2, "--pose-drift applies to sequences only");
    fails_with(&["synth", "--out", o, "--occluded"], 2, "--occluded applies to sequences only; add --sequence");
    bad(&["--occluded"], "--occluded (`occluder`) = true must go with the handheld path");
    assert!(!Path::new(o).exists(), "a refused command writes nothing");
}

#[test]
fn synth_occluded_sequence_names_a_target_hidden_in_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("occ");
    let o = synth_sequence(&out, "handheld", "6", &["--occluded"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sequence_0000/ground_truth.json")).unwrap()).unwrap();
    let target = gt["occluded_target"].as_u64().expect("occluded_target recorded");
    assert_eq!(gt["occluders"].as_array().unwrap().len(), 2);
    let mut shown = 0;
    for f in gt["frames"].as_array().unwrap() {
        for ob in f["objects"].as_array().unwrap() {
            if ob["id"].as_u64() == Some(target) {
                shown += 1;
                assert!(ob["occlusion"].as_f64().unwrap() >= 0.3, "frame {}: {ob}", f["index"]);
            }
        }
    }
    assert!(shown >= 2, "the target shows in {shown} frames");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("synth.json")).unwrap()).unwrap();
    assert_eq!(record["sequence"]["occluder"], serde_json::Value::Bool(true));
}
