//! The whole evaluation: per image matching for every category and area range, accumulation,
//! and pycocotools' twelve summary numbers.

use serde::{Deserialize, Serialize};

use crate::accumulate::{Curve, accumulate};
use crate::dataset::Dataset;
use crate::matching::{ImageEval, IouType, evaluate_image};
use crate::params::Params;

/// Names of [`Summary::stats`], in pycocotools' order.
pub const STAT_NAMES: [&str; 12] =
    ["AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10", "AR100", "ARs", "ARm", "ARl"];

/// pycocotools' `COCOeval.stats`: AP@[.5:.95], AP50, AP75, AP small/medium/large, AR with 1,
/// 10, 100 detections, AR small/medium/large; -1 where there is no ground truth to measure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `segm`, `bbox` or `boundary` ([`IouType::name`]).
    pub iou_type: String,
    /// The twelve numbers, see [`STAT_NAMES`].
    pub stats: [f64; 12],
    /// AP@[.5:.95] per category `(name, AP)` (-1 without ground truth), for the categories
    /// with ground truth or detections in the dataset: a class that none of its scenes holds
    /// and no detection names (the clock, in scenes drawn from the other classes) would only
    /// add a -1, which the means leave out anyway.
    pub per_category: Vec<(String, f64)>,
}

/// The precision and recall curves of every category, area range and detection cap:
/// `curves[k][a][m]`, COCOeval's `evaluate` then `accumulate`.
fn curves(ds: &Dataset, p: &Params, iou_type: IouType) -> Vec<Vec<Vec<Option<Curve>>>> {
    let max_det = *p.max_dets.last().unwrap();
    let mut curves: Vec<Vec<Vec<Option<Curve>>>> = Vec::new();
    for &(cat, _) in &ds.categories {
        let mut per_area = Vec::new();
        for area in &p.area_rngs {
            let evals: Vec<ImageEval> = ds
                .images
                .iter()
                .filter_map(|img| {
                    let gts: Vec<_> = img.gts.iter().filter(|g| g.category == cat).collect();
                    let dts: Vec<_> = img.dts.iter().filter(|d| d.category == cat).collect();
                    evaluate_image(&gts, &dts, area, max_det, p, iou_type)
                })
                .collect();
            let refs: Vec<&ImageEval> = evals.iter().collect();
            per_area.push(p.max_dets.iter().map(|&m| accumulate(&refs, m, p)).collect());
        }
        curves.push(per_area);
    }
    curves
}

/// Evaluates the dataset's predictions.
pub fn evaluate(ds: &Dataset, iou_type: IouType) -> Summary {
    let p = Params::default();
    let curves = curves(ds, &p, iou_type);
    let area_index = |label: &str| p.area_rngs.iter().position(|a| a.label == label).unwrap();
    let m_index = |m: usize| p.max_dets.iter().position(|&x| x == m).unwrap();
    let t_index = |t: f64| p.iou_thrs.iter().position(|&x| x == t).expect("threshold in the list");
    let mean = |values: Vec<f64>| {
        let v: Vec<f64> = values.into_iter().filter(|&x| x > -1.0).collect();
        if v.is_empty() { -1.0 } else { v.iter().sum::<f64>() / v.len() as f64 }
    };
    let ap = |cats: &[usize], t: Option<usize>, a: usize, m: usize| {
        let mut v = Vec::new();
        for &k in cats {
            if let Some(c) = &curves[k][a][m] {
                for (ti, row) in c.precision.iter().enumerate() {
                    if t.is_none_or(|t| t == ti) {
                        v.extend_from_slice(row);
                    }
                }
            }
        }
        mean(v)
    };
    let ar = |a: usize, m: usize| {
        let mut v = Vec::new();
        for per_cat in &curves {
            if let Some(c) = &per_cat[a][m] {
                v.extend_from_slice(&c.recall);
            }
        }
        mean(v)
    };
    let all_cats: Vec<usize> = (0..ds.categories.len()).collect();
    let (all, m100) = (area_index("all"), m_index(100));
    let stats = [
        ap(&all_cats, None, all, m100),
        ap(&all_cats, Some(t_index(0.5)), all, m100),
        ap(&all_cats, Some(t_index(0.75)), all, m100),
        ap(&all_cats, None, area_index("small"), m100),
        ap(&all_cats, None, area_index("medium"), m100),
        ap(&all_cats, None, area_index("large"), m100),
        ar(all, m_index(1)),
        ar(all, m_index(10)),
        ar(all, m100),
        ar(area_index("small"), m100),
        ar(area_index("medium"), m100),
        ar(area_index("large"), m100),
    ];
    let present = |cat: u32| {
        ds.images
            .iter()
            .any(|img| img.gts.iter().any(|g| g.category == cat) || img.dts.iter().any(|d| d.category == cat))
    };
    let per_category = ds
        .categories
        .iter()
        .enumerate()
        .filter(|(_, (cat, _))| present(*cat))
        .map(|(k, (_, name))| (name.clone(), ap(&[k], None, all, m100)))
        .collect();
    Summary { iou_type: iou_type.name().into(), stats, per_category }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Detection, EvalImage, GroundTruthObject};
    use crate::masks::CroppedMask;

    #[test]
    fn per_category_lists_the_categories_the_dataset_holds() {
        let m = CroppedMask::from_fn(20, 20, |x, y| (5..15).contains(&x) && (5..15).contains(&y));
        let gt = GroundTruthObject::new(1, 1, m.area() as f64, m.bbox_xywh(), m.clone());
        let ds = Dataset {
            categories: vec![(1, "box".into()), (2, "book".into()), (3, "clock".into())],
            images: vec![EvalImage {
                id: 0,
                name: "s".into(),
                gts: vec![gt],
                // An exact box, and a book where there is none.
                dts: vec![
                    Detection::new(1, 0.9, m.bbox_xywh(), Some(m.clone())),
                    Detection::new(2, 0.8, m.bbox_xywh(), Some(m)),
                ],
            }],
        };
        let s = evaluate(&ds, IouType::Segm);
        // The clock (no ground truth, no detection) is left out; the book (detections only)
        // has COCO's -1; the box is found exactly.
        assert_eq!(s.per_category.len(), 2, "{:?}", s.per_category);
        assert_eq!(s.per_category[0].0, "box");
        assert!((s.per_category[0].1 - 1.0).abs() < 1e-12, "{:?}", s.per_category);
        assert_eq!(s.per_category[1], ("book".to_string(), -1.0));
        assert!((s.stats[0] - 1.0).abs() < 1e-12, "the means leave the -1 out: AP {}", s.stats[0]);
    }
}
