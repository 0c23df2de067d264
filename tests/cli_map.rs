//! `seg3d map` end to end: a synthetic orbit with its ground-truth masks becomes one map object
//! per true object, with stable ids in every frame's report and log, sizes measured on the
//! fused geometry, and every output file; the real Redwood sequence with its trajectory fuses
//! into one world; bad options and inputs are refused by flag.

use std::path::{Path, PathBuf};

#[path = "common/cli.rs"]
mod cli;

use cli::{fails_with, json, ok, s, seg3d};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A 12-frame orbit at 320x240 of one paper-setting scene, exact depth.
fn orbit(dir: &Path) -> PathBuf {
    let out = dir.join("seqs");
    let o = seg3d(&[
        "synth",
        "--sequence",
        "orbit",
        "--frames",
        "12",
        "--preset",
        "paper",
        "--size",
        "320x240",
        "--seed",
        "5",
        "--out",
        &s(&out),
    ]);
    ok(&o);
    out.join("sequence_0000")
}

fn map_labels(seq: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let gt = json(&seq.join("ground_truth.json"));
    let names: Vec<&str> = gt["class_names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    let names = names.join(",");
    let mut args = vec!["map", "--sequence", seq.to_str().unwrap()];
    let (camera, poses, labels) = (s(&seq.join("camera.json")), s(&seq.join("poses.txt")), s(&seq.join("labels")));
    args.extend(["--camera", &camera, "--poses", &poses, "--labels", &labels, "--class-names", &names]);
    let (gt_dir, out) = (s(seq), s(out));
    args.extend(["--ground-truth", &gt_dir, "--out", &out]);
    args.extend_from_slice(extra);
    seg3d(&args)
}

#[test]
fn an_orbit_with_true_masks_gives_one_object_per_true_object_with_stable_ids_and_sharpening_sizes() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = orbit(tmp.path());
    let out = tmp.path().join("map");
    ok(&map_labels(&seq, &out, &[]));
    let gt = json(&seq.join("ground_truth.json"));
    let score = json(&out.join("score.json"));
    let objects = json(&out.join("objects.json"));
    let listed = objects["objects"].as_array().unwrap();
    // Every true object seen in 3+ frames is one map object, and there is nothing else.
    let seen: Vec<u64> = gt["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["id"].as_u64().unwrap())
        .filter(|id| {
            gt["frames"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|f| f["objects"].as_array().unwrap().iter().any(|o| o["id"] == *id))
                .count()
                >= 3
        })
        .collect();
    assert!(!seen.is_empty());
    assert_eq!(listed.len(), seen.len(), "{objects}");
    assert_eq!(score["false_objects"].as_array().unwrap().len(), 0, "{score}");
    for t in score["truths"].as_array().unwrap().iter().filter(|t| seen.contains(&t["id"].as_u64().unwrap())) {
        assert_eq!(t["outcome"], "found_once", "{t}");
        assert_eq!(t["id_switches"], 0, "{t}");
        // Sizes from the fused voxels: within two pixels at 1.2 m (320x240, f = 262.5 px:
        // 4.6 mm a pixel) of the truth.
        let (f, truth) = (&t["fused_whd_mm"], &t["true_whd_mm"]);
        for i in 0..2 {
            let e = (f[i].as_f64().unwrap() - truth[i].as_f64().unwrap()).abs();
            assert!(e < 9.2, "object {} size {i}: {f} vs {truth}", t["id"]);
        }
    }
    // The ids in the log and in each frame's report are the map's.
    let ids: Vec<u64> = listed.iter().map(|o| o["id"].as_u64().unwrap()).collect();
    let log = std::fs::read_to_string(out.join("frames.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 12);
    for (k, line) in log.lines().enumerate() {
        let l: serde_json::Value = serde_json::from_str(line).unwrap();
        let report = json(&out.join("frames").join(format!("{k:06}")).join("report.json"));
        for (d, id) in l["object_ids"].as_array().unwrap().iter().enumerate() {
            assert!(ids.contains(&id.as_u64().unwrap()), "frame {k}: {id} not in {ids:?}");
            assert_eq!(report["instances"][d]["object_id"], *id, "frame {k} detection {d}");
        }
    }
    // One box per object with its id, one cloud each, the scene with the ids.
    let boxes = json(&out.join("detections3d.json"));
    let box_ids: Vec<String> =
        boxes["detections"].as_array().unwrap().iter().map(|d| d["id"].as_str().unwrap().to_string()).collect();
    assert_eq!(box_ids, ids.iter().map(|i| i.to_string()).collect::<Vec<_>>());
    assert_eq!(boxes["header"]["frame_id"], "world");
    let clouds = std::fs::read_dir(out.join("objects")).unwrap().count();
    assert_eq!(clouds, ids.len());
    let scene = std::fs::read(out.join("scene.ply")).unwrap();
    let header = String::from_utf8_lossy(&scene[..400.min(scene.len())]).into_owned();
    assert!(header.contains("property int instance") && header.contains("comment frame_id world"), "{header}");
    assert!(out.join("viewer.html").is_file() && out.join("background.ply").is_file());
    // The views of one object sharpen its size, and the map stays its surfaces' size.
    for o in objects["objects"].as_array().unwrap() {
        let history = o["size_history"].as_array().unwrap();
        assert!(history.len() >= 3, "{o}");
        let first = &history[0];
        let last = history.last().unwrap();
        assert!(last["views"].as_u64() > first["views"].as_u64());
        for i in 0..3 {
            assert!(last["uncertainty_mm"][i].as_f64() < first["uncertainty_mm"][i].as_f64(), "{o}");
        }
    }
    // Voxels of 2 mm over surfaces: far fewer points than the 12 frames' pixels.
    let points: u64 = objects["objects"].as_array().unwrap().iter().map(|o| o["points"].as_u64().unwrap()).sum();
    assert!(points > 0 && points < 12 * 320 * 240 / 4, "{points}");
    assert!(objects["memory_bytes"].as_u64().unwrap() > 0);
    // A second run into the same folder needs --force, and then replaces the map.
    fails_with(
        &[
            "map",
            "--sequence",
            &s(&seq),
            "--camera",
            &s(&seq.join("camera.json")),
            "--poses",
            &s(&seq.join("poses.txt")),
            "--labels",
            &s(&seq.join("labels")),
            "--out",
            &s(&out),
        ],
        3,
        "--force",
    );
    ok(&map_labels(&seq, &out, &["--force"]));
}

#[test]
fn the_real_redwood_sequence_fuses_into_one_world() {
    let tmp = tempfile::tempdir().unwrap();
    let data = repo("data/rgbd/redwood_livingroom_seq");
    // The same five frames with every pose the identity: the frames left unregistered.
    let identity = tmp.path().join("identity.log");
    let log: String = (0..5).map(|i| format!("{i} {i} {}\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", i + 1)).collect();
    std::fs::write(&identity, log).unwrap();
    let run = |frames: usize, out: &Path, poses: &Path| {
        let seq = out.with_extension("in");
        for sub in ["color", "depth"] {
            std::fs::create_dir_all(seq.join(sub)).unwrap();
            let mut files: Vec<_> = std::fs::read_dir(data.join(sub)).unwrap().map(|e| e.unwrap().path()).collect();
            files.sort();
            for f in files.into_iter().take(frames) {
                std::fs::copy(&f, seq.join(sub).join(f.file_name().unwrap())).unwrap();
            }
        }
        let weights = repo("models/d2_paper_prn_r18n.safetensors");
        let args = [
            "map",
            "--sequence",
            &s(&seq),
            "--camera",
            &s(&data.join("camera.json")),
            "--poses",
            &s(poses),
            "--weights",
            &s(&weights),
            "--out",
            &s(out),
        ];
        ok(&seg3d(&args));
        json(&out.join("objects.json"))
    };
    let trajectory = data.join("trajectory.log");
    let one = run(1, &tmp.path().join("one"), &trajectory);
    let five = run(5, &tmp.path().join("five"), &trajectory);
    run(5, &tmp.path().join("unregistered"), &identity);
    assert_eq!((one["frames"].as_u64(), five["frames"].as_u64()), (Some(1), Some(5)));
    // The frames overlap: registered by their poses, five frames' background fills far fewer
    // 2 cm voxels than the same frames left unregistered (the camera moves between them).
    let count = |d: &Path| {
        let bytes = std::fs::read(d.join("background.ply")).unwrap();
        let head = String::from_utf8_lossy(&bytes[..300]).into_owned();
        head.lines().find_map(|l| l.strip_prefix("element vertex ")).unwrap().trim().parse::<usize>().unwrap()
    };
    let (b1, b5) = (count(&tmp.path().join("one")), count(&tmp.path().join("five")));
    let unregistered = count(&tmp.path().join("unregistered"));
    assert!(b1 > 1000 && b5 > b1 && b5 * 100 < unregistered * 85, "{b1}, then {b5}; unregistered {unregistered}");
    assert_eq!(std::fs::read_to_string(tmp.path().join("five/frames.jsonl")).unwrap().lines().count(), 5);
}

#[test]
fn bad_map_options_and_inputs_are_refused_by_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = orbit(tmp.path());
    let (cam, poses, labels) = (s(&seq.join("camera.json")), s(&seq.join("poses.txt")), s(&seq.join("labels")));
    let out = s(&tmp.path().join("m"));
    let base = ["map", "--sequence", seq.to_str().unwrap(), "--camera", &cam, "--labels", &labels, "--out", &out];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [base, extra].concat()
    }
    fails_with(&with(&base, &["--poses", &poses, "--voxel-mm", "0"]), 2, "--voxel-mm (`voxel_m` = 0)");
    fails_with(&with(&base, &["--poses", &poses, "--min-iou", "1.5"]), 2, "--min-iou");
    fails_with(&with(&base, &["--poses", &s(&tmp.path().join("none.txt"))]), 2, "none.txt");
    fails_with(&base, 2, "--poses");
    // A label image missing for a frame names it.
    std::fs::remove_file(seq.join("labels/000003.png")).unwrap();
    fails_with(&with(&base, &["--poses", &poses, "--force"]), 2, "000003.png");
}

#[test]
fn a_tum_frame_is_placed_by_its_timestamp_in_a_groundtruth_file() {
    let tmp = tempfile::tempdir().unwrap();
    let data = repo("data/rgbd/tum_desk");
    let seq = tmp.path().join("tum");
    std::fs::create_dir_all(seq.join("rgb")).unwrap();
    std::fs::create_dir_all(seq.join("depth")).unwrap();
    std::fs::copy(data.join("color.png"), seq.join("rgb/1305031102.175304.png")).unwrap();
    std::fs::copy(data.join("depth.png"), seq.join("depth/1305031102.160407.png")).unwrap();
    let gt = tmp.path().join("groundtruth.txt");
    let weights = repo("models/d2_paper_prn_r18n.safetensors");
    let map = |line: &str, out: &Path| {
        std::fs::write(&gt, format!("# timestamp tx ty tz qx qy qz qw\n{line}\n")).unwrap();
        let args = [
            "map",
            "--sequence",
            &s(&seq),
            "--camera",
            &s(&data.join("camera.json")),
            "--poses",
            &s(&gt),
            "--weights",
            &s(&weights),
            "--out",
            &s(out),
        ];
        seg3d(&args)
    };
    ok(&map("1305031102.1753 0 0 0 0 0 0 1", &tmp.path().join("a")));
    let log = std::fs::read_to_string(tmp.path().join("a/frames.jsonl")).unwrap();
    let line: serde_json::Value = serde_json::from_str(log.lines().next().unwrap()).unwrap();
    assert!((line["timestamp"].as_f64().unwrap() - 1305031102.175304).abs() < 1e-6, "{line}");
    // A pose a second away from the frame's time is no pose for it.
    let o = map("1305031103.2 0 0 0 0 0 0 1", &tmp.path().join("b"));
    assert_eq!(o.status.code(), Some(2), "{}", cli::text(&o));
    assert!(cli::text(&o).contains("--max-time-difference-s"), "{}", cli::text(&o));
}
