//! Objects standing on a table, ray-cast exactly: a Kinect-class camera
//! (640x480, f = 525 px) looking down at the table, solids in general
//! orientation, the true mask at pixel centres and the true area coverage
//! (an anti-aliased probability map) by supersampling.

use nalgebra::Vector3;
use seg3d_core::Camera;

pub type V3 = Vector3<f64>;

/// Solids in the camera frame (x right, y down, z forward), metres.
#[derive(Clone, Copy, Debug)]
pub enum Solid {
    /// A cuboid: centre, unit axes (orthonormal), half sizes along them.
    Cuboid {
        center: V3,
        axes: [V3; 3],
        half: [f64; 3],
    },
    /// A capped cylinder: centre of its base disc, unit axis, radius, height along the axis.
    Cylinder {
        base: V3,
        axis: V3,
        radius: f64,
        height: f64,
    },
    Sphere {
        center: V3,
        radius: f64,
    },
    /// The infinite plane `normal . x + offset = 0`.
    Plane {
        normal: V3,
        offset: f64,
    },
}

impl Solid {
    /// Smallest t > 0 with `t d` on the surface, for the ray `t d` from the origin.
    pub fn hit(&self, d: &V3) -> Option<f64> {
        match *self {
            Solid::Plane { normal, offset } => {
                let den = normal.dot(d);
                (den != 0.0).then(|| -offset / den).filter(|&t| t > 0.0)
            }
            Solid::Sphere { center, radius } => {
                let a = d.dot(d);
                let b = -2.0 * d.dot(&center);
                let c = center.dot(&center) - radius * radius;
                let disc = b * b - 4.0 * a * c;
                (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a)).filter(|&t| t > 0.0)
            }
            Solid::Cuboid { center, axes, half } => {
                let o = -center;
                let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
                for k in 0..3 {
                    let (ok, dk) = (axes[k].dot(&o), axes[k].dot(d));
                    if dk == 0.0 {
                        if ok.abs() > half[k] {
                            return None;
                        }
                    } else {
                        let (a, b) = ((-half[k] - ok) / dk, (half[k] - ok) / dk);
                        t0 = t0.max(a.min(b));
                        t1 = t1.min(a.max(b));
                    }
                }
                (t0 <= t1 && t0 > 0.0).then_some(t0)
            }
            Solid::Cylinder { base, axis, radius, height } => {
                // Side: |(t d - base) - ((t d - base) . axis) axis| = radius, 0 <= (.) . axis <= height.
                let o = -base;
                let dp = d - axis * axis.dot(d);
                let op = o - axis * axis.dot(&o);
                let a = dp.dot(&dp);
                let b = 2.0 * dp.dot(&op);
                let c = op.dot(&op) - radius * radius;
                let mut best: Option<f64> = None;
                let disc = b * b - 4.0 * a * c;
                if a > 0.0 && disc >= 0.0 {
                    for t in [(-b - disc.sqrt()) / (2.0 * a), (-b + disc.sqrt()) / (2.0 * a)] {
                        let s = axis.dot(&(d * t + o));
                        if t > 0.0 && (0.0..=height).contains(&s) && best.is_none_or(|bt| t < bt) {
                            best = Some(t);
                        }
                    }
                }
                let den = axis.dot(d);
                if den != 0.0 {
                    for s in [0.0, height] {
                        // axis . (t d - base) = s
                        let t = (s + axis.dot(&base)) / den;
                        let p = d * t - base - axis * s;
                        if t > 0.0 && p.norm() <= radius && best.is_none_or(|bt| t < bt) {
                            best = Some(t);
                        }
                    }
                }
                best
            }
        }
    }
}

/// The camera and the table: the camera looks down by `depression` at a
/// table whose point on the optical axis at range `distance` is the aim
/// point, `aim_height` above the table (aim at an object's middle, so it
/// stays in view).
#[derive(Clone, Debug)]
pub struct Tabletop {
    pub camera: Camera,
    /// Upward unit normal of the table.
    pub up: V3,
    /// Horizontal unit vectors: image right, and forward (away from the camera).
    pub right: V3,
    pub forward: V3,
    /// Table: `up . x + offset = 0`.
    pub offset: f64,
    pub distance: f64,
    pub aim_height: f64,
}

impl Tabletop {
    pub fn new(distance: f64, depression_deg: f64, aim_height: f64) -> Tabletop {
        let b = depression_deg.to_radians();
        let up = V3::new(0.0, -b.cos(), -b.sin());
        let forward = V3::new(0.0, -b.sin(), b.cos());
        // up . (0, 0, D) + offset = aim_height.
        let offset = aim_height + distance * b.sin();
        Tabletop {
            camera: Camera::pinhole(640, 480, 525.0, 525.0, 319.5, 239.5),
            up,
            right: V3::x(),
            forward,
            offset,
            distance,
            aim_height,
        }
    }

    /// The point on the table below the aim point, moved `right_m` and `forward_m`.
    pub fn base(&self, right_m: f64, forward_m: f64) -> V3 {
        V3::new(0.0, 0.0, self.distance) - self.up * self.aim_height + self.right * right_m + self.forward * forward_m
    }

    pub fn table(&self) -> Solid {
        Solid::Plane { normal: self.up, offset: self.offset }
    }

    /// Horizontal unit vectors turned by `yaw` from (right, forward) about up.
    pub fn yawed(&self, yaw_deg: f64) -> (V3, V3) {
        let (s, c) = yaw_deg.to_radians().sin_cos();
        (self.right * c + self.forward * s, -self.right * s + self.forward * c)
    }

    /// A box of footprint `length x width` (length along the yawed right), `height` tall, on the table.
    pub fn cuboid(&self, base: V3, yaw_deg: f64, length: f64, width: f64, height: f64) -> Solid {
        let (a, b) = self.yawed(yaw_deg);
        Solid::Cuboid {
            center: base + self.up * (height / 2.0),
            axes: [a, b, self.up],
            half: [length / 2.0, width / 2.0, height / 2.0],
        }
    }
}

/// Ray-cast: z depth and solid index per pixel centre (`-1`: nothing).
pub struct Frame {
    pub depth: Vec<f32>,
    pub id: Vec<i32>,
}

fn ray(camera: &Camera, u: f64, v: f64) -> V3 {
    V3::new((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0)
}

fn nearest(solids: &[Solid], d: &V3) -> (f64, i32) {
    let mut best = (f64::INFINITY, -1);
    for (k, s) in solids.iter().enumerate() {
        if let Some(t) = s.hit(d)
            && t < best.0
        {
            best = (t, k as i32);
        }
    }
    best
}

pub fn render(camera: &Camera, solids: &[Solid]) -> Frame {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut depth = vec![0.0f32; w * h];
    let mut id = vec![-1i32; w * h];
    for v in 0..h {
        for u in 0..w {
            let (t, k) = nearest(solids, &ray(camera, u as f64, v as f64));
            if k >= 0 {
                // Rays have z = 1, so t is the z depth.
                depth[v * w + u] = t as f32;
                id[v * w + u] = k;
            }
        }
    }
    Frame { depth, id }
}

/// The fraction of each pixel's area that sees solid `k` (an `s x s` grid of
/// sub-pixel rays); pixels whose 3x3 neighbourhood of centres all agree are
/// taken as 0 or 1 without supersampling.
pub fn coverage(camera: &Camera, solids: &[Solid], frame: &Frame, k: i32, s: usize) -> Vec<f32> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = vec![0.0f32; w * h];
    for v in 0..h {
        for u in 0..w {
            let me = frame.id[v * w + u] == k;
            let mut uniform = true;
            for dv in -1i64..=1 {
                for du in -1i64..=1 {
                    let (uu, vv) = (u as i64 + du, v as i64 + dv);
                    if uu >= 0 && vv >= 0 && (uu as usize) < w && (vv as usize) < h {
                        uniform &= (frame.id[vv as usize * w + uu as usize] == k) == me;
                    }
                }
            }
            if uniform {
                out[v * w + u] = me as u8 as f32;
                continue;
            }
            let mut hits = 0;
            for i in 0..s {
                for j in 0..s {
                    let su = u as f64 - 0.5 + (i as f64 + 0.5) / s as f64;
                    let sv = v as f64 - 0.5 + (j as f64 + 0.5) / s as f64;
                    hits += (nearest(solids, &ray(camera, su, sv)).1 == k) as usize;
                }
            }
            out[v * w + u] = hits as f32 / (s * s) as f32;
        }
    }
    out
}
