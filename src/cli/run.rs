//! `seg3d run`: detect and lift one frame, a list of frames or a sequence, the model loaded
//! once.

use std::cell::RefCell;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use seg3d::categories::Categories;
use seg3d::coordinate_frames::{CoordinateFrame, PoseSources};
use seg3d::inputs::{self, FramePaths};
use seg3d::outputs::{self, FrameOptions};
use seg3d::pipeline::ms;
use seg3d::{Error, Frame, Pipeline, Result};
use seg3d_core::Camera;
use seg3d_io::{FramePosition, timestamp_from_file_name};

use super::batch::{self, ResultsFile};
use super::flags::{DepthFlags, MaskFlags, ModelFlags, OutFlags, PoseFlags};
use super::output::{Detection, lift_and_write, prepare_out};
use super::pipelined::Overlap;
use super::shards::ShardFlags;
use super::table::{print_table, print_timings};

#[derive(Args)]
pub struct RunArgs {
    /// Colour images (PNG/JPEG), each aligned with the depth image in the same position of
    /// --depth; several give one output folder each, named by the colour file.
    #[arg(long, value_name = "FILE", num_args = 1.., required_unless_present_any = ["sequence", "associations", "sequences"], conflicts_with_all = ["sequence", "associations", "sequences"])]
    pub(super) color: Vec<PathBuf>,
    /// Depth images: 16-bit PNG (with a depth scale), 32-bit float TIFF or .npy (metres).
    #[arg(long, value_name = "FILE", num_args = 1.., required_unless_present_any = ["sequence", "associations", "sequences"], conflicts_with_all = ["sequence", "associations", "sequences"])]
    pub(super) depth: Vec<PathBuf>,
    /// A sequence folder with color/ (or rgb/) and depth/ subfolders, matched by sorted name.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["associations", "sequences"])]
    pub(super) sequence: Option<PathBuf>,
    /// A TUM associations file: lines `t_rgb rgb/x.png t_depth depth/y.png`.
    #[arg(long, value_name = "FILE", conflicts_with = "sequences")]
    pub(super) associations: Option<PathBuf>,
    /// Many sequences: a folder of sequence folders, or a text file listing them one a line
    /// (relative to the file's folder; `#` starts a comment). Outputs go to
    /// --out/<sequence>/<frame>/, each frame a unit of a sharded, resumable run (see
    /// --shard-index, --resume and `seg3d merge`).
    #[arg(long, value_name = "LIST|DIR", conflicts_with = "poses")]
    pub(super) sequences: Option<PathBuf>,
    /// Camera intrinsics: seg3d JSON, Open3D JSON or ROS camera_info YAML (with --sequences:
    /// default each sequence's camera.json).
    #[arg(long, value_name = "FILE", required_unless_present = "sequences")]
    pub(super) camera: Option<PathBuf>,
    #[command(flatten)]
    pub(super) model: ModelFlags,
    #[command(flatten)]
    pub(super) depth_flags: DepthFlags,
    #[command(flatten)]
    pub(super) out: OutFlags,
    #[command(flatten)]
    pub(super) masks: MaskFlags,
    #[command(flatten)]
    pub(super) poses: PoseFlags,
    #[command(flatten)]
    pub(super) shards: ShardFlags,
    /// Run a set's frames strictly one after the other (read, detect, lift, write), instead of
    /// reading and detecting the next frame while one is lifted and written. The same files;
    /// for comparing and measuring.
    #[arg(long)]
    pub(super) no_pipeline: bool,
}

impl RunArgs {
    /// How a set's frames are run: pipelined unless --no-pipeline.
    pub(super) fn overlap(&self) -> Overlap {
        if self.no_pipeline { Overlap::Sequential } else { Overlap::Pipelined }
    }
}

/// The frames the arguments name.
pub(super) fn frame_list(a: &RunArgs) -> Result<Vec<FramePaths>> {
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

/// One frame read, with its place in the sequence and the coordinate frames it is written in.
pub(super) struct ReadFrame {
    pub(super) frame: Frame,
    pub(super) position: FramePosition,
    pub(super) targets: Vec<CoordinateFrame>,
    pub(super) read_ms: f64,
}

/// What a run reads: the camera, the frames and where their poses come from.
pub(super) struct RunInputs {
    camera: Camera,
    pub(super) frames: Vec<FramePaths>,
    sources: PoseSources,
    depth_scale: Option<f64>,
    by_association: bool,
    /// One frame named by --color/--depth: its outputs go to --out itself.
    single: bool,
}

impl RunInputs {
    fn of(a: &RunArgs) -> Result<RunInputs> {
        let camera = inputs::read_camera(a.camera.as_deref().unwrap_or(std::path::Path::new("camera.json")))?;
        let frames = frame_list(a)?;
        RunInputs::with(a, camera, frames)
    }

    /// The inputs of `frames` seen by `camera`, with the poses and depth flags of `a`.
    pub(super) fn with(a: &RunArgs, camera: Camera, frames: Vec<FramePaths>) -> Result<RunInputs> {
        let single = a.sequence.is_none() && a.associations.is_none() && frames.len() == 1;
        let sources = a.poses.sources()?;
        let (depth_scale, by_association) = (a.depth_flags.depth_scale, a.associations.is_some());
        Ok(RunInputs { camera, frames, sources, depth_scale, by_association, single })
    }

    /// Frame `index`: read, placed in time (the associations file's colour time, else the time
    /// in its colour file's name, as TUM names files) and given its coordinate frames.
    pub(super) fn read(&self, index: usize) -> Result<ReadFrame> {
        let t0 = Instant::now();
        let fp = &self.frames[index];
        let frame = inputs::read_frame(&fp.color, &fp.depth, &self.camera, self.depth_scale)?;
        let timestamp = if self.by_association { fp.name.parse().ok() } else { None };
        let position = FramePosition { index, timestamp: timestamp.or_else(|| timestamp_from_file_name(&fp.color)) };
        let targets = self.sources.frames_of(&position)?;
        Ok(ReadFrame { frame, position, targets, read_ms: ms(t0) })
    }

    /// The frames' names (their output folders).
    fn names(&self) -> Vec<String> {
        self.frames.iter().map(|f| f.name.clone()).collect()
    }
}

/// The plain run: every frame of the arguments into the output folder
/// ([`run_units::run`](super::run_units::run) decides between this and a run by units).
pub fn run(a: RunArgs) -> Result<u8> {
    let lift_config = a.depth_flags.lift_config_for(&a.model.weights)?;
    let run = RunInputs::of(&a)?;
    // A single frame (and its pose) is read before the (slow) model load, so that a bad file
    // fails fast.
    let first = if run.single { Some(run.read(0)?) } else { None };
    outputs::check_output_dir(&a.out.out, a.out.force)?;
    let model = a.model.load()?;
    let categories = Categories::of_model(model.config());
    let pipeline = Pipeline::new(model, lift_config)?.with_classes(a.model.classes.clone());
    prepare_out(&a.out.out, a.out.force)?;
    let results = RefCell::new(Vec::new());
    // Reading and detecting a frame (a second thread's work for the frame after the one the
    // back is at), then lifting and writing it, in frame order.
    let front = |i: usize| -> Result<(ReadFrame, Detection)> {
        let read = run.read(i)?;
        let detection = Detection::of(&pipeline, &read.frame);
        Ok((read, detection))
    };
    let back = |i: usize, front: Result<(ReadFrame, Detection)>| -> Result<String> {
        let (read, detection) = front?;
        let (dir, fresh) = match run.single {
            true => (a.out.out.clone(), None),
            false => (a.out.out.join(outputs::file_safe_keep_case(&run.frames[i].name)), Some(a.out.force)),
        };
        let options = FrameOptions {
            cloud: a.out.cloud_options(),
            mask_pngs: a.masks.mask_pngs,
            frames: read.targets,
            stamp: read.position.timestamp,
            categories: Some(categories.clone()),
        };
        let frame = (read.frame, read.read_ms);
        let (res, written) = lift_and_write(&pipeline, &a.model, frame, detection, (&dir, fresh), options)?;
        results.borrow_mut().extend(super::detect::coco(i as u64, &res.instances, &categories));
        if run.single {
            print_table(&res.lifted, true);
            print_timings(&res.timings);
            return Ok(format!("wrote {written} files to {}", dir.display()));
        }
        Ok(format!("{} instances", res.lifted.instances.len()))
    };
    let file =
        ResultsFile { out: &a.out.out, results: &results, wanted: a.masks.results.is_some(), force: a.out.force };
    match first {
        Some(read) => batch::one(
            |i| {
                let detection = Detection::of(&pipeline, &read.frame);
                back(i, Ok((read, detection)))
            },
            file,
        ),
        None => batch::for_each_staged(&run.names(), "frame", a.overlap(), front, back, file),
    }
}
