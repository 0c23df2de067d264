//! The coordinate frames outputs are written in besides the camera's: the world frame of a
//! pose file (camera to world per captured frame) and the frame of fixed extrinsics (camera to
//! robot). In seg3d a "frame" alone is an RGB-D capture ([`Frame`](crate::Frame)); a frame of
//! reference is a [`CoordinateFrame`], named by its `frame_id`; a capture's place in a sequence
//! is a [`FramePosition`].

use std::path::Path;

use seg3d_core::RigidTransform;
use seg3d_io::{CameraPoses, Extrinsics, FramePosition, WORLD_FRAME_ID};

use crate::error::{Error, OptionField, Result};
use crate::message;

/// The name outputs give the camera's own frame.
pub const CAMERA_FRAME_ID: &str = "camera";

/// A coordinate frame a captured frame's clouds, centroids and boxes are also written in.
#[derive(Clone, Debug, PartialEq)]
pub struct CoordinateFrame {
    /// Its name (`world`, `base_link`, ...), as written in the files.
    pub frame_id: String,
    /// Camera to it.
    pub camera_to_frame: RigidTransform,
}

/// Where the coordinate frames come from: camera poses and fixed extrinsics.
#[derive(Clone, Debug, Default)]
pub struct PoseSources {
    /// Camera poses per frame (to [`WORLD_FRAME_ID`]).
    pub poses: Option<CameraPoses>,
    /// A fixed camera-to-robot transform.
    pub extrinsics: Option<Extrinsics>,
    /// The largest time difference between a frame and the TUM pose matched to it, seconds.
    pub max_time_difference_s: f64,
}

impl PoseSources {
    /// Reads the pose file and the extrinsics file, either optional (`poses`, `extrinsics`
    /// name them in errors); `max_time_difference_s` must be finite and at least 0.
    pub fn load(poses: Option<&Path>, extrinsics: Option<&Path>, max_time_difference_s: f64) -> Result<PoseSources> {
        if !(max_time_difference_s.is_finite() && max_time_difference_s >= 0.0) {
            return Err(Error::InvalidOption(message![
                OptionField::MaxTimeDifferenceS,
                format!(" {max_time_difference_s} must be a finite number of seconds >= 0"),
            ]));
        }
        let poses = match poses {
            Some(p) => {
                crate::inputs::exists(p, message!["pose file (", OptionField::Poses, ")"])?;
                Some(CameraPoses::from_file(p)?)
            }
            None => None,
        };
        let extrinsics = match extrinsics {
            Some(p) => {
                crate::inputs::exists(p, message!["extrinsics file (", OptionField::Extrinsics, ")"])?;
                let e = Extrinsics::from_file(p)?;
                if e.frame_id == CAMERA_FRAME_ID || (poses.is_some() && e.frame_id == WORLD_FRAME_ID) {
                    return Err(Error::input(format!(
                        "extrinsics file {}: frame_id `{}` is already the name of the {} frame; name the robot's frame \
                         (e.g. base_link)",
                        p.display(),
                        e.frame_id,
                        if e.frame_id == CAMERA_FRAME_ID { "camera's" } else { "pose file's" }
                    )));
                }
                Some(e)
            }
            None => None,
        };
        Ok(PoseSources { poses, extrinsics, max_time_difference_s })
    }

    /// Whether any frame besides the camera's is asked for.
    pub fn is_empty(&self) -> bool {
        self.poses.is_none() && self.extrinsics.is_none()
    }

    /// The target frames of one frame of the input: the world (its pose) then the robot's.
    pub fn frames_of(&self, frame: &FramePosition) -> Result<Vec<CoordinateFrame>> {
        let mut out = Vec::new();
        if let Some(p) = &self.poses {
            let camera_to_frame = p.camera_to_world(frame, self.max_time_difference_s)?;
            out.push(CoordinateFrame { frame_id: WORLD_FRAME_ID.into(), camera_to_frame });
        }
        if let Some(e) = &self.extrinsics {
            out.push(CoordinateFrame { frame_id: e.frame_id.clone(), camera_to_frame: e.camera_to_frame });
        }
        Ok(out)
    }
}
