//! Precision and recall over all images: pycocotools' `COCOeval.accumulate`, with 101-point
//! interpolated precision.

use crate::matching::ImageEval;
use crate::params::Params;

/// Precision `[t][r]` (101 recall thresholds) and recall `[t]` of one category, area range and
/// detection limit; `None` when there is no non-ignored ground truth (pycocotools' -1).
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Interpolated precision at each recall threshold, per IoU threshold.
    pub precision: Vec<Vec<f64>>,
    /// Final recall per IoU threshold.
    pub recall: Vec<f64>,
}

/// `accumulate` for one (category, area, max_det) from its per-image results, in image order.
pub fn accumulate(evals: &[&ImageEval], max_det: usize, params: &Params) -> Option<Curve> {
    if evals.is_empty() {
        return None;
    }
    let mut scores = Vec::new();
    for e in evals {
        scores.extend(e.dt_scores.iter().take(max_det).copied());
    }
    // np.argsort(-scores, kind='mergesort'): stable, so ties keep image order.
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| (-scores[a]).total_cmp(&(-scores[b])));
    let npig = evals.iter().map(|e| e.gt_ignore.iter().filter(|&&i| !i).count()).sum::<usize>();
    if npig == 0 {
        return None;
    }
    let t_n = params.iou_thrs.len();
    let mut precision = Vec::with_capacity(t_n);
    let mut recall = Vec::with_capacity(t_n);
    for t in 0..t_n {
        let mut matched = Vec::new();
        let mut ignored = Vec::new();
        for e in evals {
            let k = e.dt_scores.len().min(max_det);
            matched.extend_from_slice(&e.dt_matched[t][..k]);
            ignored.extend_from_slice(&e.dt_ignore[t][..k]);
        }
        let (mut tp, mut fp) = (0.0f64, 0.0f64);
        let mut rc = Vec::with_capacity(order.len());
        let mut pr = Vec::with_capacity(order.len());
        for &i in &order {
            if !ignored[i] {
                if matched[i] {
                    tp += 1.0;
                } else {
                    fp += 1.0;
                }
            }
            rc.push(tp / npig as f64);
            pr.push(tp / (fp + tp + f64::EPSILON));
        }
        recall.push(rc.last().copied().unwrap_or(0.0));
        for i in (1..pr.len()).rev() {
            if pr[i] > pr[i - 1] {
                pr[i - 1] = pr[i];
            }
        }
        let q = params
            .rec_thrs
            .iter()
            .map(|&r| {
                // np.searchsorted(rc, r, side='left'): the first index with rc >= r.
                let pi = rc.partition_point(|&x| x < r);
                if pi < pr.len() { pr[pi] } else { 0.0 }
            })
            .collect();
        precision.push(q);
    }
    Some(Curve { precision, recall })
}
