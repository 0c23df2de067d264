//! `viewer.html`: one self-contained page (no network at all) that shows a
//! lifted frame in 3D with three.js.
//!
//! The page holds the vendored three.js modules (see `three_modules.rs`),
//! the clouds as base64 little-endian `Float32Array` positions and
//! `Uint8Array` RGB, the boxes' 12 edges and the labels, and 170 lines of
//! its own script (`assets/viewer/viewer.js`): orbit, zoom and pan
//! (three.js' `OrbitControls`), a toggle for the background, the boxes, the
//! labels and each object, and a click that shows the picked point's
//! coordinates and instance.

use std::io::{self, Write};
use std::path::Path;

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use seg3d_core::nalgebra::Vector3;
use serde::Serialize;

use crate::error::{Result, ViewerError};
use crate::palette::instance_color;
use seg3d_core::PointCloud;
use seg3d_lift::LiftedFrame;
use seg3d_lift::Obb;
use seg3d_lift::{MEASURED_SIZE_NAME, MeasuredSize};

const TEMPLATE: &str = include_str!("../assets/viewer/page.html");
const APP: &str = include_str!("../assets/viewer/viewer.js");

/// The page's background colour (sRGB).
const CLEAR_COLOR: [u8; 3] = [22, 24, 29];
/// Drawn colour of a background point without colour.
const BACKGROUND_GREY: [u8; 3] = [150, 150, 150];
/// How far the first view is turned from [`ViewerScene::viewpoint`] about
/// the orbit target: about the up axis, then up over the scene, degrees.
/// Enough to see the boxes' depth, little enough to recognise the camera's
/// picture.
const ORBIT_YAW_DEG: f64 = 20.0;
const ORBIT_PITCH_DEG: f64 = 15.0;
/// The first view stands this much farther from the target than the
/// viewpoint does, so that the turned picture still fits the window.
const BACK_OFF: f64 = 1.1;

/// One object of a [`ViewerScene`].
#[derive(Clone, Debug)]
pub struct ViewerObject<'a> {
    /// The number shown on its label (the instance's index in the frame).
    pub index: usize,
    /// Class label.
    pub class_name: String,
    /// Detection score.
    pub score: f32,
    /// Its points, drawn in `color`.
    pub cloud: &'a PointCloud,
    /// Its box, drawn as 12 edges with a label on top; `None` draws neither. With `size`, the
    /// box those sizes span (standing on the support plane); without, the PCA box of the
    /// visible surface, and the label names it so.
    pub obb: Option<Obb>,
    /// Its measured size ([`ObjectSize::measured`](crate::ObjectSize::measured)), shown on
    /// the label with its uncertainty and lower-bound flag.
    pub size: Option<MeasuredSize>,
    /// Its colour (sRGB).
    pub color: [u8; 3],
}

/// Where the first view looks from (before it is turned by a few degrees
/// to show depth), in the scene's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPoint {
    /// Eye position, metres.
    pub eye: [f64; 3],
    /// Viewing direction (any length but zero).
    pub forward: [f64; 3],
    /// The direction shown as up on screen (any length but zero, not along `forward`).
    pub up: [f64; 3],
    /// Vertical field of view, degrees, in (0, 180).
    pub vertical_fov_deg: f64,
}

impl ViewPoint {
    /// The view of the camera that took the frame: at the origin of its own
    /// frame (x right, y down, z forward), with its vertical field of view.
    pub fn camera(height_px: u32, fy: f64) -> ViewPoint {
        ViewPoint {
            eye: [0.0; 3],
            forward: [0.0, 0.0, 1.0],
            up: [0.0, -1.0, 0.0],
            vertical_fov_deg: 2.0 * (height_px as f64 / 2.0 / fy).atan().to_degrees(),
        }
    }
}

/// What a viewer page shows. Coordinates are in one frame, named by
/// `frame_id`, metres; picking a point shows them in that frame.
#[derive(Clone, Debug)]
pub struct ViewerScene<'a> {
    /// The objects, each in its own colour with its box and label.
    pub objects: Vec<ViewerObject<'a>>,
    /// The rest of the frame, drawn in its own colours dimmed (or grey when
    /// it has none) and hidden by a toggle.
    pub background: Option<&'a PointCloud>,
    /// The frame's name, shown with picked coordinates (`"camera"` for
    /// [`ViewerScene::from_frame`]).
    pub frame_id: String,
    /// Where the first view looks from.
    pub viewpoint: ViewPoint,
    /// The angle a point is drawn across, seen from the viewpoint, radians:
    /// each cloud's points are drawn `point_angle_rad * d` metres wide, `d`
    /// its median distance from the viewpoint's eye along `forward` (so a
    /// lifted cloud with `1 / fx` radians per pixel shows as a surface
    /// with `point_angle_rad` around `1.5 / fx`). Points grow as one zooms in.
    pub point_angle_rad: f64,
}

impl<'a> ViewerScene<'a> {
    /// A lifted frame in its camera frame: every instance (colour
    /// [`instance_color`] of its position; its gravity-aligned size on the
    /// support plane and the box standing there where the size was measured,
    /// else the PCA box of its visible surface; empty instances listed
    /// without points), the background, the camera's own view, and points
    /// 1.5 pixels wide (`point_angle_rad = 1.5 / fx`), so that neighbours
    /// overlap and a surface shows no cracks.
    pub fn from_frame(frame: &'a LiftedFrame) -> ViewerScene<'a> {
        let objects = frame
            .instances
            .iter()
            .enumerate()
            .map(|(i, inst)| {
                let sized = inst.size.as_ref().and_then(|s| Some((s.measured()?, s.support_box()?)));
                ViewerObject {
                    index: inst.index,
                    class_name: inst.class_name.clone(),
                    score: inst.score,
                    cloud: &inst.cloud,
                    obb: match sized {
                        Some((_, b)) => Some(b),
                        None => inst.measurements.map(|m| m.obb),
                    },
                    size: sized.map(|(m, _)| m),
                    color: instance_color(i),
                }
            })
            .collect::<Vec<_>>();
        ViewerScene {
            objects,
            background: Some(&frame.background),
            frame_id: "camera".into(),
            viewpoint: ViewPoint::camera(frame.camera.height, frame.camera.fy),
            point_angle_rad: 1.5 / frame.camera.fx,
        }
    }
}

/// How the page is written.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewerOptions {
    /// Page title, also shown at the top of the side panel.
    pub title: String,
    /// Most points written. When the scene has more, every cloud keeps one
    /// point in `stride = ceil(total / max_points)` (the same stride for all,
    /// so densities stay comparable) and the page says so. The default,
    /// 400,000, keeps every point of a 640x480 frame (307,200 pixels). In
    /// base64 a background point takes 20 bytes of page (12 of position, 3
    /// of colour), an object point 16 (its colour is the object's).
    pub max_points: usize,
}

impl Default for ViewerOptions {
    fn default() -> ViewerOptions {
        ViewerOptions { title: "seg3d viewer".into(), max_points: 400_000 }
    }
}

/// The first view of a written page.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InitialView {
    /// Eye position.
    pub eye: [f64; 3],
    /// The point looked at and orbited about: the centroid of the objects'
    /// points (of the background's when no object has points).
    pub target: [f64; 3],
    /// Screen up (unit).
    pub up: [f64; 3],
    /// Vertical field of view, degrees.
    pub vertical_fov_deg: f64,
}

/// What [`write_viewer_html`] wrote.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewerSummary {
    /// Points written, all clouds together.
    pub points: usize,
    /// One point in `stride` was kept (1: all).
    pub stride: usize,
    /// The page's first view (a perspective camera looking from `eye` at
    /// `target`, three.js' `lookAt` convention).
    pub initial_view: InitialView,
    /// Size of the page, bytes.
    pub bytes: u64,
}

#[derive(Serialize)]
struct PageCloud {
    count: usize,
    point_size_m: f64,
    positions: String,
    colors: Option<String>,
}

#[derive(Serialize)]
struct PageObject {
    label: String,
    size: Option<String>,
    legend: String,
    color: [u8; 3],
    box_color: [u8; 3],
    cloud: PageCloud,
    box_edges: Option<Vec<f32>>,
    label_anchor: Option<[f64; 3]>,
}

/// The first view, with the depth range of the page's camera.
#[derive(Serialize)]
struct PageView {
    #[serde(flatten)]
    initial: InitialView,
    near: f64,
    far: f64,
}

#[derive(Serialize)]
struct PageData {
    title: String,
    note: String,
    measurement: String,
    frame_id: String,
    clear_color: [u8; 3],
    view: PageView,
    background: Option<PageCloud>,
    background_color: [u8; 3],
    objects: Vec<PageObject>,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn invalid(msg: String) -> ViewerError {
    ViewerError::InvalidOptions(msg)
}

fn unit(a: [f64; 3], field: &str) -> Result<Vector3<f64>> {
    let v = v3(a);
    let n = v.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(invalid(format!("{field} is {a:?}; give a finite, non-zero direction")));
    }
    Ok(v / n)
}

fn check_finite(cloud: &PointCloud, what: &str) -> Result<()> {
    match cloud.points().iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        None => Ok(()),
        Some(i) => Err(ViewerError::InvalidScene(format!(
            "point {i} of {what} is {:?}; the viewer draws finite points only (drop NaN/inf points first)",
            cloud.points()[i]
        ))),
    }
}

fn validate(scene: &ViewerScene<'_>, options: &ViewerOptions) -> Result<(Vector3<f64>, Vector3<f64>)> {
    if options.max_points == 0 {
        return Err(invalid("ViewerOptions::max_points is 0; set it to at least 1 (default 400000)".into()));
    }
    let vp = &scene.viewpoint;
    let forward = unit(vp.forward, "ViewerScene::viewpoint.forward")?;
    let up = unit(vp.up, "ViewerScene::viewpoint.up")?;
    if forward.cross(&up).norm() < 1e-6 {
        return Err(invalid(format!(
            "ViewerScene::viewpoint.up {:?} is along viewpoint.forward {:?}; give an up direction across the view",
            vp.up, vp.forward
        )));
    }
    if !(vp.vertical_fov_deg > 0.0 && vp.vertical_fov_deg < 180.0) {
        return Err(invalid(format!(
            "ViewerScene::viewpoint.vertical_fov_deg is {}; give an angle between 0 and 180 degrees",
            vp.vertical_fov_deg
        )));
    }
    if !vp.eye.iter().all(|c| c.is_finite()) {
        return Err(invalid(format!("ViewerScene::viewpoint.eye is {:?}; give a finite position", vp.eye)));
    }
    if !(scene.point_angle_rad.is_finite() && scene.point_angle_rad > 0.0) {
        return Err(invalid(format!(
            "ViewerScene::point_angle_rad is {}; give a positive angle (about 1.5 / fx)",
            scene.point_angle_rad
        )));
    }
    for o in &scene.objects {
        check_finite(o.cloud, &format!("object {} ({})", o.index, o.class_name))?;
        if let Some(b) = &o.obb {
            let all = b.center.iter().chain(b.extents.iter()).chain(b.axes.iter().flatten());
            if !all.copied().all(f64::is_finite) {
                return Err(ViewerError::InvalidScene(format!(
                    "the box of object {} ({}) has a non-finite value: {b:?}",
                    o.index, o.class_name
                )));
            }
        }
    }
    if let Some(bg) = scene.background {
        check_finite(bg, "the background")?;
    }
    Ok((forward, up))
}

/// The 12 edges of `b`, as 24 endpoints (x, y, z each).
fn box_edges(b: &Obb) -> Vec<f32> {
    let corner = |i: usize| -> Vector3<f64> {
        let mut c = b.center;
        for k in 0..3 {
            let s = if i >> k & 1 == 1 { 0.5 } else { -0.5 };
            c += b.axes[k] * (s * b.extents[k]);
        }
        c
    };
    let mut out = Vec::with_capacity(72);
    for i in 0..8 {
        for k in 0..3 {
            // Each edge once: from the corner with bit k clear to the one with it set.
            if i >> k & 1 == 0 {
                for c in [corner(i), corner(i | 1 << k)] {
                    out.extend([c.x as f32, c.y as f32, c.z as f32]);
                }
            }
        }
    }
    out
}

/// The middle of the box's top face, seen along `up`: where its label sits.
fn label_anchor(b: &Obb, up: &Vector3<f64>) -> [f64; 3] {
    let reach: f64 = (0..3).map(|k| 0.5 * b.extents[k] * b.axes[k].dot(up).abs()).sum();
    let a = b.center + up * reach;
    [a.x, a.y, a.z]
}

/// The median of `(p - eye) . forward` over (a sample of) `points`.
fn median_distance(points: &[[f32; 3]], eye: &Vector3<f64>, forward: &Vector3<f64>) -> f64 {
    let mut d: Vec<f64> =
        points.iter().step_by(points.len() / 4096 + 1).map(|p| (v3(p.map(f64::from)) - eye).dot(forward)).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(1.0)
}

fn encode_cloud(
    cloud: &PointCloud,
    stride: usize,
    size: impl Fn(&[[f32; 3]]) -> f64,
    colors: Option<&dyn Fn([u8; 3]) -> [u8; 3]>,
) -> PageCloud {
    let pts = cloud.points();
    let mut pos = vec![0u8; pts.len().div_ceil(stride) * 12];
    for (bytes, p) in pos.chunks_exact_mut(12).zip(pts.iter().step_by(stride)) {
        for (b, c) in bytes.chunks_exact_mut(4).zip(p) {
            b.copy_from_slice(&c.to_le_bytes());
        }
    }
    let colors = match (colors, cloud.colors()) {
        (Some(f), Some(cs)) => {
            let mut rgb = vec![0u8; cs.len().div_ceil(stride) * 3];
            for (out, &c) in rgb.chunks_exact_mut(3).zip(cs.iter().step_by(stride)) {
                out.copy_from_slice(&f(c));
            }
            Some(BASE64.encode(rgb))
        }
        _ => None,
    };
    PageCloud { count: pts.len().div_ceil(stride), point_size_m: size(pts), positions: BASE64.encode(pos), colors }
}

/// A background colour turned down so that objects stand out: halfway to
/// its own grey, then 60% of the way from the page colour.
fn dimmed(c: [u8; 3]) -> [u8; 3] {
    let luma = 0.299 * c[0] as f64 + 0.587 * c[1] as f64 + 0.114 * c[2] as f64;
    std::array::from_fn(|k| {
        let desat = 0.5 * c[k] as f64 + 0.5 * luma;
        seg3d_core::channel_u8(CLEAR_COLOR[k] as f64 + 0.6 * (desat - CLEAR_COLOR[k] as f64))
    })
}

/// A lighter tint of an instance colour, for its box edges (40% towards white).
fn tint(c: [u8; 3]) -> [u8; 3] {
    c.map(|x| (x as f64 + 0.4 * (255.0 - x as f64)).round() as u8)
}

/// Box sides in one unit: centimetres when all are under a metre (one
/// decimal under 10 cm), else metres.
fn fmt_extents(e: [f64; 3]) -> String {
    if e.iter().all(|&x| x < 1.0) {
        let cm = e.map(|x| if x < 0.1 { format!("{:.1}", x * 100.0) } else { format!("{:.0}", x * 100.0) });
        format!("{} cm", cm.join(" × "))
    } else {
        format!("{} m", e.map(|x| format!("{x:.2}")).join(" × "))
    }
}

/// Page text for one object: label, size line, legend line. The size line is the measured
/// size (`W × H × D mm ± ...`) where there is one, else the PCA box's sides named as such.
fn object_text(o: &ViewerObject<'_>) -> (String, Option<String>, String) {
    let label = format!("{} {} {:.2}", o.index, o.class_name, o.score);
    let size = match (&o.size, &o.obb) {
        (Some(s), _) => Some(s.text()),
        (None, Some(b)) => Some(format!("visible PCA box {}", fmt_extents(b.extents.into()))),
        (None, None) => None,
    };
    let legend = match &size {
        Some(s) => format!("{label} · {} points · {s}", o.cloud.len()),
        None => format!("{label} · no points"),
    };
    (label, size, legend)
}

/// The page's data as the JSON of a `<script type="application/json">` element: every `<`
/// escaped, so no string in it (a class name, a title) can end the element. The clouds' base64,
/// nearly all of a page's bytes, does not go through the serialiser (which would scan every byte
/// of it for escapes and grow one string of it all): each cloud's strings are serialised empty
/// and written into their places with the page ([`ScriptJson::write`]).
struct ScriptJson {
    /// The JSON, with every cloud's `"positions":""` and `"colors":""` empty.
    json: String,
    /// The base64 strings, in the order of their empty fields in `json`.
    blobs: Vec<String>,
}

/// A cloud's emptied fields as they appear in the JSON. Such a text is the JSON's own structure
/// wherever it appears: inside a string every `"` is escaped, so no string can hold it.
const EMPTIED_FIELDS: [&str; 2] = ["\"positions\":\"\"", "\"colors\":\"\""];

impl ScriptJson {
    fn new(mut data: PageData) -> Result<ScriptJson> {
        let mut blobs = Vec::new();
        // In the order the serialiser writes them: the background, then the objects; in each,
        // the positions, then the colours.
        for cloud in data.background.iter_mut().chain(data.objects.iter_mut().map(|o| &mut o.cloud)) {
            blobs.push(std::mem::take(&mut cloud.positions));
            if let Some(colors) = cloud.colors.as_mut() {
                blobs.push(std::mem::take(colors));
            }
        }
        let json = serde_json::to_string(&data)?;
        // The base64 holds no `<`: only the rest is looked at and, if a name holds one, copied.
        let json = if json.contains('<') { json.replace('<', "\\u003c") } else { json };
        Ok(ScriptJson { json, blobs })
    }

    /// Writes the JSON with each cloud's base64 in its place.
    fn write(&self, w: &mut impl Write) -> io::Result<()> {
        let mut rest = self.json.as_str();
        for blob in &self.blobs {
            // The closing quote of the next emptied field.
            let at = EMPTIED_FIELDS
                .iter()
                .filter_map(|f| rest.find(f).map(|i| i + f.len() - 1))
                .min()
                .ok_or_else(|| io::Error::other("the viewer's page data lost the field of a cloud"))?;
            w.write_all(&rest.as_bytes()[..at])?;
            w.write_all(blob.as_bytes())?;
            rest = &rest[at..];
        }
        w.write_all(rest.as_bytes())
    }
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn rotate(v: Vector3<f64>, axis: &Vector3<f64>, deg: f64) -> Vector3<f64> {
    seg3d_core::nalgebra::Rotation3::from_axis_angle(
        &seg3d_core::nalgebra::Unit::new_normalize(*axis),
        deg.to_radians(),
    ) * v
}

/// The first view: from the viewpoint towards the objects' centroid, turned
/// about it by the orbit angles and backed off.
fn initial_view(scene: &ViewerScene<'_>, forward: Vector3<f64>, up: Vector3<f64>) -> (InitialView, f64, f64) {
    let mut sum = Vector3::zeros();
    let mut n = 0usize;
    for o in &scene.objects {
        for p in o.cloud.points() {
            sum += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        }
        n += o.cloud.len();
    }
    if n == 0
        && let Some(bg) = scene.background
    {
        for p in bg.points() {
            sum += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        }
        n = bg.len();
    }
    let eye0 = v3(scene.viewpoint.eye);
    let target = if n > 0 { sum / n as f64 } else { eye0 + forward };
    let mut offset = eye0 - target;
    if offset.norm() < 1e-9 {
        offset = -forward;
    }
    offset = rotate(offset, &up, ORBIT_YAW_DEG);
    let right = offset.cross(&up);
    if right.norm() > 1e-9 {
        // Turning about `offset x up` by a positive angle lifts the eye towards `up`:
        // the offset's change, `right x offset`, is along `up` (for unit vectors,
        // (o x u) x o = u - (o . u) o).
        offset = rotate(offset, &right, ORBIT_PITCH_DEG);
    }
    offset *= BACK_OFF;
    let eye = target + offset;
    let mut radius: f64 = 0.0;
    let clouds = scene.objects.iter().map(|o| o.cloud).chain(scene.background);
    for c in clouds {
        for p in c.points() {
            radius = radius.max((Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - target).norm());
        }
    }
    let d = offset.norm();
    let near = (d.max(radius) * 1e-3).max(1e-6);
    let far = (d + radius) * 20.0;
    let view = InitialView {
        eye: [eye.x, eye.y, eye.z],
        target: [target.x, target.y, target.z],
        up: [up.x, up.y, up.z],
        vertical_fov_deg: scene.viewpoint.vertical_fov_deg,
    };
    (view, near, far)
}

fn page_data(scene: &ViewerScene<'_>, options: &ViewerOptions) -> Result<(PageData, ViewerSummary)> {
    let (forward, up) = validate(scene, options)?;
    let total: usize =
        scene.objects.iter().map(|o| o.cloud.len()).sum::<usize>() + scene.background.map_or(0, |b| b.len());
    let stride = total.div_ceil(options.max_points).max(1);
    let (view, near, far) = initial_view(scene, forward, up);
    let eye = v3(scene.viewpoint.eye);
    let point_size = |pts: &[[f32; 3]]| scene.point_angle_rad * median_distance(pts, &eye, &forward).abs();
    let objects: Vec<PageObject> = scene
        .objects
        .iter()
        .map(|o| {
            let (label, size, legend) = object_text(o);
            PageObject {
                label,
                size,
                legend,
                color: o.color,
                box_color: tint(o.color),
                cloud: encode_cloud(o.cloud, stride, point_size, None),
                box_edges: o.obb.as_ref().map(box_edges),
                label_anchor: o.obb.as_ref().map(|b| label_anchor(b, &up)),
            }
        })
        .collect();
    let background = scene.background.map(|b| encode_cloud(b, stride, point_size, Some(&dimmed)));
    let points = objects.iter().map(|o| o.cloud.count).sum::<usize>() + background.as_ref().map_or(0, |b| b.count);
    let note = if stride > 1 {
        format!(
            "{points} of {total} points shown (one in {stride}; ViewerOptions::max_points = {})",
            options.max_points
        )
    } else {
        format!("{total} points")
    };
    let data = PageData {
        title: options.title.clone(),
        note,
        measurement: format!(
            "sizes: {MEASURED_SIZE_NAME}, width × height × depth ± the stated uncertainty; boxes stand on \
             that plane (a label saying \"visible PCA box\" gives the box of the surface the camera saw, \
             where no size was measured)"
        ),
        frame_id: scene.frame_id.clone(),
        clear_color: CLEAR_COLOR,
        view: PageView { initial: view, near, far },
        background,
        background_color: dimmed(BACKGROUND_GREY),
        objects,
    };
    Ok((data, ViewerSummary { points, stride, initial_view: view, bytes: 0 }))
}

/// Streams the page: the template with the modules, the data and the app
/// script in their places.
fn write_page(w: &mut impl Write, title: &str, data: &ScriptJson) -> io::Result<()> {
    let clear = format!("rgb({}, {}, {})", CLEAR_COLOR[0], CLEAR_COLOR[1], CLEAR_COLOR[2]);
    let page = TEMPLATE.replace("@@TITLE@@", &html_escape(title)).replace("@@CLEAR@@", &clear);
    for (i, part) in page.split("@@MODULES@@").enumerate() {
        if i > 0 {
            crate::three_modules::write_module_scripts(w)?;
        }
        for (j, part) in part.split("@@DATA@@").enumerate() {
            if j > 0 {
                data.write(w)?;
            }
            for (k, part) in part.split("@@APP@@").enumerate() {
                if k > 0 {
                    w.write_all(APP.as_bytes())?;
                }
                w.write_all(part.as_bytes())?;
            }
        }
    }
    Ok(())
}

/// Writes `scene` as a self-contained `viewer.html` at `path` (no network:
/// three.js and the data are inside the page). With `overwrite = false` an
/// existing file is an error and is left untouched.
///
/// The page draws each object's points in its colour with its box (12
/// edges, a lighter tint) and a label (index, class, score, box size),
/// the background in its own colours dimmed; drag orbits, right-drag or
/// shift-drag pans, the wheel zooms, checkboxes hide the background, the
/// boxes, the labels or any object, and a click shows the nearest point
/// under the cursor: its coordinates in `scene.frame_id` and its object.
/// Positions are kept as the `f32` values of the clouds.
pub fn write_viewer_html(
    path: impl AsRef<Path>,
    scene: &ViewerScene<'_>,
    options: &ViewerOptions,
    overwrite: bool,
) -> Result<ViewerSummary> {
    let path = path.as_ref();
    let (data, mut summary) = page_data(scene, options)?;
    let json = ScriptJson::new(data)?;
    seg3d_io::write_output_with(path, overwrite, |w| write_page(w, &options.title, &json))?;
    summary.bytes =
        std::fs::metadata(path).map_err(|source| seg3d_io::IoError::Write { path: path.to_path_buf(), source })?.len();
    Ok(summary)
}

/// Bytes of three.js the page inlines.
pub fn viewer_library_bytes() -> usize {
    crate::three_modules::vendored_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obb() -> Obb {
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        Obb {
            center: Vector3::new(0.1, -0.2, 1.5),
            axes: [Vector3::new(c, 0.0, s), Vector3::new(0.0, 1.0, 0.0), Vector3::new(-s, 0.0, c)],
            extents: Vector3::new(0.4, 0.2, 0.1),
        }
    }

    #[test]
    fn box_edges_are_the_twelve_edges_of_the_box() {
        let b = obb();
        let e = box_edges(&b);
        assert_eq!(e.len(), 72);
        let mut lengths: Vec<f64> = e
            .chunks(6)
            .map(|s| ((s[0] - s[3]) as f64).hypot((s[1] - s[4]) as f64).hypot((s[2] - s[5]) as f64))
            .collect();
        lengths.sort_by(f64::total_cmp);
        // Four edges along each axis, as long as its extent (f32 endpoints: 1e-6 m).
        for (k, want) in [0.1, 0.2, 0.4].iter().enumerate() {
            for l in &lengths[4 * k..4 * k + 4] {
                assert!((l - want).abs() < 1e-6, "{lengths:?}");
            }
        }
        // Every endpoint is a corner: its offset from the centre is ±extent/2 along each axis.
        for p in e.chunks(3) {
            let d = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - b.center;
            for k in 0..3 {
                assert!((d.dot(&b.axes[k]).abs() - b.extents[k] / 2.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn the_label_sits_on_the_box_top_along_up() {
        let b = obb();
        let up = Vector3::new(0.0, -1.0, 0.0);
        // axes[1] is along y with extent 0.2: the top is 0.1 above the centre.
        let a = label_anchor(&b, &up);
        assert!((a[0] - 0.1).abs() < 1e-12 && (a[1] - -0.3).abs() < 1e-12 && (a[2] - 1.5).abs() < 1e-12, "{a:?}");
    }

    /// A page view for the tests of the page's data.
    fn test_view() -> PageView {
        PageView {
            initial: InitialView { eye: [0.0; 3], target: [0.0; 3], up: [0.0; 3], vertical_fov_deg: 1.0 },
            near: 1.0,
            far: 2.0,
        }
    }

    #[test]
    fn json_in_the_page_cannot_close_its_script_element() {
        let data = PageData {
            title: "</script><script>alert(1)</script>".into(),
            note: String::new(),
            measurement: String::new(),
            frame_id: "camera".into(),
            clear_color: CLEAR_COLOR,
            view: test_view(),
            background: None,
            background_color: [0; 3],
            objects: vec![],
        };
        let mut json = Vec::new();
        ScriptJson::new(data).unwrap().write(&mut json).unwrap();
        let json = String::from_utf8(json).unwrap();
        assert!(!json.contains('<'));
        let back: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(back["title"], "</script><script>alert(1)</script>");
    }

    /// The page's JSON with the base64 spliced in is the serialiser's JSON of the whole data
    /// (with `<` escaped), also where names hold the emptied fields' text, quotes and `<`, where
    /// a cloud is empty and where one has colours and the others not.
    #[test]
    fn the_spliced_json_is_the_serialised_data() {
        let cloud = |positions: &str, colors: Option<&str>| PageCloud {
            count: positions.len() / 16,
            point_size_m: 0.002,
            positions: positions.into(),
            colors: colors.map(String::from),
        };
        let object = |label: &str, cloud: PageCloud| PageObject {
            label: label.into(),
            size: Some("\"colors\":\"\" 12 × 3 mm".into()),
            legend: format!("{label} <b>"),
            color: [1, 2, 3],
            box_color: [4, 5, 6],
            cloud,
            box_edges: None,
            label_anchor: None,
        };
        let data = || PageData {
            title: "a \"positions\":\"\" title </script>".into(),
            note: "\"positions\":\"\"".into(),
            measurement: "sizes".into(),
            frame_id: "camera".into(),
            clear_color: CLEAR_COLOR,
            view: test_view(),
            background: Some(cloud("QUJDRA+/AAAA", Some("////AAAA"))),
            background_color: [0; 3],
            objects: vec![
                object("1 cup", cloud("AAAAAAAAAAAAAAAA", None)),
                object("2 \"positions\":\"\"", cloud("", None)),
                object("3 book", cloud("MTIzNDU2Nzg5MDEy", Some("YWJj"))),
            ],
        };
        let whole = serde_json::to_string(&data()).unwrap().replace('<', "\\u003c");
        let mut spliced = Vec::new();
        ScriptJson::new(data()).unwrap().write(&mut spliced).unwrap();
        assert_eq!(String::from_utf8(spliced).unwrap(), whole);
    }

    #[test]
    fn our_script_and_template_keep_their_markers_and_elements() {
        assert!(!APP.to_ascii_lowercase().contains("</script"));
        assert!(!APP.contains("<!--"));
        for marker in ["@@TITLE@@", "@@CLEAR@@", "@@MODULES@@", "@@DATA@@", "@@APP@@"] {
            assert_eq!(TEMPLATE.matches(marker).count(), 1, "{marker}");
        }
    }

    /// One object (index `index`, class `class`) seen by a 525 px camera.
    fn one_object_scene<'a>(
        index: usize,
        class: &str,
        cloud: &'a PointCloud,
        background: Option<&'a PointCloud>,
    ) -> ViewerScene<'a> {
        let object = ViewerObject {
            index,
            class_name: class.into(),
            score: 1.0,
            cloud,
            obb: None,
            size: None,
            color: [1, 2, 3],
        };
        ViewerScene {
            objects: vec![object],
            background,
            frame_id: "camera".into(),
            viewpoint: ViewPoint::camera(480, 525.0),
            point_angle_rad: 0.003,
        }
    }

    #[test]
    fn the_first_view_is_turned_about_the_target_and_backed_off() {
        let cloud = PointCloud::new(vec![[0.0, 0.0, 2.0], [0.25, 0.0, 2.0]], None).unwrap();
        let scene = one_object_scene(0, "a", &cloud, None);
        let (fwd, up) = validate(&scene, &ViewerOptions::default()).unwrap();
        let (v, _, _) = initial_view(&scene, fwd, up);
        assert_eq!(v.target, [0.125, 0.0, 2.0]);
        let off = v3(v.eye) - v3(v.target);
        let d0 = BACK_OFF * (0.125f64 * 0.125 + 4.0).sqrt();
        assert!((off.norm() - d0).abs() < 1e-12);
        // Lifted by the pitch towards up (-y): the eye's y is -d0 sin(15 deg).
        assert!((off.y - -d0 * ORBIT_PITCH_DEG.to_radians().sin()).abs() < 1e-9, "{off:?}");
        // The 525 px focal length over 480 rows gives 49.1 degrees.
        assert!((v.vertical_fov_deg - 2.0 * (240.0f64 / 525.0).atan().to_degrees()).abs() < 1e-12);
    }

    #[test]
    fn bad_options_and_points_are_named() {
        let bad = PointCloud::new(vec![[0.0, f32::NAN, 1.0]], None).unwrap();
        let mut scene = one_object_scene(3, "cup", &bad, None);
        let err = page_data(&scene, &ViewerOptions::default()).err().unwrap().to_string();
        assert!(err.contains("point 0 of object 3 (cup)"), "{err}");
        let err = page_data(&scene, &ViewerOptions { max_points: 0, ..Default::default() }).err().unwrap().to_string();
        assert!(err.contains("ViewerOptions::max_points"), "{err}");
        scene.viewpoint.up = [0.0, 0.0, 2.0];
        let err = page_data(&scene, &ViewerOptions::default()).err().unwrap().to_string();
        assert!(err.contains("viewpoint.up"), "{err}");
    }

    #[test]
    fn a_stride_keeps_the_total_under_max_points() {
        let pts: Vec<[f32; 3]> = (0..1001).map(|i| [i as f32, 0.0, 1.0]).collect();
        let cloud = PointCloud::new(pts.clone(), Some(vec![[9, 9, 9]; 1001])).unwrap();
        let bg = PointCloud::new(pts, None).unwrap();
        let scene = one_object_scene(0, "a", &cloud, Some(&bg));
        let (data, summary) = page_data(&scene, &ViewerOptions { max_points: 500, ..Default::default() }).unwrap();
        // 2002 points over 500: stride 5, each cloud keeps indices 0, 5, ..., 1000 = 201 points.
        assert_eq!(summary.stride, 5);
        assert_eq!(summary.points, 402);
        let pos = BASE64.decode(&data.objects[0].cloud.positions).unwrap();
        assert_eq!(pos.len(), 201 * 12);
        assert_eq!(f32::from_le_bytes(pos[12..16].try_into().unwrap()), 5.0);
        assert_eq!(f32::from_le_bytes(pos[pos.len() - 12..pos.len() - 8].try_into().unwrap()), 1000.0);
        // Objects are drawn in their colour: their RGB is not sent; the colourless background has none either.
        assert!(data.objects[0].cloud.colors.is_none() && data.background.as_ref().unwrap().colors.is_none());
    }
}
