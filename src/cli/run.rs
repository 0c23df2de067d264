//! `seg3d run`: detect and lift one frame, a list of frames or a sequence, the model loaded
//! once.

use std::path::PathBuf;
use std::time::Instant;

use crate::cli::exit_codes::EXIT_OK;
use clap::Args;
use seg3d::categories::Categories;
use seg3d::inputs::{self, FramePaths};
use seg3d::outputs::{self, FrameOptions};
use seg3d::pipeline::ms;
use seg3d::{Error, Pipeline, Result};
use seg3d_io::{FrameRef, timestamp_from_file_name};

use super::batch;
use super::flags::{DepthFlags, MaskFlags, ModelFlags, OutFlags, PoseFlags};
use super::output::{print_table, print_timings, process_frame};

#[derive(Args)]
pub struct RunArgs {
    /// Colour images (PNG/JPEG), each aligned with the depth image in the same position of
    /// --depth; several give one output folder each, named by the colour file.
    #[arg(long, value_name = "FILE", num_args = 1.., required_unless_present_any = ["sequence", "associations"], conflicts_with_all = ["sequence", "associations"])]
    color: Vec<PathBuf>,
    /// Depth images: 16-bit PNG (with a depth scale), 32-bit float TIFF or .npy (metres).
    #[arg(long, value_name = "FILE", num_args = 1.., required_unless_present_any = ["sequence", "associations"], conflicts_with_all = ["sequence", "associations"])]
    depth: Vec<PathBuf>,
    /// A sequence folder with color/ (or rgb/) and depth/ subfolders, matched by sorted name.
    #[arg(long, value_name = "DIR", conflicts_with = "associations")]
    sequence: Option<PathBuf>,
    /// A TUM associations file: lines `t_rgb rgb/x.png t_depth depth/y.png`.
    #[arg(long, value_name = "FILE")]
    associations: Option<PathBuf>,
    /// Camera intrinsics: seg3d JSON, Open3D JSON or ROS camera_info YAML.
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    depth_flags: DepthFlags,
    #[command(flatten)]
    out: OutFlags,
    #[command(flatten)]
    masks: MaskFlags,
    #[command(flatten)]
    poses: PoseFlags,
}

/// The frames the arguments name.
fn frame_list(a: &RunArgs) -> Result<Vec<FramePaths>> {
    match (&a.sequence, &a.associations) {
        (Some(dir), _) => inputs::sequence_dir(dir),
        (None, Some(file)) => inputs::associations(file),
        (None, None) if a.color.len() == a.depth.len() => {
            let names = if a.color.len() == 1 { vec![String::new()] } else { inputs::frame_names(&a.color)? };
            Ok(names
                .into_iter()
                .zip(a.color.iter().zip(&a.depth))
                .map(|(name, (c, d))| FramePaths { name, color: c.clone(), depth: d.clone() })
                .collect())
        }
        _ => Err(Error::invalid_option(format!(
            "{} colour images but {} depth images; give one --depth per --color, in the same order",
            a.color.len(),
            a.depth.len()
        ))),
    }
}

/// Where frame `index` of the list stands in time: the associations file's colour time, else
/// the time in its colour file's name (TUM names files by it).
fn frame_ref(a: &RunArgs, index: usize, fp: &FramePaths) -> FrameRef {
    let timestamp = if a.associations.is_some() { fp.name.parse().ok() } else { None };
    FrameRef { index, timestamp: timestamp.or_else(|| timestamp_from_file_name(&fp.color)) }
}

pub fn run(a: RunArgs) -> Result<u8> {
    let lift_config = a.depth_flags.lift_config()?;
    let camera = inputs::read_camera(&a.camera)?;
    let frames = frame_list(&a)?;
    let sources = a.poses.sources()?;
    let single = a.sequence.is_none() && a.associations.is_none() && frames.len() == 1;
    // Check the inputs of a single frame (and its pose) before the (slow) model load.
    let t_read = Instant::now();
    let first = if single {
        let f = &frames[0];
        let frame = inputs::read_frame(&f.color, &f.depth, &camera, a.depth_flags.depth_scale)?;
        Some((frame, sources.frames_of(&frame_ref(&a, 0, f))?))
    } else {
        None
    };
    let read_ms = ms(t_read);
    outputs::check_output_dir(&a.out.out, a.out.force)?;
    let model = a.model.load()?;
    let categories = Categories::of_model(model.config());
    let pipeline = Pipeline::new(model, lift_config)?.with_classes(a.model.classes.clone());
    outputs::prepare_dir(&a.out.out, a.out.force)?;
    let options = |fr: &FrameRef, targets| FrameOptions {
        cloud: a.out.cloud_options(),
        mask_pngs: a.masks.mask_pngs,
        frames: targets,
        stamp: fr.timestamp,
        categories: Some(categories.clone()),
    };
    let mut results = Vec::new();

    if let Some((frame, targets)) = first {
        let fr = frame_ref(&a, 0, &frames[0]);
        let (res, written) =
            process_frame(&pipeline, &a.model, frame.clone(), read_ms, &a.out.out, options(&fr, targets))?;
        results.extend(super::detect::coco(0, &frame, &res.detections, &categories));
        print_table(&res.lifted, Some(&res.detections));
        print_timings(&res.timings);
        write_results(&a, &results)?;
        eprintln!("wrote {} files to {}", written, a.out.out.display());
        return Ok(EXIT_OK);
    }

    let names: Vec<String> = frames.iter().map(|f| f.name.clone()).collect();
    let results = std::cell::RefCell::new(results);
    let step = |i: usize| -> Result<String> {
        let fp = &frames[i];
        let t0 = Instant::now();
        let frame = inputs::read_frame(&fp.color, &fp.depth, &camera, a.depth_flags.depth_scale)?;
        let fr = frame_ref(&a, i, fp);
        let targets = sources.frames_of(&fr)?;
        let dir = a.out.out.join(outputs::file_safe_keep_case(&fp.name));
        outputs::prepare_dir(&dir, a.out.force)?;
        let (res, _) = process_frame(&pipeline, &a.model, frame.clone(), ms(t0), &dir, options(&fr, targets))?;
        results.borrow_mut().extend(super::detect::coco(i as u64, &frame, &res.detections, &categories));
        Ok(format!("{} instances", res.lifted.instances.len()))
    };
    batch::for_each(&names, "frame", &a.out.out, step, || write_results(&a, &results.borrow()))
}

fn write_results(a: &RunArgs, results: &[seg3d_eval::CocoResult]) -> Result<()> {
    batch::write_results(&a.out.out, results, a.masks.results.is_some(), a.out.force)
}
