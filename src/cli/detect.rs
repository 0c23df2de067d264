//! `seg3d detect`: 2D detection of colour images (no depth), one model load for all of them:
//! per image `detections.json` (masks as COCO RLE), `instances.png` and `overlay.png`, and
//! with `--results coco` one COCO results file for the set.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli::exit_codes::EXIT_OK;
use clap::Args;
use seg3d::categories::Categories;
use seg3d::outputs::{self, DetectionRecord};
use seg3d::pipeline::{instances_of, ms};
use seg3d::{Frame, Pipeline, Result, inputs, render};
use seg3d_core::{Camera, DepthImage};
use seg3d_lift::LiftConfig;
use seg3d_model::Detection;

use super::batch;
use super::flags::{MaskFlags, ModelFlags};

#[derive(Args)]
pub struct DetectArgs {
    /// Colour images (PNG/JPEG); several give one output folder each, named by the file.
    #[arg(long, value_name = "FILE", num_args = 1.., required_unless_present = "images", conflicts_with = "images")]
    color: Vec<PathBuf>,
    /// A folder of colour images (every .png, .jpg, .jpeg, .tif, .tiff in it, by name).
    #[arg(long, value_name = "DIR")]
    images: Option<PathBuf>,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    masks: MaskFlags,
    /// Output folder (refused if it exists, unless --force).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Write into an existing output folder.
    #[arg(long)]
    force: bool,
}

/// `detections.json`.
#[derive(serde::Serialize)]
struct DetectReport {
    image: String,
    width: u32,
    height: u32,
    backend: String,
    weights: String,
    detections: Vec<DetectionRecord>,
    detect_ms: f64,
}

/// Reads a colour image as a frame without depth.
fn read_image(path: &Path) -> Result<Frame> {
    inputs::exists(path, "colour image")?;
    let color = seg3d_io::read_color(path)?;
    let (w, h) = (color.width(), color.height());
    Ok(Frame {
        name: path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        depth: DepthImage::from_metres(w, h, vec![0.0; (w * h) as usize])?,
        camera: Camera::pinhole(w, h, 1.0, 1.0, 0.0, 0.0),
        color,
    })
}

/// Writes one image's outputs into `dir`.
fn write_image(
    a: &DetectArgs,
    path: &Path,
    frame: &Frame,
    detections: &[Detection],
    categories: &Categories,
    detect_ms: f64,
    dir: &Path,
) -> Result<()> {
    let (w, h) = (frame.color.width(), frame.color.height());
    let masks: Vec<Vec<bool>> = detections.iter().map(|d| d.mask.binary()).collect();
    let items: Vec<render::OverlayItem<'_>> = detections
        .iter()
        .zip(&masks)
        .enumerate()
        .map(|(i, (d, m))| render::OverlayItem {
            mask: m,
            bbox: Some(d.bbox),
            label: format!("{i} {} {:.2}", d.class_name, d.score),
        })
        .collect();
    outputs::save_png(&dir.join("overlay.png"), &render::overlay(w, h, frame.color.as_bytes(), &items))?;
    outputs::write_masks(dir, w, h, &instances_of(detections, frame)?, a.masks.mask_pngs)?;
    let report = DetectReport {
        image: path.display().to_string(),
        width: w,
        height: h,
        backend: a.model.detector.backend.to_string(),
        weights: a.model.weights.display().to_string(),
        detections: DetectionRecord::all_with(detections, categories),
        detect_ms,
    };
    outputs::write_json(&dir.join("detections.json"), &report)
}

fn print_detections(detections: &[Detection], detect_ms: f64) {
    println!("{:>3}  {:<16} {:>6} {:>8}  {:>28}", "#", "class", "score", "mask px", "box (x0, y0, x1, y1)");
    for (i, d) in detections.iter().enumerate() {
        let b = d.bbox;
        println!(
            "{i:>3}  {:<16} {:>6.3} {:>8}  {:>28}",
            d.class_name,
            d.score,
            d.mask.area(),
            format!("{:.0}, {:.0}, {:.0}, {:.0}", b[0], b[1], b[2], b[3])
        );
    }
    println!("detect: {detect_ms:.0} ms");
}

pub fn detect(a: DetectArgs) -> Result<u8> {
    let paths = match &a.images {
        Some(dir) => inputs::images_in(dir)?,
        None => a.color.clone(),
    };
    let names = inputs::frame_names(&paths)?;
    let single = a.images.is_none() && paths.len() == 1;
    // A single image is read before the (slow) model load, so that a bad file fails fast.
    let first = if single { Some(read_image(&paths[0])?) } else { None };
    outputs::check_output_dir(&a.out, a.force)?;
    let model = a.model.load()?;
    let categories = Categories::of_model(model.config());
    let pipeline = Pipeline::new(model, LiftConfig::default())?.with_classes(a.model.classes.clone());
    outputs::prepare_dir(&a.out, a.force)?;
    let mut results = Vec::new();

    if let Some(frame) = first {
        let t0 = Instant::now();
        let detections = pipeline.detect(&frame)?;
        let detect_ms = ms(t0);
        write_image(&a, &paths[0], &frame, &detections, &categories, detect_ms, &a.out)?;
        results.extend(coco(0, &frame, &detections, &categories));
        print_detections(&detections, detect_ms);
        write_results(&a, &results)?;
        eprintln!("wrote overlay.png, instances.png and detections.json to {}", a.out.display());
        return Ok(EXIT_OK);
    }

    let results = std::cell::RefCell::new(results);
    let step = |i: usize| -> Result<String> {
        let frame = read_image(&paths[i])?;
        let t0 = Instant::now();
        let detections = pipeline.detect(&frame)?;
        let detect_ms = ms(t0);
        let dir = a.out.join(outputs::file_safe_keep_case(&names[i]));
        outputs::prepare_dir(&dir, a.force)?;
        write_image(&a, &paths[i], &frame, &detections, &categories, detect_ms, &dir)?;
        results.borrow_mut().extend(coco(i as u64, &frame, &detections, &categories));
        Ok(format!("{} detections", detections.len()))
    };
    batch::for_each(&names, "image", &a.out, step, || write_results(&a, &results.borrow()))
}

/// The COCO results of one image.
pub fn coco(
    image_id: u64,
    frame: &Frame,
    detections: &[Detection],
    categories: &Categories,
) -> Vec<seg3d_eval::CocoResult> {
    let (w, h) = (frame.color.width(), frame.color.height());
    seg3d::eval::results_from_detections(image_id, w, h, detections, |d| Some(categories.id(&d.class_name))).0
}

fn write_results(a: &DetectArgs, results: &[seg3d_eval::CocoResult]) -> Result<()> {
    batch::write_results(&a.out, results, a.masks.results.is_some(), a.force)
}
