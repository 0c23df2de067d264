//! The model's parity checks against the Python references: reference images, dense comparisons, detection
//! matching and the tolerances they use (each documented where it is defined).

use seg3d_model::{
    Detection, FeatureMaps, Flavour, MaskRcnn, PYRAMID_LEVELS, RawDetection, RgbImage, Rpn, RpnCandidates,
};

use crate::{
    Fixture, Reference, box_distance, box_iou, boxes_agree, compare, device, frame_file, load_rgb, unpack_bits,
};

/// Dense tensors: largest absolute error at most this fraction of the reference's largest
/// magnitude (both sides compute in f32; see the parity test files for why it suffices).
pub const DENSE_TOL: f64 = 1e-4;

/// The input images of the fixtures: `synth` (tests/fixtures/synthetic.png) and `tum` (the
/// TUM desk frame): (width, height, RGB bytes).
pub fn image_for(input: &str) -> (usize, usize, Vec<u8>) {
    match input {
        "synth" => load_rgb(&crate::fixture_path("synthetic.png")),
        "tum" => load_rgb(&frame_file("tum_desk", "color.png")),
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

/// Sigmoid probabilities `ours` (of `shape`) against the reference `name`, given the logits
/// they came from. Probabilities are sigmoids of logits of magnitude `L`: logits within
/// `DENSE_TOL * L` move a probability by at most `DENSE_TOL * L / 4` (`σ' <= 1/4`), so that is
/// the bound. Returns the largest absolute error.
pub fn check_probabilities(what: &str, ours: &[f32], shape: &[usize], logits: &[f32], fx: &Fixture, name: &str) -> f64 {
    let l = logits.iter().fold(0.0f64, |m, v| m.max(f64::from(v.abs())));
    let bound = DENSE_TOL * l / 4.0;
    let (err, _) = compare(ours, shape, &fx.reference(name));
    eprintln!("{what}: max abs err {err:.3e}, logit scale {l:.2}, bound {bound:.3e}");
    assert!(err <= bound, "{what}: error {err:.3e} above {bound:.3e}");
    err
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

/// The whole pipeline from the image, on `backend`, against the reference's final output for
/// fixture `{prefix}_{model_name}`: detections as in [`match_detections`], the first K masks
/// (stored bit for bit) at IoU >= 0.99.
pub fn end_to_end(prefix: &str, model_name: &str, input: &str, backend: &str) {
    let weights = crate::fixture_path(&format!("{prefix}_{model_name}.safetensors"));
    end_to_end_with(&weights, prefix, model_name, input, backend);
}

/// [`end_to_end`] with the model loaded from `weights` (a converted copy of the fixture's
/// weights, say) instead of the fixture's own weights file.
pub fn end_to_end_with(weights: &std::path::Path, prefix: &str, model_name: &str, input: &str, backend: &str) {
    let (w, h, pixels) = image_for(input);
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
    let (w, h, px) = load_rgb(&crate::fixture_path("synthetic.png"));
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

/// How our RPN proposals compare with the reference's ([`proposals_match`]).
#[derive(Debug)]
pub struct ProposalComparison {
    /// Reference proposals found among our proposals.
    pub matched: usize,
    /// Proposals in one set only, each explained by a near tie (or a cascade of near ties).
    pub explained: usize,
    /// Largest coordinate difference (px) and score difference of the matched proposals.
    pub box_error: f32,
    /// See `box_error`.
    pub score_error: f32,
}

/// IoU as torchvision's CPU NMS kernel computes it (f32).
fn nms_iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
}

/// Bound on |IoU(a', b') - IoU(a, b)| when every coordinate of a and b moves by at most `e`:
/// the intersection's sides and each box's sides move by at most 2e, so
/// |dI| <= 2e (iw + ih) + 4e^2, |dA| <= 2e (wa + ha) + 4e^2 (same for B), |dU| <= |dA| + |dB| + |dI|,
/// and |I'/U' - I/U| = |dI - IoU dU| / U' <= (|dI| + IoU |dU|) / (U - |dU|). Both sides compute
/// the IoU in f32 (five roundings, each within 2^-24 relative): 1e-6 more covers them.
fn iou_error_bound(a: [f32; 4], b: [f32; 4], e: f64) -> f64 {
    let side = |lo: f32, hi: f32| (hi - lo).max(0.0) as f64;
    let (iw, ih) = (side(a[0].max(b[0]), a[2].min(b[2])), side(a[1].max(b[1]), a[3].min(b[3])));
    let (wa, ha, wb, hb) = (side(a[0], a[2]), side(a[1], a[3]), side(b[0], b[2]), side(b[1], b[3]));
    let di = 2.0 * e * (iw + ih) + 4.0 * e * e;
    let du = 2.0 * e * (wa + ha + wb + hb) + 8.0 * e * e + di;
    let (inter, union) = (iw * ih, wa * ha + wb * hb - iw * ih);
    let iou = if union > 0.0 { inter / union } else { 0.0 };
    if union - du <= 0.0 { f64::INFINITY } else { (di + iou * du) / (union - du) + 1e-6 }
}

/// What an RPN's proposal scores are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProposalScores {
    /// Objectness logits (detectron2).
    Logits,
    /// Sigmoids of the objectness logits (torchvision).
    Probabilities,
}

impl ProposalScores {
    /// The scores a model of this flavour's RPN gives.
    pub fn of(flavour: Flavour) -> ProposalScores {
        match flavour {
            Flavour::Torchvision => ProposalScores::Probabilities,
            Flavour::Detectron2 => ProposalScores::Logits,
        }
    }
}

/// RPN proposals against the reference's, aware of near ties instead of counting a share.
///
/// Greedy NMS (boxes in score order, each kept unless a kept box of its level before it
/// overlaps it by more than the threshold) has exactly one output, characterised by two
/// conditions: no kept box is overlapped above the threshold by an earlier kept box of its
/// level, and every dropped box is. A decision can come out the other way in another
/// implementation only where float noise can move an IoU across the threshold or swap two
/// scores. So the reference's proposals are mapped onto our NMS input (`ours`: every kept
/// reference proposal must be one of our candidates, box and score within the parity
/// tolerance), and the reference's kept set is checked against the two conditions evaluated
/// on our candidates, where a pairwise decision whose IoU lies within its error bound of the
/// threshold, or an order of two scores within their error, may go either way:
/// - a kept reference proposal must not be overlapped by another kept one *beyond* the bound;
/// - each of our candidates the reference dropped must be overlapped, possibly (within the
///   bound), by a kept reference proposal of its level that possibly came first, or be at
///   the per-level top-k cut or the post-NMS cap within the score error (the reference may
///   not have had it at all).
///
/// A reference proposal absent from our candidates must sit at a level's top-k cut. The
/// errors are measured: the largest coordinate and score differences over the matched
/// proposals, doubled (the unmatched ones come from the same arithmetic), plus the rounding
/// of torchvision's per-level coordinate offset (batched NMS of at most 1000 boxes adds
/// `level * (max coordinate + 1)` to every coordinate, rounding it to the f32 grid there).
/// Every proposal in both sets must match; the ones in one set only are counted as explained.
pub fn proposals_match(
    what: &str,
    rpn: &Rpn,
    ours: &RpnCandidates,
    ref_boxes: &[[f32; 4]],
    ref_scores: &[f32],
    scale: f32,
    kind: ProposalScores,
) -> ProposalComparison {
    let kept = rpn.select(ours);
    let (nms_thresh, post_nms_top_n) = (rpn.nms_thresh(), rpn.post_nms_top_n());
    let n = ours.boxes.len();
    let tol = proposal_score_tolerance(ours, ref_scores, kind);
    let mapped = map_onto_candidates(ours, ref_boxes, ref_scores, scale, tol);
    let pairs: Vec<(usize, usize)> = mapped.iter().enumerate().filter_map(|(r, m)| m.map(|j| (r, j))).collect();
    let box_error = pairs.iter().map(|&(r, j)| box_distance(ours.boxes[j], ref_boxes[r])).fold(0.0, f32::max);
    let score_error = pairs.iter().map(|&(r, j)| (ours.scores[j] - ref_scores[r]).abs()).fold(0.0, f32::max);
    let max_coordinate =
        ours.boxes.iter().flatten().chain(ref_boxes.iter().flatten()).fold(0f32, |m, v| m.max(v.abs()));
    let levels = ours.top_k_cut.len() as f32;
    let offset_rounding = if n <= 1000 { (levels * (max_coordinate + 1.0)) * f32::EPSILON / 2.0 } else { 0.0 };
    let e = 2.0 * box_error as f64 + 2.0 * offset_rounding as f64;
    let es = 2.0 * score_error;

    let check = NmsCheck { what, ours, ref_boxes, ref_scores, nms_thresh, e, es };
    let missing = check.missing_at_cuts(&mapped);
    let kept_ref: Vec<usize> = pairs.iter().map(|&(_, j)| j).collect();
    check.assert_kept_apart(&kept_ref);
    let ambiguous_used = check.explain_dropped(&kept_ref, &missing, post_nms_top_n);
    let ours_kept: std::collections::BTreeSet<usize> = kept.iter().copied().collect();
    let theirs: std::collections::BTreeSet<usize> = kept_ref.iter().copied().collect();
    let explained = ours_kept.symmetric_difference(&theirs).count() + missing.len();
    let matched = ours_kept.intersection(&theirs).count();
    eprintln!(
        "{what}: {} reference proposals, {} ours; {matched} in both; {explained} in one set only, each \
         explained by a near tie ({ambiguous_used} suppressions within the IoU bound); measured error \
         {box_error:.2e} px, score {score_error:.2e}",
        ref_boxes.len(),
        kept.len()
    );
    assert!(
        box_error <= 1e-4 * scale && score_error <= tol,
        "{what}: matched proposals differ by {box_error} px / score {score_error}"
    );
    ProposalComparison { matched, explained, box_error, score_error }
}

/// The score tolerance of [`proposals_match`].
fn proposal_score_tolerance(ours: &RpnCandidates, ref_scores: &[f32], kind: ProposalScores) -> f32 {
    // The scores come from the objectness logits, a dense output of the RPN head like the FPN
    // levels it reads, so the logits are held to the same criterion as every dense tensor
    // ([`DENSE_TOL`] of the largest magnitude L): an error relative to each score alone would
    // demand more of a logit near 0 than of the map it belongs to (seen: 5.2e-4 on a logit of
    // 3.47 where L is about 10). A sigmoid moves by at most a quarter of its logit's change.
    let logit = |s: f32| match kind {
        ProposalScores::Logits => s.abs(),
        ProposalScores::Probabilities => {
            let p = s.clamp(f32::EPSILON, 1.0 - f32::EPSILON);
            (p / (1.0 - p)).ln().abs()
        }
    };
    let logit_scale = ours.scores.iter().chain(ref_scores).fold(1f32, |m, &s| m.max(logit(s)));
    (DENSE_TOL as f32) * logit_scale * if kind == ProposalScores::Probabilities { 0.25 } else { 1.0 }
}

/// For each reference proposal, the candidate of `ours` it is.
fn map_onto_candidates(
    ours: &RpnCandidates,
    ref_boxes: &[[f32; 4]],
    ref_scores: &[f32],
    scale: f32,
    tol: f32,
) -> Vec<Option<usize>> {
    let n = ours.boxes.len();
    // Each reference proposal onto the nearest unused candidate (coordinates, then score).
    let mut used = vec![false; n];
    let mut mapped: Vec<Option<usize>> = Vec::with_capacity(ref_boxes.len());
    for (r, s) in ref_boxes.iter().zip(ref_scores) {
        let best = (0..n)
            .filter(|&j| !used[j] && boxes_agree(ours.boxes[j], *r, scale) && (ours.scores[j] - s).abs() <= tol)
            .min_by(|&a, &b| {
                let key = |j: usize| (box_distance(ours.boxes[j], *r), (ours.scores[j] - s).abs());
                key(a).partial_cmp(&key(b)).unwrap()
            });
        if let Some(j) = best {
            used[j] = true;
        }
        mapped.push(best);
    }
    mapped
}

/// The NMS conditions of [`proposals_match`], checked on our candidates: the reference's
/// proposals, the IoU threshold, and the measured coordinate (`e`) and score (`es`) errors.
struct NmsCheck<'a> {
    what: &'a str,
    ours: &'a RpnCandidates,
    ref_boxes: &'a [[f32; 4]],
    ref_scores: &'a [f32],
    nms_thresh: f64,
    e: f64,
    es: f32,
}

impl NmsCheck<'_> {
    /// The reference proposals that are not among our candidates (`mapped` is `None`); each
    /// must be at a top-k cut.
    fn missing_at_cuts(&self, mapped: &[Option<usize>]) -> Vec<usize> {
        let NmsCheck { what, ours, ref_boxes, ref_scores, es, .. } = *self;
        let n = ours.boxes.len();
        // The k-th largest of a list moves by at most as much as its values do, so a level's cut in
        // the reference is within `es` of ours: a reference proposal missing from our candidates
        // scored at most our last taken + es, and one of ours the reference may have left out
        // scores at most our last taken + 2 es.
        let missing: Vec<usize> = (0..ref_boxes.len()).filter(|&r| mapped[r].is_none()).collect();
        for &r in &missing {
            let at_cut = ours.top_k_cut.iter().flatten().any(|c| ref_scores[r] <= c.last_taken + es);
            let nearest = (0..n).min_by(|&a, &b| {
                box_distance(ours.boxes[a], ref_boxes[r]).total_cmp(&box_distance(ours.boxes[b], ref_boxes[r]))
            });
            let near = nearest.map(|j| {
                let owner = mapped.iter().position(|m| *m == Some(j));
                format!(
                    "nearest candidate {j} {:?} score {} (level {}), taken by reference proposal {owner:?}",
                    ours.boxes[j], ours.scores[j], ours.levels[j]
                )
            });
            assert!(
                at_cut,
                "{what}: reference proposal {r} {:?} (score {}) is not among our candidates and not at a top-k cut; {}",
                ref_boxes[r],
                ref_scores[r],
                near.unwrap_or_default()
            );
        }
        missing
    }

    /// Kept by the reference (`kept_ref`, our indices): never overlapped beyond the bound by
    /// another kept proposal.
    fn assert_kept_apart(&self, kept_ref: &[usize]) {
        let NmsCheck { what, ours, nms_thresh, e, .. } = *self;
        for &j in kept_ref {
            for &i in kept_ref {
                if i != j && ours.levels[i] == ours.levels[j] {
                    let iou = nms_iou(ours.boxes[i], ours.boxes[j]) as f64;
                    let bound = iou_error_bound(ours.boxes[i], ours.boxes[j], e);
                    assert!(
                        iou - bound <= nms_thresh,
                        "{what}: the reference keeps candidates {i} and {j} although they overlap by {iou:.6} \
                         (threshold {nms_thresh}, error bound {bound:.2e})"
                    );
                }
            }
        }
    }

    /// Dropped by the reference: possibly suppressed by a kept one, or possibly never a
    /// candidate. How many were suppressed only within the IoU bound.
    fn explain_dropped(&self, kept_ref: &[usize], missing: &[usize], post_nms_top_n: usize) -> usize {
        let NmsCheck { what, ours, ref_boxes, ref_scores, nms_thresh, e, es } = *self;
        let n = ours.boxes.len();
        let in_ref = {
            let mut v = vec![false; n];
            kept_ref.iter().for_each(|&j| v[j] = true);
            v
        };
        // Each score is within `es` of the reference's, so i may precede j there when si >= sj - 2 es.
        let possibly_before = |si: f32, sj: f32| si >= sj - 2.0 * es;
        let min_ref_score = ref_scores.iter().copied().fold(f32::INFINITY, f32::min);
        let mut ambiguous_used = 0usize;
        for j in (0..n).filter(|&j| !in_ref[j]) {
            let sj = ours.scores[j];
            let suppressor = kept_ref
                .iter()
                .map(|&i| (ours.boxes[i], ours.scores[i], Some(ours.levels[i])))
                .chain(missing.iter().map(|&r| (ref_boxes[r], ref_scores[r], None)))
                .find(|&(b, s, level)| {
                    level.is_none_or(|l| l == ours.levels[j])
                        && possibly_before(s, sj)
                        && nms_iou(b, ours.boxes[j]) as f64 + iou_error_bound(b, ours.boxes[j], e) > nms_thresh
                });
            if let Some((b, _, _)) = suppressor {
                let iou = nms_iou(b, ours.boxes[j]) as f64;
                if iou <= nms_thresh {
                    ambiguous_used += 1;
                }
                continue;
            }
            let at_cut = ours.top_k_cut[ours.levels[j]].is_some_and(|c| sj <= c.last_taken + 2.0 * es);
            let at_cap = ref_boxes.len() == post_nms_top_n && sj <= min_ref_score + es;
            assert!(
                at_cut || at_cap,
                "{what}: candidate {j} {:?} (score {sj}, level {}) was dropped by the reference, but no kept \
                 reference proposal can have suppressed it and it is neither at the top-k cut nor at the cap",
                ours.boxes[j],
                ours.levels[j]
            );
        }
        ambiguous_used
    }
}

/// The pyramid levels with every value x of level i moved by seeded uniform noise of at most
/// `rel[i] * |x|` (rounding errors grow with the magnitudes summed, so they are relative).
pub fn perturbed_levels(levels: &FeatureMaps, rel: &[f64], seed: u64) -> FeatureMaps {
    let mut state = seed;
    let mut unit = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let tensors = levels
        .maps()
        .iter()
        .zip(rel)
        .map(|(m, &rel)| {
            let dims = m.tensor.dims();
            let mut v = seg3d_model::floats(m.tensor.clone()).unwrap();
            v.iter_mut().for_each(|x| *x += (unit() * rel * x.abs() as f64) as f32);
            seg3d_model::to_device(v, dims, &m.tensor.device())
        })
        .collect();
    FeatureMaps::new(&PYRAMID_LEVELS, tensors)
}

/// The RPN of fixture model `{prefix}_{model_name}` on `input`, run on flex from pyramid
/// levels perturbed by [`perturbed_levels`] (three seeds), must still match the reference's
/// proposals by [`proposals_match`]. The parity tests run on one machine with one set of
/// kernels (flex's gemm picks AVX-512 or AVX2 at run time, whichever the CPU has); this stands
/// in for the other instruction set or backend. Another kernel set sums the same f32 products
/// in another order, as the reference's does, so it differs from ours by about as much as we
/// differ from the reference: each value moves by up to twice its level's measured relative
/// error against the reference (the largest error over the level, relative to its largest
/// value), times its own magnitude. The dense tolerance itself is not the model: it bounds
/// what the dense checks accept, and noise of that size on every value, small ones included,
/// moves box regressions by up to 6e-4 of a box (seen), beyond what rounding does (0.024 px
/// of 660 between flex and the reference). Returns the explained counts.
/// `level_keys` name the fixture's tensors of the levels p2..p6.
pub fn rpn_matches_under_noise(prefix: &str, model_name: &str, input: &str, level_keys: &[&str]) -> Vec<usize> {
    let (w, h, pixels) = image_for(input);
    let model = MaskRcnn::load(crate::fixture_path(&format!("{prefix}_{model_name}.safetensors")), &device("flex"))
        .expect("model loads");
    let fx = Fixture::open(&format!("{prefix}_{model_name}_{input}.safetensors"));
    let pre = model.preprocess(RgbImage::new(w, h, &pixels).unwrap()).unwrap();
    let features = model.features(&pre);
    let rel: Vec<f64> = features
        .maps()
        .iter()
        .zip(level_keys)
        .map(|(m, key)| {
            let measured =
                check_dense(key, &seg3d_model::floats(m.tensor.clone()).unwrap(), &m.tensor.dims(), &fx, key);
            2.0 * measured.max(f32::EPSILON as f64)
        })
        .collect();
    let scale = pre.resized[0].max(pre.resized[1]) as f32;
    (1..=3)
        .map(|seed| {
            let levels = perturbed_levels(&features, &rel, seed);
            let rpn = model.proposal_generator();
            let candidates = rpn.candidates(&levels, &pre).unwrap();
            proposals_match(
                &format!("rpn, levels perturbed (seed {seed})"),
                rpn,
                &candidates,
                &fx.boxes("rpn.proposals"),
                &fx.f32s("rpn.scores"),
                scale,
                ProposalScores::of(model.config().flavour),
            )
            .explained
        })
        .collect()
}
