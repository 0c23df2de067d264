//! Stage-by-stage parity of the detectron2 flavour (plain Mask R-CNN and PointRend) against
//! our PyTorch re-implementation of detectron2's inference (`tests/reference/d2_reference.py`;
//! its README lists every tensor and the semantics).
//!
//! Tolerances, and why:
//! - the Pillow-resized 8-bit image: exact (integer arithmetic on both sides);
//! - dense tensors: largest error at most 1e-4 of the reference's largest magnitude (f32 on
//!   both sides, sums in another order, batch norm folded into the convs);
//! - detections: same count, same labels, box IoU >= 0.999, scores within 1e-4;
//! - boxes "agree" at IoU >= 0.999, or for sliver boxes (random weights make some a fraction
//!   of a pixel wide, where IoU is ill-conditioned) with every coordinate within 1e-4 of the
//!   image's long side;
//! - RPN proposals: every proposal in both sets agrees, and one in one set only must be
//!   explained by a near tie (an NMS decision within the IoU error bound of the threshold, a
//!   score order or top-k cut within the measured score error, or a cascade of those; see
//!   `seg3d_testkit::parity::proposals_match` and the margins table of the reference README);
//! - PointRend steps: the uncertain-point selection of steps 1-3 has gaps down to 1e-7
//!   between the 784th and 785th point, below the f32 noise of the features, so a selected
//!   point may swap with its neighbour (we report how many detections select exactly the
//!   reference's set). Per step we require the predicted-class logits within 1e-4 of the
//!   largest magnitude on all but 0.1 % of the sampled cells, at least one (a swapped point
//!   leaves one cell with the upsampled instead of the refined value);
//! - final masks: IoU >= 0.99 against the reference's binary masks.

use seg3d_model::{MaskHead, MaskRcnn, RawDetection, RgbImage, floats, ints, resize_bilinear_u8};
use seg3d_testkit::parity::{
    DENSE_TOL, ProposalScores, check_dense, check_probabilities, end_to_end, image_for, match_detections,
    proposals_match, rpn_matches_under_noise,
};
use seg3d_testkit::{Fixture, Reference, compare, device};

/// The predicted-class channel of a reference `[D, K, S, S]` tensor, as dense values (full or
/// sampled form); compared cell by cell, counting cells off by more than the tolerance.
fn check_class_logits(what: &str, ours: &[f32], s: usize, labels: &[usize], k: usize, fx: &Fixture, name: &str) {
    let per = s * s;
    let (values, idx): (Vec<f64>, Vec<usize>) = match fx.reference(name) {
        Reference::Full(t) => (t.values, (0..labels.len() * k * per).collect()),
        Reference::Sampled { idx, val, .. } => (val, idx),
    };
    let mut absmax = 0.0f64;
    let mut compared = Vec::new();
    for (v, i) in values.iter().zip(&idx) {
        let (d, rest) = (i / (k * per), i % (k * per));
        let (c, cell) = (rest / per, rest % per);
        if c == labels[d] {
            absmax = absmax.max(v.abs());
            compared.push((ours[d * per + cell] as f64, *v));
        }
    }
    let tol = DENSE_TOL * absmax;
    let off = compared.iter().filter(|(a, b)| (a - b).abs() > tol).count();
    let worst = compared.iter().map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!("{what}: {} cells compared, {off} beyond {tol:.2e}, worst {worst:.3e}", compared.len());
    // A swapped point changes one cell; the fixture holds a sample of the cells, so a single
    // swapped cell can land in it: allow 0.1 % of the compared cells, at least one.
    let allowed = (0.001 * compared.len() as f64).max(1.0);
    assert!(off as f64 <= allowed, "{what}: {off} of {} cells differ", compared.len());
}

fn stages(model_name: &str, input: &str) {
    stages_on(model_name, input, "flex");
}

// Long on purpose (issue 27): one walk through the model, stage by stage, each stage fed the
// previous one's output and compared with detectron2's there before the next; split up, the
// story of where a difference first appears would be spread over functions.
fn stages_on(model_name: &str, input: &str, backend: &str) {
    let (w, h, pixels) = image_for(input);
    eprintln!("== stage by stage on {backend}");
    let dev = device(backend);
    let model = MaskRcnn::load(seg3d_testkit::fixture_path(&format!("d2_{model_name}.safetensors")), &dev)
        .expect("model loads");
    let fx = Fixture::open(&format!("d2_{model_name}_{input}.safetensors"));
    let cfg = model.config().clone();

    // Pillow's resize, exactly (HWC, BGR in the fixture).
    let resized = fx.usizes("resized_size");
    let ours = resize_bilinear_u8(&pixels, 3, [h, w], [resized[0], resized[1]]);
    let bgr: Vec<f32> = ours.chunks_exact(3).flat_map(|p| [p[2] as f32, p[1] as f32, p[0] as f32]).collect();
    let (err, _) = compare(&bgr, &[resized[0], resized[1], 3], &fx.reference("resized_image"));
    assert_eq!(err, 0.0, "Pillow resize differs");

    let pre = model.preprocess(RgbImage::new(w, h, &pixels).unwrap()).unwrap();
    assert_eq!(pre.resized.to_vec(), resized);
    check_dense("preprocessed", &pre.data, &[1, 3, pre.padded[0], pre.padded[1]], &fx, "preprocessed");
    let features = model.features(&pre);
    for map in features.maps() {
        let key = format!("fpn.{}", map.name);
        let shape = map.tensor.dims().to_vec();
        check_dense(&key, &floats(map.tensor.clone()).unwrap(), &shape, &fx, &key);
    }

    let rpn = model.proposal_generator();
    let candidates = rpn.candidates(&features, &pre).unwrap();
    let ref_props = fx.boxes("rpn.proposals");
    let ref_scores = fx.f32s("rpn.scores");
    let scale = pre.resized[0].max(pre.resized[1]) as f32;
    proposals_match(
        &format!("rpn on {backend}"),
        rpn,
        &candidates,
        &ref_props,
        &ref_scores,
        scale,
        ProposalScores::of(model.config().flavour),
    );

    let heads = model.roi_heads();
    let pooled = heads.box_pooled(&features, &ref_props, &pre);
    let shape = pooled.dims().to_vec();
    check_dense("box.pooled", &floats(pooled.clone()).unwrap(), &shape, &fx, "box.pooled");
    let out = heads.box_predictions(pooled).unwrap();
    check_dense("box.class_logits", &out.class_logits, &[ref_props.len(), cfg.num_classes], &fx, "box.class_logits");
    let nreg = out.box_regression.len() / ref_props.len();
    check_dense("box.box_regression", &out.box_regression, &[ref_props.len(), nreg], &fx, "box.box_regression");

    let ref_boxes = fx.boxes("det.boxes_resized");
    let ref_det_scores = fx.f32s("det.scores");
    let ref_labels = fx.usizes("det.labels");
    let dets = heads.box_predictor().inference(
        &ref_props,
        &fx.f32s("box.class_logits"),
        &fx.f32s("box.box_regression"),
        pre.resized,
    );
    let (iou, ds) = match_detections(
        &dets,
        &ref_boxes,
        &ref_det_scores,
        &ref_labels,
        pre.resized[0].max(pre.resized[1]) as f32,
        1e-4,
    );
    eprintln!("box inference: {} detections, worst IoU {iou:.6}, worst score diff {ds:.2e}", dets.len());

    let ref_raw: Vec<RawDetection> = ref_boxes
        .iter()
        .zip(&ref_det_scores)
        .zip(&ref_labels)
        .map(|((b, s), l)| RawDetection { bbox: *b, score: *s, label: *l })
        .collect();
    let k = cfg.num_classes - 1;
    if let MaskHead::PointRend(head) = heads.mask_head() {
        let labels: Vec<usize> = ref_raw.iter().map(|d| d.label).collect();
        let trace = head.forward(&features, &ref_boxes, &labels, pre.padded, true).unwrap();
        let shape = trace.coarse_features.dims().to_vec();
        check_dense(
            "point_rend.coarse_features",
            &floats(trace.coarse_features).unwrap(),
            &shape,
            &fx,
            "point_rend.coarse_features",
        );
        let shape = trace.coarse_logits.dims().to_vec();
        check_dense(
            "point_rend.coarse_logits",
            &floats(trace.coarse_logits).unwrap(),
            &shape,
            &fx,
            "point_rend.coarse_logits",
        );
        for (s, step) in trace.steps.iter().enumerate() {
            let idx = ints(step.point_indices.clone()).unwrap();
            let p = step.point_indices.dims()[1];
            let sets = fx.get(&format!("point_rend.step{s}.point_indices_set")).values.clone();
            let same = (0..ref_raw.len())
                .filter(|&d| {
                    let row = &idx[d * p..(d + 1) * p];
                    let sum: i64 = row.iter().sum();
                    let sq: i64 = row.iter().map(|v| v * v).sum();
                    sum as f64 == sets[d * 2] && sq as f64 == sets[d * 2 + 1]
                })
                .count();
            // Reported, not asserted: see the module docs (selection gaps below the f32 noise).
            eprintln!("step {s}: {same}/{} detections select exactly the reference's point set", ref_raw.len());
            if s == 0 {
                let shape = step.point_logits.dims().to_vec();
                check_dense(
                    "point_rend.step0.point_logits",
                    &floats(step.point_logits.clone()).unwrap(),
                    &shape,
                    &fx,
                    "point_rend.step0.point_logits",
                );
            }
            let side = step.logits.dims()[2];
            let ours = floats(step.logits.clone()).unwrap();
            check_class_logits(
                &format!("point_rend.step{s}.logits"),
                &ours,
                side,
                &ref_labels,
                k,
                &fx,
                &format!("point_rend.step{s}.logits"),
            );
        }
    } else {
        let MaskHead::Standard(head) = heads.mask_head() else { unreachable!("the other kind is handled above") };
        let mp = head.pooled(&features, &ref_boxes, pre.resized[0]);
        let shape = mp.dims().to_vec();
        check_dense("mask.pooled", &floats(mp.clone()).unwrap(), &shape, &fx, "mask.pooled");
        let (probs, side) = heads.mask_probabilities(&features, &ref_raw, &pre).unwrap();
        let labels: Vec<usize> = ref_raw.iter().map(|d| d.label).collect();
        let logits = floats(head.class_logits(mp, &labels)).unwrap();
        check_probabilities("mask.probs", &probs, &[ref_raw.len(), 1, side, side], &logits, &fx, "mask.probs");
    }
}

#[test]
fn pointrend_synthetic_stage_by_stage() {
    stages("prn", "synth");
}

#[test]
fn pointrend_tum_stage_by_stage() {
    stages("prn", "tum");
}

#[test]
fn mask_rcnn_synthetic_stage_by_stage() {
    stages("mrcnn", "synth");
}

#[test]
fn mask_rcnn_tum_stage_by_stage() {
    stages("mrcnn", "tum");
}

#[test]
fn pointrend_synthetic_stage_by_stage_ndarray() {
    stages_on("prn", "synth", "ndarray");
}

#[test]
fn pointrend_synthetic_stage_by_stage_wgpu() {
    stages_on("prn", "synth", "wgpu");
}

#[test]
fn pointrend_tum_end_to_end_flex() {
    end_to_end("d2", "prn", "tum", "flex");
}

#[test]
fn mask_rcnn_tum_end_to_end_flex() {
    end_to_end("d2", "mrcnn", "tum", "flex");
}

#[test]
fn pointrend_synthetic_end_to_end_ndarray() {
    end_to_end("d2", "prn", "synth", "ndarray");
}

#[test]
fn mask_rcnn_synthetic_end_to_end_ndarray() {
    end_to_end("d2", "mrcnn", "synth", "ndarray");
}

#[test]
fn pointrend_synthetic_end_to_end_wgpu() {
    end_to_end("d2", "prn", "synth", "wgpu");
}

#[test]
fn mask_rcnn_tum_end_to_end_wgpu() {
    end_to_end("d2", "mrcnn", "tum", "wgpu");
}

#[test]
fn pointrend_synthetic_rpn_holds_under_twice_the_measured_level_error() {
    rpn_matches_under_noise("d2", "prn", "synth", &["fpn.p2", "fpn.p3", "fpn.p4", "fpn.p5", "fpn.p6"]);
}
