//! Whether the whole object was seen: truncated by the image border, or
//! occluded by something in front of it. Either way its measured sizes are
//! lower bounds.
//!
//! Occlusion is read off the pixels just outside the outline (one and two
//! pixels out along each outline point's normal). An outline point is
//! *occluded* when one of them
//! - belongs to another instance whose median depth is nearer than this
//!   object's, or
//! - has valid depth nearer than this object's surface at the outline point
//!   by more than `size.occlusion_margin_m + 3√2 σ(z)` (the difference of two
//!   noisy depths at 3σ), and is not on the support plane (within its inlier
//!   distance): the table just in front of an object's bottom edge is nearer
//!   than the edge, but it is the table, not an occluder.
//!
//! The object is occluded when at least [`MIN_OCCLUDED_POINTS`] outline points are.

use nalgebra::Vector3;

use crate::size::outline::OutlinePoint;
use crate::size::support_plane::SupportPlane;

/// Outline points that must be occluded for the object to be (one noisy pixel is not enough).
pub(crate) const MIN_OCCLUDED_POINTS: usize = 3;

/// Counts the occluded outline points. `surface_z[i]` is the object's depth
/// at outline point `i`; `point_at` gives a pixel's valid camera-frame
/// point, `nearer_instance` whether it belongs to a nearer instance.
pub(crate) fn occluded_points(
    points: &[OutlinePoint],
    surface_z: &[Option<f64>],
    plane: &SupportPlane,
    margin: impl Fn(f64) -> f64,
    (width, height): (u32, u32),
    point_at: &dyn Fn(u32, u32) -> Option<Vector3<f64>>,
    nearer_instance: &dyn Fn(u32, u32) -> bool,
) -> usize {
    let mut count = 0;
    for (p, z) in points.iter().zip(surface_z) {
        let Some(out) = p.outside else { continue };
        let step = [p.normal[0] as i64, p.normal[1] as i64];
        let mut occluded = false;
        for k in 0..2i64 {
            let (u, v) = (out[0] as i64 + k * step[0], out[1] as i64 + k * step[1]);
            if u < 0 || v < 0 || u >= width as i64 || v >= height as i64 {
                break;
            }
            let (u, v) = (u as u32, v as u32);
            if nearer_instance(u, v) {
                occluded = true;
                break;
            }
            if let (Some(z), Some(x)) = (z, point_at(u, v))
                && x.z < z - margin(*z)
                && plane.height(x).abs() > plane.threshold_m
            {
                occluded = true;
                break;
            }
        }
        count += occluded as usize;
    }
    count
}
