//! The plane an object stands on, from the background around it, as robot
//! tabletop pipelines find it (PCL's `SACSegmentation` + prism extraction,
//! Open3D's `segment_plane`).
//!
//! 1. Points: the valid background pixels within `size.ring_px` of the
//!    object's mask in the image (outside every dilated instance mask) and
//!    within `size.ring_max_distance_m` of the object in 3D, so the fit sees
//!    the surface right around the object, not the far room.
//! 2. Planes: seeded 3-point RANSAC with inlier distance `t`, least squares on
//!    the inliers; the inlier distance then adapts to the residuals
//!    (`t <- clamp(3.5 rms, t0, 4 t0)`, three rounds, so noisier depth keeps
//!    its whole inlier distribution). Up to three planes are taken in turn,
//!    each from the points the previous ones left, while one has at least
//!    `size.min_plane_points` inliers and `size.min_plane_fraction` of the
//!    ring.
//!    A plane seen within 3° of grazing is set aside (it nearly contains
//!    the camera's rays, so scattered depths fit it).
//! 3. Choice: the normal of each plane is turned towards the object (the
//!    median object point is on its positive side); a plane qualifies when at
//!    least 90 % of the object's points are above `-t`. Of those, the plane
//!    the object stands on: its lowest points (1st percentile of their
//!    heights) within `t` of the plane, the plane with most inliers among
//!    such; failing that, the plane nearest the object's lowest points.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::size::plane_fit::{PlaneFit, SplitMix64, least_squares, ransac_plane};

/// A plane whose inliers are seen, at the median, within 3° of grazing
/// (`|n . ray| < sin 3°`) nearly contains the camera's rays: points at any
/// depth along a row of pixels lie on it, so it says nothing about a
/// surface. Such planes are set aside (a table seen from 15° down is seen
/// at 15° or more near the object).
const MIN_INCIDENCE: f64 = 0.052_335_956; // sin 3°
use crate::size::size_config::SizeConfig;
use crate::size::size_error::SizeError;

/// The support plane: `height(x) = normal . x + offset_m`, camera frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SupportPlane {
    /// Unit normal, pointing to the side the object is on ("up").
    #[serde(with = "seg3d_core::vec3_serde")]
    pub normal: Vector3<f64>,
    /// Offset, metres: the camera centre is `offset_m` above the plane.
    pub offset_m: f64,
    /// Background points the fit was given.
    pub ring_points: usize,
    /// Inliers of the chosen plane.
    pub inliers: usize,
    /// RMS orthogonal residual of the inliers, metres.
    pub rms_m: f64,
    /// Inlier distance after adaptation, metres.
    pub threshold_m: f64,
    /// Centroid of the inliers, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub centroid_m: Vector3<f64>,
    /// Standard error of the plane's height at the centroid, metres.
    pub offset_sigma_m: f64,
    /// Standard error of the normal's direction, radians.
    pub tilt_sigma_rad: f64,
}

impl SupportPlane {
    /// Signed height of a camera-frame point above the plane, metres.
    pub fn height(&self, p: Vector3<f64>) -> f64 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] + self.offset_m
    }
}

/// Fits the support plane of `object` (camera-frame points, metres) from the
/// background points `ring` around it (see the module docs for how).
/// `threshold_m` is the starting inlier distance (`size.plane_threshold_m`,
/// or larger for a known noisy sensor).
pub fn fit_support_plane(
    ring: &[Vector3<f64>],
    object: &[Vector3<f64>],
    threshold_m: f64,
    config: &SizeConfig,
) -> Result<SupportPlane, SizeError> {
    fit(ring, object, threshold_m, config).map(|(s, _)| s)
}

/// As [`fit_support_plane`], also giving the fit itself.
pub(crate) fn fit(
    ring: &[Vector3<f64>],
    object: &[Vector3<f64>],
    threshold: f64,
    config: &SizeConfig,
) -> Result<(SupportPlane, PlaneFit), SizeError> {
    if ring.len() < config.min_plane_points {
        return Err(SizeError::TooFewPlanePoints {
            found: ring.len(),
            needed: config.min_plane_points,
            ring_px: config.ring_px,
        });
    }
    let needed = config.min_plane_points.max((config.min_plane_fraction * ring.len() as f64).ceil() as usize);
    let planes = ring_planes(ring, threshold, needed, config);
    let found = planes.len();
    let Some((plane, t)) = plane_it_stands_on(object, planes) else {
        return Err(SizeError::NoSupportPlane { points: ring.len(), planes: found, needed });
    };
    let support = SupportPlane {
        normal: plane.normal,
        offset_m: plane.offset,
        ring_points: ring.len(),
        inliers: plane.inliers.len(),
        rms_m: plane.rms,
        threshold_m: t,
        centroid_m: plane.centroid,
        offset_sigma_m: plane.offset_sigma,
        tilt_sigma_rad: plane.tilt_sigma,
    };
    Ok((support, plane))
}

/// Up to three planes in `ring`, each found by RANSAC among the points the
/// earlier ones left, refitted with a widened threshold, of at least `needed`
/// inliers (indices into `ring`) and not seen near grazing; with the inlier
/// distance each ended at.
fn ring_planes(ring: &[Vector3<f64>], threshold: f64, needed: usize, config: &SizeConfig) -> Vec<(PlaneFit, f64)> {
    let mut rng = SplitMix64::new(config.seed);
    let mut remaining: Vec<usize> = (0..ring.len()).collect();
    let mut planes: Vec<(PlaneFit, f64)> = Vec::new();
    for _ in 0..3 {
        if remaining.len() < needed {
            break;
        }
        let pts: Vec<Vector3<f64>> = remaining.iter().map(|&i| ring[i]).collect();
        let Some(plane) = ransac_plane(&pts, threshold, config.ransac_iterations, &mut rng) else {
            break;
        };
        let (mut plane, t) = widen_to_residuals(&pts, plane, threshold);
        if plane.inliers.len() < needed {
            break;
        }
        // Back to indices into `ring`.
        plane.inliers = plane.inliers.iter().map(|&i| remaining[i]).collect();
        let taken: std::collections::HashSet<usize> = plane.inliers.iter().copied().collect();
        remaining.retain(|i| !taken.contains(i));
        let mut incidence: Vec<f64> =
            plane.inliers.iter().map(|&i| plane.normal.dot(&ring[i].normalize()).abs()).collect();
        incidence.sort_by(f64::total_cmp);
        if incidence[incidence.len() / 2] >= MIN_INCIDENCE {
            planes.push((plane, t));
        }
    }
    planes
}

/// Refits `plane` to the points of `pts` within `3.5 rms` of it (between
/// `threshold` and four times it), up to three times while that distance
/// grows; the plane and the distance it ended at.
fn widen_to_residuals(pts: &[Vector3<f64>], mut plane: PlaneFit, threshold: f64) -> (PlaneFit, f64) {
    let mut t = threshold;
    for _ in 0..3 {
        let t_new = (3.5 * plane.rms).clamp(threshold, 4.0 * threshold);
        if t_new <= t {
            break;
        }
        t = t_new;
        let idx: Vec<usize> = (0..pts.len()).filter(|&i| plane.distance(&pts[i]).abs() <= t).collect();
        match least_squares(pts, &idx) {
            Some(p) => plane = p,
            None => break,
        }
    }
    (plane, t)
}

/// Of `planes`, the one `object` stands on: facing it (flipped if need be),
/// with 90% of its points above; one it touches before one it does not, then
/// the most inliers, or else the nearest below it.
fn plane_it_stands_on(object: &[Vector3<f64>], planes: Vec<(PlaneFit, f64)>) -> Option<(PlaneFit, f64)> {
    let mut best: Option<(bool, usize, f64, PlaneFit, f64)> = None;
    for (plane, t) in planes {
        let mut heights: Vec<f64> = object.iter().map(|p| plane.distance(p)).collect();
        heights.sort_by(f64::total_cmp);
        let plane = if heights.is_empty() || heights[heights.len() / 2] >= 0.0 {
            plane
        } else {
            heights = heights.iter().rev().map(|h| -h).collect();
            plane.flipped()
        };
        let above = heights.iter().filter(|&&h| h >= -t).count();
        if heights.is_empty() || (above as f64) < 0.9 * heights.len() as f64 {
            continue;
        }
        let lowest = heights[heights.len() / 100];
        let touching = lowest.abs() <= t;
        let better = match &best {
            None => true,
            Some((bt, bn, bl, _, _)) => match (touching, *bt) {
                (true, false) => true,
                (false, true) => false,
                (true, true) => plane.inliers.len() > *bn,
                (false, false) => lowest.abs() < bl.abs(),
            },
        };
        if better {
            best = Some((touching, plane.inliers.len(), lowest, plane, t));
        }
    }
    best.map(|(_, _, _, plane, t)| (plane, t))
}
