//! An object's support plane fused over views: each view's plane (fitted by seg3d-lift in
//! the camera frame) moved into the world frame and averaged, weighted by its inliers.

use nalgebra::Vector3;
use seg3d_core::RigidTransform;
use seg3d_lift::SupportPlane;
use serde::{Deserialize, Serialize};

/// A plane in the world frame: `height(x) = normal . x + offset_m`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldPlane {
    /// Unit upward normal.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub normal: Vector3<f64>,
    /// Offset, metres.
    pub offset_m: f64,
}

/// The weighted sum of the views' planes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlaneSum {
    normal: Vector3<f64>,
    offset: f64,
    weight: f64,
}

impl PlaneSum {
    /// Adds one view's camera-frame plane, its camera at `camera_to_world`.
    pub fn add(&mut self, plane: &SupportPlane, camera_to_world: &RigidTransform) {
        let n = camera_to_world.apply_vector(plane.normal);
        let offset = plane.offset_m - n.dot(&camera_to_world.translation());
        let w = plane.inliers.max(1) as f64;
        self.normal += n * w;
        self.offset += offset * w;
        self.weight += w;
    }

    /// Adds another sum (a merged object's).
    pub fn absorb(&mut self, other: &PlaneSum) {
        self.normal += other.normal;
        self.offset += other.offset;
        self.weight += other.weight;
    }

    /// The mean plane; `None` before any view or when the normals cancel.
    pub fn plane(&self) -> Option<WorldPlane> {
        let norm = self.normal.norm();
        if self.weight <= 0.0 || norm < 1e-9 * self.weight {
            return None;
        }
        // The mean of unit normals is shorter than one; its offset scales with it.
        Some(WorldPlane { normal: self.normal / norm, offset_m: self.offset / norm })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(normal: Vector3<f64>, offset_m: f64, inliers: usize) -> SupportPlane {
        SupportPlane {
            normal,
            offset_m,
            ring_points: inliers,
            inliers,
            rms_m: 0.001,
            threshold_m: 0.005,
            centroid_m: Vector3::zeros(),
            offset_sigma_m: 0.0,
            tilt_sigma_rad: 0.0,
        }
    }

    #[test]
    fn a_table_seen_from_two_poses_is_one_world_plane() {
        // The table z = 0.7 (world, z up). Camera A at (0, -1, 1.2) looking along +y, level:
        // camera x = world x, camera y = world -z, camera z = world y.
        let rows = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]];
        let a = RigidTransform::from_rotation(rows, Vector3::new(0.0, -1.0, 1.2)).unwrap();
        // In A's frame world up is camera -y; the camera is 0.5 m above the table.
        let in_a = plane(Vector3::new(0.0, -1.0, 0.0), 0.5, 100);
        // Camera B: the identity pose at (0, 0, 2): up is camera +z, 1.3 m above.
        let b = RigidTransform::from_rotation(
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            Vector3::new(0.0, 0.0, 2.0),
        )
        .unwrap();
        let in_b = plane(Vector3::new(0.0, 0.0, 1.0), 1.3, 300);
        let mut sum = PlaneSum::default();
        sum.add(&in_a, &a);
        sum.add(&in_b, &b);
        let p = sum.plane().unwrap();
        assert!((p.normal - Vector3::z()).norm() < 1e-12, "{}", p.normal);
        assert!((p.offset_m + 0.7).abs() < 1e-12, "{}", p.offset_m);
        assert!(PlaneSum::default().plane().is_none());
    }
}
