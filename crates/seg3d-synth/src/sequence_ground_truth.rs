//! The ground truth of a sequence folder (`ground_truth.json`): how it was made (seed, index,
//! path and its parameters, noise, pose error), the camera, the table and the objects in the
//! world frame, and per frame its file, its true camera-to-world pose and what it shows of
//! each object.
//!
//! World frame: z up, the floor at z = 0, the table centred on the origin (see
//! [`crate::scene`]). Camera frame: x right, y down, z forward (seg3d-lift's); a pose maps it
//! to the world, `X_world = R · X_camera + t`.

use seg3d_core::Camera;
use serde::{Deserialize, Serialize};

use crate::camera_path::CameraPath;
use crate::classes::{Diameter, Dimensions, ObjectClass};
use crate::error::{Result, SynthError};
use crate::exact::{quaternion_xyzw, rows};
use crate::noise::NoiseConfig;
use crate::pose_error::{CameraToWorld, PoseErrorConfig};
use crate::render::Render;
use crate::sequence::{Sequence, camera_to_world};
use crate::shapes::Primitive;

/// The format tag of [`SequenceGroundTruth::format`].
pub const SEQUENCE_FORMAT: &str = "seg3d-synth sequence ground truth 1";

/// A camera-to-world pose, as matrix and as TUM quaternion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseWorldGt {
    /// Camera centre, world frame, metres (TUM's `tx ty tz`).
    pub position_world_m: [f64; 3],
    /// Camera-to-world rotation, row-major (its columns are the camera's axes in the world).
    pub rotation_camera_to_world: [[f64; 3]; 3],
    /// The same rotation as a unit quaternion `[qx, qy, qz, qw]`, `qw >= 0` (TUM's order).
    pub quaternion_xyzw: [f64; 4],
}

impl From<&CameraToWorld> for PoseWorldGt {
    fn from(p: &CameraToWorld) -> PoseWorldGt {
        PoseWorldGt {
            position_world_m: p.position.into(),
            rotation_camera_to_world: rows(&p.rotation),
            quaternion_xyzw: quaternion_xyzw(&p.rotation),
        }
    }
}

/// The table: its top is the plane z = `height_m` of the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldTableGt {
    /// Height of the top above the floor, metres.
    pub height_m: f64,
    /// Size of the top (world x, world y), metres, centred on the origin.
    pub size_m: [f64; 2],
}

/// One object, world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldObjectGt {
    /// Its value in every frame's label image.
    pub id: u16,
    /// Class name.
    pub class: ObjectClass,
    /// True dimensions, metres (width along local x, depth along local y, height vertical).
    pub dimensions_m: Dimensions,
    /// A clock's diameter ([`ObjectClass::diameter`]); absent for the other classes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<Diameter>,
    /// The dimensions in decreasing order (comparable with `Obb::extents`).
    pub extents_sorted_m: [f64; 3],
    /// Centre of the base (resting on the table), world frame, metres.
    pub base_world_m: [f64; 3],
    /// Centre of the full bounding box, world frame, metres.
    pub center_world_m: [f64; 3],
    /// Rotation about the vertical axis, degrees.
    pub yaw_deg: f64,
    /// Local-to-world rotation, row-major; its columns are the width, depth and height axes.
    pub rotation_world: [[f64; 3]; 3],
    /// The shape, local frame (z up, origin at the base centre).
    pub shape: Vec<Primitive>,
}

/// What one frame shows of one object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameObjectGt {
    /// The object's id.
    pub id: u16,
    /// Pixels labelled with it.
    pub visible_px: usize,
    /// Pixels where it is in front of the room and table (hidden by other objects or not).
    pub unoccluded_px: usize,
    /// `1 - visible_px / unoccluded_px`: the share hidden by other objects.
    pub occlusion: f64,
    /// The visible mask touches the image border.
    pub truncated: bool,
    /// Bounding box of the visible mask `[x0, y0, x1, y1]`, pixel edges (`x1`, `y1` exclusive).
    pub bbox_px: [u32; 4],
}

/// One frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameGt {
    /// Frame number, from 0; also its timestamp in `poses.txt`.
    pub index: u32,
    /// The file name in `color/`, `depth/` and `labels/` (`000007.png`).
    pub file_name: String,
    /// The true pose the frame was rendered from.
    pub camera_to_world: PoseWorldGt,
    /// The pose written to `poses.txt` when it has pose error (absent otherwise: the true one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub written_camera_to_world: Option<PoseWorldGt>,
    /// The point looked at, world frame.
    pub look_at_world_m: [f64; 3],
    /// Distance from the path's target, metres.
    pub distance_m: f64,
    /// Azimuth about the path's target, degrees.
    pub azimuth_deg: f64,
    /// Elevation above the table plane, degrees.
    pub elevation_deg: f64,
    /// The objects with at least one visible pixel, in id order.
    pub objects: Vec<FrameObjectGt>,
}

/// The ground truth of one sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceGroundTruth {
    /// [`SEQUENCE_FORMAT`].
    pub format: String,
    /// The seed.
    pub seed: u64,
    /// The sequence's (and its scene's) index.
    pub index: u64,
    /// The camera path and its parameters.
    pub path: CameraPath,
    /// The sensor noise of every frame, if any.
    pub noise: Option<NoiseConfig>,
    /// The error on the written poses, if any (then `poses_true.txt` holds the true ones).
    pub pose_error: Option<PoseErrorConfig>,
    /// Intrinsics (as in `camera.json`).
    pub camera: Camera,
    /// The table.
    pub table: WorldTableGt,
    /// Light position, world frame, metres.
    pub light_world_m: [f64; 3],
    /// Class names in id order (`seg3d lift --class-names`).
    pub class_names: Vec<String>,
    /// The objects, in id order, world frame.
    pub objects: Vec<WorldObjectGt>,
    /// In an occluded sequence, the id of the object hidden by at least 30 % in every frame
    /// that shows it (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluded_target: Option<u16>,
    /// In an occluded sequence, the ids of the two objects that hide it (absent otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub occluders: Vec<u16>,
    /// The frames, in order.
    pub frames: Vec<FrameGt>,
}

/// The file name of frame `frame` (six digits, so sorted order is frame order).
pub fn frame_file_name(frame: u32) -> String {
    format!("{frame:06}.png")
}

impl FrameGt {
    /// Frame `frame` of `seq` as `render` shows it.
    pub fn new(seq: &Sequence, frame: u32, render: &Render) -> FrameGt {
        let (w, h) = (render.width, render.height);
        let p = &seq.poses[frame as usize];
        let objects = seq
            .scene
            .objects
            .iter()
            .zip(&render.stats)
            .filter(|(_, s)| s.visible_px > 0)
            .map(|(o, s)| FrameObjectGt {
                id: o.id,
                visible_px: s.visible_px,
                unoccluded_px: s.unoccluded_px,
                occlusion: s.occlusion(),
                truncated: s.truncated(w, h),
                bbox_px: s.bbox.unwrap_or([0, 0, 0, 0]),
            })
            .collect();
        FrameGt {
            index: frame,
            file_name: frame_file_name(frame),
            camera_to_world: (&camera_to_world(p)).into(),
            written_camera_to_world: seq.config.pose_error.map(|_| (&seq.written[frame as usize]).into()),
            look_at_world_m: p.look_at.into(),
            distance_m: p.distance_m,
            azimuth_deg: p.azimuth_deg,
            elevation_deg: p.elevation_deg,
            objects,
        }
    }
}

impl SequenceGroundTruth {
    /// The ground truth of `seq` with its rendered frames' records.
    pub fn new(seq: &Sequence, frames: Vec<FrameGt>) -> SequenceGroundTruth {
        let s = &seq.scene;
        let objects = s
            .objects
            .iter()
            .map(|o| WorldObjectGt {
                id: o.id,
                class: o.class,
                dimensions_m: o.dims,
                diameter: o.class.diameter(&o.primitives),
                extents_sorted_m: o.dims.sorted_extents(),
                base_world_m: o.position.into(),
                center_world_m: o.center().into(),
                yaw_deg: o.yaw_deg,
                rotation_world: rows(&o.rotation),
                shape: o.primitives.clone(),
            })
            .collect();
        SequenceGroundTruth {
            format: SEQUENCE_FORMAT.into(),
            seed: seq.seed,
            index: seq.index,
            path: seq.path.clone(),
            noise: seq.config.noise,
            pose_error: seq.config.pose_error,
            camera: s.camera.clone(),
            table: WorldTableGt { height_m: s.table.height, size_m: s.table.size },
            light_world_m: s.light.position.into(),
            class_names: s.objects.iter().map(|o| o.class.name().to_string()).collect(),
            objects,
            occluded_target: seq.occlusion.map(|o| o.target),
            occluders: seq.occlusion.map_or_else(Vec::new, |o| o.occluders.to_vec()),
            frames,
        }
    }

    /// Pretty-printed JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Parses the JSON; a document of another format is refused ([`SynthError::Format`]).
    pub fn from_json(text: &str) -> Result<SequenceGroundTruth> {
        #[derive(Deserialize)]
        struct Tag {
            format: Option<String>,
        }
        let tag: Tag = serde_json::from_str(text)?;
        match tag.format.as_deref() {
            Some(SEQUENCE_FORMAT) => Ok(serde_json::from_str(text)?),
            other => {
                Err(SynthError::Format { found: other.unwrap_or("(none)").to_string(), expected: SEQUENCE_FORMAT })
            }
        }
    }
}
