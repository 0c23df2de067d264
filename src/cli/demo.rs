//! `seg3d demo`: synthetic scenes with known object sizes, run through the shipped model and
//! lifted as `seg3d run` does, with the paper's Table 2 analogue printed: by default in the
//! paper's own setting, beside the paper's figures; `--tabletop` for the small tabletop scenes
//! at 1-3 m.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli::exit_codes::EXIT_OK;
use clap::Args;
use seg3d::demo::{ClassCoverage, DetectionCounts, ErrorSummary, FalseDetection, ObjectRow, SceneScore};
use seg3d::outputs::{self, CloudFormat, CloudOptions, DetectionRecord};
use seg3d::pipeline::{Timings, ms};
use seg3d::synth::Preset;
use seg3d::{Backend, Error, Frame, Pipeline, Result, inputs, models};
use seg3d_core::Instances;
use seg3d_lift::{LiftConfig, LiftedFrame, OutlierFilter, SizeCalibration, lift_frame};
use seg3d_synth::{GroundTruth, SizeMode};

use super::flags::{DepthFlags, DetectorFlags, ModelFlags, parse_backend, parse_count_range, parse_size};
use super::output::{prepare_out, process_frame, write_frame};
use super::synth::SizesArg;
use super::table::print_timings;

#[derive(Args)]
pub struct DemoArgs {
    /// Output folder (refused if it exists, unless --force); the generated scenes go to
    /// DIR/scenes/scene_IIII.
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    out: PathBuf,
    /// The tabletop scenes instead of the paper's setting: `seg3d synth` scenes at 320x240,
    /// 1-3 m, 1..8 objects of five classes at random sizes, and the shipped d2_synth_prn_r18n
    /// model. Without it (the default) the demo runs the paper's setting: scenes of
    /// `seg3d synth --preset paper` (640x480, f = 525, 0.5-1.2 m, book, bottle, cup and clock
    /// at the paper's sizes, Kinect-like noise), the shipped d2_paper_prn_r18n model, and the
    /// paper's Table 2 printed beside seg3d's figures.
    #[arg(long)]
    tabletop: bool,
    /// The paper's setting (the default; kept so that scripts written for it still run).
    #[arg(long, hide = true, conflicts_with = "tabletop")]
    paper: bool,
    /// Seed of the generated scenes (as `seg3d synth --seed`).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Index of the first generated scene in the seed's sequence (as `seg3d synth --first`).
    #[arg(long, default_value_t = 6, value_name = "I")]
    index: u64,
    /// Scenes to run: I .. I+N (default 10; 1 with --tabletop). The first scene's outputs are
    /// written as `seg3d run` writes them; every scene's rows go to demo.json and the summary.
    #[arg(long, value_name = "N")]
    scenes: Option<u64>,
    /// Image size of the generated scenes (default 640x480; 320x240 with --tabletop, at which
    /// its model works).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Objects per generated scene: MIN..MAX (inclusive) or N (default 1..4; 1..8 with --tabletop).
    #[arg(long, value_name = "MIN..MAX", value_parser = parse_count_range)]
    objects: Option<(u32, u32)>,
    /// Camera-to-table distance range of the generated scenes, metres (default 0.5 1.2; 1 3
    /// with --tabletop).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"])]
    distance: Option<Vec<f64>>,
    /// Object sizes of the generated scenes (default paper; random with --tabletop).
    #[arg(long, value_enum)]
    sizes: Option<SizesArg>,
    /// Generate the scenes without sensor noise (default: with `seg3d synth --noise`).
    #[arg(long)]
    no_noise: bool,
    /// Use this scene folder (as `seg3d synth` writes one) instead of generating a scene.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["seed", "index", "scenes", "size", "objects", "distance", "sizes", "no_noise"])]
    scene: Option<PathBuf>,
    /// Weights file (default: the shipped PointRend model d2_paper_prn_r18n.safetensors, or
    /// d2_synth_prn_r18n.safetensors with --tabletop, found in $SEG3D_MODELS, next to the binary
    /// or in models/ of the source tree; the shipped plain Mask R-CNN is tv_synth_r18n.safetensors there).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Lift the ground-truth masks instead of the model's (no model runs).
    #[arg(long, conflicts_with_all = ["weights", "score_thresh"])]
    true_masks: bool,
    /// Burn backend.
    #[arg(long, default_value = "flex", value_parser = parse_backend)]
    backend: Backend,
    /// wgpu device: N (N-th discrete GPU), discrete:N, integrated:N, virtual:N, cpu, default.
    #[arg(long, value_name = "N")]
    device: Option<String>,
    /// Minimum detection score.
    #[arg(long, value_name = "X", default_value_t = 0.5)]
    score_thresh: f32,
    /// PointRend subdivision steps (default: the model's; each doubles the mask's side per box).
    #[arg(long, value_name = "N", conflicts_with = "true_masks")]
    subdivision_steps: Option<usize>,
    #[command(flatten)]
    depth_flags: DepthFlags,
    /// Write the size calibration of these scenes to FILE (refused if it exists, unless
    /// --force): per class and dimension, the factor that makes each size's bound the interval
    /// that held 90 % of these unoccluded objects' true sizes (split-conformal). Name it
    /// `<weights>.size-calibration.json` beside the weights for `seg3d run`, `map` and `demo` to
    /// use it by default; calibrate on scenes of their own (other seeds than the figures').
    #[arg(long, value_name = "FILE", conflicts_with = "true_masks")]
    calibrate_sizes: Option<PathBuf>,
    /// With --calibrate-sizes: pool the unoccluded objects of these earlier runs' demo.json
    /// (of the same model and sensor) with this run's.
    #[arg(long, value_name = "DEMO_JSON", num_args = 1.., requires = "calibrate_sizes")]
    calibrate_with: Vec<PathBuf>,
    /// Write into an existing output folder, replacing seg3d's files there.
    #[arg(long)]
    force: bool,
}

/// One scene's rows in demo.json.
#[derive(serde::Serialize)]
struct SceneRows {
    scene: String,
    seed: u64,
    index: u64,
    distance_m: f64,
    /// Its objects' rows and its false detections.
    #[serde(flatten)]
    score: SceneScore,
}

/// What one scene gave: the instances lifted (the model's, or the true masks), the lifted frame
/// and its timings.
struct SceneRun {
    instances: Instances,
    lifted: LiftedFrame,
    timings: Timings,
}

pub fn demo(a: DemoArgs) -> Result<u8> {
    let paper = a.paper || !a.tabletop;
    outputs::check_output_dir(&a.out, a.force)?;
    let weights = demo_weights(&a, paper)?;
    // The true masks are not the model's: its size calibration does not apply to them.
    let lift_config =
        if a.true_masks { a.depth_flags.lift_config()? } else { a.depth_flags.lift_config_for(&weights)? };
    if let Some(path) = &a.calibrate_sizes
        && path.exists()
        && !a.force
    {
        return Err(Error::invalid_option(format!(
            "{} already exists; pass --force to replace it, or name another --calibrate-sizes file",
            path.display()
        )));
    }
    // Earlier runs to pool, read before the scenes run so that a bad file fails fast.
    let earlier: Vec<_> =
        a.calibrate_with.iter().map(|p| seg3d::demo::calibration_samples_of_report(p)).collect::<Result<_>>()?;
    let count = a.scenes.unwrap_or(if paper { 10 } else { 1 });
    if count == 0 {
        return Err(Error::invalid_option("--scenes 0: run at least one scene"));
    }
    prepare_out(&a.out, a.force)?;
    let scene_dirs = demo_scenes(&a, paper, count)?;
    let flags = ModelFlags::for_weights(weights.clone(), demo_detector(&a));
    let pipeline = if a.true_masks { None } else { Some(Pipeline::new(flags.load()?, lift_config.clone())?) };
    let mut scenes = Vec::new();
    let mut first_detections = None;
    let mut first_timings = Timings::default();
    let mut written = 0;
    for (k, scene_dir) in scene_dirs.iter().enumerate() {
        let t0 = Instant::now();
        let gt = seg3d::demo::read_ground_truth(&scene_dir.join("ground_truth.json"))?;
        let camera = inputs::read_camera(&scene_dir.join("camera.json"))?;
        let frame = inputs::read_frame(&scene_dir.join("color.png"), &scene_dir.join("depth.png"), &camera, None)?;
        let labels = seg3d::demo::read_labels(&scene_dir.join("labels.png"), camera.width, camera.height)?;
        let read_ms = ms(t0);
        // The first scene's outputs are written as `seg3d run` writes them.
        let write = k == 0;
        let out = write.then_some(a.out.as_path());
        let run = match &pipeline {
            None => lift_true_masks(scene_dir, &gt, &frame, &lift_config, read_ms, out, &mut written)?,
            Some(pipeline) => detect_and_lift(pipeline, &flags, &frame, read_ms, out, &mut written)?,
        };
        if write {
            let figure = seg3d::size_figure::size_figure(&frame.color, &frame.camera, &run.lifted)?;
            outputs::save_png(&a.out.join("sizes.png"), &figure, outputs::Picture::Drawing)?;
            written += 1;
            first_timings = run.timings;
            first_detections = pipeline.is_some().then(|| DetectionRecord::all(&run.instances));
        }
        let scored = seg3d::demo::score(&gt, &labels, &run.instances, &run.lifted);
        if scene_dirs.len() == 1 {
            let detections = pipeline.is_some().then_some(run.instances.len());
            print_scene_table(&a, &weights, scene_dir, &gt, detections, &scored);
        } else {
            print_scene_line(scene_dir, &gt, &scored);
        }
        scenes.push(SceneRows {
            scene: scene_dir.display().to_string(),
            seed: gt.seed,
            index: gt.index,
            distance_m: gt.camera_pose.distance_m,
            score: scored,
        });
    }
    let all: Vec<ObjectRow> = scenes.iter().flat_map(|s| s.score.objects.iter().cloned()).collect();
    print_summary(&a, paper, &weights, &scenes, &all);
    print_timings(&first_timings);
    let report = demo_report(&a, &weights, &lift_config, first_detections, &scenes, &all);
    outputs::write_json(&a.out.join("demo.json"), &report)?;
    if let Some(path) = &a.calibrate_sizes {
        let on = format!(
            "{}: {} scenes of seed {} from index {}, sizes {}, noise {}",
            weights.file_name().map_or_else(|| weights.display().to_string(), |n| n.to_string_lossy().into()),
            scenes.len(),
            a.seed,
            a.index,
            match (a.sizes, paper) {
                (Some(SizesArg::Paper), _) | (None, true) => "paper",
                (Some(SizesArg::Random), _) | (None, false) => "random",
            },
            if a.no_noise { "off" } else { "on" }
        );
        let mut samples = seg3d::demo::calibration_samples(&all);
        let mut on = vec![on];
        for (s, what) in earlier {
            samples.extend(s);
            on.push(what);
        }
        let calibration = SizeCalibration::from_samples(CALIBRATION_LEVEL, on.join("; "), &samples)?;
        seg3d::size_calibrations::write(path, &calibration, a.force)?;
        eprintln!("wrote the size calibration of {} measurements to {}", samples.len(), path.display());
    }
    eprintln!("wrote {} files and demo.json to {}", written, a.out.display());
    Ok(EXIT_OK)
}

/// The weights the demo runs: `--weights`, or the shipped model of its setting.
fn demo_weights(a: &DemoArgs, paper: bool) -> Result<PathBuf> {
    let default_model = if paper { models::PAPER_MODEL } else { models::DEMO_MODEL };
    Ok(match (&a.weights, a.true_masks) {
        (Some(w), _) => {
            inputs::exists(w, "weights file")?;
            w.clone()
        }
        (None, false) => models::find(default_model)?,
        (None, true) => PathBuf::from(default_model),
    })
}

/// The scene folders: `--scene`, or `count` scenes generated into `out/scenes`.
fn demo_scenes(a: &DemoArgs, paper: bool, count: u64) -> Result<Vec<PathBuf>> {
    if let Some(dir) = &a.scene {
        return Ok(vec![dir.clone()]);
    }
    let tabletop = a.tabletop;
    let opts = seg3d::synth::SynthOptions {
        out: a.out.join("scenes"),
        seed: a.seed,
        count,
        first: a.index,
        preset: if paper { Preset::Paper } else { Preset::Tabletop },
        size: a.size.or(tabletop.then_some((320, 240))),
        objects: a.objects.or(tabletop.then_some((1, 8))),
        distance: a.distance.as_ref().map(|d| (d[0], d[1])).or(tabletop.then_some((1.0, 3.0))),
        sizes: a.sizes.map(SizeMode::from).unwrap_or(if paper { SizeMode::Paper } else { SizeMode::Random }),
        noise: !a.no_noise,
        force: a.force,
        ..Default::default()
    };
    seg3d::synth::run(&opts)
}

/// The detector options of the demo's flags.
fn demo_detector(a: &DemoArgs) -> DetectorFlags {
    DetectorFlags {
        backend: a.backend,
        device: a.device.clone(),
        score_thresh: Some(a.score_thresh),
        subdivision_steps: a.subdivision_steps,
        min_size: None,
        max_size: None,
    }
}

const DEMO_CLOUDS: CloudOptions = CloudOptions { format: CloudFormat::Ply, ascii: false };

/// Lifts the scene's true masks (its label image); with `out`, writes what `seg3d run` writes
/// there and adds the files to `written`.
fn lift_true_masks(
    scene_dir: &Path,
    gt: &GroundTruth,
    frame: &Frame,
    lift_config: &LiftConfig,
    read_ms: f64,
    out: Option<&Path>,
    written: &mut usize,
) -> Result<SceneRun> {
    let instances = inputs::masks_from_label_png(&scene_dir.join("labels.png"), &frame.camera, &gt.class_names)?;
    let t1 = Instant::now();
    let lifted = lift_frame(&frame.camera, &frame.depth, Some(frame.color.view()), instances.as_slice(), lift_config)?;
    let mut timings = Timings { read_ms, lift_ms: ms(t1), ..Timings::default() };
    if let Some(dir) = out {
        *written = write_frame(dir, frame, &instances, &lifted, None, DEMO_CLOUDS, &mut timings)?;
    }
    Ok(SceneRun { instances, lifted, timings })
}

/// Detects and lifts the scene with the model; with `out`, writes what `seg3d run` writes there
/// and adds the files to `written`.
fn detect_and_lift(
    pipeline: &Pipeline,
    flags: &ModelFlags,
    frame: &Frame,
    read_ms: f64,
    out: Option<&Path>,
    written: &mut usize,
) -> Result<SceneRun> {
    let res = match out {
        Some(dir) => {
            let (res, n) = process_frame(pipeline, flags, frame.clone(), read_ms, (dir, None), DEMO_CLOUDS)?;
            *written = n;
            res
        }
        None => {
            let mut res = pipeline.process(frame)?;
            res.timings.read_ms = read_ms;
            res
        }
    };
    Ok(SceneRun { instances: res.instances, lifted: res.lifted, timings: res.timings })
}

/// The table of one scene run alone: what found the masks (`detections`: how many the model
/// found, `None` for the true masks), then each object's true and measured sizes.
fn print_scene_table(
    a: &DemoArgs,
    weights: &Path,
    scene_dir: &Path,
    gt: &GroundTruth,
    detections: Option<usize>,
    scored: &SceneScore,
) {
    let what = match detections {
        Some(n) => format!(
            "{} on {}: {} detection{} with score >= {}",
            weights.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            a.backend,
            n,
            if n == 1 { "" } else { "s" },
            a.score_thresh
        ),
        None => "the ground-truth masks".into(),
    };
    println!(
        "scene {} (seed {}, index {}): {} objects, camera {:.2} m from the table; {what}",
        scene_dir.display(),
        gt.seed,
        gt.index,
        gt.objects.len(),
        gt.camera_pose.distance_m
    );
    print!("{}", seg3d::demo::table(scored));
}

/// One scene's line among several: matched objects, false detections and the median error.
fn print_scene_line(scene_dir: &Path, gt: &GroundTruth, scored: &SceneScore) {
    let c = DetectionCounts::of([scored]);
    let s = ErrorSummary::of(&scored.objects, |_| true);
    println!(
        "scene {} ({:.2} m): matched {} of {} objects, {} false detection{}{}",
        scene_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        gt.camera_pose.distance_m,
        c.matched,
        c.objects,
        c.false_detections,
        if c.false_detections == 1 { "" } else { "s" },
        s.map(|s| format!(", median |W,H error| {:.1} mm ({:.2} px)", s.median_mm, s.median_px)).unwrap_or_default()
    );
    for f in &scored.false_detections {
        print!("  {}", seg3d::demo::false_detection_line(f));
    }
}

/// What found the masks, as the summary names it.
fn masks_what(a: &DemoArgs, weights: &Path) -> String {
    if a.true_masks {
        "true masks".to_string()
    } else {
        weights.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
    }
}

/// The summary over several scenes, and the paper's Table 2 beside seg3d's in its setting.
fn print_summary(a: &DemoArgs, paper: bool, weights: &Path, scenes: &[SceneRows], all: &[ObjectRow]) {
    let masks_what = masks_what(a, weights);
    let counts = DetectionCounts::of(scenes.iter().map(|s| &s.score));
    if scenes.len() > 1 {
        println!(
            "all {} scenes ({masks_what}, noise {}): {}",
            scenes.len(),
            if a.no_noise { "off" } else { "on" },
            counts.line()
        );
        print!("{}", ErrorSummary::line("unoccluded", ErrorSummary::of(all, ObjectRow::unoccluded)));
        print!("{}", ErrorSummary::line("occluded or truncated", ErrorSummary::of(all, |r| !r.unoccluded())));
    }
    let interval = match interval_level(all) {
        Some(level) => format!("calibrated {:.0} % interval", level * 100.0),
        None => "bound".to_string(),
    };
    let coverage: Vec<String> = ClassCoverage::by_class(all)
        .iter()
        .filter_map(|(class, c)| Some(format!("{class} {}/{} ({:.0} %)", c.within, c.errors, c.share()? * 100.0)))
        .collect();
    if !coverage.is_empty() {
        println!("unoccluded W and H errors within the stated ± ({interval}): {}", coverage.join(", "));
    }
    if paper {
        println!("the paper's Table 2 beside seg3d's (unoccluded objects of {} scenes, {masks_what}):", scenes.len());
        print!("{}", seg3d::demo::paper_table(all));
    }
}

/// `demo.json`.
#[derive(serde::Serialize)]
struct DemoReport<'a> {
    masks: &'static str,
    weights: Option<String>,
    score_thresh: Option<f32>,
    noise: bool,
    /// The first scene's detections.
    detections: Option<Vec<DetectionRecord>>,
    filter: OutlierFilter,
    match_iou: f64,
    unoccluded_share: f64,
    unoccluded: Option<ErrorSummary>,
    occluded: Option<ErrorSummary>,
    /// The level of the calibrated interval the ± is; `None`: the ± is the bound.
    interval_level: Option<f64>,
    /// Per true class: unoccluded W and H errors within the ±.
    coverage: BTreeMap<String, ClassCoverage>,
    /// Objects matched and detections matched to none, every scene together.
    counts: DetectionCounts,
    recall: Option<f64>,
    precision: Option<f64>,
    /// Every scene's false detections, in order.
    false_detections: Vec<FalseDetection>,
    scenes: &'a [SceneRows],
    /// Every scene's rows, in order (the first scene's alone when there is one).
    objects: &'a [ObjectRow],
}

fn demo_report<'a>(
    a: &DemoArgs,
    weights: &Path,
    lift_config: &LiftConfig,
    detections: Option<Vec<DetectionRecord>>,
    scenes: &'a [SceneRows],
    all: &'a [ObjectRow],
) -> DemoReport<'a> {
    let counts = DetectionCounts::of(scenes.iter().map(|s| &s.score));
    DemoReport {
        masks: if a.true_masks { "ground truth" } else { "model" },
        weights: (!a.true_masks).then(|| weights.display().to_string()),
        score_thresh: (!a.true_masks).then_some(a.score_thresh),
        noise: !a.no_noise,
        detections,
        filter: lift_config.filter,
        match_iou: seg3d::demo::MATCH_IOU,
        unoccluded_share: seg3d::demo::UNOCCLUDED_SHARE,
        unoccluded: ErrorSummary::of(all, ObjectRow::unoccluded),
        occluded: ErrorSummary::of(all, |r| !r.unoccluded()),
        interval_level: interval_level(all),
        coverage: ClassCoverage::by_class(all),
        counts,
        recall: counts.recall(),
        precision: counts.precision(),
        false_detections: scenes.iter().flat_map(|s| s.score.false_detections.iter().cloned()).collect(),
        scenes,
        objects: all,
    }
}

/// The share a size calibration's intervals are calibrated to.
const CALIBRATION_LEVEL: f64 = 0.9;

/// The calibrated level of the rows' ± (the lifting's size calibration, the same for every
/// row); `None` where the ± is the bound.
fn interval_level(rows: &[ObjectRow]) -> Option<f64> {
    rows.iter().find_map(|r| r.interval_level)
}
