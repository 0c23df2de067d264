//! A plain figure of mask quality next to AP: each ground-truth object is matched to the
//! detection of its own class, with score >= [`MIN_SCORE`], that has the highest mask IoU with
//! it, if that IoU is >= [`MIN_MASK_IOU`]; the mean mask IoU and the mean boundary IoU
//! ([`crate::boundary`]) over the matched objects then say how good the masks of the found
//! objects are, inside and along their outline.
//!
//! Each object is matched on its own (a detection is not taken off the table once matched;
//! with ground-truth masks that do not overlap, a detection has IoU >= 0.5 with two objects
//! only if it is exactly their union of two equal halves). Ties keep the higher-scored
//! detection.

use serde::{Deserialize, Serialize};

use crate::boundary::DILATION_RATIO;
use crate::dataset::Dataset;
use crate::masks::mask_iou;

/// Smallest detection score considered.
pub const MIN_SCORE: f64 = 0.5;
/// Smallest mask IoU at which an object counts as matched.
pub const MIN_MASK_IOU: f64 = 0.5;

/// The matched figure. Field names are those of `seg3d eval --out`'s `matched` object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Matched {
    /// [`MIN_SCORE`]: detections below it are not considered.
    pub min_score: f64,
    /// [`MIN_MASK_IOU`]: an object is matched when its best detection reaches it.
    pub min_mask_iou: f64,
    /// The boundary width as a fraction of the image diagonal ([`DILATION_RATIO`]).
    pub boundary_dilation_ratio: f64,
    /// Ground-truth objects.
    pub objects: usize,
    /// Objects with a match.
    pub matched_objects: usize,
    /// Mean mask IoU of the matched objects with their detections (null when none matched).
    pub mean_mask_iou_of_matched: Option<f64>,
    /// Mean boundary IoU of the matched objects with their detections (null when none matched).
    pub mean_boundary_iou_of_matched: Option<f64>,
}

/// One object's match: the detection's index in its image's `dts`, mask IoU, boundary IoU.
pub type ObjectMatch = Option<(usize, f64, f64)>;

/// Per image, per ground-truth object, its match.
pub fn match_objects(ds: &Dataset) -> Vec<Vec<ObjectMatch>> {
    ds.images
        .iter()
        .map(|img| {
            let mut order: Vec<usize> = (0..img.dts.len()).filter(|&i| img.dts[i].score >= MIN_SCORE).collect();
            order.sort_by(|&a, &b| img.dts[b].score.total_cmp(&img.dts[a].score));
            img.gts
                .iter()
                .map(|g| {
                    let mut best: Option<(usize, f64)> = None;
                    for &i in &order {
                        let d = &img.dts[i];
                        let Some(m) = d.mask.as_ref().filter(|_| d.category == g.category) else { continue };
                        let v = mask_iou(m, &g.mask);
                        if v >= MIN_MASK_IOU && best.is_none_or(|(_, b)| v > b) {
                            best = Some((i, v));
                        }
                    }
                    best.map(|(i, v)| (i, v, mask_iou(img.dts[i].boundary().unwrap(), g.boundary())))
                })
                .collect()
        })
        .collect()
}

/// The matched figure of the dataset's predictions.
pub fn matched(ds: &Dataset) -> Matched {
    let all: Vec<ObjectMatch> = match_objects(ds).into_iter().flatten().collect();
    let found: Vec<(f64, f64)> = all.iter().flatten().map(|&(_, m, b)| (m, b)).collect();
    let mean =
        |f: fn(&(f64, f64)) -> f64| (!found.is_empty()).then(|| found.iter().map(f).sum::<f64>() / found.len() as f64);
    Matched {
        min_score: MIN_SCORE,
        min_mask_iou: MIN_MASK_IOU,
        boundary_dilation_ratio: DILATION_RATIO,
        objects: all.len(),
        matched_objects: found.len(),
        mean_mask_iou_of_matched: mean(|p| p.0),
        mean_boundary_iou_of_matched: mean(|p| p.1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Detection, EvalImage, GroundTruthObject};
    use crate::masks::CroppedMask;

    fn rect(x0: u32, y0: u32, x1: u32, y1: u32) -> CroppedMask {
        CroppedMask::from_fn(20, 20, |x, y| (x0..x1).contains(&x) && (y0..y1).contains(&y))
    }

    fn gt(id: u64, category: u32, m: CroppedMask) -> GroundTruthObject {
        GroundTruthObject::new(id, category, m.area() as f64, m.bbox_xywh(), m)
    }

    fn dt(category: u32, score: f64, m: CroppedMask) -> Detection {
        Detection::new(category, score, m.bbox_xywh(), Some(m))
    }

    #[test]
    fn best_same_class_detection_above_the_score_and_iou_thresholds() {
        let a = rect(5, 5, 15, 15);
        let b = rect(0, 16, 4, 20);
        let c = rect(16, 0, 20, 4);
        let dts = vec![
            // For a: the 1 px shift (mask IoU 9/11, boundary IoU 1/3) at score 0.6 ...
            dt(1, 0.6, rect(6, 5, 16, 15)),
            // ... beats the exact mask of the wrong class and the exact mask below score 0.5.
            dt(2, 0.9, a.clone()),
            dt(1, 0.4, a.clone()),
            // For b: exact (both IoUs 1).
            dt(1, 0.7, b.clone()),
            // For c: IoU 4/16 < 0.5, not matched.
            dt(3, 0.8, rect(16, 0, 20, 1)),
        ];
        let ds = Dataset {
            categories: vec![(1, "box".into()), (2, "book".into()), (3, "cup".into())],
            images: vec![EvalImage { id: 0, name: "s".into(), gts: vec![gt(1, 1, a), gt(2, 1, b), gt(3, 3, c)], dts }],
        };
        let m = match_objects(&ds);
        assert_eq!(m[0][0].map(|x| x.0), Some(0));
        assert_eq!(m[0][1], Some((3, 1.0, 1.0)));
        assert_eq!(m[0][2], None);
        let s = matched(&ds);
        assert_eq!((s.objects, s.matched_objects), (3, 2));
        assert!((s.mean_mask_iou_of_matched.unwrap() - (9.0 / 11.0 + 1.0) / 2.0).abs() < 1e-15);
        assert!((s.mean_boundary_iou_of_matched.unwrap() - (1.0 / 3.0 + 1.0) / 2.0).abs() < 1e-15);
        let none = Dataset { images: vec![EvalImage { dts: Vec::new(), ..ds.images[0].clone() }], ..ds };
        let s = matched(&none);
        assert_eq!((s.objects, s.matched_objects, s.mean_boundary_iou_of_matched), (3, 0, None));
    }
}
