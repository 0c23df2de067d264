//! A plain figure of mask quality next to AP: ground-truth objects are matched one-to-one to
//! detections of their own class with score >= [`MIN_SCORE`], greedily by mask IoU (largest
//! first, at least [`MIN_MASK_IOU`]: [`match_objects`], the matching rule `seg3d demo` uses
//! too); the mean mask IoU and the mean boundary IoU ([`crate::boundary`]) over the matched
//! objects then say how good the masks of the found objects are, inside and along their outline.
//!
//! One-to-one: a detection matched to one object is not matched to another. With ground-truth
//! masks that do not overlap (those of a label image), a detection has mask IoU >= 0.5 with two
//! objects only if it is exactly the union of two equal halves (IoU 0.5 with each); then the
//! first object in ground-truth order takes it. Equal IoUs go to the higher-scored detection
//! (then the earlier in the results file), then to the earlier object.

use serde::{Deserialize, Serialize};

use crate::boundary::DILATION_RATIO;
use crate::dataset::Dataset;
use crate::masks::mask_iou;

/// Smallest detection score considered.
pub const MIN_SCORE: f64 = 0.5;
/// Smallest mask IoU at which an object counts as matched.
pub const MIN_MASK_IOU: f64 = 0.5;

/// The matched figure: objects matched one-to-one to detections ([`match_dataset`]). Field
/// names are those of `seg3d eval --out`'s `matched` object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Matched {
    /// [`MIN_SCORE`]: detections below it are not considered.
    pub min_score: f64,
    /// [`MIN_MASK_IOU`]: the smallest mask IoU of a matched object and detection.
    pub min_mask_iou: f64,
    /// The boundary width as a fraction of the image diagonal ([`DILATION_RATIO`]).
    pub boundary_dilation_ratio: f64,
    /// Ground-truth objects.
    pub objects: usize,
    /// Objects with a match (each with its own detection).
    pub matched_objects: usize,
    /// Mean mask IoU of the matched objects with their detections (null when none matched).
    pub mean_mask_iou_of_matched: Option<f64>,
    /// Mean boundary IoU of the matched objects with their detections (null when none matched).
    pub mean_boundary_iou_of_matched: Option<f64>,
}

/// seg3d's matching rule, for `seg3d eval`'s matched figure and `seg3d demo`'s table: pairs
/// detections and objects one-to-one by IoU, greedily. `iou[i][k]` is the IoU of detection `i`
/// (rows in rank order: by descending score) with object `k`, of `n_objects`; only pairs with
/// IoU >= `min_iou` are candidates. Candidates are taken largest IoU first, equal IoUs by lower
/// detection index, then lower object index; a candidate is matched when neither its detection
/// nor its object is matched yet. For each object, its detection and their IoU.
pub fn match_objects(iou: &[Vec<f64>], n_objects: usize, min_iou: f64) -> Vec<Option<(usize, f64)>> {
    match_objects_where(iou, n_objects, min_iou, |_, _| true)
}

/// [`match_objects`] with only the pairs `(detection, object)` for which `may_match` holds as
/// candidates (the matched figure: the same class); `iou` of the other pairs is not read.
pub fn match_objects_where(
    iou: &[Vec<f64>],
    n_objects: usize,
    min_iou: f64,
    may_match: impl Fn(usize, usize) -> bool,
) -> Vec<Option<(usize, f64)>> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, row) in iou.iter().enumerate() {
        for (k, &v) in row.iter().enumerate() {
            if may_match(i, k) && v >= min_iou {
                pairs.push((v, i, k));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![None; n_objects];
    let mut used = vec![false; iou.len()];
    for (v, i, k) in pairs {
        if out[k].is_none() && !used[i] {
            out[k] = Some((i, v));
            used[i] = true;
        }
    }
    out
}

/// One object's match: the detection's index in its image's `dts`, mask IoU, boundary IoU.
pub type ObjectMatch = Option<(usize, f64, f64)>;

/// Per image, per ground-truth object, its match by [`match_objects`]: among the detections
/// with score >= [`MIN_SCORE`], ranked by descending score (equal scores in file order), of the
/// object's class, at mask IoU >= [`MIN_MASK_IOU`].
pub fn match_dataset(ds: &Dataset) -> Vec<Vec<ObjectMatch>> {
    ds.images
        .iter()
        .map(|img| {
            let mut rank: Vec<usize> = (0..img.dts.len()).filter(|&i| img.dts[i].score >= MIN_SCORE).collect();
            rank.sort_by(|&a, &b| img.dts[b].score.total_cmp(&img.dts[a].score));
            let same_class = |r: usize, k: usize| img.dts[rank[r]].category == img.gts[k].category;
            let iou: Vec<Vec<f64>> = rank
                .iter()
                .enumerate()
                .map(|(r, &i)| {
                    let d = &img.dts[i];
                    (0..img.gts.len())
                        .map(|k| match &d.mask {
                            Some(m) if same_class(r, k) => mask_iou(m, &img.gts[k].mask),
                            _ => 0.0,
                        })
                        .collect()
                })
                .collect();
            let matched = match_objects_where(&iou, img.gts.len(), MIN_MASK_IOU, |r, k| {
                same_class(r, k) && img.dts[rank[r]].mask.is_some()
            });
            matched
                .into_iter()
                .zip(&img.gts)
                .map(|(m, g)| {
                    m.map(|(r, v)| {
                        let d = &img.dts[rank[r]];
                        (rank[r], v, mask_iou(d.boundary().expect("matched detections have masks"), g.boundary()))
                    })
                })
                .collect()
        })
        .collect()
}

/// The matched figure of the dataset's predictions.
pub fn matched(ds: &Dataset) -> Matched {
    let all: Vec<ObjectMatch> = match_dataset(ds).into_iter().flatten().collect();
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
        let m = match_dataset(&ds);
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

    fn image(gts: Vec<GroundTruthObject>, dts: Vec<Detection>) -> Dataset {
        Dataset { categories: vec![(1, "box".into())], images: vec![EvalImage { id: 0, name: "s".into(), gts, dts }] }
    }

    #[test]
    fn the_rule_takes_the_largest_iou_first_and_is_one_to_one() {
        // Detection 0 overlaps both objects, object 1 more; detection 1 only object 1, less.
        // Object 1 takes detection 0 (0.9); object 0's only candidate is then used, and
        // detection 1's only object taken.
        let iou = vec![vec![0.6, 0.9], vec![0.0, 0.7]];
        assert_eq!(match_objects(&iou, 2, 0.5), vec![None, Some((0, 0.9))]);
        // Below min_iou is no candidate; not every object need have one.
        assert_eq!(match_objects(&iou, 2, 0.95), vec![None, None]);
        assert_eq!(match_objects(&[], 3, 0.5), vec![None; 3]);
        // Equal IoUs: the lower detection index (the higher score) first, then the lower object.
        assert_eq!(match_objects(&[vec![0.7], vec![0.7]], 1, 0.5), vec![Some((0, 0.7))]);
        assert_eq!(match_objects(&[vec![0.7, 0.7]], 2, 0.5), vec![Some((0, 0.7)), None]);
        assert_eq!(match_objects(&[vec![0.7, 0.7], vec![0.7, 0.7]], 2, 0.5), vec![Some((0, 0.7)), Some((1, 0.7))]);
        // A gate leaves pairs out: object 1 is not detection 0's, so detection 0 goes to object 0.
        assert_eq!(match_objects_where(&iou, 2, 0.5, |i, k| (i, k) != (0, 1)), vec![Some((0, 0.6)), Some((1, 0.7))]);
    }

    #[test]
    fn a_detection_over_two_objects_matches_only_the_better_one() {
        // Overlapping ground truth: a = x 0..10 (100 px), b = x 3..12 (90 px), rows 0..10. The
        // detection x 1..11 has mask IoU 90/110 with a and 80/110 with b: it is a's. b then takes
        // its next best detection, x 3..12 over rows 0..6 (IoU 54/90 = 0.6 < 80/110), although
        // that one scores lower. (Matching each object on its own gave b the first detection too.)
        let (a, b) = (rect(0, 0, 10, 10), rect(3, 0, 12, 10));
        let ds = image(
            vec![gt(1, 1, a.clone()), gt(2, 1, b.clone())],
            vec![dt(1, 0.6, rect(3, 0, 12, 6)), dt(1, 0.9, rect(1, 0, 11, 10))],
        );
        assert!((mask_iou(&ds.images[0].dts[1].mask.clone().unwrap(), &b) - 80.0 / 110.0).abs() < 1e-15);
        let m = match_dataset(&ds);
        assert_eq!(
            m[0].iter().map(|x| x.map(|x| (x.0, x.1))).collect::<Vec<_>>(),
            [Some((1, 90.0 / 110.0)), Some((0, 0.6))]
        );
        let s = matched(&ds);
        assert_eq!((s.objects, s.matched_objects), (2, 2));
        assert!((s.mean_mask_iou_of_matched.unwrap() - (90.0 / 110.0 + 0.6) / 2.0).abs() < 1e-15);
        // Without the second detection b finds none.
        let one = image(ds.images[0].gts.clone(), vec![dt(1, 0.9, rect(1, 0, 11, 10))]);
        assert_eq!(match_dataset(&one)[0].iter().map(|x| x.map(|x| x.0)).collect::<Vec<_>>(), [Some(0), None]);
        assert_eq!(matched(&one).matched_objects, 1);
    }

    #[test]
    fn the_union_of_two_equal_label_image_objects_matches_the_first() {
        // Disjoint ground truth (as in a label image): the one case in which a detection reaches
        // IoU 0.5 with two objects, the exact union of two equal halves. The first object takes it.
        let ds = image(
            vec![gt(1, 1, rect(0, 0, 10, 10)), gt(2, 1, rect(10, 0, 20, 10))],
            vec![dt(1, 0.9, rect(0, 0, 20, 10))],
        );
        let m = match_dataset(&ds);
        assert_eq!(m[0][0].map(|x| (x.0, x.1)), Some((0, 0.5)));
        assert_eq!(m[0][1], None);
        let s = matched(&ds);
        assert_eq!((s.objects, s.matched_objects), (2, 1), "matched each on its own, both objects were");
    }
}
