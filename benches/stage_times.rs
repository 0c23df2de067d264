//! Stage-by-stage timing of the detector on one image, for the peer comparison script
//! (benches/compare_peers.py) and for quick looks by hand.
//!
//! ```sh
//! export CARGO_TARGET_DIR=$HOME/.cache/seg3d-target
//! cargo bench --workspace --bench stage_times -- --weights W.safetensors --max-detections 100 \
//!     --runs 5 --json out.json
//! ```
//!
//! Without `--weights` it runs full-size seeded random weights of `--preset` (written once to
//! `~/.cache/seg3d-bench`); without `--image`, the TUM desk frame (or the repository's sample).
//! It prints the median of each stage and writes every run's times, the detections and the
//! peak resident memory as JSON.

mod support;

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use seg3d::Backend;
use seg3d::pipeline::{ModelOptions, load_model};
use seg3d_model::{Detection, MaskRcnn, ModelConfig};
use serde_json::json;
use support::{Frame, STAGES, median, read_frame, stage_pass};

#[derive(Parser, Debug)]
#[command(about = "Stage-by-stage timing of seg3d's detector")]
struct Args {
    /// seg3d weights file; seeded random full-size weights of --preset when absent.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Preset for random weights: torchvision, d2-mask-rcnn or pointrend.
    #[arg(long, default_value = "torchvision")]
    preset: String,
    /// RGB image (PNG/JPEG); the TUM desk frame when absent.
    #[arg(long)]
    image: Option<PathBuf>,
    /// At most this many detections.
    #[arg(long)]
    max_detections: Option<usize>,
    /// Score threshold.
    #[arg(long)]
    score_thresh: Option<f32>,
    /// flex, ndarray or wgpu.
    #[arg(long, default_value = "flex")]
    backend: Backend,
    /// GPU index for wgpu.
    #[arg(long)]
    device: Option<String>,
    /// Untimed passes first.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Timed passes.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Where to write the JSON record.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn preset(name: &str) -> ModelConfig {
    match name {
        "torchvision" => ModelConfig::torchvision_maskrcnn_resnet50_fpn_coco(),
        "d2-mask-rcnn" => ModelConfig::detectron2_mask_rcnn_r50_fpn_3x_coco(),
        "pointrend" => ModelConfig::detectron2_pointrend_rcnn_r50_fpn_3x_coco(),
        other => {
            eprintln!("unknown --preset {other}; use torchvision, d2-mask-rcnn or pointrend");
            std::process::exit(2);
        }
    }
}

/// Peak resident memory of this process (kB), from /proc (0 where there is none).
fn peak_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

fn main() {
    seg3d::allocator::tune_for_inference(); // as the seg3d binary does
    let args = Args::parse();
    if args.runs == 0 {
        eprintln!("--runs must be at least 1");
        std::process::exit(2);
    }
    let weights = args.weights.clone().unwrap_or_else(|| {
        let config = preset(&args.preset);
        support::random_weights(&format!("random-{}", args.preset), &config, 1)
    });
    let frame = match &args.image {
        Some(p) => read_frame(p),
        None => support::bench_frame(),
    };
    let device = seg3d::backend::device(args.backend, args.device.as_deref()).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(3);
    });
    let options =
        ModelOptions { max_detections: args.max_detections, score_thresh: args.score_thresh, ..Default::default() };
    let t0 = Instant::now();
    let model = load_model(&weights, &device, &options).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(4);
    });
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;

    let timings = time_passes(&model, &frame, &args);
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let rss = print_report(&args, &frame, &timings, threads, load_ms);
    if let Some(path) = &args.json {
        let report = Report { weights: &weights, frame: &frame, timings: &timings, threads, load_ms, rss };
        write_json(path, &args, &report);
    }
}

/// What the timed passes measured.
struct Timings {
    /// Milliseconds of each of [`STAGES`] in each run.
    per_stage: Vec<Vec<f64>>,
    /// Milliseconds of each run through `detect`.
    end_to_end: Vec<f64>,
    /// The last stage-by-stage pass's detections.
    detections: Vec<Detection>,
}

/// `args.warmup` untimed passes, then `args.runs` stage by stage and as many end to end.
fn time_passes(model: &MaskRcnn, frame: &Frame, args: &Args) -> Timings {
    for _ in 0..args.warmup {
        stage_pass(model, frame);
    }
    let mut per_stage: Vec<Vec<f64>> = vec![Vec::with_capacity(args.runs); STAGES.len()];
    let mut detections = Vec::new();
    for _ in 0..args.runs {
        let pass = stage_pass(model, frame);
        for (i, (name, ms)) in pass.stages.iter().enumerate() {
            debug_assert_eq!(*name, STAGES[i]);
            per_stage[i].push(*ms);
        }
        detections = pass.detections;
    }
    // End to end through the public entry point, as `seg3d run` calls it.
    let mut end_to_end = Vec::with_capacity(args.runs);
    for _ in 0..args.runs {
        let t = Instant::now();
        let d = model.detect(frame.image()).expect("detect");
        end_to_end.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(d.len(), detections.len(), "detect() and the stage-by-stage pass disagree on the detections");
    }
    Timings { per_stage, end_to_end, detections }
}

/// Prints the medians; the peak RSS, which it also prints.
fn print_report(args: &Args, frame: &Frame, timings: &Timings, threads: usize, load_ms: f64) -> u64 {
    let Timings { per_stage, end_to_end, detections } = timings;
    println!(
        "seg3d {} on {} ({}x{}), {} detections, {} threads, load {:.0} ms",
        args.backend,
        frame.source,
        frame.width,
        frame.height,
        detections.len(),
        threads,
        load_ms
    );
    println!("{:<16} {:>12}", "stage", "median ms");
    for (i, name) in STAGES.iter().enumerate() {
        println!("{:<16} {:>12.1}", name, median(&per_stage[i]));
    }
    println!("{:<16} {:>12.1}", "end to end", median(end_to_end));
    let rss = peak_rss_kb();
    println!("peak RSS {:.0} MB", rss as f64 / 1024.0);
    rss
}

/// Everything `--json` records besides the arguments.
struct Report<'a> {
    weights: &'a Path,
    frame: &'a Frame,
    timings: &'a Timings,
    threads: usize,
    load_ms: f64,
    rss: u64,
}

/// Writes the `--json` record to `path`.
fn write_json(path: &Path, args: &Args, report: &Report<'_>) {
    let Report { weights, frame, timings, threads, load_ms, rss } = *report;
    let Timings { per_stage, end_to_end, detections } = timings;
    let stages: serde_json::Map<String, serde_json::Value> =
        STAGES.iter().zip(per_stage).map(|(n, v)| (n.to_string(), json!(v))).collect();
    let mut stages = stages;
    // The peers report backbone and FPN together as well.
    let sum: Vec<f64> = per_stage[1].iter().zip(&per_stage[2]).map(|(a, b)| a + b).collect();
    stages.insert("backbone_fpn".into(), json!(sum));
    let dets: Vec<_> = detections
        .iter()
        .map(|d| json!({"box": d.bbox, "score": d.score, "label": d.label, "class": d.class_name}))
        .collect();
    let record = json!({
        "backend": args.backend.name(),
        "threads": threads,
        "weights": weights.display().to_string(),
        "image": frame.source,
        "load_ms": load_ms,
        "runs": args.runs,
        "stages_ms": stages,
        "end_to_end_ms": end_to_end,
        "detections": dets,
        "peak_rss_kb": rss,
    });
    let text = serde_json::to_string_pretty(&record).expect("json");
    std::fs::write(path, text).unwrap_or_else(|e| {
        eprintln!("cannot write {}: {e}", path.display());
        std::process::exit(1);
    });
}
