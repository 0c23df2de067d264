//! The one output step of the subcommands that write a frame (`run`, `lift`, `demo`): the
//! clouds, report and images of [`seg3d::outputs::write_frame`] into a folder made for them.

use std::path::Path;

use seg3d::categories::Categories;
use seg3d::outputs::{self, FrameOptions, FrameOutputs, ModelRecord};
use seg3d::pipeline::{FrameResult, Timings};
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
    (dir, fresh): (&Path, Option<bool>),
    opts: impl Into<FrameOptions>,
) -> Result<(FrameResult, usize)> {
    let mut opts = opts.into();
    opts.categories.get_or_insert_with(|| Categories::of_model(pipeline.model().config()));
    if let Some(force) = fresh {
        outputs::prepare_dir(dir, force, is_ours)?;
    }
    let mut res = pipeline.process(&frame)?;
    res.timings.read_ms = read_ms;
    let written = write_frame(dir, &frame, &res.instances, &res.lifted, Some(model), opts, &mut res.timings)?;
    Ok((res, written))
}
