//! Why numbers do not form a rigid transform, and the tolerances that decide it. Apart from
//! `transform.rs` so that the crate's error type, which wraps it, depends on no geometry.

/// How far from 1 a quaternion's norm may be before it is rejected rather
/// than normalised. TUM's `groundtruth.txt` prints each component with 4
/// decimals, so rounding moves the norm by at most 4 x 0.5e-4 = 2e-4; a
/// quaternion further than 1e-3 from unit length is not a rounded rotation
/// but a wrong one (swapped columns, a missing component, a scale).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// How far a rotation matrix may be from orthonormal: the largest entry of
/// `RᵀR - I`. Open3D writes `trajectory.log` with 8 decimals, so each entry
/// is off by at most 5e-9 and `RᵀR - I` by at most about 3 x 2 x 5e-9 =
/// 3e-8; 1e-6 keeps a wide margin while any scale or shear of 0.0001% is
/// refused.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Why numbers do not form a rigid transform.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TransformError {
    /// A NaN or infinite value.
    #[error("{what} has a value that is not a finite number: {values:?}")]
    NotFinite {
        /// Which part (translation, quaternion, matrix).
        what: &'static str,
        /// The values.
        values: Vec<f64>,
    },
    /// A quaternion that is not of unit length (within
    /// [`QUATERNION_NORM_TOLERANCE`]).
    #[error(
        "quaternion (qx, qy, qz, qw) = {q:?} has norm {norm}, not 1 (within {QUATERNION_NORM_TOLERANCE}); \
         give a unit quaternion in the order qx qy qz qw"
    )]
    QuaternionNotUnit {
        /// The quaternion, x y z w.
        q: [f64; 4],
        /// Its norm.
        norm: f64,
    },
    /// A 3x3 block that is not a rotation: not orthonormal, or a reflection.
    #[error(
        "the 3x3 rotation block is not a rotation: largest entry of RᵀR - I is {deviation:e} \
         (at most {ROTATION_TOLERANCE:e} allowed) and det(R) = {det}; a camera pose must be \
         rigid (orthonormal, det +1, no scale)"
    )]
    NotRotation {
        /// Largest `|RᵀR - I|` entry.
        deviation: f64,
        /// Determinant.
        det: f64,
    },
    /// A 4x4 matrix whose last row is not `0 0 0 1`.
    #[error("the last row of a 4x4 rigid transform must be 0 0 0 1, not {row:?}")]
    BottomRow {
        /// The row found.
        row: [f64; 4],
    },
}
