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
    /// AP@[.5:.95] per category `(name, AP)` (-1 without ground truth).
    pub per_category: Vec<(String, f64)>,
}

/// Evaluates the dataset's predictions.
pub fn evaluate(ds: &Dataset, iou_type: IouType) -> Summary {
    let p = Params::default();
    let max_det = *p.max_dets.last().unwrap();
    // curves[k][a][m]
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
                    evaluate_image(&gts, &dts, area, max_det, &p, iou_type)
                })
                .collect();
            let refs: Vec<&ImageEval> = evals.iter().collect();
            per_area.push(p.max_dets.iter().map(|&m| accumulate(&refs, m, &p)).collect());
        }
        curves.push(per_area);
    }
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
    let per_category =
        ds.categories.iter().enumerate().map(|(k, (_, name))| (name.clone(), ap(&[k], None, all, m100))).collect();
    Summary { iou_type: iou_type.name().into(), stats, per_category }
}
