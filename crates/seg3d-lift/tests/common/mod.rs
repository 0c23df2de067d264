//! Shared test helpers: data paths, a deterministic RNG, and a ray-casting
//! renderer for analytic scenes (exact depth and exact instance ids per
//! pixel, for a pinhole camera).
#![allow(dead_code)]

pub mod tabletop;

use std::path::PathBuf;

use seg3d_core::{Camera, DepthKind};

/// `tests/fixtures` at the workspace root.
pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// The folder of the real RGB-D frames (`tum_desk/`, `redwood_livingroom/`, committed under
/// `data/rgbd/`; see `seg3d_testkit::frames`), after checking both frames' images: a test
/// that needs them fails, saying how to get them, when they are missing.
pub fn sample_data() -> PathBuf {
    seg3d_testkit::frame_dir("redwood_livingroom");
    seg3d_testkit::frame_dir("tum_desk").parent().expect("a frame folder has a parent").to_path_buf()
}

/// SplitMix64 with Box-Muller normals: deterministic and dependency-free.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

/// Primitives, in the camera frame (x right, y down, z forward), metres.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A box with half sizes `half` (box frame), rotated by `yaw` radians
    /// about the camera's y axis, centred at `center`.
    Box {
        center: [f64; 3],
        half: [f64; 3],
        yaw: f64,
    },
    Sphere {
        center: [f64; 3],
        radius: f64,
    },
    /// A cylinder with its axis along camera y.
    CylinderY {
        center: [f64; 3],
        radius: f64,
        half_height: f64,
    },
    /// A rectangle centred at `center` spanning `±half[0]` along `u_axis` and
    /// `±half[1]` along `v_axis` (unit, orthogonal).
    Rect {
        center: [f64; 3],
        u_axis: [f64; 3],
        v_axis: [f64; 3],
        half: [f64; 2],
    },
    /// The infinite plane `z = z0` (a wall facing the camera).
    Wall {
        z0: f64,
    },
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Shape {
    /// Smallest t > 0 with `t * d` on the surface, for a ray from the origin
    /// with direction `d` (not normalised).
    pub fn hit(&self, d: [f64; 3]) -> Option<f64> {
        match *self {
            Shape::Wall { z0 } => (d[2] > 0.0).then(|| z0 / d[2]),
            Shape::Sphere { center, radius } => {
                // |t d - c|^2 = r^2
                let a = dot(d, d);
                let b = -2.0 * dot(d, center);
                let c = dot(center, center) - radius * radius;
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                (t > 0.0).then_some(t)
            }
            Shape::CylinderY { center, radius, half_height } => {
                // Side: (t dx - cx)^2 + (t dz - cz)^2 = r^2, with |t dy - cy| <= h.
                let a = d[0] * d[0] + d[2] * d[2];
                let b = -2.0 * (d[0] * center[0] + d[2] * center[2]);
                let c = center[0] * center[0] + center[2] * center[2] - radius * radius;
                let mut best: Option<f64> = None;
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    if t > 0.0 && (t * d[1] - center[1]).abs() <= half_height {
                        best = Some(t);
                    }
                }
                for cap in [center[1] - half_height, center[1] + half_height] {
                    if d[1] != 0.0 {
                        let t = cap / d[1];
                        let (x, z) = (t * d[0] - center[0], t * d[2] - center[2]);
                        if t > 0.0 && x * x + z * z <= radius * radius && best.is_none_or(|b| t < b) {
                            best = Some(t);
                        }
                    }
                }
                best
            }
            Shape::Box { center, half, yaw } => {
                // Into the box frame: rotate by -yaw about y.
                let (s, c) = yaw.sin_cos();
                let rot = |v: [f64; 3]| [c * v[0] - s * v[2], v[1], s * v[0] + c * v[2]];
                let o = rot(sub([0.0; 3], center));
                let dd = rot(d);
                let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
                for k in 0..3 {
                    if dd[k] == 0.0 {
                        if o[k].abs() > half[k] {
                            return None;
                        }
                    } else {
                        let a = (-half[k] - o[k]) / dd[k];
                        let b = (half[k] - o[k]) / dd[k];
                        t0 = t0.max(a.min(b));
                        t1 = t1.min(a.max(b));
                    }
                }
                (t0 <= t1 && t0 > 0.0).then_some(t0)
            }
            Shape::Rect { center, u_axis, v_axis, half } => {
                let n = [
                    u_axis[1] * v_axis[2] - u_axis[2] * v_axis[1],
                    u_axis[2] * v_axis[0] - u_axis[0] * v_axis[2],
                    u_axis[0] * v_axis[1] - u_axis[1] * v_axis[0],
                ];
                let denom = dot(n, d);
                if denom == 0.0 {
                    return None;
                }
                let t = dot(n, center) / denom;
                let p = sub([t * d[0], t * d[1], t * d[2]], center);
                (t > 0.0 && dot(p, u_axis).abs() <= half[0] && dot(p, v_axis).abs() <= half[1]).then_some(t)
            }
        }
    }
}

/// A rendered frame: depth (z or ray distance, metres) and the index of
/// the shape each pixel sees (`-1` for none).
pub struct Render {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<f32>,
    pub id: Vec<i32>,
}

/// Ray-casts `shapes` through every pixel centre of a pinhole `camera`.
pub fn render(camera: &Camera, shapes: &[Shape], kind: DepthKind) -> Render {
    let (w, h) = (camera.width, camera.height);
    let mut depth = vec![0.0f32; (w * h) as usize];
    let mut id = vec![-1i32; (w * h) as usize];
    for v in 0..h {
        for u in 0..w {
            let d = [(u as f64 - camera.cx) / camera.fx, (v as f64 - camera.cy) / camera.fy, 1.0];
            let mut best = (f64::INFINITY, -1);
            for (k, s) in shapes.iter().enumerate() {
                if let Some(t) = s.hit(d)
                    && t < best.0
                {
                    best = (t, k as i32);
                }
            }
            if best.1 >= 0 {
                let i = (v * w + u) as usize;
                // Direction has z = 1, so t is the z depth.
                depth[i] = match kind {
                    DepthKind::Z => best.0 as f32,
                    DepthKind::Ray => (best.0 * dot(d, d).sqrt()) as f32,
                };
                id[i] = best.1;
            }
        }
    }
    Render { width: w, height: h, depth, id }
}

impl Render {
    pub fn mask_of(&self, k: i32) -> Vec<bool> {
        self.id.iter().map(|&i| i == k).collect()
    }
}

/// Brute-force square dilation of a boolean mask (independent of the crate's).
pub fn dilate_bool(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    let mut out = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            if !mask[y * w + x] {
                continue;
            }
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    out[yy * w + xx] = true;
                }
            }
        }
    }
    out
}
