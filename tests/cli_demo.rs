//! What a newcomer sees first, `seg3d demo` (the README's main command): the paper's setting
//! by default; one measured size for each object in the table, `demo.json`, `report.json`,
//! `detections3d.json` and the viewer's labels (read in headless Chromium); and every
//! detection accounted for: matched to an object, or listed and counted as false.

#[path = "../crates/seg3d-viewer/tests/browser/mod.rs"]
#[allow(dead_code)] // the viewer's own test clicks and takes screenshots; this one reads the labels
mod browser;
#[path = "common/cli.rs"]
mod cli;

use std::path::Path;

use cli::{json, ok, s, seg3d};
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

fn triple(v: &Value) -> [f64; 3] {
    [f(&v[0]), f(&v[1]), f(&v[2])]
}

/// Each detection of `report.json` is either matched to exactly one object of `demo.json`'s
/// first scene or listed among its false detections, and the counts and ratios agree.
fn every_detection_is_accounted_for(out: &Path, stdout: &str) {
    let report = json(&out.join("report.json"));
    let demo = json(&out.join("demo.json"));
    let scene = &demo["scenes"][0];
    let detections = report["detections"].as_array().unwrap().len();
    let mut seen = vec![0usize; detections];
    for r in scene["objects"].as_array().unwrap() {
        if let Some(i) = r["instance"].as_u64() {
            seen[i as usize] += 1;
        }
    }
    for fd in scene["false_detections"].as_array().unwrap() {
        let i = fd["instance"].as_u64().unwrap() as usize;
        seen[i] += 1;
        assert!(
            stdout.contains(&format!("false  #{i} {} ", fd["class"].as_str().unwrap())),
            "false detection #{i} not listed:\n{stdout}"
        );
        assert!(f(&fd["best_iou"]) < 1.0);
    }
    assert!(seen.iter().all(|&n| n == 1), "detections matched or listed {seen:?} times");
    let counts = &demo["counts"];
    let all_objects: usize =
        demo["scenes"].as_array().unwrap().iter().map(|s| s["objects"].as_array().unwrap().len()).sum();
    assert_eq!(counts["objects"].as_u64(), Some(all_objects as u64));
    let (d, fd, m) = (f(&counts["detections"]), f(&counts["false_detections"]), f(&counts["matched"]));
    // The counts against what was written, not against each other: with one scene the
    // detections counted are report.json's; with more, the first scene's share is.
    let scenes = demo["scenes"].as_array().unwrap();
    if scenes.len() == 1 {
        assert_eq!(d as usize, detections, "counted detections against report.json: {counts}");
    }
    let matched_rows: usize =
        scenes.iter().map(|s| s["objects"].as_array().unwrap().iter().filter(|r| r["instance"].is_u64()).count()).sum();
    assert_eq!(m as usize, matched_rows, "{counts}");
    assert!(d >= detections as f64, "{counts}: fewer than the first scene's {detections} detections");
    if d > 0.0 {
        assert!((f(&demo["precision"]) - m / d).abs() < 1e-12, "{demo}");
    }
    assert!((f(&demo["recall"]) - m / all_objects as f64).abs() < 1e-12);
    let totals = demo["false_detections"].as_array().unwrap().len();
    assert_eq!(totals as f64, fd);
}

/// The README's main command: the paper's setting (640x480 scenes, the paper-setting model,
/// ten scenes) and the paper's Table 2 beside seg3d's, with precision beside recall.
#[test]
fn demo_runs_the_papers_setting_by_default() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = seg3d(&["demo", "--out", &s(&out)]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let report = json(&out.join("report.json"));
    assert!(report["weights"].as_str().unwrap().ends_with("models/d2_paper_prn_r18n.safetensors"), "{report}");
    let gt = json(&out.join("scenes/scene_0006/ground_truth.json"));
    assert_eq!((gt["camera"]["width"].as_u64(), gt["camera"]["height"].as_u64()), (Some(640), Some(480)));
    let demo = json(&out.join("demo.json"));
    assert_eq!(demo["scenes"].as_array().unwrap().len(), 10, "ten scenes by default");
    for want in ["the paper's Table 2 beside seg3d's", "recall", "precision", "false"] {
        assert!(stdout.contains(want), "the summary lacks `{want}`:\n{stdout}");
    }
    for dim in ["book    width", "bottle  height", "clock   diameter", "cup     width"] {
        assert!(stdout.contains(dim), "no paper row `{dim}`:\n{stdout}");
    }
    every_detection_is_accounted_for(&out, &stdout);
}

/// One scene where the one cup gets a second, false detection (the case reported in the
/// issue): the table lists it, the summary counts it, demo.json records it.
#[test]
fn a_false_detection_is_listed_counted_and_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = seg3d(&["demo", "--seed", "9100", "--index", "0", "--scenes", "1", "--out", &s(&out)]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let demo = json(&out.join("demo.json"));
    let false_detections = demo["scenes"][0]["false_detections"].as_array().unwrap();
    assert!(!false_detections.is_empty(), "no false detection recorded:\n{stdout}");
    let line = stdout.lines().find(|l| l.starts_with("matched ")).expect("a counts line");
    let n = false_detections.len();
    let d = demo["counts"]["detections"].as_u64().unwrap();
    assert!(line.contains(&format!("{n} of {d} detection")) && line.contains("(precision"), "{line}");
    assert!(f(&demo["precision"]) < 1.0);
    every_detection_is_accounted_for(&out, &stdout);
}

/// The same size, with its uncertainty and lower-bound flag, in the demo's table and
/// demo.json, report.json (`measured_size`), the box of detections3d.json and the viewer's
/// label, read from the page in headless Chromium; the viewer names the measurement and the frame.
#[test]
fn one_measured_size_everywhere() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = seg3d(&["demo", "--scenes", "1", "--out", &s(&out)]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let demo = json(&out.join("demo.json"));
    let report = json(&out.join("report.json"));
    let d3 = json(&out.join("detections3d.json"));
    let instances = report["lift"]["instances"].as_array().unwrap();
    let boxes = d3["detections"].as_array().unwrap();
    let mut checked = Vec::new();
    for r in demo["objects"].as_array().unwrap().iter().filter(|r| r["measured_mm"].is_array()) {
        let i = r["instance"].as_u64().unwrap() as usize;
        let (m, u) = (triple(&r["measured_mm"]), triple(&r["uncertainty_mm"]));
        let lower = r["lower_bound"].as_bool().unwrap();
        // report.json
        let ms = &instances[i]["measured_size"];
        assert_eq!((triple(&ms["whd_mm"]), triple(&ms["uncertainty_mm"])), (m, u), "report.json, instance {i}");
        assert_eq!(ms["lower_bound"].as_bool(), Some(lower));
        // detections3d.json: the box's sides are width, depth, height
        let det = boxes
            .iter()
            .find(|b| b["id"].as_str().and_then(|id| id.parse::<usize>().ok()) == Some(i))
            .unwrap_or_else(|| panic!("no box {i}: {d3}"));
        let size = &det["bbox"]["size"];
        for (got, want) in [(f(&size["x"]), m[0]), (f(&size["y"]), m[2]), (f(&size["z"]), m[1])] {
            assert!((got * 1e3 - want).abs() < 1e-9, "detections3d.json box {i}: {size} against {m:?} mm");
        }
        // the table's row
        let measured = format!("{:.0} x {:.0} x {:.0}", m[0], m[1], m[2]);
        assert!(
            stdout.lines().any(|l| l.contains(&measured) && l.contains(&format!("#{i} "))),
            "no table row with {measured} for #{i}:\n{stdout}"
        );
        checked.push((i, m, u, lower));
    }
    assert!(!checked.is_empty(), "no object measured:\n{stdout}");

    // The viewer, as a person sees it.
    let Some(bin) = browser::chromium("one_measured_size_everywhere") else { return };
    let mut b = browser::Browser::launch(&bin, 1000, 700);
    let page = out.join("viewer.html");
    b.open(
        &page,
        "document.documentElement.dataset.seg3dViewer === 'ready' || document.getElementById('errors').textContent",
    );
    assert_eq!(b.eval("document.getElementById('errors').textContent"), "", "the page reported errors");
    let labels = b.eval("JSON.stringify([...document.querySelectorAll('.label')].map((e) => e.textContent))");
    let labels: Vec<String> = serde_json::from_str(labels.as_str().unwrap()).unwrap();
    for (i, m, u, lower) in checked {
        let class = instances[i]["class_name"].as_str().unwrap();
        let label = labels
            .iter()
            .find(|l| l.starts_with(&format!("{i} {class} ")))
            .unwrap_or_else(|| panic!("no label for {i} {class}: {labels:?}"));
        let text = format!("{:.0} × {:.0} × {:.0} mm ± {:.0} {:.0} {:.0}", m[0], m[1], m[2], u[0], u[1], u[2]);
        assert!(label.contains(&text), "label {label:?} lacks {text:?}");
        assert_eq!(label.contains("lower bound"), lower, "label {label:?}: lower bound {lower}");
    }
    let measurement = b.eval("document.getElementById('measurement').textContent");
    assert!(measurement.as_str().unwrap().contains("gravity-aligned size on the support plane"), "{measurement}");
    let note = b.eval("document.getElementById('note').textContent");
    assert!(note.as_str().unwrap().contains("coordinates in the camera frame"), "{note}");
}

/// `--calibrate-sizes` writes the split-conformal factors of its scenes' ratios |error| / bound;
/// a run with that calibration states each size's ± as the factor times its bound, labelled a
/// 90 % interval; the shipped model's calibration beside its weights is the default, not for
/// the true masks, and `--no-size-calibration` states the bound. A calibration file is never
/// overwritten without --force, and a broken one is refused by name.
#[test]
fn a_size_calibration_turns_the_bound_into_the_stated_interval() {
    let tmp = tempfile::tempdir().unwrap();
    let cal = tmp.path().join("cal.json");
    let scenes = ["--seed", "9300", "--index", "0", "--scenes", "3"];
    let run = |name: &str, extra: &[&str]| -> Value {
        let out = tmp.path().join(name);
        let out_s = s(&out);
        let mut args = vec!["demo", "--out", &out_s];
        args.extend_from_slice(&scenes);
        args.extend_from_slice(extra);
        let o = seg3d(&args);
        ok(&o);
        json(&out.join("demo.json"))
    };
    let bound = run("bound", &["--no-size-calibration", "--calibrate-sizes", &s(&cal)]);
    assert!(bound["interval_level"].is_null(), "{}", bound["interval_level"]);
    // The factors, recomputed here from demo.json's rows: unoccluded, by the detection's class.
    let mut ratios: [Vec<f64>; 3] = Default::default();
    let rows: Vec<&Value> = bound["objects"].as_array().unwrap().iter().filter(|r| r["bound_mm"].is_array()).collect();
    assert!(!rows.is_empty());
    for r in &rows {
        assert_eq!(triple(&r["uncertainty_mm"]), triple(&r["bound_mm"]), "without a calibration the ± is the bound");
        if f(&r["occlusion"]) <= 0.01 && !r["truncated"].as_bool().unwrap() {
            let (e, b) = (triple(&r["error_mm"]), triple(&r["bound_mm"]));
            for k in 0..3 {
                ratios[k].push(e[k].abs() / b[k]);
            }
        }
    }
    let c = json(&cal);
    assert_eq!(f(&c["level"]), 0.9);
    for (k, mut r) in ratios.into_iter().enumerate() {
        r.sort_by(f64::total_cmp);
        let rank = ((r.len() + 1) as f64 * 0.9).ceil() as usize;
        let want = r[rank.min(r.len()) - 1];
        assert_eq!(f(&c["pooled"]["factors"][k]), want, "pooled factor {k} of {} ratios", r.len());
        assert_eq!(c["pooled"]["measurements"][k].as_u64(), Some(r.len() as u64));
    }
    // Three scenes give every class fewer than 20 measurements: each takes the pooled factors.
    let with = run("with", &["--size-calibration", &s(&cal)]);
    assert_eq!(f(&with["interval_level"]), 0.9);
    let pooled = triple(&c["pooled"]["factors"]);
    for r in with["objects"].as_array().unwrap().iter().filter(|r| r["bound_mm"].is_array()) {
        let (u, b) = (triple(&r["uncertainty_mm"]), triple(&r["bound_mm"]));
        for k in 0..3 {
            assert!((u[k] - pooled[k] * b[k]).abs() <= 1e-9 * u[k].abs().max(1.0), "{r}");
        }
    }
    // The shipped model's own calibration is the default; the true masks are not the model's.
    let shipped = run("shipped", &[]);
    assert_eq!(f(&shipped["interval_level"]), 0.9);
    let truth = run("truth", &["--true-masks"]);
    assert!(truth["interval_level"].is_null());
    // Never overwritten without --force; a broken file is refused by name.
    let out = tmp.path().join("again");
    let o = seg3d(&["demo", "--scenes", "1", "--out", &s(&out), "--calibrate-sizes", &s(&cal)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cal.json"), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(json(&cal), c, "the calibration was changed");
    std::fs::write(&cal, "{\"level\": 0.9}").unwrap();
    let o = seg3d(&["demo", "--scenes", "1", "--out", &s(&out), "--size-calibration", &s(&cal)]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cal.json") && err.contains("not a seg3d size calibration"), "{err}");
}
