//! Measurements of the visible surface: centroid, median depth, axis-aligned
//! and PCA-oriented bounding boxes of the points the camera sees (the
//! *visible-surface box*). An object's size is [`ObjectSize`](crate::ObjectSize).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use seg3d_core::{PointCloud, RigidTransform};

/// Axis-aligned bounds in the camera frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Smallest x, y, z.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub min: Vector3<f64>,
    /// Largest x, y, z.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub max: Vector3<f64>,
}

/// An oriented bounding box from principal component analysis.
///
/// `axes[i]` is the unit eigenvector of the points' covariance with the
/// i-th largest eigenvalue (so `axes[0]` is the direction of greatest
/// spread); `axes[2] = axes[0] x axes[1]` (right-handed), and `axes[0]`,
/// `axes[1]` point towards their largest-magnitude component's positive
/// side, so the result is deterministic. `extents[i]` is `max - min` of the
/// points projected on `axes[i]`, metres, and `center` the middle of those
/// ranges. The box holds the *visible* surface only: a depth camera sees
/// the front of an object, so the extent along the viewing direction is the
/// depth of the visible surface, not of the object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obb {
    /// Box centre, camera frame, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub center: Vector3<f64>,
    /// Unit axes, largest spread first.
    #[serde(with = "seg3d_core::vec3_serde::rows3")]
    pub axes: [Vector3<f64>; 3],
    /// Side lengths along `axes`, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub extents: Vector3<f64>,
}

impl Obb {
    /// This box moved by `t`: its centre as a point, its axes as directions (the extents are
    /// unchanged by a rigid motion).
    pub fn transformed(&self, t: &RigidTransform) -> Obb {
        Obb { center: t.apply_point(self.center), axes: self.axes.map(|a| t.apply_vector(a)), extents: self.extents }
    }
}

/// Measurements of one cloud.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurements {
    /// Number of points.
    pub point_count: usize,
    /// Mean of the points, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub centroid: Vector3<f64>,
    /// Median z, metres (mean of the two middle values for an even count).
    pub median_depth_m: f64,
    /// Axis-aligned bounds of the visible surface.
    pub aabb: Aabb,
    /// PCA-oriented box of the visible surface (the visible-surface box; not
    /// the object's size, see [`ObjectSize`](crate::ObjectSize)).
    pub obb: Obb,
}

/// Measures a cloud; `None` when it is empty.
pub fn measure(cloud: &PointCloud) -> Option<Measurements> {
    let mut scratch = Vec::new();
    measure_points(cloud.points(), &mut scratch)
}

pub(crate) fn measure_points(points: &[[f32; 3]], scratch: &mut Vec<f32>) -> Option<Measurements> {
    if points.is_empty() {
        return None;
    }
    let n = points.len() as f64;
    let mut sum = Vector3::zeros();
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for p in points {
        let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        sum += v;
        for i in 0..3 {
            min[i] = min[i].min(v[i]);
            max[i] = max[i].max(v[i]);
        }
    }
    let c = sum / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = Vector3::new(p[0] as f64 - c.x, p[1] as f64 - c.y, p[2] as f64 - c.z);
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mut axes = [Vector3::zeros(); 3];
    for (k, &i) in order.iter().take(2).enumerate() {
        let mut a: Vector3<f64> = eig.eigenvectors.column(i).into_owned().normalize();
        let imax = a.iamax();
        if a[imax] < 0.0 {
            a = -a;
        }
        axes[k] = a;
    }
    axes[2] = axes[0].cross(&axes[1]).normalize();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        let d = Vector3::new(p[0] as f64 - c.x, p[1] as f64 - c.y, p[2] as f64 - c.z);
        for k in 0..3 {
            let t = d.dot(&axes[k]);
            lo[k] = lo[k].min(t);
            hi[k] = hi[k].max(t);
        }
    }
    let mut center = c;
    for k in 0..3 {
        center += axes[k] * ((lo[k] + hi[k]) / 2.0);
    }
    scratch.clear();
    scratch.extend(points.iter().map(|p| p[2]));
    let median_depth_m = crate::lifter::outlier_filter::median_in_place(scratch) as f64;
    Some(Measurements {
        point_count: points.len(),
        centroid: c,
        median_depth_m,
        aabb: Aabb { min: Vector3::from(min), max: Vector3::from(max) },
        obb: Obb { center, axes, extents: Vector3::new(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) },
    })
}
