//! The `seg3d` command: RGB-D frames to 3D object instances. See README.md, "The seg3d
//! command", for every subcommand, option, output and exit code. Each subcommand lives in its
//! own module under `cli/`; this file parses the command line and dispatches.

mod cli;

use std::process::ExitCode;

use crate::cli::exit_codes::EXIT_OK;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "seg3d",
    version,
    about = "RGB-D frames to 3D object instances: Mask R-CNN / PointRend on Burn, lifted to coloured point clouds",
    after_help = "Exit codes: 0 success, 1 other failure (writing, device error while running), 2 bad usage \
                  or input, 3 output folder exists (use --force), 4 backend cannot start, 5 some frames \
                  of a sequence failed (the others were written), 6 a sharded run is incomplete (seg3d merge: \
                  resubmit with --resume)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Detect objects and lift them to 3D, for one frame, several or a sequence: clouds,
    /// scene.ply, report.json, detections3d.json, instances.png, overlay, depth and view
    /// images, viewer.html; optionally a COCO results file and the world or robot frame.
    Run(cli::run::RunArgs),
    /// Detect objects in colour images only (2D), one, several or a folder: detections.json
    /// (masks as COCO RLE), instances.png and overlay.png; optionally a COCO results file.
    Detect(cli::detect::DetectArgs),
    /// Lift user-given masks to 3D (no model): label PNG or one PNG per instance.
    Lift(cli::lift::LiftArgs),
    /// Fuse a posed sequence into one object map: stable ids, fused clouds and sizes that
    /// sharpen with every view (objects.json, objects/, scene.ply, detections3d.json,
    /// viewer.html, a report per frame naming each detection's object).
    Map(cli::map::MapArgs),
    /// Merge the manifests of a sharded `run` (one per shard, in OUT/manifest/) into
    /// OUT/manifest.jsonl and report what is done, failed (retryable or bad input) and
    /// missing. Exit 0 when every unit is done, 6 when some are missing or failed retryably
    /// (resubmit with --resume), 2 when some have bad input.
    Merge(cli::merge::MergeArgs),
    /// Serve models over HTTP with KServe's Open Inference Protocol (V2), the protocol Triton's
    /// and KServe's clients speak: health, metadata, inference (JSON or binary tensors), and
    /// Prometheus metrics at /metrics. Runs until SIGTERM or SIGINT, then finishes the requests
    /// it admitted.
    Serve(cli::serve::ServeArgs),
    /// Summarise a weights file: config, tensor count, parameters, dtypes; checks the tensor
    /// digests and that every value is finite.
    Inspect(cli::inspect::InspectArgs),
    /// Generate seeded synthetic tabletop scenes with ground truth (colour, depth, labels,
    /// camera, sizes and poses), one folder per scene.
    Synth(cli::synth::SynthArgs),
    /// COCO mask, box and boundary AP on a folder of synth scenes, of a predictions file or a
    /// model, and the mean mask and boundary IoU of the objects found.
    ///
    /// Boundary AP (Cheng et al. 2021, as their boundary-iou-api computes it): COCO AP in which
    /// the IoU of a detection and an object is min(mask IoU, boundary IoU). A mask's boundary is
    /// the mask minus its erosion by d px (3x3 square, d times, the image padded with 1 px of
    /// zeros so that the image border counts as outside): its pixels within d px of its outside
    /// or of the image border, d = max(1, round(0.02 x image diagonal)), 8 px at 320x240.
    /// Boundary IoU of two masks is the IoU of their boundaries.
    ///
    /// Matched: ground-truth objects and detections of the same class with score >= 0.5, paired
    /// one to one greedily by mask IoU (largest first, at least 0.5): the one rule `seg3d demo`
    /// matches by too. Printed, and written to --out as
    /// `matched`: `matched_objects` of `objects`, `mean_mask_iou_of_matched` and
    /// `mean_boundary_iou_of_matched` (means over the matched objects).
    Eval(cli::eval::EvalArgs),
    /// Generate a synthetic scene, run the shipped model on it, lift, write what `run` writes,
    /// and print true against measured object sizes (the paper's Table 2).
    Demo(cli::demo::DemoArgs),
}

fn main() -> ExitCode {
    seg3d::allocator::tune_for_inference();
    let outcome = match Cli::parse().command {
        Command::Run(a) => cli::run_units::run(a),
        Command::Detect(a) => cli::detect::detect(a),
        Command::Lift(a) => cli::lift::lift(a),
        Command::Map(a) => cli::map_units::map(a),
        Command::Merge(a) => cli::merge::merge(a),
        Command::Serve(a) => cli::serve::serve(a),
        Command::Inspect(a) => cli::inspect::inspect(a).map(|_| EXIT_OK),
        Command::Synth(a) => cli::synth::synth(a).map(|_| EXIT_OK),
        Command::Eval(a) => cli::eval::eval(a).map(|_| EXIT_OK),
        Command::Demo(a) => cli::demo::demo(a),
    };
    match outcome {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("seg3d: error: {}", cli::errors::describe(&e));
            ExitCode::from(cli::exit_codes::exit_code(&e))
        }
    }
}
