//! `scene.ply`: every cloud of a frame in one PLY with per-point labels,
//! `x y z [red green blue] instance class`, the per-vertex layout of
//! ScanNet-style instance segmentation data.
//!
//! `instance` and `class` are `int` properties. 0 means "no object" in both,
//! as in ScanNet's evaluation (its instance ids start at 1 and 0 is
//! unannotated; its label 0 is unannotated too): the background gets
//! `instance 0, class 0`, instance `i` of the frame gets `instance i + 1`
//! (the value `instances.png` gives its pixels) and its category id as
//! `class` (which must then be at least 1, e.g. COCO's category ids or the
//! synthetic classes' `category_id`).

use std::io::Write;
use std::path::Path;

use seg3d_core::CoreError;
use seg3d_core::PointCloud;

use crate::error::{IoError, Result};
use crate::ply::{PlyFormat, frame_comment, write_header, write_vertices};
use seg3d_lift::LiftedFrame;

/// One cloud of a scene and the labels all its points get.
#[derive(Clone, Copy, Debug)]
pub struct ScenePart<'a> {
    /// The points (all parts in the same frame).
    pub cloud: &'a PointCloud,
    /// Instance label: 0 background, `i + 1` for instance `i`.
    pub instance: i32,
    /// Class label: 0 background, else the category id.
    pub class: i32,
}

/// `frame`'s clouds as scene parts, camera frame: the background (instance 0, class 0) then each
/// instance `i` (instance `i + 1`, class `class_id(class_name)`). Empty instances add no points.
pub fn scene_parts(frame: &LiftedFrame, class_id: impl Fn(&str) -> i32) -> Vec<ScenePart<'_>> {
    std::iter::once(ScenePart { cloud: &frame.background, instance: 0, class: 0 })
        .chain(frame.instances.iter().map(|i| ScenePart {
            cloud: &i.cloud,
            instance: i.index as i32 + 1,
            class: class_id(&i.class_name),
        }))
        .collect()
}

/// Writes the parts into one new PLY, saying in a `comment frame_id` header
/// line which frame the points are in; colours are written when every part
/// has them. With `overwrite = false` an existing file is an error and is
/// left untouched.
pub fn write_scene_ply(
    path: impl AsRef<Path>,
    parts: &[ScenePart<'_>],
    frame_id: &str,
    format: PlyFormat,
    overwrite: bool,
) -> Result<()> {
    let colored = scene_colored(parts)?;
    crate::output_file::write_output_with(path.as_ref(), overwrite, |w| {
        write_scene(w, parts, frame_id, format, colored)
    })
}

/// Whether the parts have colours: every non-empty one, or none (an error
/// if only some do).
fn scene_colored(parts: &[ScenePart<'_>]) -> Result<bool> {
    let filled: Vec<_> = parts.iter().filter(|p| !p.cloud.is_empty()).collect();
    let with = filled.iter().filter(|p| p.cloud.colors().is_some()).count();
    if with != 0 && with != filled.len() {
        return Err(IoError::Core(CoreError::InvalidBuffer(format!(
            "{with} of {} non-empty scene clouds have colours; give colours for all of them or none",
            filled.len()
        ))));
    }
    Ok(with != 0)
}

fn write_scene(
    w: &mut impl Write,
    parts: &[ScenePart<'_>],
    frame_id: &str,
    format: PlyFormat,
    colored: bool,
) -> std::io::Result<()> {
    let n = parts.iter().map(|p| p.cloud.len()).sum();
    write_header(w, format, &[frame_comment(frame_id)], n, colored, &["instance", "class"])?;
    for p in parts {
        write_vertices(w, format, p.cloud, &[p.instance, p.class])?;
    }
    Ok(())
}
