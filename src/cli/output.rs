//! The one output step of the subcommands that write a frame (`run`, `lift`, `demo`): the
//! clouds, report and images of [`seg3d::outputs::write_frame`], the table of instances and
//! the timings line.

use std::path::Path;

use seg3d::categories::Categories;
use seg3d::outputs::{self, FrameOptions, FrameOutputs};
use seg3d::pipeline::{FrameResult, Timings};
use seg3d::{Frame, Pipeline, Result};
use seg3d_lift::LiftedFrame;
use seg3d_model::Detection;

use super::flags::ModelFlags;

/// Writes `frame`'s outputs into `dir` (made by `outputs::prepare_dir`): `lifted` from
/// `masks`, with the `detections` and the model (`model`) they came from when one ran. The
/// write time is added to `timings`; returns the number of files written. `opts` is what to
/// write (a bare [`seg3d::outputs::CloudOptions`] writes every default output).
#[allow(clippy::too_many_arguments)]
pub fn write_frame(
    dir: &Path,
    frame: &Frame,
    lifted: &LiftedFrame,
    detections: Option<&[Detection]>,
    masks: Vec<Vec<bool>>,
    model: Option<&ModelFlags>,
    opts: impl Into<FrameOptions>,
    timings: &mut Timings,
) -> Result<usize> {
    let out = FrameOutputs {
        name: &frame.name,
        color: &frame.color,
        depth: &frame.depth,
        detections,
        masks,
        lifted,
        backend: model.map(|m| m.detector.backend.to_string()),
        weights: model.map(|m| m.weights.display().to_string()),
    };
    Ok(outputs::write_frame(dir, &out, &opts.into(), timings)?.len())
}

/// Detects and lifts `frame` with `pipeline` (loaded from `model`) and writes its outputs
/// into `dir`; `read_ms` is the time its files took to read. Returns the result and the
/// number of files written.
pub fn process_frame(
    pipeline: &Pipeline,
    model: &ModelFlags,
    frame: Frame,
    read_ms: f64,
    dir: &Path,
    opts: impl Into<FrameOptions>,
) -> Result<(FrameResult, usize)> {
    let mut opts = opts.into();
    opts.categories.get_or_insert_with(|| Categories::of_model(pipeline.model().config()));
    let mut res = pipeline.process(&frame)?;
    res.timings.read_ms = read_ms;
    let masks: Vec<Vec<bool>> = res.detections.iter().map(|d| d.mask.binary()).collect();
    let written =
        write_frame(dir, &frame, &res.lifted, Some(&res.detections), masks, Some(model), opts, &mut res.timings)?;
    Ok((res, written))
}

/// The table of lifted instances (scores when a model ran): each one's measured size
/// (`ObjectSize::measured`, as the viewer, `report.json` and `detections3d.json` give it), or
/// the PCA box of its visible surface, named so, where no size was measured.
pub fn print_table(lifted: &LiftedFrame, detections: Option<&[Detection]>) {
    println!(
        "{:>3}  {:<16} {:>6} {:>8}  size W x H x D (mm) on the support plane ± stated",
        "#", "class", "score", "points"
    );
    for inst in &lifted.instances {
        let score = if detections.is_some() { format!("{:.3}", inst.score) } else { "-".into() };
        let size = match (inst.size.as_ref().and_then(|s| s.measured()), &inst.measurements, inst.empty) {
            (Some(m), _, _) => {
                let ([w, h, d], [uw, uh, ud]) = (m.whd_mm, m.uncertainty_mm);
                let lower = if m.lower_bound { ", lower bound" } else { "" };
                format!("{w:.0} x {h:.0} x {d:.0} ± {uw:.0} {uh:.0} {ud:.0}{lower}")
            }
            (None, Some(m), _) => {
                let e = m.obb.extents;
                format!("visible PCA box {:.0} x {:.0} x {:.0}", e[0] * 1e3, e[1] * 1e3, e[2] * 1e3)
            }
            (None, None, Some(r)) => format!("empty: {r:?}"),
            (None, None, None) => "empty".into(),
        };
        println!("{:>3}  {:<16} {:>6} {:>8}  {size}", inst.index, inst.class_name, score, inst.cloud.len());
    }
    println!("background: {} points", lifted.background.len());
}

/// The timings line.
pub fn print_timings(t: &Timings) {
    println!(
        "timings: read {:.0} ms, detect {:.0} ms, lift {:.1} ms, write {:.0} ms",
        t.read_ms, t.detect_ms, t.lift_ms, t.write_ms
    );
}
