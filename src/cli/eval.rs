//! `seg3d eval`: COCO mask, box and boundary AP of a predictions file or a model on a folder of
//! synthetic scenes.

use std::path::PathBuf;

use clap::Args;
use seg3d::{Error, Pipeline, Result, inputs, outputs};
use seg3d_lift::LiftConfig;

use super::flags::{DetectorFlags, ModelFlags};

#[derive(Args)]
pub struct EvalArgs {
    /// A folder of scenes as `seg3d synth` writes them.
    #[arg(long, value_name = "DIR")]
    scenes: PathBuf,
    /// COCO results JSON (image_id = scene index, category_id = class position + 1,
    /// segmentation as compressed or uncompressed RLE), e.g. `seg3d detect --results coco`'s.
    #[arg(long, value_name = "FILE", required_unless_present = "weights", conflicts_with = "weights")]
    predictions: Option<PathBuf>,
    /// Run this model on each scene's colour image instead.
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// How the model runs (with --weights).
    #[command(flatten)]
    detector: DetectorFlags,
    /// Width of the boundary band of boundary AP and the matched boundary IoU, as a fraction of
    /// the image diagonal (Cheng et al.'s 0.02 by default: 8 px at 320x240; smaller values look
    /// at the outline alone).
    #[arg(long, value_name = "X", default_value_t = seg3d_eval::DILATION_RATIO, value_parser = parse_dilation_ratio)]
    boundary_dilation_ratio: f64,
    /// Also write the model's predictions as COCO results (with --weights).
    #[arg(long, value_name = "FILE", requires = "weights")]
    write_predictions: Option<PathBuf>,
    /// Write the figures as JSON: `segm`, `bbox` and `boundary` (mask, box and boundary AP:
    /// `stats` in the order of `stat_names`, `per_category` AP), `boundary_dilation_ratio`
    /// and `matched` (see above).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
}

fn parse_dilation_ratio(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("{s:?}: give a fraction of the image diagonal in (0, 1], e.g. 0.02")),
    }
}

pub fn eval(a: EvalArgs) -> Result<()> {
    for p in [&a.out, &a.write_predictions].into_iter().flatten() {
        if p.exists() && !a.force {
            return Err(Error::FileExists(p.clone()));
        }
    }
    let mut ds = seg3d::eval::load_scenes(&a.scenes)?;
    if let Some(p) = &a.predictions {
        seg3d::eval::load_predictions(&mut ds, p)?;
    } else if let Some(weights) = &a.weights {
        let model = ModelFlags::for_weights(weights.clone(), a.detector.clone()).load()?;
        let pipeline = Pipeline::new(model, LiftConfig::default())?;
        let mut results = Vec::new();
        let mut dropped = 0;
        for img in &ds.images {
            let dir = a.scenes.join(&img.name);
            let camera = inputs::read_camera(&dir.join("camera.json"))?;
            let frame = inputs::read_frame(&dir.join("color.png"), &dir.join("depth.png"), &camera, None)?;
            let dets = pipeline.detect(&frame)?;
            let (r, d) = seg3d::eval::results_from_instances(img.id, &dets, seg3d::eval::synth_category);
            eprintln!("{}: {} detections, {} of the scenes' classes", img.name, dets.len(), r.len());
            results.extend(r);
            dropped += d;
        }
        if dropped > 0 {
            eprintln!("{dropped} detections of classes the scenes do not have were left out");
        }
        if let Some(p) = &a.write_predictions {
            outputs::write_coco_results(p, &results, a.force)?;
        }
        ds.add_predictions(&results, weights).map_err(|e| Error::input(e.to_string()))?;
    }
    let report = seg3d::eval::report(&mut ds, a.boundary_dilation_ratio);
    if let Some(p) = &a.out {
        outputs::write_json_replacing(p, &report, a.force)?;
    }
    Ok(())
}
