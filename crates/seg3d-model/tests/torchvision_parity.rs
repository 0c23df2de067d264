//! Stage-by-stage parity of the torchvision flavour against torchvision 0.29.2 itself (fixtures
//! written by `tests/reference/torchvision_reference.py`; see its README for the tensor list).
//!
//! Tolerances, and why:
//! - dense tensors (preprocessed input, FPN levels, pooled features, head outputs, mask
//!   probabilities): largest absolute error at most 1e-4 of the reference's largest magnitude.
//!   Both sides compute in f32; convolution sums in a different order (and the batch norm
//!   folded into the weights) move values by a few ulps per layer, well below this bound.
//! - detections: the same count, every reference detection matched by one of ours with the
//!   same label, box IoU >= 0.999 and score within 1e-4; binary masks at IoU >= 0.99.
//! - boxes "agree" when IoU >= 0.999 or, for the sliver boxes random weights produce (a
//!   fraction of a pixel wide, where IoU is ill-conditioned), when every coordinate is within
//!   1e-4 of the image's long side: a relative 1e-5 error in a delta moves a 500-pixel anchor's
//!   edge by a few thousandths of a pixel, which is all of a 0.03-pixel box;
//! - RPN proposals: every proposal in both sets agrees (box IoU >= 0.999, score within 1e-4),
//!   and a proposal in one set only must be explained by a near tie: an NMS decision whose IoU
//!   lies within the error bound of the threshold, a score order or a top-k cut within the
//!   measured score error, or a cascade of those (`seg3d_testkit::parity::proposals_match` derives
//!   the bounds from the measured errors and checks the reference's set decision by decision).

use seg3d_model::{MaskHead, MaskRcnn, RawDetection, RgbImage, floats};
use seg3d_testkit::parity::{
    ProposalScores, check_dense, check_probabilities, end_to_end, image_for, match_detections, proposals_match,
    rpn_matches_under_noise,
};
use seg3d_testkit::{Fixture, device};

fn stages(model_name: &str, input: &str) {
    stages_on(model_name, input, "flex");
}

// Long on purpose (issue 27): one walk through the model, stage by stage, each stage fed the
// previous one's output and compared with torchvision's there before the next; split up, the
// story of where a difference first appears would be spread over functions.
fn stages_on(model_name: &str, input: &str, backend: &str) {
    let (w, h, pixels) = image_for(input);
    eprintln!("== stage by stage on {backend}");
    let dev = device(backend);
    let model = MaskRcnn::load(seg3d_testkit::fixture_path(&format!("tv_{model_name}.safetensors")), &dev)
        .expect("model loads");
    let fx = Fixture::open(&format!("tv_{model_name}_{input}.safetensors"));
    let image = RgbImage::new(w, h, &pixels).unwrap();

    // Preprocessing.
    let pre = model.preprocess(image).unwrap();
    assert_eq!(pre.resized.to_vec(), fx.usizes("resized_size"), "resized size");
    assert_eq!(pre.original.to_vec(), fx.usizes("orig_size"), "original size");
    check_dense("preprocessed", &pre.data, &[1, 3, pre.padded[0], pre.padded[1]], &fx, "preprocessed");

    // Backbone + FPN.
    let features = model.features(&pre);
    // torchvision names the levels p2..p6 '0'..'3' and 'pool'.
    for (level, key) in ["p2", "p3", "p4", "p5", "p6"].iter().zip(["fpn.0", "fpn.1", "fpn.2", "fpn.3", "fpn.pool"]) {
        let map = &features.get(level).tensor;
        let shape = map.dims().to_vec();
        check_dense(key, &floats(map.clone()).unwrap(), &shape, &fx, key);
    }

    // RPN.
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

    // Box head on the reference proposals.
    let heads = model.roi_heads();
    let pooled = heads.box_pooled(&features, &ref_props, &pre);
    let shape = pooled.dims().to_vec();
    check_dense("box.pooled", &floats(pooled.clone()).unwrap(), &shape, &fx, "box.pooled");
    let out = heads.box_predictions(pooled).unwrap();
    let nc = model.config().num_classes;
    check_dense("box.class_logits", &out.class_logits, &[ref_props.len(), nc], &fx, "box.class_logits");
    let nreg = out.box_regression.len() / ref_props.len();
    check_dense("box.box_regression", &out.box_regression, &[ref_props.len(), nreg], &fx, "box.box_regression");

    // Box inference from the reference head outputs: exact same decisions expected.
    let ref_det_boxes = fx.boxes("det.boxes_resized");
    let ref_det_scores = fx.f32s("det.scores");
    let ref_det_labels = fx.usizes("det.labels");
    let dets = heads.box_predictor().inference(
        &ref_props,
        &fx.f32s("box.class_logits"),
        &fx.f32s("box.box_regression"),
        pre.resized,
    );
    let (iou, ds) = match_detections(
        &dets,
        &ref_det_boxes,
        &ref_det_scores,
        &ref_det_labels,
        pre.resized[0].max(pre.resized[1]) as f32,
        1e-4,
    );
    eprintln!(
        "box inference from reference head outputs: {} detections, worst IoU {iou:.6}, worst score diff {ds:.2e}",
        dets.len()
    );

    // Mask head on the reference detections.
    let ref_raw: Vec<RawDetection> = ref_det_boxes
        .iter()
        .zip(&ref_det_scores)
        .zip(&ref_det_labels)
        .map(|((b, s), l)| RawDetection { bbox: *b, score: *s, label: *l })
        .collect();
    if !ref_raw.is_empty() {
        let MaskHead::Standard(head) = heads.mask_head() else { panic!("torchvision models have the standard head") };
        let mp = head.pooled(&features, &ref_det_boxes, pre.resized[0]);
        let shape = mp.dims().to_vec();
        check_dense("mask.pooled", &floats(mp.clone()).unwrap(), &shape, &fx, "mask.pooled");
        let (probs, side) = heads.mask_probabilities(&features, &ref_raw, &pre).unwrap();
        let labels: Vec<usize> = ref_raw.iter().map(|d| d.label).collect();
        let logits = floats(head.class_logits(mp, &labels)).unwrap();
        check_probabilities("mask.probs", &probs, &[ref_raw.len(), 1, side, side], &logits, &fx, "mask.probs");
    }
}

#[test]
fn r50n_synthetic_stage_by_stage() {
    stages("r50n", "synth");
}

#[test]
fn r50n_tum_stage_by_stage() {
    stages("r50n", "tum");
}

#[test]
fn r18n_synthetic_stage_by_stage() {
    stages("r18n", "synth");
}

#[test]
fn r18n_tum_stage_by_stage() {
    stages("r18n", "tum");
}

#[test]
fn r18n_synthetic_stage_by_stage_ndarray() {
    stages_on("r18n", "synth", "ndarray");
}

#[test]
fn r18n_synthetic_stage_by_stage_wgpu() {
    stages_on("r18n", "synth", "wgpu");
}

#[test]
fn r50n_tum_end_to_end_flex() {
    end_to_end("tv", "r50n", "tum", "flex");
}

#[test]
fn r18n_synthetic_end_to_end_flex() {
    end_to_end("tv", "r18n", "synth", "flex");
}

#[test]
fn r18n_tum_end_to_end_ndarray() {
    end_to_end("tv", "r18n", "tum", "ndarray");
}

#[test]
fn r50n_synthetic_end_to_end_ndarray() {
    end_to_end("tv", "r50n", "synth", "ndarray");
}

#[test]
fn r18n_synthetic_end_to_end_wgpu() {
    end_to_end("tv", "r18n", "synth", "wgpu");
}

#[test]
fn r18n_tum_end_to_end_wgpu() {
    end_to_end("tv", "r18n", "tum", "wgpu");
}

#[test]
fn r50n_synthetic_rpn_holds_under_twice_the_measured_level_error() {
    rpn_matches_under_noise("tv", "r50n", "synth", &["fpn.0", "fpn.1", "fpn.2", "fpn.3", "fpn.pool"]);
}
