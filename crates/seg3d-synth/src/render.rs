//! Ray casting: one ray through each pixel centre gives the z depth, the instance label and a
//! Lambert-shaded colour (a point light with ambient fill and hard shadows).
//!
//! Pixel `(u, v)` looks along `(x_n, y_n, 1)` in the camera frame with
//! `x_n = (u - cx) / fx`, `y_n = (v - cy) / fy`: the pixel-centre convention of seg3d-core's
//! [`Camera`](seg3d_core::Camera), so that lifting a depth pixel gives back the very surface
//! point the renderer hit. With that unnormalised direction the ray parameter is the depth
//! along the optical axis.

use seg3d_core::nalgebra::Vector3;

use crate::exact::{apply, apply_transposed};
use crate::scene::{Object, Scene};
use crate::shapes::{Hit, Primitive};
use crate::texture::Material;

/// What the camera sees, noise-free.
#[derive(Clone, Debug, PartialEq)]
pub struct Render {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Depth along the optical axis, metres, row-major; 0 where the ray hits nothing.
    pub depth_m: Vec<f64>,
    /// Instance label per pixel: 0 background, `id` of the nearest object otherwise.
    pub labels: Vec<u16>,
    /// 8-bit RGB, row-major.
    pub color: Vec<u8>,
    /// Per object (in scene order), what of it is in the image.
    pub stats: Vec<ObjectStats>,
}

/// How much of an object the image shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObjectStats {
    /// Pixels labelled with the object (it is the nearest surface there).
    pub visible_px: usize,
    /// Pixels where the object is in front of the room and table, whether or not another
    /// object hides it (its amodal area without the image border).
    pub unoccluded_px: usize,
    /// Bounding box of the visible pixels, `[x0, y0, x1, y1]`, pixel edges (exclusive end).
    pub bbox: Option<[u32; 4]>,
}

impl ObjectStats {
    /// `1 - visible_px / unoccluded_px`: the share hidden by other objects (0 when unseen).
    pub fn occlusion(&self) -> f64 {
        if self.unoccluded_px == 0 { 0.0 } else { 1.0 - self.visible_px as f64 / self.unoccluded_px as f64 }
    }

    /// Whether the visible mask touches the border of a `width` x `height` image.
    pub fn truncated(&self, width: u32, height: u32) -> bool {
        self.bbox.is_some_and(|b| b[0] == 0 || b[1] == 0 || b[2] == width || b[3] == height)
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Surface {
    Room,
    Table(usize),
    Object(usize),
}

/// The nearest hit of a world-frame ray on an object, or `None`.
pub fn hit_object(obj: &Object, o: Vector3<f64>, d: Vector3<f64>) -> Option<Hit> {
    // Bounding-sphere cull.
    let c = obj.position + Vector3::new(0.0, 0.0, obj.bound.0);
    let oc = o - c;
    let (a, b, cc) = (d.dot(&d), oc.dot(&d), oc.dot(&oc) - obj.bound.1 * obj.bound.1);
    if b * b - a * cc < 0.0 || (b > 0.0 && cc > 0.0) {
        return None;
    }
    let ol = apply_transposed(&obj.rotation, &(o - obj.position));
    let dl = apply_transposed(&obj.rotation, &d);
    let mut best: Option<Hit> = None;
    for p in &obj.primitives {
        if let Some(h) = p.intersect(ol, dl)
            && best.is_none_or(|b| h.t < b.t)
        {
            best = Some(h);
        }
    }
    best
}

fn nearest(
    scene: &Scene,
    o: Vector3<f64>,
    d: Vector3<f64>,
    mut unoccluded: impl FnMut(usize),
) -> Option<(f64, Vector3<f64>, Surface)> {
    let room = Primitive::Cuboid { min: scene.room.min.into(), max: scene.room.max.into() };
    let mut best: Option<(f64, Vector3<f64>, Surface)> = room.intersect(o, d).map(|h| (h.t, h.normal, Surface::Room));
    for (i, part) in scene.table.parts.iter().enumerate() {
        if let Some(h) = part.shape.intersect(o, d)
            && best.is_none_or(|b| h.t < b.0)
        {
            best = Some((h.t, h.normal, Surface::Table(i)));
        }
    }
    let static_t = best.map_or(f64::INFINITY, |b| b.0);
    for (i, obj) in scene.objects.iter().enumerate() {
        if let Some(h) = hit_object(obj, o, d) {
            if h.t < static_t {
                unoccluded(i);
            }
            if best.is_none_or(|b| h.t < b.0) {
                best = Some((h.t, apply(&obj.rotation, &h.normal), Surface::Object(i)));
            }
        }
    }
    best
}

/// Whether anything but the room blocks the segment from `p` to the light.
fn in_shadow(scene: &Scene, p: Vector3<f64>) -> bool {
    let d = scene.light.position - p;
    let blocks = |h: Option<Hit>| h.is_some_and(|h| h.t < 1.0);
    scene.table.parts.iter().any(|s| blocks(s.shape.intersect(p, d)))
        || scene.objects.iter().any(|obj| blocks(hit_object(obj, p, d)))
}

/// The world direction of the ray through pixel `(u, v)`, scaled so that its camera-z
/// component is 1.
pub fn pixel_ray(scene: &Scene, u: u32, v: u32) -> Vector3<f64> {
    let c = &scene.camera;
    let cam = Vector3::new((u as f64 - c.cx) / c.fx, (v as f64 - c.cy) / c.fy, 1.0);
    apply_transposed(&scene.pose.rotation, &cam)
}

/// Visible pixels per object (labels only, no shading): what scene generation uses to drop
/// objects nobody can see.
pub fn visibility(scene: &Scene) -> Vec<usize> {
    let mut counts = vec![0; scene.objects.len()];
    for v in 0..scene.camera.height {
        for u in 0..scene.camera.width {
            if let Some((_, _, Surface::Object(i))) =
                nearest(scene, scene.pose.position, pixel_ray(scene, u, v), |_| {})
            {
                counts[i] += 1;
            }
        }
    }
    counts
}

/// What the image shows of each object (labels only, no shading): the very
/// [`Render::stats`] that [`render`] gives, at a fraction of its cost.
pub fn object_stats(scene: &Scene) -> Vec<ObjectStats> {
    let mut stats = vec![ObjectStats::default(); scene.objects.len()];
    for v in 0..scene.camera.height {
        for u in 0..scene.camera.width {
            let hit = nearest(scene, scene.pose.position, pixel_ray(scene, u, v), |k| stats[k].unoccluded_px += 1);
            if let Some((_, _, Surface::Object(k))) = hit {
                let s = &mut stats[k];
                s.visible_px += 1;
                s.bbox = Some(match s.bbox {
                    None => [u, v, u + 1, v + 1],
                    Some(b) => [b[0].min(u), b[1].min(v), b[2].max(u + 1), b[3].max(v + 1)],
                });
            }
        }
    }
    stats
}

/// Renders the scene noise-free.
pub fn render(scene: &Scene) -> Render {
    let (w, h) = (scene.camera.width, scene.camera.height);
    let n = w as usize * h as usize;
    let mut out = Render {
        width: w,
        height: h,
        depth_m: vec![0.0; n],
        labels: vec![0; n],
        color: vec![0; 3 * n],
        stats: vec![ObjectStats::default(); scene.objects.len()],
    };
    let o = scene.pose.position;
    let light = scene.light;
    for v in 0..h {
        for u in 0..w {
            let i = v as usize * w as usize + u as usize;
            let d = pixel_ray(scene, u, v);
            let stats = &mut out.stats;
            let Some((t, normal, surface)) = nearest(scene, o, d, |k| stats[k].unoccluded_px += 1) else {
                continue;
            };
            let p = o + d * t;
            let (material, tex_point): (&Material, Vector3<f64>) = match surface {
                Surface::Room => {
                    let m = match normal.z {
                        z if z < -0.5 => &scene.room.floor,
                        z if z > 0.5 => &scene.room.ceiling,
                        _ => &scene.room.walls,
                    };
                    (m, p)
                }
                Surface::Table(k) => (&scene.table.parts[k].material, p),
                Surface::Object(k) => {
                    let obj = &scene.objects[k];
                    out.labels[i] = obj.id;
                    let s = &mut out.stats[k];
                    s.visible_px += 1;
                    s.bbox = Some(match s.bbox {
                        None => [u, v, u + 1, v + 1],
                        Some(b) => [b[0].min(u), b[1].min(v), b[2].max(u + 1), b[3].max(v + 1)],
                    });
                    (&obj.material, apply_transposed(&obj.rotation, &(p - obj.position)))
                }
            };
            out.depth_m[i] = t;
            let n = if normal.dot(&d) > 0.0 { -normal } else { normal };
            let to_light = light.position - p;
            let mut lambert = (n.dot(&to_light) / to_light.norm()).max(0.0);
            if lambert > 0.0 && in_shadow(scene, p + n * 1e-6) {
                lambert = 0.0;
            }
            let shade = light.ambient + light.diffuse * lambert;
            let albedo = material.albedo(tex_point);
            for k in 0..3 {
                // Gamma 2 (a square root: exact in IEEE arithmetic, unlike powf).
                let c = (albedo[k] * shade).clamp(0.0, 1.0).sqrt();
                out.color[3 * i + k] = (c * 255.0 + 0.5).floor() as u8;
            }
        }
    }
    out
}
