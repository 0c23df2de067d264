//! Oriented 3D boxes of any origin: the PCA box today, a support-plane
//! aligned box or any other tomorrow.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::lifter::measure::Obb;
use seg3d_core::RigidTransform;
use seg3d_core::TransformError;

/// A box with a centre, an orientation and a size along its own axes: the
/// box occupies `pose.apply_point(s)` for every `s` with `|s_i| <= size_i / 2`.
/// This is `vision_msgs/BoundingBox3D`'s content (centre pose + size).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    /// Box frame to the frame the box is given in: the rotation's columns
    /// are the box's axes, the translation its centre.
    pub pose: RigidTransform,
    /// Side lengths along the box's axes, metres.
    #[serde(with = "seg3d_core::vec3_serde")]
    pub size: Vector3<f64>,
}

impl OrientedBox {
    /// A box from its centre, its axes (unit, orthogonal, right-handed:
    /// `axes[2] = axes[0] x axes[1]`) and its side lengths along them.
    pub fn new(
        center: Vector3<f64>,
        axes: [Vector3<f64>; 3],
        size: Vector3<f64>,
    ) -> Result<OrientedBox, TransformError> {
        // Rows of the rotation whose columns are the axes.
        let rows = [0, 1, 2].map(|i| [axes[0][i], axes[1][i], axes[2][i]]);
        Ok(OrientedBox { pose: RigidTransform::from_rotation(rows, center)?, size })
    }

    /// The PCA box ([`Obb`]: its axes are right-handed by construction).
    pub fn from_obb(obb: &Obb) -> Result<OrientedBox, TransformError> {
        OrientedBox::new(obb.center, obb.axes, obb.extents)
    }

    /// The centre.
    pub fn center(&self) -> Vector3<f64> {
        self.pose.translation()
    }

    /// The orientation as a unit quaternion `[x, y, z, w]`, `w >= 0`.
    pub fn quaternion(&self) -> [f64; 4] {
        self.pose.quaternion()
    }

    /// The same box in another frame: `to_frame` maps this box's frame to it.
    pub fn transformed(&self, to_frame: &RigidTransform) -> OrientedBox {
        OrientedBox { pose: to_frame.compose(&self.pose), size: self.size }
    }
}
