//! `seg3d eval` end to end: the committed predictions on `seg3d synth` scenes give
//! pycocotools' figures and the Boundary AP and matched figures of the OpenCV + pycocotools
//! reference (crates/seg3d-eval/tests/fixtures), a model run writes its predictions and
//! figures, and bad inputs give their exit codes.

use std::path::PathBuf;

#[path = "common/cli.rs"]
mod cli;

use cli::{json, ok, seg3d, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn eval_of_the_committed_predictions_gives_pycocotools_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let scenes = tmp.path().join("scenes");
    let s = scenes.to_str().unwrap();
    ok(&seg3d(&["synth", "--out", s, "--seed", "7", "--count", "8", "--size", "320x240", "--distance", "0.5", "1.5"]));
    let fixtures = root().join("crates/seg3d-eval/tests/fixtures");
    let predictions = fixtures.join("predictions.json");
    let eval = |extra: &[&str], out: &PathBuf| {
        let mut args = vec!["eval", "--scenes", s, "--predictions", predictions.to_str().unwrap()];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        seg3d(&args)
    };
    let report = tmp.path().join("eval.json");
    let o = eval(&[], &report);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stdout).contains("AP50"), "{}", text(&o));
    let ours = json(&report);
    let expected = json(&fixtures.join("pycocotools_expected.json"));
    assert_eq!(ours["scenes"], 8);
    assert_eq!(ours["predictions"], expected["predictions"]);
    for key in ["segm", "bbox"] {
        for k in 0..12 {
            let (a, b) = (ours[key]["stats"][k].as_f64().unwrap(), expected[key]["stats"][k].as_f64().unwrap());
            assert!((a - b).abs() <= 1e-3, "{key} {}: {a} vs pycocotools {b}", expected["stat_names"][k]);
        }
    }
    // Boundary AP and the matched figure: the OpenCV + pycocotools reference
    // (tests/reference/boundary_iou_reference.py).
    let reference = json(&fixtures.join("boundary_expected.json"));
    assert_eq!(ours["boundary"]["iou_type"], "boundary");
    assert_eq!(ours["boundary_dilation_ratio"], 0.02);
    assert_boundary_figures(&ours, &reference["boundary"], &reference["matched"], "0.02");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("boundary") && stdout.contains("matched (one to one, same class"), "{}", text(&o));
    // An existing report is refused.
    let o = eval(&[], &report);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));

    // A 2 px band (--boundary-dilation-ratio 0.005): the reference's figures at that ratio.
    let small = tmp.path().join("eval_small.json");
    ok(&eval(&["--boundary-dilation-ratio", "0.005"], &small));
    let ours = json(&small);
    let r = &reference["small_ratio"];
    assert_eq!(ours["boundary_dilation_ratio"], r["dilation_ratio"]);
    assert_boundary_figures(&ours, &r["boundary"], &r["matched"], "0.005");
    // Mask and box AP do not depend on the band.
    assert_eq!(ours["segm"], json(&report)["segm"]);
    for bad in ["0", "-0.1", "1.5", "two"] {
        let flag = format!("--boundary-dilation-ratio={bad}");
        let o = seg3d(&["eval", "--scenes", s, "--predictions", "x.json", &flag]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", text(&o));
        assert!(text(&o).contains("fraction of the image diagonal"), "{bad}: {}", text(&o));
    }
}

/// Our report's boundary AP (all twelve figures to 1e-3) and matched figure (counts and
/// thresholds equal, mean IoUs to 1e-3) against the reference's at one dilation ratio.
fn assert_boundary_figures(
    ours: &serde_json::Value,
    boundary: &serde_json::Value,
    matched: &serde_json::Value,
    ratio: &str,
) {
    for k in 0..12 {
        let (a, b) = (ours["boundary"]["stats"][k].as_f64().unwrap(), boundary["stats"][k].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-3, "boundary at {ratio}, stat {k}: {a} vs reference {b}");
    }
    let m = &ours["matched"];
    for key in ["objects", "matched_objects", "min_score", "min_mask_iou"] {
        assert_eq!(m[key], matched[key], "matched.{key} at {ratio}");
    }
    for key in ["mean_mask_iou_of_matched", "mean_boundary_iou_of_matched"] {
        let (a, b) = (m[key].as_f64().unwrap(), matched[key].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-3, "matched.{key} at {ratio}: {a} vs reference {b}");
    }
}

#[test]
fn eval_runs_a_model_and_writes_its_predictions() {
    let tmp = tempfile::tempdir().unwrap();
    let scenes = tmp.path().join("scenes");
    let s = scenes.to_str().unwrap();
    ok(&seg3d(&["synth", "--out", s, "--seed", "1", "--size", "160x120"]));
    let preds = tmp.path().join("preds.json");
    let report = tmp.path().join("eval.json");
    let weights = root().join("tests/fixtures/d2_prn.safetensors");
    let o = seg3d(&[
        "eval",
        "--scenes",
        s,
        "--weights",
        weights.to_str().unwrap(),
        "--min-size",
        "120",
        "--write-predictions",
        preds.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
    ]);
    ok(&o);
    // The seeded fixture model is untrained: whatever it finds, the files are well formed.
    assert!(json(&preds).is_array());
    let r = json(&report);
    for key in ["segm", "bbox", "boundary"] {
        let stats = r[key]["stats"].as_array().unwrap();
        assert_eq!(stats.len(), 12);
        assert!(stats.iter().all(|v| (-1.0..=1.0).contains(&v.as_f64().unwrap())), "{key}: {stats:?}");
    }
    let m = &r["matched"];
    assert_eq!(m["objects"], r["ground_truth"]);
    assert!(m["matched_objects"].as_u64().unwrap() <= m["objects"].as_u64().unwrap(), "{m}");
}

#[test]
fn eval_rejects_bad_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nothing");
    let o = seg3d(&["eval", "--scenes", missing.to_str().unwrap(), "--predictions", "x.json"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("does not exist"), "{}", text(&o));
    let o = seg3d(&["eval", "--scenes", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "needs --predictions or --weights: {}", text(&o));
    let scenes = tmp.path().join("scenes");
    ok(&seg3d(&["synth", "--out", scenes.to_str().unwrap(), "--size", "160x120"]));
    let bad = tmp.path().join("bad.json");
    std::fs::write(&bad, r#"[{"image_id": 99, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]}]"#).unwrap();
    let o = seg3d(&["eval", "--scenes", scenes.to_str().unwrap(), "--predictions", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("no scene has index 99"), "{}", text(&o));
}
