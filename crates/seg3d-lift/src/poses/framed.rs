//! Measurements of a cloud expressed in another frame (world, robot), with
//! the frame's name attached so that no output is ambiguous about it.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::lifter::measure::{Aabb, Obb, measure};
use seg3d_core::PointCloud;
use seg3d_core::RigidTransform;

/// A cloud's centroid and boxes in a named frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramedMeasurements {
    /// The frame the values are in (`world`, `base_link`, ...).
    pub frame_id: String,
    /// Mean of the points, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub centroid: Vector3<f64>,
    /// Axis-aligned bounds along this frame's axes (of the transformed
    /// points, so not the camera-frame box's corners).
    pub aabb: Aabb,
    /// The camera-frame PCA box moved into this frame (PCA commutes with
    /// rigid motions: the same box, here).
    pub obb: Obb,
}

/// Measures `cloud` (camera frame) in the frame that `camera_to_frame` maps
/// into; `None` for an empty cloud.
pub fn measure_in_frame(
    cloud: &PointCloud,
    camera_to_frame: &RigidTransform,
    frame_id: impl Into<String>,
) -> Option<FramedMeasurements> {
    let m = measure(cloud)?;
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for p in cloud.points() {
        let q = camera_to_frame.apply_point(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        for k in 0..3 {
            min[k] = min[k].min(q[k]);
            max[k] = max[k].max(q[k]);
        }
    }
    Some(FramedMeasurements {
        frame_id: frame_id.into(),
        centroid: camera_to_frame.apply_point(m.centroid),
        aabb: Aabb { min: Vector3::from(min), max: Vector3::from(max) },
        obb: m.obb.transformed(camera_to_frame),
    })
}
