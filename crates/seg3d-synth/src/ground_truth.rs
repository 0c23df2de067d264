//! The ground-truth JSON written next to each scene's images: the camera, its pose, the table
//! plane, and per object its label value, class, true dimensions, pose and visibility.
//!
//! Frames: "world" is z up with the floor at z = 0 (see [`crate::scene`]); "camera" is
//! seg3d-lift's (x right, y down, z forward, metres), the frame lifted clouds are in.
//!
//! Comparing with seg3d-lift's measurements: `Obb::extents` are sorted by decreasing spread;
//! `extents_sorted_m` are the object's true dimensions in that order, what the PCA box of a
//! cloud covering the whole object would report. A camera sees only the front of an object, so
//! a lifted cloud's extents are those of its visible surface: compare only what the view can
//! show (see the crate's tests).

use seg3d_core::Camera;
use seg3d_core::nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::classes::{Diameter, Dimensions, ObjectClass};
use crate::exact::{apply, mat_mul, rows};
use crate::noise::NoiseConfig;
use crate::render::Render;
use crate::scene::Scene;
use crate::shapes::Primitive;

/// The format tag of [`GroundTruth::format`].
pub const FORMAT: &str = "seg3d-synth ground truth 1";

/// The file names of one scene, relative to its folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Files {
    /// 8-bit RGB PNG.
    pub color: String,
    /// 16-bit PNG, `camera.depth_scale` units per metre along the optical axis, 0 = no depth.
    pub depth: String,
    /// 16-bit PNG, 0 = background, `id` = that object (what `seg3d lift --labels` reads).
    pub labels: String,
    /// seg3d's camera JSON.
    pub camera: String,
}

/// Where the camera is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraPoseGt {
    /// Centre of projection, world frame, metres.
    pub position_world_m: [f64; 3],
    /// World-to-camera rotation, row-major (rows: the camera's x, y, z axes in the world).
    pub rotation_world_to_camera: [[f64; 3]; 3],
    /// The point the optical axis goes through, world frame (on the table top).
    pub target_world_m: [f64; 3],
    /// Camera-to-target distance, metres.
    pub distance_m: f64,
    /// Azimuth around the table's front (-y) side, degrees.
    pub azimuth_deg: f64,
    /// Elevation above the table plane, degrees.
    pub elevation_deg: f64,
}

/// The table top, a plane `normal · X = offset_m` in the camera frame (within `size_m`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableGt {
    /// Height of the top above the floor, metres.
    pub height_m: f64,
    /// Size of the top (world x, world y), metres.
    pub size_m: [f64; 2],
    /// Unit normal of the top (pointing up), camera frame.
    pub plane_normal_camera: [f64; 3],
    /// Offset of the plane along the normal, camera frame, metres.
    pub plane_offset_m: f64,
}

/// Where an object is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseGt {
    /// Centre of the base (resting on the table), world frame, metres.
    pub base_world_m: [f64; 3],
    /// Rotation about the vertical axis, degrees.
    pub yaw_deg: f64,
    /// Local-to-world rotation, row-major; its columns are the width, depth and height axes.
    pub rotation_world: [[f64; 3]; 3],
    /// Centre of the object's full bounding box, camera frame, metres.
    pub center_camera_m: [f64; 3],
    /// Local-to-camera rotation, row-major; its columns are the width, depth and height axes
    /// in the camera frame.
    pub rotation_camera: [[f64; 3]; 3],
}

/// One object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectGt {
    /// Its value in the label image (1-based, in order).
    pub id: u16,
    /// Class name.
    pub class: ObjectClass,
    /// True dimensions, metres (width along local x, depth along local y, height vertical).
    pub dimensions_m: Dimensions,
    /// A clock's diameter and which dimensions it spans ([`ObjectClass::diameter`]); absent
    /// for the other classes (a cup's or a bottle's diameter is its width and its depth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<Diameter>,
    /// The dimensions in decreasing order (comparable with `Obb::extents`).
    pub extents_sorted_m: [f64; 3],
    /// Pose.
    pub pose: PoseGt,
    /// The shape, local frame (z up, origin at the base centre).
    pub shape: Vec<Primitive>,
    /// Pixels labelled with this object.
    pub visible_px: usize,
    /// Pixels where it is in front of the room and table (hidden by other objects or not).
    pub unoccluded_px: usize,
    /// `1 - visible_px / unoccluded_px`: the share hidden by other objects.
    pub occlusion: f64,
    /// The visible mask touches the image border (the object may extend beyond it).
    pub truncated: bool,
    /// Bounding box of the visible mask `[x0, y0, x1, y1]`, pixel edges (`x1`, `y1` exclusive).
    pub bbox_px: [u32; 4],
}

/// The ground truth of one scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// [`FORMAT`].
    pub format: String,
    /// The seed the scene was generated from.
    pub seed: u64,
    /// The scene's index in the seed's sequence.
    pub index: u64,
    /// The scene's files.
    pub files: Files,
    /// Intrinsics (as in the camera file).
    pub camera: Camera,
    /// Extrinsics.
    pub camera_pose: CameraPoseGt,
    /// The table top.
    pub table: TableGt,
    /// Light position, world frame, metres.
    pub light_world_m: [f64; 3],
    /// The sensor noise applied to depth and colour, if any.
    pub noise: Option<NoiseConfig>,
    /// Class names in label order: `seg3d lift --labels labels.png --class-names` takes them.
    pub class_names: Vec<String>,
    /// The objects, in label order.
    pub objects: Vec<ObjectGt>,
}

/// The standard file names.
pub fn files() -> Files {
    Files {
        color: "color.png".into(),
        depth: "depth.png".into(),
        labels: "labels.png".into(),
        camera: "camera.json".into(),
    }
}

impl GroundTruth {
    /// The ground truth of `scene` as `render` shows it.
    pub fn new(scene: &Scene, render: &Render, seed: u64, index: u64, noise: Option<NoiseConfig>) -> GroundTruth {
        let pose = &scene.pose;
        let up = apply(&pose.rotation, &Vector3::new(0.0, 0.0, 1.0));
        let on_top = pose.to_camera(scene.target);
        let (w, h) = (scene.camera.width, scene.camera.height);
        let objects = scene
            .objects
            .iter()
            .zip(&render.stats)
            .map(|(o, s)| {
                let bbox = s.bbox.unwrap_or([0, 0, 0, 0]);
                ObjectGt {
                    id: o.id,
                    class: o.class,
                    dimensions_m: o.dims,
                    diameter: o.class.diameter(&o.primitives),
                    extents_sorted_m: o.dims.sorted_extents(),
                    pose: PoseGt {
                        base_world_m: o.position.into(),
                        yaw_deg: o.yaw_deg,
                        rotation_world: rows(&o.rotation),
                        center_camera_m: pose.to_camera(o.center()).into(),
                        rotation_camera: rows(&mat_mul(&pose.rotation, &o.rotation)),
                    },
                    shape: o.primitives.clone(),
                    visible_px: s.visible_px,
                    unoccluded_px: s.unoccluded_px,
                    occlusion: s.occlusion(),
                    truncated: s.truncated(w, h),
                    bbox_px: bbox,
                }
            })
            .collect();
        GroundTruth {
            format: FORMAT.into(),
            seed,
            index,
            files: files(),
            camera: scene.camera.clone(),
            camera_pose: CameraPoseGt {
                position_world_m: pose.position.into(),
                rotation_world_to_camera: rows(&pose.rotation),
                target_world_m: scene.target.into(),
                distance_m: scene.distance_m,
                azimuth_deg: scene.azimuth_deg,
                elevation_deg: scene.elevation_deg,
            },
            table: TableGt {
                height_m: scene.table.height,
                size_m: scene.table.size,
                plane_normal_camera: up.into(),
                plane_offset_m: up.dot(&on_top),
            },
            light_world_m: scene.light.position.into(),
            noise,
            class_names: scene.objects.iter().map(|o| o.class.name().to_string()).collect(),
            objects,
        }
    }

    /// Pretty-printed JSON.
    pub fn to_json(&self) -> crate::Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Parses the JSON.
    pub fn from_json(text: &str) -> crate::Result<GroundTruth> {
        Ok(serde_json::from_str(text)?)
    }
}
