//! Boundary IoU and Boundary AP against the reference definition: the committed predictions on
//! the eight `seg3d synth` scenes of `tests/pycocotools.rs` give the figures that
//! `tests/reference/boundary_iou_reference.py` computed with OpenCV's erosion (the
//! boundary-iou-api's `mask_to_boundary`) and pycocotools 2.0.11's COCOeval with
//! min(mask IoU, boundary IoU) as the IoU (`tests/fixtures/boundary_expected.json`): every
//! boundary's pixel count exactly, Boundary AP's twelve figures and per-class AP, and the matched
//! figure, to 1e-3. The expected numbers come from OpenCV and pycocotools, not from this crate.

use seg3d_eval::{CroppedMask, DILATION_RATIO, IouType, STAT_NAMES, evaluate, load_scenes, mask_to_boundary, matched};
use serde_json::Value;

mod common;
use common::{fixture, fixture_json, scenes};

fn close(ours: f64, theirs: &Value, what: &str) -> f64 {
    let t = theirs.as_f64().unwrap();
    assert!((ours - t).abs() <= 1e-3, "{what}: ours {ours}, reference {t}");
    (ours - t).abs()
}

#[test]
fn boundaries_of_hand_made_rectangles_match_opencv() {
    let expected = fixture_json("boundary_expected.json");
    assert_eq!(expected["dilation_ratio"].as_f64(), Some(DILATION_RATIO));
    let cases = expected["synthetic"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for c in cases {
        let s: Vec<u32> = c["size"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        let r: Vec<u32> = c["rect"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        let m = CroppedMask::from_fn(s[0], s[1], |x, y| (r[0]..r[2]).contains(&x) && (r[1]..r[3]).contains(&y));
        let b = mask_to_boundary(&m, DILATION_RATIO);
        assert_eq!(b.area(), c["boundary_px"].as_u64().unwrap(), "{s:?} image, rect {r:?}");
    }
}

#[test]
fn boundary_ap_and_matched_ious_match_the_reference() {
    let tmp = tempfile::tempdir().unwrap();
    scenes(tmp.path());
    let mut ds = load_scenes(tmp.path()).unwrap();
    let expected = fixture_json("boundary_expected.json");
    let gt_px: Vec<u64> = ds.images.iter().flat_map(|i| i.gts.iter().map(|g| g.boundary().area())).collect();
    let want: Vec<u64> = expected["gt_boundary_px"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(gt_px, want, "ground-truth boundaries (pixels per object)");

    // Predictions in file order: their boundaries, then AP.
    let results: Vec<seg3d_eval::CocoResult> =
        serde_json::from_str(&std::fs::read_to_string(fixture("predictions.json")).unwrap()).unwrap();
    let dt_px: Vec<u64> = results
        .iter()
        .map(|r| mask_to_boundary(&CroppedMask::from(r.segmentation.as_ref().unwrap()), DILATION_RATIO).area())
        .collect();
    let want: Vec<u64> = expected["dt_boundary_px"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(dt_px, want, "predicted boundaries (pixels per prediction)");
    ds.load_predictions(&fixture("predictions.json")).unwrap();

    let ours = evaluate(&ds, IouType::Boundary);
    assert_eq!(ours.iou_type, "boundary");
    let mut worst = 0.0f64;
    for (k, name) in STAT_NAMES.iter().enumerate() {
        worst = worst.max(close(ours.stats[k], &expected["boundary"]["stats"][k], &format!("boundary {name}")));
    }
    for (name, ap) in &ours.per_category {
        worst = worst.max(close(*ap, &expected["boundary"]["per_category_ap"][name], &format!("boundary AP {name}")));
    }
    // Boundary AP is below mask AP: the minimum of two IoUs can only be lower.
    let segm = evaluate(&ds, IouType::Segm);
    assert!(ours.stats[0] < segm.stats[0], "boundary AP {} mask AP {}", ours.stats[0], segm.stats[0]);

    let m = matched(&ds);
    let e = &expected["matched"];
    assert_eq!(m.objects as u64, e["objects"].as_u64().unwrap());
    assert_eq!(m.matched_objects as u64, e["matched_objects"].as_u64().unwrap());
    assert_eq!((m.min_score, m.min_mask_iou), (0.5, 0.5));
    worst = worst.max(close(m.mean_mask_iou_of_matched.unwrap(), &e["mean_mask_iou_of_matched"], "mean mask IoU"));
    worst = worst.max(close(
        m.mean_boundary_iou_of_matched.unwrap(),
        &e["mean_boundary_iou_of_matched"],
        "mean boundary IoU",
    ));
    eprintln!(
        "boundary AP {:.4} (mask AP {:.4}); matched {} of {}, mean boundary IoU {:.4}; largest difference from the \
         reference {worst:.2e}",
        ours.stats[0],
        segm.stats[0],
        m.matched_objects,
        m.objects,
        m.mean_boundary_iou_of_matched.unwrap()
    );
}
