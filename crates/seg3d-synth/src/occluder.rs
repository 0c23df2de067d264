//! An occluded sequence's layout: one object (the target) stands just behind two upright
//! occluders (books standing on edge, or boxes) that leave a narrow slot between them, all
//! three facing the middle of a hand-held arc. From every pose of the arc the occluders hide
//! at least [`MIN_OCCLUSION`] of the target's unoccluded pixels, while the slot, seen from the
//! arc's two ends, sweeps across the target's whole width (and shows it from the table to
//! its top), so that the frames together show all of it.
//!
//! The arc sweeps [`OCCLUDED_SWEEP_DEG`] instead of the usual 150-220°: no pair of occluders
//! hides a third of an object from every side, and a slot that shows all of it from the ends
//! of a narrower arc still does. Each layout drawn is checked by rendering every frame's
//! labels ([`render::object_stats`]); one that falls short is drawn again, up to
//! [`TRIES`] times. Other objects near the three, or on the cameras' side of them, are taken
//! off the table, and the rest renumbered (the target and the occluders come last).

use seg3d_core::nalgebra::Vector3;

use crate::camera_path::{CameraPath, PathPose};
use crate::classes::{Dimensions, ObjectClass, cuboid};
use crate::error::{Result, SynthError};
use crate::exact::sin_cos_deg;
use crate::render;
use crate::rng::Rng;
use crate::scene::{Object, Scene, SceneConfig};
use crate::shapes::Primitive;
use crate::texture::random_object_material;

/// The least share of the target's unoccluded pixels the occluders hide in every frame that
/// shows it.
pub const MIN_OCCLUSION: f64 = 0.3;

/// The sweep of an occluded sequence's hand-held arc, degrees.
pub const OCCLUDED_SWEEP_DEG: [f64; 2] = [60.0, 80.0];

/// Layouts drawn before giving up.
pub const TRIES: u32 = 60;

/// The classes a target may be of (upright objects a slot can show whole).
pub const TARGET_CLASSES: [ObjectClass; 3] = [ObjectClass::Cup, ObjectClass::Bottle, ObjectClass::Box];

/// The classes an occluder may be of (a book standing on edge is preferred: it is thin).
pub const OCCLUDER_CLASSES: [ObjectClass; 2] = [ObjectClass::Book, ObjectClass::Box];

/// Which objects of an occluded sequence are the target and its occluders.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Occlusion {
    /// The target's id.
    pub target: u16,
    /// The two occluders' ids.
    pub occluders: [u16; 2],
}

/// Whether `classes` allow an occluded layout: a target class and an occluder class.
pub fn classes_allow(classes: &[ObjectClass]) -> bool {
    TARGET_CLASSES.iter().any(|c| classes.contains(c)) && OCCLUDER_CLASSES.iter().any(|c| classes.contains(c))
}

/// One drawn layout: the three objects, world frame, before ids.
struct Layout {
    target: Object,
    occluders: [Object; 2],
    /// Radius about the target's base centre that holds all three.
    reach: f64,
}

/// `sin / cos` of an angle, degrees.
fn tan_deg(deg: f64) -> f64 {
    let (s, c) = sin_cos_deg(deg);
    s / c
}

/// An occluder of `class` at least `min_height` high and `min_width` wide, as thin as the
/// class allows: `(dims, primitives)` with its width along local x and its thickness along
/// local y, or `None` when this draw misses.
fn draw_occluder(
    class: ObjectClass,
    min_height: f64,
    min_width: f64,
    rng: &mut Rng,
) -> Option<(Dimensions, Vec<Primitive>)> {
    let (d, _) = class.build(rng);
    // The three sides, thickness first.
    let mut sides = [d.width, d.depth, d.height];
    sides.sort_by(f64::total_cmp);
    let [t, a, b] = sides;
    if t > 0.08 {
        return None;
    }
    // Stand it on the edge that makes it tall enough and wide enough, the taller way first.
    [(a, b), (b, a)].into_iter().find(|&(w, h)| h >= min_height && w >= min_width).map(|(w, h)| cuboid(w, t, h))
}

/// Draws one layout round `centre` (a table-top point) facing azimuth `facing_deg`, for an arc
/// reaching `half_sweep_deg` to either side; `None` when the draw does not fit.
fn draw_layout(
    config: &SceneConfig,
    centre: Vector3<f64>,
    facing_deg: f64,
    half_sweep_deg: f64,
    max_elevation_deg: f64,
    rng: &mut Rng,
) -> Option<Layout> {
    let targets: Vec<ObjectClass> = TARGET_CLASSES.into_iter().filter(|c| config.classes.contains(c)).collect();
    let occluder_class = OCCLUDER_CLASSES.into_iter().find(|c| config.classes.contains(c))?;
    let class = *targets.get(rng.below(targets.len().max(1) as u32) as usize)?;
    let (dims, primitives) = class.build_sized(config.sizes, rng)?;
    let (w, d, h) = (dims.width, dims.depth, dims.height);
    if w > 0.14 || h > 0.2 {
        return None;
    }
    let tan_sweep = tan_deg(half_sweep_deg);
    let tan_elev = tan_deg(max_elevation_deg.min(70.0));
    let round = matches!(class, ObjectClass::Cup | ObjectClass::Bottle);
    // How far the target's outer edges lie behind its front.
    let edge_depth = if round { d / 2.0 } else { 0.0 };
    // The thickness is unknown until the occluder is drawn: draw it for the slot's sake first
    // with the least height and width it might need, then check the real needs.
    let min_height = h + 0.06;
    let thick_guess = 0.03;
    let slot0 = 0.25 * w + thick_guess * tan_sweep;
    let gap0 = (((w - slot0) / 2.0 + 0.01) / tan_sweep - edge_depth).max(0.01);
    let min_width = (w - slot0) / 2.0 + (gap0 + d) * tan_sweep + 0.015;
    let (odims, oprims) = draw_occluder(occluder_class, min_height, min_width, rng)?;
    let t = odims.depth;
    let slot = 0.25 * w + t * tan_sweep;
    // Far enough behind the occluders that the slot, seen from the arc's ends, reaches past
    // the target's edges.
    let gap = (((w - slot) / 2.0 + 0.01) / tan_sweep - edge_depth).max(0.01);
    // Wide enough that no view sees past an occluder's outer edge onto the target.
    if odims.width < (w - slot) / 2.0 + (gap + d) * tan_sweep + 0.015 {
        return None;
    }
    // Tall enough that the target's top is mostly below the line over the occluders' tops.
    if odims.height < h + 0.4 * (gap + d) * tan_elev {
        return None;
    }
    let (sa, ca) = sin_cos_deg(facing_deg);
    let towards = Vector3::new(sa, -ca, 0.0);
    let across = Vector3::new(ca, sa, 0.0);
    let forward = d / 2.0 + gap + t / 2.0;
    let sideways = slot / 2.0 + odims.width / 2.0;
    let target = Object::new(0, class, dims, primitives, centre, facing_deg, random_object_material(rng));
    let occluders = [-1.0, 1.0].map(|side| {
        let at = centre + towards * forward + across * (side * sideways);
        Object::new(0, occluder_class, odims, oprims.clone(), at, facing_deg, random_object_material(rng))
    });
    let far_x = slot / 2.0 + odims.width;
    let far_y = d / 2.0 + gap + t;
    let reach = (far_x * far_x + far_y * far_y).sqrt().max(ObjectClass::footprint_radius(&dims));
    Some(Layout { target, occluders, reach })
}

/// Whether a footprint of radius `r` at `p` lies on the table with 1 cm to spare.
fn on_table(scene: &Scene, p: Vector3<f64>, r: f64) -> bool {
    let (hx, hy) = (scene.table.size[0] / 2.0, scene.table.size[1] / 2.0);
    p.x.abs() + r + 0.01 <= hx && p.y.abs() + r + 0.01 <= hy
}

/// Rearranges `scene` for an occluded sequence along `path` (a hand-held arc) seen from
/// `poses`: the target at the path's centre behind two occluders, checked frame by frame.
pub fn place(
    scene: &mut Scene,
    config: &SceneConfig,
    path: &CameraPath,
    poses: &[PathPose],
    rng: &mut Rng,
) -> Result<Occlusion> {
    let half_sweep_deg = match path {
        CameraPath::Handheld { sweep_deg, .. } => sweep_deg / 2.0,
        CameraPath::Orbit { .. } => {
            return Err(SynthError::InvalidField {
                field: "occluder",
                value: "true".into(),
                requirement: "go with the handheld path (no occluder hides an object from every side of an orbit)",
            });
        }
    };
    let facing_deg = path.middle_azimuth_deg();
    let max_elevation_deg = poses.iter().map(|p| p.elevation_deg).fold(0.0, f64::max);
    let centre = Vector3::new(scene.target.x, scene.target.y, scene.table.height);
    let (sa, ca) = sin_cos_deg(facing_deg);
    let towards = Vector3::new(sa, -ca, 0.0);
    // Objects within this angle of the cameras' side of the target could stand in the way.
    let (_, cos_clear) = sin_cos_deg((half_sweep_deg + 30.0).min(180.0));
    let original = std::mem::take(&mut scene.objects);
    for _ in 0..TRIES {
        let Some(layout) = draw_layout(config, centre, facing_deg, half_sweep_deg, max_elevation_deg, rng) else {
            continue;
        };
        let fits = on_table(scene, layout.target.position, ObjectClass::footprint_radius(&layout.target.dims))
            && layout.occluders.iter().all(|o| on_table(scene, o.position, ObjectClass::footprint_radius(&o.dims)));
        if !fits {
            continue;
        }
        let mut objects: Vec<Object> = original
            .iter()
            .filter(|o| {
                let off = Vector3::new(o.position.x - centre.x, o.position.y - centre.y, 0.0);
                let r = ObjectClass::footprint_radius(&o.dims);
                let dist = off.norm();
                let clear = dist >= layout.reach + r + 0.02;
                let behind = dist == 0.0 || off.dot(&towards) / dist < cos_clear;
                clear && behind
            })
            .cloned()
            .collect();
        objects.push(layout.target);
        objects.extend(layout.occluders);
        for (i, o) in objects.iter_mut().enumerate() {
            o.id = i as u16 + 1;
        }
        let n = objects.len();
        let occlusion = Occlusion { target: n as u16 - 2, occluders: [n as u16 - 1, n as u16] };
        scene.objects = objects;
        if hidden_enough(scene, poses, n - 3) {
            return Ok(occlusion);
        }
    }
    scene.objects = original;
    Err(SynthError::Layout(format!(
        "no occluded layout hides the target by {:.0} % in every frame in {TRIES} tries; \
         try another seed, a smaller elevation or a larger distance",
        MIN_OCCLUSION * 100.0
    )))
}

/// Whether object `k` of `scene` is hidden by at least [`MIN_OCCLUSION`] in every pose that
/// shows it, and shown by at least two.
fn hidden_enough(scene: &Scene, poses: &[PathPose], k: usize) -> bool {
    let mut shown = 0;
    for p in poses {
        let view = Scene { pose: p.pose, ..scene.clone() };
        let s = render::object_stats(&view)[k];
        if s.visible_px > 0 {
            if s.occlusion() < MIN_OCCLUSION {
                return false;
            }
            shown += 1;
        }
    }
    shown >= 2.min(poses.len())
}
