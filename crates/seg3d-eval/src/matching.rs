//! Matching one image's detections of one category to its ground truth, for one area range
//! and detection limit: pycocotools' `COCOeval.evaluateImg`, step for step.

use crate::dataset::{Detection, GroundTruthObject};
use crate::masks::{box_iou, mask_iou};
use crate::params::{AreaRange, Params};

/// Which IoU to match on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IouType {
    /// Mask IoU (`segm`).
    Segm,
    /// Box IoU (`bbox`).
    Bbox,
    /// Boundary AP's IoU (the boundary-iou-api's `boundary`): min(mask IoU, boundary IoU), see
    /// [`crate::boundary`]. (Their COCOeval takes the minimum for non-crowd ground truth only
    /// and keeps the mask IoU for crowd regions; the scenes have no crowd.)
    Boundary,
}

impl IouType {
    /// The name pycocotools and the boundary-iou-api give it: `segm`, `bbox`, `boundary`.
    pub fn name(self) -> &'static str {
        match self {
            IouType::Segm => "segm",
            IouType::Bbox => "bbox",
            IouType::Boundary => "boundary",
        }
    }
}

/// The result for one (image, category, area range, max detections).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImageEval {
    /// Scores of the kept detections, in score order.
    pub dt_scores: Vec<f64>,
    /// Per IoU threshold, per detection: matched to a ground truth.
    pub dt_matched: Vec<Vec<bool>>,
    /// Per IoU threshold, per detection: ignored (matched to an ignored ground truth, or
    /// unmatched and outside the area range).
    pub dt_ignore: Vec<Vec<bool>>,
    /// Per ground truth (non-ignored first): ignored.
    pub gt_ignore: Vec<bool>,
}

/// The detection's area for the range check: the mask's (segm, boundary) or the box's (bbox),
/// as pycocotools' `loadRes` sets it (for masks, from results without a `bbox`, as detectron2
/// passes them).
pub fn det_area(d: &Detection, iou_type: IouType) -> f64 {
    match iou_type {
        IouType::Segm | IouType::Boundary => d.mask.as_ref().map_or(0.0, |m| m.area() as f64),
        IouType::Bbox => d.bbox[2] * d.bbox[3],
    }
}

/// The IoU of a detection and a ground truth (0 for a detection without a mask, in segm and
/// boundary).
pub fn iou(d: &Detection, g: &GroundTruthObject, iou_type: IouType) -> f64 {
    match iou_type {
        IouType::Bbox => box_iou(&d.bbox, &g.bbox),
        IouType::Segm => d.mask.as_ref().map_or(0.0, |m| mask_iou(m, &g.mask)),
        IouType::Boundary => match (&d.mask, d.boundary()) {
            (Some(m), Some(b)) => mask_iou(m, &g.mask).min(mask_iou(b, g.boundary())),
            _ => 0.0,
        },
    }
}

/// Indices that sort `keys` ascending, stably (NumPy's `argsort(kind='mergesort')`).
fn stable_argsort(keys: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..keys.len()).collect();
    idx.sort_by(|&a, &b| keys[a].total_cmp(&keys[b]));
    idx
}

/// `evaluateImg`: `gts` and `dts` of one image and category (detections in input order).
/// `None` when both are empty.
pub fn evaluate_image(
    gts: &[&GroundTruthObject],
    dts: &[&Detection],
    area: &AreaRange,
    max_det: usize,
    params: &Params,
    iou_type: IouType,
) -> Option<ImageEval> {
    if gts.is_empty() && dts.is_empty() {
        return None;
    }
    let ignore: Vec<f64> = gts.iter().map(|g| (g.area < area.min || g.area > area.max) as u8 as f64).collect();
    let gt_order = stable_argsort(&ignore);
    let gts: Vec<&GroundTruthObject> = gt_order.iter().map(|&i| gts[i]).collect();
    let gt_ignore: Vec<bool> = gt_order.iter().map(|&i| ignore[i] != 0.0).collect();
    let neg: Vec<f64> = dts.iter().map(|d| -d.score).collect();
    let dts: Vec<&Detection> = stable_argsort(&neg).into_iter().take(max_det).map(|i| dts[i]).collect();
    let ious: Vec<Vec<f64>> = dts.iter().map(|d| gts.iter().map(|g| iou(d, g, iou_type)).collect()).collect();
    let (t_n, g_n, d_n) = (params.iou_thrs.len(), gts.len(), dts.len());
    let mut dt_matched = vec![vec![false; d_n]; t_n];
    let mut dt_ignore = vec![vec![false; d_n]; t_n];
    if g_n > 0 && d_n > 0 {
        for (ti, &t) in params.iou_thrs.iter().enumerate() {
            let mut gt_matched = vec![false; g_n];
            for di in 0..d_n {
                let mut best = t.min(1.0 - 1e-10);
                let mut m: Option<usize> = None;
                for gi in 0..g_n {
                    // Non-crowd ground truth matches once.
                    if gt_matched[gi] {
                        continue;
                    }
                    // Once matched to a real ground truth, ignored ones (sorted last) do not count.
                    if m.is_some_and(|m| !gt_ignore[m]) && gt_ignore[gi] {
                        break;
                    }
                    if ious[di][gi] < best {
                        continue;
                    }
                    best = ious[di][gi];
                    m = Some(gi);
                }
                if let Some(m) = m {
                    dt_ignore[ti][di] = gt_ignore[m];
                    dt_matched[ti][di] = true;
                    gt_matched[m] = true;
                }
            }
        }
    }
    for (di, d) in dts.iter().enumerate() {
        let a = det_area(d, iou_type);
        if a < area.min || a > area.max {
            for ti in 0..t_n {
                if !dt_matched[ti][di] {
                    dt_ignore[ti][di] = true;
                }
            }
        }
    }
    Some(ImageEval { dt_scores: dts.iter().map(|d| d.score).collect(), dt_matched, dt_ignore, gt_ignore })
}
