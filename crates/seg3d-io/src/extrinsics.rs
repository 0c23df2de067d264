//! A fixed camera-to-robot (or any other frame) transform, read from JSON.
//!
//! The file names the target frame and gives the transform that maps camera
//! points (x right, y down, z forward, metres: the optical frame) into it,
//! `p_frame = R p_camera + t`, either as a translation and a unit quaternion
//! (what `ros2 run tf2_ros tf2_echo <frame_id> <camera_optical_frame>` prints):
//!
//! ```json
//! { "frame_id": "base_link",
//!   "translation_m": [0.10, 0.0, 0.45],
//!   "quaternion_xyzw": [-0.5, 0.5, -0.5, 0.5] }
//! ```
//!
//! or as a 4x4 homogeneous matrix, rows:
//!
//! ```json
//! { "frame_id": "base_link",
//!   "matrix": [[0, 0, 1, 0.10], [-1, 0, 0, 0.0], [0, -1, 0, 0.45], [0, 0, 0, 1]] }
//! ```
//!
//! (Both examples are the same camera: looking along the robot's x axis,
//! 10 cm ahead of and 45 cm above `base_link`.) Unknown fields are an error.

use std::path::Path;

use serde::Deserialize;

use crate::error::{IoError, Result};
use seg3d_core::RigidTransform;
use seg3d_core::nalgebra::Vector3;

/// A fixed transform from the camera frame into a named frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Extrinsics {
    /// The target frame's name, as written in outputs (e.g. `base_link`).
    pub frame_id: String,
    /// Camera to that frame.
    pub camera_to_frame: RigidTransform,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExtrinsics {
    frame_id: String,
    translation_m: Option<[f64; 3]>,
    quaternion_xyzw: Option<[f64; 4]>,
    matrix: Option<[[f64; 4]; 4]>,
}

impl Extrinsics {
    /// Reads an extrinsics file (see the module docs).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Extrinsics> {
        let path = path.as_ref();
        let text =
            std::fs::read_to_string(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
        Extrinsics::parse(&text, path)
    }

    /// Parses the JSON text of an extrinsics file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Extrinsics> {
        let err = |location: &str, message: String| IoError::PoseFile {
            path: path.to_path_buf(),
            location: location.into(),
            message,
        };
        let raw: RawExtrinsics = serde_json::from_str(text).map_err(|e| {
            err(
                "JSON",
                format!(
                    "{e}; expected {{\"frame_id\", \"translation_m\": [x, y, z], \"quaternion_xyzw\": [x, y, z, w]}} \
                     or {{\"frame_id\", \"matrix\": 4 rows of 4}}"
                ),
            )
        })?;
        if raw.frame_id.trim().is_empty() {
            return Err(err("field \"frame_id\"", "is empty; name the frame the camera is mounted in".into()));
        }
        let invalid = |location: &str| {
            let location = location.to_string();
            move |source| IoError::InvalidPose { path: path.to_path_buf(), location, source }
        };
        let camera_to_frame = match (raw.translation_m, raw.quaternion_xyzw, raw.matrix) {
            (Some(t), Some(q), None) => {
                RigidTransform::from_quaternion(Vector3::from(t), q).map_err(invalid("field \"quaternion_xyzw\""))?
            }
            (None, None, Some(m)) => RigidTransform::from_matrix(m).map_err(invalid("field \"matrix\""))?,
            _ => {
                return Err(err(
                    "fields",
                    "give either \"translation_m\" and \"quaternion_xyzw\", or \"matrix\" alone".into(),
                ));
            }
        };
        Ok(Extrinsics { frame_id: raw.frame_id, camera_to_frame })
    }
}
