//! `seg3d run` by units: every frame of --sequences (or of a set of frames) is a unit, written
//! whole into --out/<sequence>/<frame>/ with a done marker, its line in the shard's manifest
//! (the next unit's frame read and detected while one is lifted and written, as `run` does).
//! A shard (--shard-index/--shard-count, a Slurm array task, a Kubernetes Indexed Job) does its
//! block of the sorted units; --resume skips the done ones. `seg3d merge` then says what is
//! missing.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Instant;

use seg3d::categories::Categories;
use seg3d::error::OptionField;
use seg3d::inputs::{self, FramePaths};
use seg3d::manifest::{self, ManifestWriter, Plan, UnitStatus, Versions};
use seg3d::outputs::{self, FrameOptions};
use seg3d::sharding::{self, Shard};
use seg3d::unit_outputs::{Digests, UnitDir};
use seg3d::{Error, Pipeline, Result, message};
use seg3d_lift::LiftConfig;
use seg3d_model::sha256_hex;

use super::errors::describe;
use super::output::{Detection, lift_and_write};
use super::pipelined;
use super::progress::Progress;
use super::run::{ReadFrame, RunArgs, RunInputs, frame_list};
use super::shards::{ShardReport, named_sequences};

/// `seg3d run`: by units when the arguments ask for it ([`wanted`]), else the plain run.
pub fn run(a: RunArgs) -> Result<u8> {
    match wanted(&a)? {
        Some(shard) => run_units(&a, shard),
        None => super::run::run(a),
    }
}

/// The shard to run when `a` asks for a run by units: --sequences, a shard from the flags or
/// the environment, or --resume. `None`: the plain run.
fn wanted(a: &RunArgs) -> Result<Option<Shard>> {
    let set = a.sequences.is_some() || a.sequence.is_some() || a.associations.is_some() || a.color.len() > 1;
    if !set {
        // One frame: a scheduler's variables are not ours to act on, but flags are refused.
        if a.shards.asked() {
            return Err(Error::invalid_option(message![
                OptionField::ShardIndex,
                ", ",
                OptionField::ShardCount,
                " and ",
                OptionField::Resume,
                " split a set of frames; give ",
                OptionField::Sequences,
                ", ",
                OptionField::Sequence,
                " or several --color"
            ]));
        }
        return Ok(None);
    }
    let shard = a.shards.shard(|name| std::env::var(name).ok())?;
    Ok(match shard {
        Some(s) => Some(s),
        None if a.sequences.is_some() || a.shards.resume => Some(Shard::WHOLE),
        None => None,
    })
}

/// One unit: a frame of one of the run's inputs.
struct Unit {
    name: String,
    input: usize,
    frame: usize,
}

/// The frames of one sequence (or of the whole set) and the camera file they are seen with.
struct Input {
    run: RunInputs,
    camera: PathBuf,
}

/// The run's inputs (one per sequence, or one for the whole set) and its units in order.
fn units(a: &RunArgs) -> Result<(Vec<Input>, Vec<Unit>)> {
    let mut inputs = Vec::new();
    match &a.sequences {
        Some(source) => {
            for (name, dir) in named_sequences(sharding::sequence_list(source)?)? {
                let camera_file = a.camera.clone().unwrap_or_else(|| dir.join("camera.json"));
                let camera = inputs::read_camera(&camera_file)?;
                let frames = inputs::sequence_dir(&dir)?;
                let frames = frames
                    .into_iter()
                    .map(|f| FramePaths { name: format!("{name}/{}", outputs::file_safe_keep_case(&f.name)), ..f })
                    .collect();
                inputs.push(Input { run: RunInputs::with(a, camera, frames)?, camera: camera_file });
            }
        }
        None => {
            let camera_file = a.camera.clone().expect("clap requires --camera without --sequences");
            let camera = inputs::read_camera(&camera_file)?;
            let frames = frame_list(a)?
                .into_iter()
                .map(|f| FramePaths { name: outputs::file_safe_keep_case(&f.name), ..f })
                .collect();
            inputs.push(Input { run: RunInputs::with(a, camera, frames)?, camera: camera_file });
        }
    }
    let units = inputs
        .iter()
        .enumerate()
        .flat_map(|(input, i)| {
            i.run.frames.iter().enumerate().map(move |(frame, f)| Unit { name: f.name.clone(), input, frame })
        })
        .collect();
    Ok((inputs, units))
}

/// SHA-256 of a file's bytes, read in blocks.
pub(super) fn file_digest(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::input(format!("cannot read {}: {e}", path.display())))?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).map_err(|e| Error::input(format!("cannot read {}: {e}", path.display())))?;
    Ok(sha256_hex(&bytes))
}

/// What in `a` changes the outputs, as one string: everything but the inputs, --out, --force
/// and the shard flags, with the size calibration of `lift` (found beside the weights or
/// named), so that a calibration replaced between a run and its resumption does not mix into it.
fn options_text(a: &RunArgs, lift: &LiftConfig) -> String {
    let m = &a.model;
    format!(
        "detector {:?}; classes {:?}; max_detections {:?}; depth {:?}; format {:?}; ascii {}; mask_pngs {}; poses {:?}; \
         size_calibration {:?}",
        m.detector,
        m.classes,
        m.max_detections,
        a.depth_flags,
        a.out.format,
        a.out.ascii,
        a.masks.mask_pngs,
        a.poses,
        lift.size.calibration
    )
}

fn run_units(a: &RunArgs, shard: Shard) -> Result<u8> {
    if a.masks.results.is_some() {
        return Err(Error::invalid_option(message![
            "--results writes one file for a whole run, which a sharded or resumable run does not have; each \
             frame's detections are in its report.json and detections3d.json (drop --results, or run without ",
            OptionField::Sequences,
            ", ",
            OptionField::ShardIndex,
            " and ",
            OptionField::Resume,
            ")"
        ]));
    }
    let lift_config = a.depth_flags.lift_config_for(&a.model.weights)?;
    let (inputs, units) = units(a)?;
    let model_digest = file_digest(&a.model.weights)?;
    let options_digest = sha256_hex(options_text(a, &lift_config).as_bytes());
    let out = &a.out.out;
    if out.exists() && !out.is_dir() {
        return Err(Error::invalid_option(message![OptionField::Out, format!(" {} is not a folder", out.display())]));
    }
    let plan = Plan {
        command: "run".into(),
        model: model_digest.clone(),
        options: options_digest.clone(),
        units: units.iter().map(|u| u.name.clone()).collect(),
    };
    manifest::settle_plan(out, &plan, a.out.force)?;
    let mine = &units[shard.range(units.len())];
    // Every unit of the shard judged before the (slow) model load: a unit made otherwise
    // fails the run at once.
    let mut work = Vec::with_capacity(mine.len());
    for u in mine {
        let fp = &inputs[u.input].run.frames[u.frame];
        let input = file_digest(&fp.color)? + &file_digest(&fp.depth)? + &file_digest(&inputs[u.input].camera)?;
        let digests = Digests {
            input: sha256_hex(input.as_bytes()),
            model: model_digest.clone(),
            options: options_digest.clone(),
        };
        let dir = UnitDir::new(out, &u.name);
        let needed = dir.needs_work(&digests, a.shards.resume, a.out.force)?;
        work.push((dir, digests, needed));
    }
    let mut writer = ManifestWriter::open(out, shard)?;
    let versions = Versions { seg3d: seg3d::VERSION.into(), model: model_digest.clone() };
    let report = ShardReport { shard, versions };
    // A frame's unit holds one frame, unless it failed.
    let record = |u: &Unit, status, objects, seconds: f64, error: Option<&Error>| {
        report.record(&u.name, status, usize::from(status != UnitStatus::Failed), objects, seconds, error)
    };
    let todo = work.iter().filter(|w| w.2).count();
    report.started("units", units.len(), todo, writer.path());
    let pipeline = if todo > 0 {
        let model = a.model.load()?;
        Some(Pipeline::new(model, lift_config)?.with_classes(a.model.classes.clone()))
    } else {
        None
    };
    let categories = pipeline.as_ref().map(|p| Categories::of_model(p.model().config()));
    let mut failed: Vec<(String, Error)> = Vec::new();
    let start = Instant::now();
    let mut progress = Progress::new(mine.len());
    // Reading and detecting a unit's frame (a second thread's work for the unit after the one
    // the back is at), with the seconds it took; nothing for a unit already done.
    let front = |i: usize| -> Option<(Result<(ReadFrame, Detection)>, f64)> {
        let (u, (_, _, needed)) = (&mine[i], &work[i]);
        if !needed {
            return None;
        }
        let pipeline = pipeline.as_ref().expect("loaded when a unit needs work");
        let t0 = Instant::now();
        let read = inputs[u.input].run.read(u.frame).map(|read| {
            let detection = Detection::of(pipeline, &read.frame);
            (read, detection)
        });
        Some((read, t0.elapsed().as_secs_f64()))
    };
    // Lifting and writing it whole into its unit folder, and its line in the manifest.
    let back = |i: usize, front: Option<(Result<(ReadFrame, Detection)>, f64)>| -> Result<()> {
        let (u, (dir, digests, _)) = (&mine[i], &work[i]);
        let Some((read, front_s)) = front else {
            writer.record(&record(u, UnitStatus::Skipped, 0, 0.0, None))?;
            progress.update(i + 1, start);
            return Ok(());
        };
        let pipeline = pipeline.as_ref().expect("loaded when a unit needs work");
        let t0 = Instant::now();
        let step = || -> Result<usize> {
            let (read, detection) = read?;
            let temp = dir.begin()?;
            let options = FrameOptions {
                cloud: a.out.cloud_options(),
                mask_pngs: a.masks.mask_pngs,
                frames: read.targets,
                stamp: read.position.timestamp,
                categories: categories.clone(),
            };
            let frame = (read.frame, read.read_ms);
            let (res, _) = lift_and_write(pipeline, &a.model, frame, detection, (temp, None), options)?;
            dir.commit(digests)?;
            Ok(res.lifted.instances.len())
        };
        let outcome = step();
        let seconds = front_s + t0.elapsed().as_secs_f64();
        match outcome {
            Ok(objects) => {
                writer.record(&record(u, UnitStatus::Done, objects, seconds, None))?;
                progress.message(&format!("frame {}: {objects} instances", u.name));
            }
            Err(e) => {
                dir.abandon()?;
                writer.record(&record(u, UnitStatus::Failed, 0, seconds, Some(&e)))?;
                progress.message(&format!("frame {} FAILED, skipped: {}", u.name, describe(&e)));
                failed.push((u.name.clone(), e));
            }
        }
        progress.update(i + 1, start);
        Ok(())
    };
    pipelined::run(mine.len(), a.overlap(), front, back)?;
    progress.finish();
    super::shards::finish(shard, ("frames", "done"), mine.len(), todo, failed, out)
}
