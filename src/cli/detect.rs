//! `seg3d detect`: 2D detection of colour images (no depth), one model load for all of them:
//! per image `detections.json` (masks as COCO RLE), `instances.png` and `overlay.png`, and
//! with `--results coco` one COCO results file for the set. Several images run pipelined: the
//! next image is read and detected while one is written (`--no-pipeline`: in turn).

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli::exit_codes::EXIT_OK;
use clap::Args;
use seg3d::categories::Categories;
use seg3d::outputs::{self, DetectionRecord};
use seg3d::pipeline::ms;
use seg3d::{Frame, Pipeline, Result, inputs, render};
use seg3d_core::Instances;
use seg3d_core::{Camera, DepthImage};
use seg3d_lift::LiftConfig;

use super::batch::{self, ResultsFile};
use super::flags::{MaskFlags, ModelFlags};
use super::output::prepare_out;
use super::pipelined::Overlap;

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
    /// Run the images strictly one after the other (read, detect, write), instead of reading
    /// and detecting the next image while one is written. The same files; for comparing and
    /// measuring.
    #[arg(long)]
    no_pipeline: bool,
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
    detected: &Detected,
    categories: &Categories,
    dir: &Path,
) -> Result<()> {
    let (w, h) = (frame.color.width(), frame.color.height());
    let items = render::overlay_items(&detected.instances, true);
    outputs::save_png(
        &dir.join("overlay.png"),
        &render::overlay(w, h, frame.color.as_bytes(), &items),
        outputs::Picture::Photo,
    )?;
    outputs::write_masks(dir, &detected.instances, a.masks.mask_pngs)?;
    let report = DetectReport {
        image: path.display().to_string(),
        width: w,
        height: h,
        backend: a.model.detector.backend.to_string(),
        weights: a.model.weights.display().to_string(),
        detections: DetectionRecord::all_with(&detected.instances, categories),
        detect_ms: detected.detect_ms,
    };
    outputs::write_json(&dir.join("detections.json"), &report)
}

/// What the detector found in one image, and how long it took.
struct Detected {
    instances: Instances,
    detect_ms: f64,
}

impl Detected {
    fn on(pipeline: &Pipeline, frame: &Frame) -> Result<Detected> {
        let t0 = Instant::now();
        let instances = pipeline.detect(frame)?;
        Ok(Detected { instances, detect_ms: ms(t0) })
    }
}

fn print_detections(detected: &Detected) {
    println!("{:>3}  {:<16} {:>6} {:>8}  {:>28}", "#", "class", "score", "mask px", "box (x0, y0, x1, y1)");
    for (i, d) in detected.instances.iter().enumerate() {
        let b = d.bbox.unwrap_or_default();
        println!(
            "{i:>3}  {:<16} {:>6.3} {:>8}  {:>28}",
            d.class_name,
            d.score,
            d.mask.count(),
            format!("{:.0}, {:.0}, {:.0}, {:.0}", b[0], b[1], b[2], b[3])
        );
    }
    println!("detect: {:.0} ms", detected.detect_ms);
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
    prepare_out(&a.out, a.force)?;
    let mut results = Vec::new();

    if let Some(frame) = first {
        let detected = Detected::on(&pipeline, &frame)?;
        write_image(&a, &paths[0], &frame, &detected, &categories, &a.out)?;
        results.extend(coco(0, &detected.instances, &categories));
        print_detections(&detected);
        batch::write_results(&a.out, &results, a.masks.results.is_some(), a.force)?;
        eprintln!("wrote overlay.png, instances.png and detections.json to {}", a.out.display());
        return Ok(EXIT_OK);
    }

    let results = RefCell::new(results);
    // Reading and detecting an image (a second thread's work for the image after the one
    // being written, unless --no-pipeline), then writing it, in order.
    let front = |i: usize| -> Result<(Frame, Detected)> {
        let frame = read_image(&paths[i])?;
        let detected = Detected::on(&pipeline, &frame)?;
        Ok((frame, detected))
    };
    let back = |i: usize, front: Result<(Frame, Detected)>| -> Result<String> {
        let (frame, detected) = front?;
        let dir = a.out.join(outputs::file_safe_keep_case(&names[i]));
        prepare_out(&dir, a.force)?;
        write_image(&a, &paths[i], &frame, &detected, &categories, &dir)?;
        results.borrow_mut().extend(coco(i as u64, &detected.instances, &categories));
        Ok(format!("{} detections", detected.instances.len()))
    };
    let file = ResultsFile { out: &a.out, results: &results, wanted: a.masks.results.is_some(), force: a.force };
    let overlap = if a.no_pipeline { Overlap::Sequential } else { Overlap::Pipelined };
    batch::for_each_staged(&names, "image", overlap, front, back, file)
}

/// The COCO results of one image.
pub fn coco(image_id: u64, instances: &Instances, categories: &Categories) -> Vec<seg3d_eval::CocoResult> {
    seg3d::eval::results_from_instances(image_id, instances, |d| Some(categories.id(&d.class_name))).0
}
