//! The geometric primitives objects are built from, each in its object's local frame (z up,
//! origin at the centre of the object's base), with exact ray intersection.
//!
//! Rays are `o + t d` with `d` not necessarily unit length: the renderer scales its rays so that
//! `t` is the depth along the camera's optical axis, and a rigid transform into the local frame
//! keeps `t`.

use seg3d_core::nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::exact::normalized;

/// Hits closer than this (in units of `t`) are ignored, so a shadow ray does not hit the surface
/// it starts on.
pub const EPS: f64 = 1e-9;

/// One primitive, local frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Primitive {
    /// An axis-aligned box from `min` to `max`.
    Cuboid {
        /// Smallest corner.
        min: [f64; 3],
        /// Largest corner.
        max: [f64; 3],
    },
    /// A closed cylinder about the z axis from `z0` to `z1`.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Bottom.
        z0: f64,
        /// Top.
        z1: f64,
    },
    /// A closed cone frustum about the z axis: radius `r0` at `z0`, `r1` at `z1`
    /// (a cone when one radius is 0).
    Frustum {
        /// Radius at the bottom.
        r0: f64,
        /// Radius at the top.
        r1: f64,
        /// Bottom.
        z0: f64,
        /// Top.
        z1: f64,
    },
    /// A sphere centred on the z axis at height `cz`.
    Sphere {
        /// Radius.
        radius: f64,
        /// Height of the centre.
        cz: f64,
    },
    /// A closed cylinder lying on its side: its axis is the line `x = 0, z = cz`, parallel to
    /// the local y axis, from `y0` to `y1` (a disc standing on its edge when `y1 - y0` is
    /// small; with `cz = radius` it rests on `z = 0`). The object's yaw turns the axis to any
    /// horizontal direction.
    HorizontalCylinder {
        /// Radius.
        radius: f64,
        /// Start of the axis (local y).
        y0: f64,
        /// End of the axis (local y).
        y1: f64,
        /// Height of the axis.
        cz: f64,
    },
}

/// A ray hit: the ray parameter and the outward unit normal (local frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter.
    pub t: f64,
    /// Outward unit normal.
    pub normal: Vector3<f64>,
}

fn keep(best: &mut Option<Hit>, t: f64, normal: impl FnOnce() -> Vector3<f64>) {
    if t > EPS && t.is_finite() && best.is_none_or(|b| t < b.t) {
        *best = Some(Hit { t, normal: normal() });
    }
}

/// The roots of `a t^2 + b t + c`, smaller first; none for a negative discriminant.
fn quadratic(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    if a.abs() < 1e-18 {
        if b.abs() < 1e-18 {
            return None;
        }
        let t = -c / b;
        return Some((t, t));
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    // The numerically stable pair.
    let q = if b >= 0.0 { -0.5 * (b + s) } else { -0.5 * (b - s) };
    let (t0, t1) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
    Some(if t0 <= t1 { (t0, t1) } else { (t1, t0) })
}

impl Primitive {
    /// The nearest hit with `t > EPS`.
    pub fn intersect(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<Hit> {
        let mut best = None;
        match *self {
            Primitive::Cuboid { min, max } => {
                let mut t_near = f64::NEG_INFINITY;
                let mut t_far = f64::INFINITY;
                let mut near_axis = (0, 0.0);
                let mut far_axis = (0, 0.0);
                for k in 0..3 {
                    if d[k] == 0.0 {
                        if o[k] < min[k] || o[k] > max[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / d[k];
                    let (mut t0, mut t1) = ((min[k] - o[k]) * inv, (max[k] - o[k]) * inv);
                    let (mut s0, mut s1) = (-1.0, 1.0);
                    if t0 > t1 {
                        std::mem::swap(&mut t0, &mut t1);
                        std::mem::swap(&mut s0, &mut s1);
                    }
                    if t0 > t_near {
                        t_near = t0;
                        near_axis = (k, s0);
                    }
                    if t1 < t_far {
                        t_far = t1;
                        far_axis = (k, s1);
                    }
                }
                if t_near > t_far {
                    return None;
                }
                let axis_normal = |(k, s): (usize, f64)| {
                    let mut n = [0.0; 3];
                    n[k] = s;
                    Vector3::from(n)
                };
                keep(&mut best, t_near, || axis_normal(near_axis));
                if best.is_none() {
                    keep(&mut best, t_far, || axis_normal(far_axis));
                }
            }
            Primitive::Cylinder { radius, z0, z1 } => {
                side_hits(&mut best, o, d, radius, 0.0, z0, z1);
                caps(&mut best, o, d, z0, radius, z1, radius);
            }
            Primitive::Frustum { r0, r1, z0, z1 } => {
                side_hits(&mut best, o, d, r0, (r1 - r0) / (z1 - z0), z0, z1);
                caps(&mut best, o, d, z0, r0, z1, r1);
            }
            Primitive::Sphere { radius, cz } => {
                let oc = o - Vector3::new(0.0, 0.0, cz);
                if let Some((t0, t1)) = quadratic(d.dot(&d), 2.0 * oc.dot(&d), oc.dot(&oc) - radius * radius) {
                    for t in [t0, t1] {
                        keep(&mut best, t, || (oc + d * t) * (1.0 / radius));
                    }
                }
            }
            Primitive::HorizontalCylinder { radius, y0, y1, cz } => {
                // In the frame (x, z - cz, y) the axis is the z axis: a plain cylinder there.
                // The coordinate swap keeps distances, so t is unchanged; normals swap back.
                let to_axis = |v: Vector3<f64>, dz: f64| Vector3::new(v.x, v.z - dz, v.y);
                let (oa, da) = (to_axis(o, cz), to_axis(d, 0.0));
                side_hits(&mut best, oa, da, radius, 0.0, y0, y1);
                caps(&mut best, oa, da, y0, radius, y1, radius);
                if let Some(h) = &mut best {
                    h.normal = Vector3::new(h.normal.x, h.normal.z, h.normal.y);
                }
            }
        }
        best
    }

    /// The primitive's bounds in its local frame.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Primitive::Cuboid { min, max } => (min, max),
            Primitive::Cylinder { radius: r, z0, z1 } => ([-r, -r, z0], [r, r, z1]),
            Primitive::Frustum { r0, r1, z0, z1 } => {
                let r = r0.max(r1);
                ([-r, -r, z0], [r, r, z1])
            }
            Primitive::Sphere { radius: r, cz } => ([-r, -r, cz - r], [r, r, cz + r]),
            Primitive::HorizontalCylinder { radius: r, y0, y1, cz } => ([-r, y0, cz - r], [r, y1, cz + r]),
        }
    }
}

/// Hits on the side of a cylinder or frustum about z: radius `r0 + k (z - z0)` for z in [z0, z1].
fn side_hits(best: &mut Option<Hit>, o: Vector3<f64>, d: Vector3<f64>, r0: f64, k: f64, z0: f64, z1: f64) {
    let q = r0 + k * (o.z - z0);
    let p = k * d.z;
    let a = d.x * d.x + d.y * d.y - p * p;
    let b = 2.0 * (o.x * d.x + o.y * d.y - q * p);
    let c = o.x * o.x + o.y * o.y - q * q;
    let Some((t0, t1)) = quadratic(a, b, c) else { return };
    for t in [t0, t1] {
        let h = o + d * t;
        let r = r0 + k * (h.z - z0);
        if h.z >= z0 && h.z <= z1 && r > 0.0 {
            keep(best, t, || normalized(&Vector3::new(h.x, h.y, -r * k)));
        }
    }
}

/// Hits on the bottom (radius `ra` at `za`) and top (radius `rb` at `zb`) discs.
fn caps(best: &mut Option<Hit>, o: Vector3<f64>, d: Vector3<f64>, za: f64, ra: f64, zb: f64, rb: f64) {
    if d.z == 0.0 {
        return;
    }
    for (z, r, nz) in [(za, ra, -1.0), (zb, rb, 1.0)] {
        let t = (z - o.z) / d.z;
        let h = o + d * t;
        if h.x * h.x + h.y * h.y <= r * r {
            keep(best, t, || Vector3::new(0.0, 0.0, nz));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_primitive_is_hit_where_expected() {
        let o = Vector3::new(0.0, -2.0, 0.05);
        let d = Vector3::new(0.0, 1.0, 0.0);
        let cuboid = Primitive::Cuboid { min: [-0.1, -0.2, 0.0], max: [0.1, 0.2, 0.1] };
        let h = cuboid.intersect(o, d).unwrap();
        assert!((h.t - 1.8).abs() < 1e-12 && h.normal == Vector3::new(0.0, -1.0, 0.0));
        let cyl = Primitive::Cylinder { radius: 0.05, z0: 0.0, z1: 0.1 };
        let h = cyl.intersect(o, d).unwrap();
        assert!((h.t - 1.95).abs() < 1e-12 && (h.normal - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        let sphere = Primitive::Sphere { radius: 0.05, cz: 0.05 };
        let h = sphere.intersect(o, d).unwrap();
        assert!((h.t - 1.95).abs() < 1e-12);
        // A cone of radius 0.1 at z = 0 narrowing to 0 at z = 0.1: radius 0.05 at z = 0.05.
        let cone = Primitive::Frustum { r0: 0.1, r1: 0.0, z0: 0.0, z1: 0.1 };
        let h = cone.intersect(o, d).unwrap();
        assert!((h.t - 1.95).abs() < 1e-12, "{}", h.t);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!((h.normal - Vector3::new(0.0, -s, s)).norm() < 1e-12, "{:?}", h.normal);
        // From above: the top cap.
        let h = cyl.intersect(Vector3::new(0.01, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.0)).unwrap();
        assert!((h.t - 0.9).abs() < 1e-12 && h.normal == Vector3::new(0.0, 0.0, 1.0));
        // Misses.
        assert!(cyl.intersect(Vector3::new(0.06, -2.0, 0.05), d).is_none());
        assert!(cuboid.intersect(Vector3::new(0.0, -2.0, 0.2), d).is_none());
        assert!(sphere.intersect(o, -d).is_none());
    }

    #[test]
    fn a_horizontal_cylinder_is_hit_on_its_face_and_its_rim() {
        // A disc of radius 0.1, 0.04 thick, standing on z = 0 with its axis along y.
        let disc = Primitive::HorizontalCylinder { radius: 0.1, y0: -0.02, y1: 0.02, cz: 0.1 };
        assert_eq!(disc.bounds(), ([-0.1, -0.02, 0.0], [0.1, 0.02, 0.2]));
        // Along its axis (from -y): the front face at y = -0.02, normal -y.
        let h = disc.intersect(Vector3::new(0.03, -2.0, 0.15), Vector3::new(0.0, 1.0, 0.0)).unwrap();
        assert!((h.t - 1.98).abs() < 1e-12 && h.normal == Vector3::new(0.0, -1.0, 0.0), "{h:?}");
        // Just outside the rim (x² + (z - cz)² > r²): a miss.
        assert!(disc.intersect(Vector3::new(0.08, -2.0, 0.17), Vector3::new(0.0, 1.0, 0.0)).is_none());
        // From above: the top of the rim at z = 0.2, normal +z.
        let h = disc.intersect(Vector3::new(0.0, 0.01, 1.0), Vector3::new(0.0, 0.0, -1.0)).unwrap();
        assert!((h.t - 0.8).abs() < 1e-12 && (h.normal - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12, "{h:?}");
        // From +x at the axis height: the rim at x = 0.1, normal +x.
        let h = disc.intersect(Vector3::new(1.0, 0.0, 0.1), Vector3::new(-1.0, 0.0, 0.0)).unwrap();
        assert!((h.t - 0.9).abs() < 1e-12 && (h.normal - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12, "{h:?}");
        // From +x but beside the disc (|y| > 0.02): a miss.
        assert!(disc.intersect(Vector3::new(1.0, 0.03, 0.1), Vector3::new(-1.0, 0.0, 0.0)).is_none());
        // At 45 degrees in the x-z plane, through the axis: the rim, at distance r from it.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let o = Vector3::new(1.0, 0.0, 1.1);
        let h = disc.intersect(o, Vector3::new(-1.0, 0.0, -1.0)).unwrap();
        let p = o + Vector3::new(-1.0, 0.0, -1.0) * h.t;
        assert!((Vector3::new(p.x, 0.0, p.z - 0.1).norm() - 0.1).abs() < 1e-12, "{p:?}");
        assert!((h.normal - Vector3::new(s, 0.0, s)).norm() < 1e-12, "{h:?}");
    }

    #[test]
    fn from_inside_a_cuboid_the_far_face_is_hit() {
        let room = Primitive::Cuboid { min: [-3.0, -3.0, 0.0], max: [3.0, 3.0, 2.5] };
        let h = room.intersect(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 2.0, 0.0)).unwrap();
        assert!((h.t - 1.5).abs() < 1e-12 && h.normal == Vector3::new(0.0, 1.0, 0.0));
    }
}
