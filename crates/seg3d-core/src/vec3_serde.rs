//! Serde for [`Vector3<f64>`] fields as `[x, y, z]`, the layout the outputs have always had,
//! without nalgebra's `serde-serialize` feature (which would turn on `num-complex/serde`, and
//! with it rebuild the tensor backends that share that crate). Use as
//! `#[serde(with = "seg3d_core::vec3_serde")]`; [`rows3`] and [`rows4`] do the same for arrays
//! of vectors (`[[x, y, z], ...]`).

use nalgebra::Vector3;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Writes `v` as `[x, y, z]`.
pub fn serialize<S: Serializer>(v: &Vector3<f64>, s: S) -> Result<S::Ok, S::Error> {
    [v.x, v.y, v.z].serialize(s)
}

/// Reads `[x, y, z]`.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vector3<f64>, D::Error> {
    <[f64; 3]>::deserialize(d).map(Vector3::from)
}

/// Three vectors as `[[x, y, z], [x, y, z], [x, y, z]]`.
pub mod rows3 {
    use super::*;

    /// Writes the vectors in order.
    pub fn serialize<S: Serializer>(v: &[Vector3<f64>; 3], s: S) -> Result<S::Ok, S::Error> {
        v.map(|a| [a.x, a.y, a.z]).serialize(s)
    }

    /// Reads three `[x, y, z]`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[Vector3<f64>; 3], D::Error> {
        <[[f64; 3]; 3]>::deserialize(d).map(|a| a.map(Vector3::from))
    }
}

/// Four vectors as `[[x, y, z], ...]`.
pub mod rows4 {
    use super::*;

    /// Writes the vectors in order.
    pub fn serialize<S: Serializer>(v: &[Vector3<f64>; 4], s: S) -> Result<S::Ok, S::Error> {
        v.map(|a| [a.x, a.y, a.z]).serialize(s)
    }

    /// Reads four `[x, y, z]`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[Vector3<f64>; 4], D::Error> {
        <[[f64; 3]; 4]>::deserialize(d).map(|a| a.map(Vector3::from))
    }
}
