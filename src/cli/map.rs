//! `seg3d map`: a posed sequence fused into one object map with stable ids.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use seg3d::categories::Categories;
use seg3d::coordinate_frames::PoseSources;
use seg3d::inputs::{self, FramePaths};
use seg3d::map_options::MapOptions;
use seg3d::mapping::{MaskSource, SequenceMapper};
use seg3d::{Error, Pipeline, Result};
use seg3d_io::{FramePosition, timestamp_from_file_name};
use seg3d_lift::LiftConfig;
use seg3d_map::MapConfig;

use super::flags::{DepthFlags, DetectorFlags, ModelFlags, OutFlags};
use super::progress::Progress;
use super::shards::ShardFlags;

#[derive(Args, Debug)]
pub struct MapArgs {
    /// A sequence folder with color/ (or rgb/) and depth/ subfolders, matched by sorted name.
    #[arg(long, value_name = "DIR", required_unless_present_any = ["associations", "sequences"], conflicts_with_all = ["associations", "sequences"])]
    sequence: Option<PathBuf>,
    /// A TUM associations file: lines `t_rgb rgb/x.png t_depth depth/y.png`.
    #[arg(long, value_name = "FILE", conflicts_with = "sequences")]
    associations: Option<PathBuf>,
    /// Many sequences, one map each: a folder of sequence folders or a text file listing them
    /// one a line. Each sequence is a unit of a sharded, resumable run (--shard-index,
    /// --resume, `seg3d merge`), mapped into --out/<sequence>/ with its own camera.json and
    /// poses (poses.txt, groundtruth.txt or trajectory.log, the first found).
    #[arg(long, value_name = "LIST|DIR", conflicts_with_all = ["poses", "ground_truth"])]
    pub(super) sequences: Option<PathBuf>,
    /// Camera intrinsics: seg3d JSON, Open3D JSON or ROS camera_info YAML (with --sequences:
    /// default each sequence's camera.json).
    #[arg(long, value_name = "FILE", required_unless_present = "sequences")]
    camera: Option<PathBuf>,
    /// Camera-to-world poses: TUM groundtruth.txt (matched by time) or Open3D trajectory.log.
    #[arg(long, value_name = "FILE", required_unless_present = "sequences")]
    poses: Option<PathBuf>,
    /// Largest time difference, seconds, between a frame and its TUM pose.
    #[arg(long, value_name = "S", default_value_t = seg3d_io::DEFAULT_MAX_TIME_DIFFERENCE_S)]
    max_time_difference_s: f64,
    /// Weights file of the detector (not with --labels).
    #[arg(long, value_name = "FILE", required_unless_present = "labels", conflicts_with = "labels")]
    weights: Option<PathBuf>,
    #[command(flatten)]
    detector: DetectorFlags,
    /// Keep only these classes (comma-separated names).
    #[arg(long, value_name = "a,b", value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// Instead of a model, a folder of label images named as the colour files (16-bit PNG, 0
    /// background, value v object v), e.g. a `seg3d synth --sequence` folder's labels/ (with
    /// --sequences: that subfolder's name in each sequence).
    #[arg(long, value_name = "DIR")]
    labels: Option<PathBuf>,
    /// With --labels: class names by label value, comma-separated (value 1 first).
    #[arg(long, value_name = "a,b", value_delimiter = ',', requires = "labels")]
    class_names: Option<Vec<String>>,
    /// Voxel side of an object's fused geometry, millimetres (default 2).
    #[arg(long, value_name = "MM")]
    voxel_mm: Option<f64>,
    /// Detections scoring below this are left out of the map (default 0.5).
    #[arg(long, value_name = "X")]
    min_score: Option<f64>,
    /// Smallest mask IoU between a detection and an object's rendering to match (default 0.2).
    #[arg(long, value_name = "X")]
    min_iou: Option<f64>,
    /// A detection may match an object whose probability of its class is at least this
    /// (default 0.3; the object's most likely class always may).
    #[arg(long, value_name = "P")]
    class_gate: Option<f64>,
    /// Objects seen in fewer views are left out of the results (default 3).
    #[arg(long, value_name = "N")]
    min_views: Option<u32>,
    /// Objects expected visible but undetected are removed when detections / expected views
    /// falls below this (default 0.3).
    #[arg(long, value_name = "P")]
    min_existence: Option<f64>,
    /// Same-class objects whose voxels overlap by this share of the smaller merge (default 0.3).
    #[arg(long, value_name = "X")]
    merge_overlap: Option<f64>,
    /// Score the map against this `seg3d synth --sequence` folder's ground truth: score.json
    /// (objects found once, fragmented, merged, missed, false; id switches; size errors).
    #[arg(long, value_name = "DIR")]
    ground_truth: Option<PathBuf>,
    #[command(flatten)]
    depth_flags: DepthFlags,
    #[command(flatten)]
    out: OutFlags,
    #[command(flatten)]
    pub(super) shards: ShardFlags,
}

impl MapArgs {
    fn config(&self) -> MapConfig {
        let d = MapConfig::default();
        MapConfig {
            voxel_m: self.voxel_mm.map_or(d.voxel_m, |v| v * 1e-3),
            min_iou: self.min_iou.unwrap_or(d.min_iou),
            min_score: self.min_score.unwrap_or(d.min_score),
            class_gate: self.class_gate.unwrap_or(d.class_gate),
            min_views: self.min_views.unwrap_or(d.min_views),
            min_existence: self.min_existence.unwrap_or(d.min_existence),
            merge_overlap: self.merge_overlap.unwrap_or(d.merge_overlap),
            ..d
        }
    }

    fn frames(&self) -> Result<Vec<FramePaths>> {
        match (&self.sequence, &self.associations) {
            (Some(dir), _) => inputs::sequence_dir(dir),
            (None, Some(file)) => inputs::associations(file),
            (None, None) => Err(Error::invalid_option("give --sequence DIR or --associations FILE")),
        }
    }
}

/// One sequence to map: its frames, camera, poses and label images (with --labels).
pub(super) struct MapInput {
    pub(super) frames: Vec<FramePaths>,
    pub(super) camera: PathBuf,
    pub(super) poses: PathBuf,
    pub(super) labels: Option<PathBuf>,
}

/// The map of one sequence ([`map_units::map`](super::map_units::map) decides between this and
/// a map of many sequences by units).
pub fn map(a: MapArgs) -> Result<u8> {
    a.config().validate()?;
    let input = MapInput {
        frames: a.frames()?,
        camera: a.camera.clone().expect("clap requires --camera without --sequences"),
        poses: a.poses.clone().expect("clap requires --poses without --sequences"),
        labels: a.labels.clone(),
    };
    // The camera and the poses are read before the (slow) model load, so that a bad file fails
    // fast.
    inputs::read_camera(&input.camera)?;
    PoseSources::load(Some(&input.poses), None, a.max_time_difference_s)?;
    seg3d::outputs::check_output_dir(&a.out.out, a.out.force)?;
    let pipeline = a.pipeline()?;
    let summary = map_sequence(&a, pipeline.as_ref(), &input, &a.out.out, a.out.force)?;
    println!("wrote the map of {} frames to {}", summary.frames, a.out.out.display());
    Ok(super::exit_codes::EXIT_OK)
}

impl MapArgs {
    /// The sequences of --sequences.
    pub(super) fn sequence_list(&self) -> Result<Vec<PathBuf>> {
        seg3d::sharding::sequence_list(self.sequences.as_deref().expect("only with --sequences"))
    }

    /// The shard these flags and the environment give.
    pub(super) fn shard(&self) -> Result<Option<seg3d::sharding::Shard>> {
        self.shards.shard(|name| std::env::var(name).ok())
    }

    /// Whether --resume and --force were given.
    pub(super) fn resume_force(&self) -> (bool, bool) {
        (self.shards.resume, self.out.force)
    }

    /// The output folder.
    pub(super) fn out(&self) -> &std::path::Path {
        &self.out.out
    }

    /// The weights file, when a model detects.
    pub(super) fn weights(&self) -> Option<&std::path::Path> {
        self.weights.as_deref()
    }

    /// Sequence `dir` as one map's input: its frames, its camera.json (or --camera), its poses
    /// file and its --labels subfolder.
    pub(super) fn input_of(&self, dir: &std::path::Path) -> Result<MapInput> {
        let poses =
            ["poses.txt", "groundtruth.txt", "trajectory.log"].iter().map(|f| dir.join(f)).find(|p| p.is_file());
        let poses = poses.ok_or_else(|| {
            Error::input(format!(
                "sequence {} has no poses.txt, groundtruth.txt or trajectory.log; a map needs the camera's poses",
                dir.display()
            ))
        })?;
        Ok(MapInput {
            frames: inputs::sequence_dir(dir)?,
            camera: self.camera.clone().unwrap_or_else(|| dir.join("camera.json")),
            poses,
            labels: self.labels.as_ref().map(|l| dir.join(l)),
        })
    }

    /// What in these flags changes the outputs, as one string: everything but the inputs,
    /// --out, --force and the shard flags, with the size calibration in use (found beside the
    /// weights or named), so that a calibration replaced between a run and its resumption
    /// does not mix into it.
    pub(super) fn options_text(&self) -> Result<String> {
        Ok(format!(
            "detector {:?}; classes {:?}; labels {:?}; class_names {:?}; config {:?}; depth {:?}; format {:?}; ascii {}; \
             max_time_difference_s {}; size_calibration {:?}",
            self.detector,
            self.classes,
            self.labels,
            self.class_names,
            self.config(),
            self.depth_flags,
            self.out.format,
            self.out.ascii,
            self.max_time_difference_s,
            self.lift_config()?.size.calibration
        ))
    }

    /// The lifting configuration of these flags, with the weights' size calibration when the
    /// masks come from a model.
    fn lift_config(&self) -> Result<LiftConfig> {
        match &self.weights {
            Some(w) => self.depth_flags.lift_config_for(w),
            None => self.depth_flags.lift_config(),
        }
    }

    /// The detector, loaded, unless --labels gives the masks.
    pub(super) fn pipeline(&self) -> Result<Option<Pipeline>> {
        Ok(match &self.weights {
            Some(w) => {
                let lift = self.lift_config()?;
                let flags = ModelFlags {
                    weights: w.clone(),
                    detector: self.detector.clone(),
                    classes: self.classes.clone(),
                    max_detections: None,
                };
                Some(Pipeline::new(flags.load()?, lift)?.with_classes(self.classes.clone()))
            }
            None => None,
        })
    }
}

/// Maps `input` into `out` (made, or with `force` cleared of a map's files) with `pipeline`
/// or the input's label images; prints the objects and the score.
pub(super) fn map_sequence(
    a: &MapArgs,
    pipeline: Option<&Pipeline>,
    input: &MapInput,
    out: &std::path::Path,
    force: bool,
) -> Result<seg3d::map_outputs::MapSummary> {
    let config = a.config();
    config.validate()?;
    let lift = a.lift_config()?;
    let camera = inputs::read_camera(&input.camera)?;
    let frames = &input.frames;
    let poses = PoseSources::load(Some(&input.poses), None, a.max_time_difference_s)?;
    let (source, categories) = match (pipeline, &input.labels) {
        (Some(p), _) => (MaskSource::Model(p), Categories::of_model(p.model().config())),
        (None, Some(dir)) => {
            let names = a.class_names.clone().unwrap_or_default();
            let cats = Categories::of_names(names.iter().map(String::as_str));
            (MaskSource::Labels { dir: dir.clone(), class_names: names }, cats)
        }
        (None, None) => return Err(Error::invalid_option("give --weights FILE or --labels DIR")),
    };
    let options = MapOptions { out: out.to_path_buf(), force, config, lift, cloud: a.out.cloud_options() };
    let mut mapper = SequenceMapper::new(source, options, categories)?;
    if let Some(dir) = &a.ground_truth {
        mapper = mapper.with_ground_truth(dir)?;
    }
    let (mut progress, start) = (Progress::new(frames.len()), Instant::now());
    for (index, fp) in frames.iter().enumerate() {
        let frame = inputs::read_frame(&fp.color, &fp.depth, &camera, a.depth_flags.depth_scale)?;
        let timestamp = if a.associations.is_some() { fp.name.parse().ok() } else { None }
            .or_else(|| timestamp_from_file_name(&fp.color));
        let targets = poses.frames_of(&FramePosition { index, timestamp })?;
        let pose = &targets[0].camera_to_frame;
        mapper.add_frame(index, &frame, pose, timestamp)?;
        progress.update(index + 1, start);
    }
    progress.finish();
    let (summary, score) = mapper.finish()?;
    print_objects(&summary);
    if let Some(score) = &score {
        print_score(score);
    }
    Ok(summary)
}

fn print_objects(s: &seg3d::map_outputs::MapSummary) {
    println!("{:>4}  {:<14} {:>5}  {:>9}  size W x H x D (90 %)", "id", "class", "views", "existence");
    for o in &s.objects {
        let size = o.size.map_or("-".to_string(), |z| z.measured().text());
        println!("{:>4}  {:<14} {:>5}  {:>9.2}  {size}", o.id, o.class_name, o.views, o.existence);
    }
}

fn print_score(s: &seg3d::map_scoring::MapScore) {
    let eligible: Vec<_> = s.truths.iter().filter(|t| t.counts_for_found_once).collect();
    let once = eligible.iter().filter(|t| t.outcome == "found_once").count();
    let switches: usize = s.truths.iter().map(|t| t.id_switches).sum();
    println!(
        "score: {once} of {} objects seen unoccluded in 5+ frames found exactly once; {} false objects; {switches} id switches",
        eligible.len(),
        s.false_objects.len()
    );
    for t in &s.truths {
        let err = t.fused_whd_mm.map_or("-".into(), |f| {
            format!("|dW| {:.1} mm, |dH| {:.1} mm", (f[0] - t.true_whd_mm[0]).abs(), (f[1] - t.true_whd_mm[1]).abs())
        });
        println!(
            "  true {} {:<7} {:<10} map {:?}, {} switches, {err}",
            t.id, t.class_name, t.outcome, t.map_ids, t.id_switches
        );
    }
}
