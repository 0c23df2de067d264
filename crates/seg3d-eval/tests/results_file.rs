//! COCO results files as pycocotools takes them. `tests/fixtures/results_coco.json` is what
//! [`write_results`] writes for the predictions of `predictions.json` (eight `seg3d synth`
//! scenes, see `tests/pycocotools.rs`): bbox and compressed-RLE masks. pycocotools 2.0.11 read
//! that very file (`COCO.loadRes`), decoded every mask to exactly the predicted mask, and
//! scored it with `COCOeval` (`tests/reference/results_pycocotools.py` at the repository root
//! wrote `results_coco_expected.json`). Here: our writer still writes those bytes, and
//! seg3d-eval reading the file scores what pycocotools scored.
//!
//! Regenerate: `SEG3D_EVAL_WRITE_FIXTURES=/tmp/eval_scenes cargo test -p seg3d-eval --test
//! results_file` rewrites `results_coco.json` and writes the scenes there, then run the script.

use std::path::Path;

use seg3d_core::CocoRle;
use seg3d_eval::{
    CroppedMask, EvalError, IouType, STAT_NAMES, evaluate, load_scenes, read_results, results_json, write_results,
};

mod common;
use common::{fixture, fixture_json, scenes};

#[test]
fn the_writer_writes_the_file_pycocotools_read() {
    let results = read_results(&fixture("predictions.json")).unwrap();
    let text = results_json(&results);
    if let Some(dir) = std::env::var_os("SEG3D_EVAL_WRITE_FIXTURES") {
        std::fs::write(fixture("results_coco.json"), &text).unwrap();
        std::fs::create_dir_all(&dir).unwrap();
        scenes(Path::new(&dir));
    }
    let committed = std::fs::read_to_string(fixture("results_coco.json")).unwrap();
    assert!(text == committed, "write_results no longer writes tests/fixtures/results_coco.json byte for byte");
    // Through a file, the same bytes, and they read back as the same results.
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("results.json");
    write_results(&path, &results, false).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), committed);
    assert_eq!(read_results(&path).unwrap(), results);
    // Not replaced unasked.
    let e = write_results(&path, &results[..1], false).unwrap_err();
    assert!(matches!(e, EvalError::OutputExists { .. }), "{e}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), committed);
    write_results(&path, &results[..1], true).unwrap();
    assert_eq!(read_results(&path).unwrap(), results[..1]);
}

#[test]
fn seg3d_eval_scores_our_results_file_as_pycocotools_does() {
    let tmp = tempfile::tempdir().unwrap();
    scenes(tmp.path());
    let mut ds = load_scenes(tmp.path()).unwrap();
    let expected = fixture_json("results_coco_expected.json");
    assert_eq!(expected["pycocotools"], "2.0.11");
    ds.load_predictions(&fixture("results_coco.json")).unwrap();
    let n_dt: usize = ds.images.iter().map(|i| i.dts.len()).sum();
    assert_eq!(n_dt as u64, expected["results"].as_u64().unwrap());

    // The masks are the ones pycocotools decoded: same area, same box (`mask.toBbox`).
    let results = read_results(&fixture("results_coco.json")).unwrap();
    for (k, r) in results.iter().enumerate() {
        let m = CroppedMask::from(r.segmentation.as_ref().unwrap());
        assert_eq!(m.area(), expected["mask_areas"][k].as_u64().unwrap(), "result {k}");
        let bbox: Vec<f64> =
            expected["mask_bboxes"][k].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert_eq!(m.bbox_xywh().to_vec(), bbox, "result {k}");
    }

    // The same arithmetic on both sides except the order of summation in the final means
    // (NumPy sums pairwise, we left to right): over the at most 10 x 101 x 5 precision values
    // of a mean, the rounding differs by at most ~5000 x 2^-53 ≈ 6e-13.
    for (iou_type, key) in [(IouType::Segm, "segm"), (IouType::Bbox, "bbox")] {
        let ours = evaluate(&ds, iou_type);
        let mut worst = 0.0f64;
        for (k, name) in STAT_NAMES.iter().enumerate() {
            let theirs = expected[key]["stats"][k].as_f64().unwrap();
            let d = (ours.stats[k] - theirs).abs();
            worst = worst.max(d);
            assert!(d <= 1e-12, "{key} {name}: ours {} pycocotools {theirs}", ours.stats[k]);
        }
        for (name, ap) in &ours.per_category {
            let t = expected[key]["per_category_ap"][name].as_f64().unwrap();
            worst = worst.max((ap - t).abs());
            assert!((ap - t).abs() <= 1e-12, "{key} {name} AP: ours {ap} pycocotools {t}");
        }
        eprintln!("{key}: AP {:.4}; largest difference from pycocotools {worst:.2e}", ours.stats[0]);
    }
}

#[test]
fn malformed_results_name_the_result() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.json");
    let write = |text: &str| std::fs::write(&path, text).unwrap();
    write(r#"[{"image_id": 0, "category_id": 1, "score": 0.5, "segmentation": {"size": [4, 4], "counts": "1~"}}]"#);
    let e = read_results(&path).unwrap_err().to_string();
    assert!(e.contains("result 0") && e.contains("outside '0'..='o'"), "{e}");
    write(
        r#"[{"image_id": 0, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]},
            {"image_id": 0, "category_id": 1, "score": 0.5, "segmentation": {"size": [4, 4], "counts": "5"}}]"#,
    );
    let e = read_results(&path).unwrap_err().to_string();
    assert!(e.contains("result 1") && e.contains("add up to 5 pixels"), "{e}");
    // Uncompressed runs beyond pycocotools' 32-bit counts (which it would wrap).
    write(
        r#"[{"image_id": 0, "category_id": 1, "score": 0.5, "segmentation": {"size": [4, 4], "counts": [16]}},
            {"image_id": 0, "category_id": 1, "score": 0.5,
             "segmentation": {"size": [65536, 65536], "counts": [4294967296]}}]"#,
    );
    let e = read_results(&path).unwrap_err().to_string();
    assert!(e.contains("result 1") && e.contains("run 0 is 4294967296 pixels") && e.contains("32-bit"), "{e}");
    write(r#"{"image_id": 0}"#);
    assert!(read_results(&path).unwrap_err().to_string().contains("not a JSON list"));
    // A mask whose runs do not cover its size cannot be made, so it cannot be written either.
    let e = CocoRle::from_runs(2, 2, vec![1, 2]).unwrap_err().to_string();
    assert!(e.contains("add up to 3 pixels"), "{e}");
}
