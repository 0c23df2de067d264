//! seg3d-eval against pycocotools: the committed predictions on eight `seg3d synth` scenes
//! (seed 7, 320x240, 0.5-1.5 m, regenerated here: the generator is deterministic) give the
//! figures pycocotools 2.0.11's COCOeval gave for them (`tests/fixtures/pycocotools_expected.json`,
//! made by `tests/reference/eval_pycocotools.py` at the repository root), to 1e-3. The
//! expected numbers come from pycocotools, not from this crate.

use std::path::Path;

use seg3d_core::CocoRle;
use seg3d_eval::{CocoResult, IouType, STAT_NAMES, evaluate, load_scenes};

mod common;
use common::{fixture, fixture_json, scenes};

#[test]
fn mask_and_box_ap_match_pycocotools() {
    let tmp = tempfile::tempdir().unwrap();
    scenes(tmp.path());
    let mut ds = load_scenes(tmp.path()).unwrap();
    let expected = fixture_json("pycocotools_expected.json");
    assert_eq!(ds.images.len() as u64, expected["images"].as_u64().unwrap());
    let n_gt: usize = ds.images.iter().map(|i| i.gts.len()).sum();
    assert_eq!(n_gt as u64, expected["ground_truth"].as_u64().unwrap(), "the regenerated scenes are the fixture's");
    ds.load_predictions(&fixture("predictions.json")).unwrap();
    let n_dt: usize = ds.images.iter().map(|i| i.dts.len()).sum();
    assert_eq!(n_dt as u64, expected["predictions"].as_u64().unwrap());
    for (iou_type, key) in [(IouType::Segm, "segm"), (IouType::Bbox, "bbox")] {
        let ours = evaluate(&ds, iou_type);
        let theirs: Vec<f64> = expected[key]["stats"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let mut worst = 0.0f64;
        for (k, name) in STAT_NAMES.iter().enumerate() {
            let d = (ours.stats[k] - theirs[k]).abs();
            worst = worst.max(d);
            assert!(d <= 1e-3, "{key} {name}: ours {} pycocotools {}", ours.stats[k], theirs[k]);
        }
        for (name, ap) in &ours.per_category {
            let t = expected[key]["per_category_ap"][name].as_f64().unwrap();
            worst = worst.max((ap - t).abs());
            assert!((ap - t).abs() <= 1e-3, "{key} {name} AP: ours {ap} pycocotools {t}");
        }
        eprintln!(
            "{key}: AP {:.4} AP50 {:.4} AP75 {:.4}; largest difference from pycocotools {worst:.2e}",
            ours.stats[0], ours.stats[1], ours.stats[2]
        );
    }
}

#[test]
fn the_true_masks_score_one_and_no_predictions_zero() {
    let tmp = tempfile::tempdir().unwrap();
    scenes(tmp.path());
    let mut ds = load_scenes(tmp.path()).unwrap();
    let empty = evaluate(&ds, IouType::Segm);
    assert_eq!(empty.stats[0], 0.0, "no predictions: AP 0");
    let perfect: Vec<CocoResult> = ds
        .images
        .iter()
        .flat_map(|img| {
            img.gts.iter().map(|g| CocoResult {
                image_id: img.id,
                category_id: g.category,
                score: 0.9,
                bbox: Some(g.bbox),
                segmentation: Some(CocoRle::encode(&g.mask.to_mask())),
            })
        })
        .collect();
    ds.add_predictions(&perfect, Path::new("<perfect>")).unwrap();
    for t in [IouType::Segm, IouType::Bbox, IouType::Boundary] {
        let s = evaluate(&ds, t);
        for (k, name) in STAT_NAMES.iter().enumerate() {
            if *name == "AR1" {
                // One detection per image and category: scenes with two cups recall one.
                assert!(s.stats[k] > 0.5 && s.stats[k] < 1.0, "{t:?} AR1 = {}", s.stats[k]);
                continue;
            }
            // 1 where ground truth exists in that range, -1 where none does.
            // (Precision is tp / (tp + fp + eps), so "1" is 1 - 2e-16.)
            assert!(
                (s.stats[k] - 1.0).abs() < 1e-12 || (s.stats[k] == -1.0 && k != 0),
                "{t:?} {name} = {}",
                s.stats[k]
            );
        }
    }
}
