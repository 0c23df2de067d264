//! The one output step of the subcommands that write a frame (`run`, `lift`, `demo`): the
//! clouds, report and images of [`seg3d::outputs::write_frame`] into a folder made for them.

use std::path::Path;
use std::time::Instant;

use seg3d::categories::Categories;
use seg3d::outputs::{self, FrameOptions, FrameOutputs, ModelRecord};
use seg3d::pipeline::{FrameResult, Timings, ms};
use seg3d::{Frame, Pipeline, Result};
use seg3d_core::Instances;
use seg3d_lift::LiftedFrame;

use super::flags::ModelFlags;

/// The files the commands write beside a frame's ([`outputs::is_frame_output`]): `detect`'s
/// `detections.json`, `demo`'s `demo.json` and `sizes.png`.
const COMMAND_FILES: &[&str] = &["detections.json", "demo.json", "sizes.png"];

/// Makes the output folder `dir` ([`outputs::prepare_dir`]); with `force`, every file a seg3d
/// command writes is cleared from it first, and nothing else.
pub fn prepare_out(dir: &Path, force: bool) -> Result<()> {
    outputs::prepare_dir(dir, force, is_ours)
}

/// Whether a seg3d command writes files of this name.
fn is_ours(name: &str) -> bool {
    outputs::is_frame_output(name) || COMMAND_FILES.contains(&name)
}

/// Writes `frame`'s outputs into `dir` (made by [`prepare_out`]): `lifted` from
/// `instances`, found by the model `model` when one ran. The write time is added to `timings`;
/// returns the number of files written. `opts` is what to write (a bare
/// [`seg3d::outputs::CloudOptions`] writes every default output).
pub fn write_frame(
    dir: &Path,
    frame: &Frame,
    instances: &Instances,
    lifted: &LiftedFrame,
    model: Option<&ModelFlags>,
    opts: impl Into<FrameOptions>,
    timings: &mut Timings,
) -> Result<usize> {
    let out = FrameOutputs {
        name: &frame.name,
        color: &frame.color,
        depth: &frame.depth,
        instances,
        lifted,
        model: model
            .map(|m| ModelRecord { backend: m.detector.backend.to_string(), weights: m.weights.display().to_string() }),
    };
    Ok(outputs::write_frame(dir, &out, &opts.into(), timings)?.len())
}

/// Detects and lifts `frame` with `pipeline` (loaded from `model`) and writes its outputs
/// into `dir`, made first ([`prepare_out`]) when `fresh` says with which `force`; `read_ms` is
/// the time its files took to read. Returns the result and the number of files written.
pub fn process_frame(
    pipeline: &Pipeline,
    model: &ModelFlags,
    frame: Frame,
    read_ms: f64,
    out: (&Path, Option<bool>),
    opts: impl Into<FrameOptions>,
) -> Result<(FrameResult, usize)> {
    let detection = Detection::of(pipeline, &frame);
    lift_and_write(pipeline, model, (frame, read_ms), detection, out, opts)
}

/// What the detector made of one frame, and how long it took: the first half of
/// [`process_frame`], which a sequence runs for the next frame while this one is lifted and
/// written ([`super::pipelined`]). A failed detection is kept, to be the frame's error at
/// the point where [`process_frame`] would meet it.
pub struct Detection {
    instances: Result<Instances>,
    detect_ms: f64,
}

impl Detection {
    /// Runs `pipeline`'s detector on `frame`.
    pub fn of(pipeline: &Pipeline, frame: &Frame) -> Detection {
        let t0 = Instant::now();
        let instances = pipeline.detect(frame);
        Detection { instances, detect_ms: ms(t0) }
    }
}

/// The second half of [`process_frame`]: makes `dir` when `fresh` says so, then lifts `frame`
/// (read in `read_ms`) with its `detection` and writes its outputs there. The files and
/// errors are those of [`process_frame`].
pub fn lift_and_write(
    pipeline: &Pipeline,
    model: &ModelFlags,
    (frame, read_ms): (Frame, f64),
    detection: Detection,
    (dir, fresh): (&Path, Option<bool>),
    opts: impl Into<FrameOptions>,
) -> Result<(FrameResult, usize)> {
    let mut opts = opts.into();
    opts.categories.get_or_insert_with(|| Categories::of_model(pipeline.model().config()));
    if let Some(force) = fresh {
        outputs::prepare_dir(dir, force, is_ours)?;
    }
    let mut res = pipeline.lift(&frame, detection.instances?)?;
    res.timings.read_ms = read_ms;
    res.timings.detect_ms = detection.detect_ms;
    let written = write_frame(dir, &frame, &res.instances, &res.lifted, Some(model), opts, &mut res.timings)?;
    Ok((res, written))
}
