//! Helpers shared by the parity tests: reference images, dense comparisons, detection
//! matching and the tolerances they use (each documented where it is defined).

use seg3d_model::fast_rcnn::RawDetection;
use seg3d_model::{Detection, MaskRcnn, RgbImage};

use super::{
    Fixture, Reference, box_distance, box_iou, boxes_agree, compare, device, load_rgb, sample_data, unpack_bits,
};

/// Dense tensors: largest absolute error at most this fraction of the reference's largest
/// magnitude (both sides compute in f32; see the parity test files for why it suffices).
pub const DENSE_TOL: f64 = 1e-4;

pub fn image_for(input: &str) -> Option<(usize, usize, Vec<u8>)> {
    match input {
        "synth" => Some(load_rgb(&super::fixture_path("synthetic.png"))),
        "tum" => sample_data().map(|d| load_rgb(&d.join("tum_desk/color.png"))),
        other => panic!("unknown input {other}"),
    }
}

pub fn check_dense(what: &str, ours: &[f32], shape: &[usize], fx: &Fixture, name: &str) -> f64 {
    let (err, absmax) = compare(ours, shape, &fx.reference(name));
    let rel = err / absmax.max(1e-12);
    eprintln!("{}: {what}: max abs err {err:.3e} (ref |max| {absmax:.3e}, relative {rel:.3e})", fx.path.display());
    assert!(rel <= DENSE_TOL, "{what}: relative error {rel:.3e} > {DENSE_TOL:e}");
    rel
}

/// Every reference detection matched by one of ours: same label, IoU >= 0.999, score within
/// 1e-4; counts equal. Returns (worst IoU, worst score difference).
pub fn match_detections(
    ours: &[RawDetection],
    ref_boxes: &[[f32; 4]],
    ref_scores: &[f32],
    ref_labels: &[usize],
    scale: f32,
    score_tol: f64,
) -> (f64, f64) {
    assert_eq!(ours.len(), ref_boxes.len(), "number of detections differs");
    let mut used = vec![false; ours.len()];
    let (mut worst_iou, mut worst_score) = (1.0f64, 0.0f64);
    for i in 0..ref_boxes.len() {
        let best = (0..ours.len())
            .filter(|&j| !used[j] && ours[j].label == ref_labels[i])
            .min_by(|&a, &b| {
                box_distance(ours[a].bbox, ref_boxes[i]).total_cmp(&box_distance(ours[b].bbox, ref_boxes[i]))
            })
            .unwrap_or_else(|| panic!("reference detection {i} (label {}) has no match", ref_labels[i]));
        used[best] = true;
        let iou = box_iou(ours[best].bbox, ref_boxes[i]);
        let ds = (ours[best].score - ref_scores[i]).abs() as f64;
        worst_iou = worst_iou.min(iou);
        worst_score = worst_score.max(ds);
        assert!(
            iou >= 0.999 || boxes_agree(ours[best].bbox, ref_boxes[i], scale),
            "detection {i}: IoU {iou} < 0.999 ({:?} vs {:?})",
            ours[best].bbox,
            ref_boxes[i]
        );
        assert!(ds <= score_tol, "detection {i}: score differs by {ds} (bound {score_tol:.2e})");
    }
    (worst_iou, worst_score)
}

/// Scores are softmax probabilities of class logits of magnitude L; logits within DENSE_TOL * L
/// move a probability by at most DENSE_TOL * L / 2 (|dp_i| <= 2 p_i (1 - p_i) max|dz|). The
/// guide's 1e-4 holds when L <= 2.
pub fn score_tolerance(fx: &Fixture) -> f64 {
    let l = match fx.reference("box.class_logits") {
        Reference::Full(t) => t.values.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        Reference::Sampled { absmax, .. } => absmax,
    };
    (DENSE_TOL * l / 2.0).max(1e-4)
}

/// IoU of two binary masks (1 when both are empty).
pub fn mask_iou(ours: &[bool], reference: &[bool]) -> f64 {
    let inter = ours.iter().zip(reference).filter(|(a, b)| **a && **b).count();
    let union = ours.iter().zip(reference).filter(|(a, b)| **a || **b).count();
    if union == 0 { 1.0 } else { inter as f64 / union as f64 }
}

/// The whole pipeline from the image, on `backend`, against the reference's final output.
/// The whole pipeline from the image, on `backend`, against the reference's final output for
/// fixture `{prefix}_{model_name}`: detections as in [`match_detections`], the first K masks
/// (stored bit for bit) at IoU >= 0.99.
pub fn end_to_end(prefix: &str, model_name: &str, input: &str, backend: &str) {
    let weights = super::fixture_path(&format!("{prefix}_{model_name}.safetensors"));
    end_to_end_with(&weights, prefix, model_name, input, backend);
}

/// [`end_to_end`] with the model loaded from `weights` (a converted copy of the fixture's
/// weights, say) instead of the fixture's own weights file.
pub fn end_to_end_with(weights: &std::path::Path, prefix: &str, model_name: &str, input: &str, backend: &str) {
    let Some((w, h, pixels)) = image_for(input) else { return };
    let dev = device(backend);
    let model = MaskRcnn::load(weights, &dev).expect("model loads");
    let fx = Fixture::open(&format!("{prefix}_{model_name}_{input}.safetensors"));
    let dets = model.detect(RgbImage::new(w, h, &pixels).unwrap()).unwrap();
    let (iou, ds, worst_mask_iou) = matches_reference(&dets, &fx, w, h, score_tolerance(&fx));
    eprintln!(
        "{backend} {prefix}_{model_name}/{input}: {} detections, worst box IoU {iou:.6}, worst score diff {ds:.2e}, worst mask IoU {worst_mask_iou:.5}",
        dets.len()
    );
}

/// Our detections `dets` on a `w x h` image against an end-to-end reference `fx`: detections
/// as in [`match_detections`] (scores within `score_tol`), and each of the masks stored bit for
/// bit (the first K, or all) at IoU >= 0.99 against our same-label detection of the closest box,
/// the stored mask's pixel count equal to its `det.mask_area`. Returns the worst box IoU, score
/// difference and mask IoU.
pub fn matches_reference(dets: &[Detection], fx: &Fixture, w: usize, h: usize, score_tol: f64) -> (f64, f64, f64) {
    let raw: Vec<RawDetection> =
        dets.iter().map(|d| RawDetection { bbox: d.bbox, score: d.score, label: d.label }).collect();
    let ref_boxes = fx.boxes("det.boxes");
    let ref_scores = fx.f32s("det.scores");
    let ref_labels = fx.usizes("det.labels");
    let (iou, ds) = match_detections(&raw, &ref_boxes, &ref_scores, &ref_labels, w.max(h) as f32, score_tol);
    let bits = fx.get("det.masks_bits");
    let areas = fx.usizes("det.mask_area");
    let (k, row) = (bits.shape[0], bits.shape[1]);
    let mut worst_mask_iou = 1.0f64;
    for i in 0..k {
        // Our detection matching reference i.
        let j = (0..dets.len())
            .filter(|&j| dets[j].label == ref_labels[i])
            .max_by(|&a, &b| box_iou(dets[a].bbox, ref_boxes[i]).total_cmp(&box_iou(dets[b].bbox, ref_boxes[i])))
            .unwrap();
        let reference = unpack_bits(&bits.values[i * row..(i + 1) * row], w * h);
        assert_eq!(reference.iter().filter(|&&b| b).count(), areas[i], "mask {i}: stored bits and det.mask_area");
        let miou = mask_iou(&dets[j].mask.binary(), &reference);
        worst_mask_iou = worst_mask_iou.min(miou);
        assert!(miou >= 0.99, "mask {i} ({}): IoU {miou} < 0.99", dets[j].class_name);
    }
    (iou, ds, worst_mask_iou)
}

/// The f16 / bf16 weights file `weights` end to end on the synthetic image against `reference`
/// (tv_r18n_f16_synth / tv_r18n_bf16_synth): the reference ran torchvision with the
/// f16/bf16-rounded weights cast back to f32. Scores are compared as in the parity tests:
/// softmax of class logits of magnitude L (the same model's f32 fixture gives L) moves by at
/// most 1e-4 * L / 2 when the logits are within 1e-4 * L.
pub fn low_precision_matches(weights: &std::path::Path, reference: &str) {
    let file = weights.display();
    let model = MaskRcnn::load(weights, &device("flex")).unwrap();
    let fx = Fixture::open(reference);
    let logit_scale = match Fixture::open("tv_r18n_synth.safetensors").reference("box.class_logits") {
        Reference::Full(t) => t.values.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        Reference::Sampled { absmax, .. } => absmax,
    };
    let score_tol = (1e-4 * logit_scale / 2.0).max(1e-4) as f32;
    let (w, h, px) = load_rgb(&super::fixture_path("synthetic.png"));
    let dets = model.detect(RgbImage::new(w, h, &px).unwrap()).unwrap();
    let boxes = fx.boxes("det.boxes");
    let scores = fx.f32s("det.scores");
    let labels = fx.usizes("det.labels");
    assert_eq!(dets.len(), boxes.len(), "{file}: number of detections");
    for i in 0..boxes.len() {
        let best = dets
            .iter()
            .filter(|d| d.label == labels[i])
            .min_by(|a, b| box_distance(a.bbox, boxes[i]).total_cmp(&box_distance(b.bbox, boxes[i])))
            .unwrap_or_else(|| panic!("{file}: no detection of label {}", labels[i]));
        let ok = boxes_agree(best.bbox, boxes[i], w.max(h) as f32) && (best.score - scores[i]).abs() <= score_tol;
        assert!(
            ok,
            "{file}: reference detection {i} {:?} {} not matched (closest {:?} {})",
            boxes[i], scores[i], best.bbox, best.score
        );
    }
}
