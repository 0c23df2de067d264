//! `seg3d eval`: COCO mask, box and boundary AP ([`seg3d_eval`]) of predictions on a folder of
//! `seg3d synth` scenes, the predictions read from a COCO results file or made by a model, and
//! the mean mask and boundary IoU of the objects matched at score >= 0.5.

use std::path::Path;

use seg3d_core::{CocoRle, Instance, Instances};
use seg3d_eval::{CocoResult, Dataset, IouType, Matched, STAT_NAMES, Summary, evaluate, matched};
use seg3d_synth::ObjectClass;
use serde::Serialize;

use crate::error::{Error, Result};

/// Reads the scenes' ground truth.
pub fn load_scenes(dir: &Path) -> Result<Dataset> {
    if !dir.is_dir() {
        return Err(Error::input(format!("scene folder {} does not exist", dir.display())));
    }
    seg3d_eval::load_scenes(dir).map_err(|e| Error::input(e.to_string()))
}

/// Reads a COCO results file into the dataset.
pub fn load_predictions(ds: &mut Dataset, path: &Path) -> Result<()> {
    crate::inputs::exists(path, "predictions file")?;
    ds.load_predictions(path).map_err(|e| Error::input(e.to_string()))
}

/// A model's instances on image `image_id` as COCO results (`bbox` as x, y, w, h and the mask
/// as compressed RLE), each with the category id `category` gives it; instances it gives none
/// are dropped (their count is the second value).
pub fn results_from_instances(
    image_id: u64,
    instances: &Instances,
    category: impl Fn(&Instance) -> Option<u32>,
) -> (Vec<CocoResult>, usize) {
    let mut out = Vec::new();
    let mut dropped = 0;
    for inst in instances {
        let Some(category_id) = category(inst) else {
            dropped += 1;
            continue;
        };
        out.push(CocoResult {
            image_id,
            category_id,
            score: inst.score as f64,
            bbox: inst.bbox.map(|b| [b[0] as f64, b[1] as f64, (b[2] - b[0]) as f64, (b[3] - b[1]) as f64]),
            segmentation: Some(CocoRle::encode(&inst.mask)),
        });
    }
    (out, dropped)
}

/// The category id of an instance of one of the synthetic scenes' classes (`None` for any
/// other class): what `seg3d eval` scores a model's detections by.
pub fn synth_category(inst: &Instance) -> Option<u32> {
    inst.class_name.parse::<ObjectClass>().ok().map(seg3d_eval::category_id)
}

/// The evaluation report (written as JSON by the command).
#[derive(Serialize)]
pub struct EvalReport {
    /// Scenes evaluated.
    pub scenes: usize,
    /// Ground-truth objects.
    pub ground_truth: usize,
    /// Predictions evaluated.
    pub predictions: usize,
    /// Names of the `stats` entries.
    pub stat_names: [&'static str; 12],
    /// Mask AP.
    pub segm: Summary,
    /// Box AP.
    pub bbox: Summary,
    /// Boundary AP (Cheng et al. 2021): COCO AP with min(mask IoU, boundary IoU) as the IoU.
    pub boundary: Summary,
    /// The boundary width as a fraction of the image diagonal (boundary AP and `matched`).
    pub boundary_dilation_ratio: f64,
    /// Objects and same-class detections at score >= 0.5 paired one to one by mask IoU (largest
    /// first, at least 0.5): the count and the mean mask and boundary IoU of the matched objects.
    pub matched: Matched,
}

/// Evaluates mask, box and boundary AP (boundaries at `dilation_ratio` of the image diagonal)
/// and the matched figure, and prints them.
pub fn report(ds: &mut Dataset, dilation_ratio: f64) -> EvalReport {
    ds.set_dilation_ratio(dilation_ratio);
    let ds = &*ds;
    let segm = evaluate(ds, IouType::Segm);
    let bbox = evaluate(ds, IouType::Bbox);
    let boundary = evaluate(ds, IouType::Boundary);
    let matched = matched(ds);
    println!("{:<6} {:>8} {:>8} {:>8}", "", "mask", "box", "boundary");
    for (k, name) in STAT_NAMES.iter().enumerate() {
        println!("{name:<6} {:>8.4} {:>8.4} {:>8.4}", segm.stats[k], bbox.stats[k], boundary.stats[k]);
    }
    for (((name, m), (_, b)), (_, c)) in segm.per_category.iter().zip(&bbox.per_category).zip(&boundary.per_category) {
        println!("AP {name:<6} {m:>5.4} {b:>8.4} {c:>8.4}");
    }
    let mean = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.4}"));
    println!(
        "matched (one to one, same class, score >= {}, mask IoU >= {}): {} of {} objects; \
         mean mask IoU {}, mean boundary IoU {}",
        matched.min_score,
        matched.min_mask_iou,
        matched.matched_objects,
        matched.objects,
        mean(matched.mean_mask_iou_of_matched),
        mean(matched.mean_boundary_iou_of_matched),
    );
    EvalReport {
        scenes: ds.images.len(),
        ground_truth: ds.images.iter().map(|i| i.gts.len()).sum(),
        predictions: ds.images.iter().map(|i| i.dts.len()).sum(),
        stat_names: STAT_NAMES,
        segm,
        bbox,
        boundary,
        boundary_dilation_ratio: dilation_ratio,
        matched,
    }
}
