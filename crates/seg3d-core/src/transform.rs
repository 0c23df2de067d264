//! Rigid transforms (rotation + translation) between coordinate frames.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::cloud::PointCloud;
use crate::transform_error::{QUATERNION_NORM_TOLERANCE, ROTATION_TOLERANCE, TransformError};

/// A rigid transform `p' = R p + t` (metres): for a pose, it maps points of
/// the child frame (the camera's) to the parent frame (world, robot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidTransform {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
}

fn finite(what: &'static str, values: &[f64]) -> Result<(), TransformError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(TransformError::NotFinite { what, values: values.to_vec() })
    }
}

impl RigidTransform {
    /// The identity.
    pub fn identity() -> RigidTransform {
        RigidTransform { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// From a rotation matrix (rows) and a translation; the rotation must be
    /// orthonormal within [`ROTATION_TOLERANCE`] with determinant +1. It is
    /// used as given (not re-orthonormalised), as Open3D uses it.
    pub fn from_rotation(rows: [[f64; 3]; 3], translation: Vector3<f64>) -> Result<RigidTransform, TransformError> {
        finite("rotation", rows.as_flattened())?;
        finite("translation", translation.as_slice())?;
        let r = Matrix3::from_fn(|i, j| rows[i][j]);
        let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
        let det = r.determinant();
        if deviation > ROTATION_TOLERANCE || det <= 0.0 {
            return Err(TransformError::NotRotation { deviation, det });
        }
        Ok(RigidTransform { rotation: r, translation })
    }

    /// From a 4x4 homogeneous matrix (rows), as `trajectory.log` holds it.
    pub fn from_matrix(m: [[f64; 4]; 4]) -> Result<RigidTransform, TransformError> {
        finite("matrix", m.as_flattened())?;
        // The bottom row is printed, not computed: anything but 0 0 0 1 (to print precision) is
        // a projective or mis-ordered matrix.
        let expected = [0.0, 0.0, 0.0, 1.0];
        if m[3].iter().zip(expected).any(|(a, b)| (a - b).abs() > ROTATION_TOLERANCE) {
            return Err(TransformError::BottomRow { row: m[3] });
        }
        let rows = [0, 1, 2].map(|i| [m[i][0], m[i][1], m[i][2]]);
        RigidTransform::from_rotation(rows, Vector3::new(m[0][3], m[1][3], m[2][3]))
    }

    /// From a translation and a quaternion `[qx, qy, qz, qw]` (TUM's order),
    /// which must have unit norm within [`QUATERNION_NORM_TOLERANCE`]; it is
    /// normalised before use.
    pub fn from_quaternion(translation: Vector3<f64>, q: [f64; 4]) -> Result<RigidTransform, TransformError> {
        finite("translation", translation.as_slice())?;
        finite("quaternion", &q)?;
        let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(TransformError::QuaternionNotUnit { q, norm });
        }
        let [x, y, z, w] = q.map(|c| c / norm);
        #[rustfmt::skip]
        let r = Matrix3::new(
            1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z),       2.0 * (x * z + w * y),
            2.0 * (x * y + w * z),       1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y),       2.0 * (y * z + w * x),       1.0 - 2.0 * (x * x + y * y),
        );
        Ok(RigidTransform { rotation: r, translation })
    }

    /// The rotation, rows.
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        [0, 1, 2].map(|i| [self.rotation[(i, 0)], self.rotation[(i, 1)], self.rotation[(i, 2)]])
    }

    /// The translation, metres.
    pub fn translation(&self) -> Vector3<f64> {
        self.translation
    }

    /// The 4x4 homogeneous matrix, rows.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let r = self.rotation();
        let t = self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t.x],
            [r[1][0], r[1][1], r[1][2], t.y],
            [r[2][0], r[2][1], r[2][2], t.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// The rotation as a unit quaternion `[qx, qy, qz, qw]` with `qw >= 0`.
    pub fn quaternion(&self) -> [f64; 4] {
        rotation_quaternion(&self.rotation)
    }

    /// The inverse transform (`Rᵀ, -Rᵀ t`).
    pub fn inverse(&self) -> RigidTransform {
        let rt = self.rotation.transpose();
        RigidTransform { rotation: rt, translation: -(rt * self.translation) }
    }

    /// `self ∘ inner`: applies `inner`, then `self` (e.g. `robot_from_world.compose(&world_from_camera)`).
    pub fn compose(&self, inner: &RigidTransform) -> RigidTransform {
        RigidTransform {
            rotation: self.rotation * inner.rotation,
            translation: self.rotation * inner.translation + self.translation,
        }
    }

    /// Maps a point.
    pub fn apply_point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// Rotates a direction (no translation).
    pub fn apply_vector(&self, v: Vector3<f64>) -> Vector3<f64> {
        self.rotation * v
    }

    /// Maps every point of a cloud (computed in f64, stored as f32); colours
    /// and source pixels are kept.
    pub fn apply_cloud(&self, cloud: &PointCloud) -> PointCloud {
        cloud.map_points(|p| {
            let q = self.apply_point(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            [q[0] as f32, q[1] as f32, q[2] as f32]
        })
    }
}

/// A rotation matrix's unit quaternion `[x, y, z, w]`, `w >= 0`.
pub(crate) fn rotation_quaternion(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.i, s * q.j, s * q.k, s * q.w]
}

/// The serialised form: rows of the rotation and the translation.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTransform {
    rotation: [[f64; 3]; 3],
    translation: [f64; 3],
}

impl Serialize for RigidTransform {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        RawTransform { rotation: self.rotation(), translation: self.translation.into() }.serialize(s)
    }
}

impl<'de> Deserialize<'de> for RigidTransform {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<RigidTransform, D::Error> {
        let raw = RawTransform::deserialize(d)?;
        RigidTransform::from_rotation(raw.rotation, Vector3::from(raw.translation)).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_matrix_inverse_and_errors() {
        // 90 degrees about z: x -> y, y -> -x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let t = RigidTransform::from_quaternion(Vector3::new(1.0, 2.0, 3.0), [0.0, 0.0, h, h]).unwrap();
        let p = t.apply_point(Vector3::x());
        // Each entry of R is within a few ulp of 0 or 1 (2 h² = 1 - 1e-16).
        for (a, b) in p.iter().zip([1.0, 3.0, 3.0]) {
            assert!((a - b).abs() < 1e-15, "{p:?}");
        }
        let back = t.inverse().apply_point(p);
        for (a, b) in back.iter().zip([1.0, 0.0, 0.0]) {
            assert!((a - b).abs() < 1e-15, "{back:?}");
        }
        let q = t.quaternion();
        for (a, b) in q.iter().zip([0.0, 0.0, h, h]) {
            assert!((a - b).abs() < 1e-15, "{q:?}");
        }
        assert!(matches!(
            RigidTransform::from_quaternion(Vector3::zeros(), [0.0, 0.0, 0.0, 2.0]),
            Err(TransformError::QuaternionNotUnit { norm, .. }) if norm == 2.0
        ));
        assert!(matches!(
            RigidTransform::from_quaternion(Vector3::zeros(), [f64::NAN, 0.0, 0.0, 1.0]),
            Err(TransformError::NotFinite { what: "quaternion", .. })
        ));
        let scaled = [[1.001, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        assert!(matches!(RigidTransform::from_matrix(scaled), Err(TransformError::NotRotation { .. })));
        let mirror = [[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        assert!(
            matches!(RigidTransform::from_matrix(mirror), Err(TransformError::NotRotation { det, .. }) if det == -1.0)
        );
        let projective = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.5, 1.0]];
        assert!(matches!(RigidTransform::from_matrix(projective), Err(TransformError::BottomRow { .. })));
    }
}
