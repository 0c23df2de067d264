//! # seg3d-io
//!
//! seg3d's file formats, each reader and writer naming the file in its errors ([`IoError`]):
//! - inputs: colour images ([`read_color`]), depth as 16-bit PNG, float TIFF or `.npy`
//!   ([`read_depth`]), camera intrinsics as seg3d or Open3D JSON or ROS `camera_info` YAML
//!   ([`read_camera`]), masks and 16-bit label images ([`read_mask_png`], [`InstanceLabels`]);
//! - poses: TUM `groundtruth.txt` and Open3D `trajectory.log` ([`CameraPoses`]), fixed
//!   camera-to-robot [`Extrinsics`];
//! - outputs: clouds as PLY ([`write_ply`], [`write_ply_in_frame`]) or PCD ([`write_pcd`]), all
//!   clouds in one labelled `scene.ply` ([`write_scene_ply`]), the per-frame report as JSON
//!   ([`FrameReport`]) and boxes in the layout of ROS 2 `vision_msgs/Detection3DArray`
//!   ([`Detection3DArray`]).
//!
//! No writer replaces an existing file unless asked ([`write_output_file`]).
#![warn(missing_docs)]

mod camera_file;
mod depth_file;
mod detections3d;
mod error;
mod extrinsics;
mod image_file;
mod label_image;
mod npy;
mod output_file;
mod pcd;
mod ply;
mod report;
mod scene_ply;
mod trajectories;

pub use camera_file::{camera_from_json, camera_from_ros_yaml, read_camera};
pub use depth_file::{decode_depth_png, read_depth, read_depth_npy, read_depth_png, read_depth_tiff};
pub use detections3d::{
    BoundingBox3D, Detection3D, Detection3DArray, Header, Object3D, ObjectHypothesis, ObjectHypothesisWithPose, Pose,
    PoseWithCovariance, Quaternion, Time, Xyz,
};
pub use error::{IoError, Result};
pub use extrinsics::Extrinsics;
pub use image_file::{decode_color, read_color, read_mask_png};
pub use label_image::{InstanceLabels, write_mask_png};
pub use output_file::{write_output_file, write_output_with};
pub use pcd::{PcdFormat, write_pcd, write_pcd_to};
pub use ply::{PlyFormat, write_ply, write_ply_in_frame, write_ply_to};
pub use report::{BackgroundReport, FrameReport, InstanceReport};
pub use scene_ply::{ScenePart, scene_parts, write_scene_ply};
pub use trajectories::{
    CameraPoses, DEFAULT_MAX_TIME_DIFFERENCE_S, FramePosition, LogPose, TimedPose, TrajectoryLog, TumTrajectory,
    WORLD_FRAME_ID, timestamp_from_file_name,
};
