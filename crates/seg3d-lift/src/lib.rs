//! # seg3d-lift
//!
//! The 3D lifting stage of seg3d: an aligned RGB-D frame plus instance masks
//! from any segmenter become one coloured point cloud per object, one for
//! the background, and measurements a robot can use. No deep-learning
//! dependency: masks are plain boolean images.
//!
//! For each instance, [`Lifter::lift`]
//! 1. fills holes inside the mask's outer contour ([`LiftConfig::fill_holes`]),
//! 2. erodes it by [`LiftConfig::erosion_px`] (edge pixels mix object and background depth),
//! 3. drops pixels with invalid depth (0, NaN, outside [`DepthRange`]),
//! 4. drops depth outliers around the object's own depth ([`OutlierFilter`]:
//!    median ± k MAD by default, or the paper's band around the mean),
//! 5. back-projects the rest through the [`Camera`] (pinhole, optional
//!    Brown-Conrady distortion, `z` or `ray` depth, see [`DepthKind`]) and
//!    [measures](Measurements) them (count, centroid, median depth, and the
//!    *visible-surface box*: axis-aligned bounds and PCA-oriented box of the
//!    points the camera sees, not the object's size),
//! 6. measures the object's gravity-aligned [size](ObjectSize) on the plane
//!    it stands on ([`LiftConfig::size`], on by default): the support plane
//!    fitted to the background around it ([`SupportPlane`]), height above
//!    it, the footprint's minimum-area rectangle, and a diameter for round
//!    classes ([`ShapeHint`]), each with an uncertainty in millimetres and
//!    flags for truncated or occluded objects. Sizes come from the object's
//!    outline before erosion ([`trace_outline`]: pixel edges of the mask, or
//!    the 0.5 crossing of its [`ProbabilityMap`] at sub-pixel precision),
//!    lifted at the object's own surface depth,
//!
//! counting what each step dropped ([`StepCounts`]). The background is every
//! valid pixel outside all (optionally dilated) masks. Clouds are written as
//! PLY ([`write_ply`]) or PCD ([`write_pcd`]), the report as JSON
//! ([`FrameReport`]), and the whole frame as one self-contained 3D page
//! ([`write_viewer_html`]: three.js inlined, no network); no writer
//! replaces an existing file unless asked.
//!
//! For the tools downstream:
//! - masks as COCO RLE in pycocotools' compressed string form ([`CocoRle`]),
//!   as one 16-bit label image ([`InstanceLabels`]) or one PNG each
//!   ([`write_mask_png`]);
//! - camera poses from TUM `groundtruth.txt` or Open3D `trajectory.log`
//!   ([`CameraPoses`]) and fixed camera-to-robot [`Extrinsics`], as
//!   [`RigidTransform`]s that move clouds, centroids and boxes into the
//!   world or robot frame ([`measure_in_frame`], [`OrientedBox`]), every
//!   output naming its frame ([`write_ply_in_frame`]);
//! - boxes in the layout of ROS 2 `vision_msgs/Detection3DArray`
//!   ([`Detection3DArray`]) and all clouds in one labelled `scene.ply`
//!   ([`write_scene_ply`]).
//!
//! With [`LiftConfig::raw`] and no instances, the background cloud equals
//! Open3D's `PointCloud.create_from_rgbd_image` point for point.
//!
//! ```
//! use seg3d_lift::{Camera, DepthImage, Instance, LiftConfig, Mask, lift_frame};
//!
//! // A 64x48 camera looking at a wall 2 m away, with a 20x20 px box 1.5 m away.
//! let camera = Camera::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
//! let in_box = |u: u32, v: u32| (20..40).contains(&u) && (14..34).contains(&v);
//! let depth: Vec<f32> = (0..48)
//!     .flat_map(|v| (0..64).map(move |u| if in_box(u, v) { 1.5 } else { 2.0 }))
//!     .collect();
//! let depth = DepthImage::from_metres(64, 48, depth)?;
//! let instances = vec![Instance {
//!     mask: Mask::from_fn(64, 48, in_box),
//!     class_name: "box".into(),
//!     score: 0.9,
//!     bbox: Some([20.0, 14.0, 40.0, 34.0]),
//! }];
//! let frame = lift_frame(&camera, &depth, None, &instances, &LiftConfig::default())?;
//! let obj = &frame.instances[0];
//! // 20x20 pixels minus 2 px of erosion on each side.
//! assert_eq!(obj.counts.points, 16 * 16);
//! let m = obj.measurements.unwrap();
//! assert!((m.median_depth_m - 1.5).abs() < 1e-6);
//! // 16 pixel centres span 15 px = 15 * 1.5 m / 60 px = 0.375 m.
//! assert!((m.obb.extents[0] - 0.375).abs() < 1e-5);
//! // The background excludes the box dilated by 3 px.
//! assert_eq!(frame.background.len(), 64 * 48 - 26 * 26);
//! # Ok::<(), seg3d_lift::LiftError>(())
//! ```
#![warn(missing_docs)]

mod camera;
mod cloud;
mod color;
mod config;
mod depth;
mod depth_noise;
mod detections3d;
mod diameter;
mod error;
mod extreme;
mod extrinsics;
mod framed;
mod image_file;
mod inline_modules;
mod label_image;
mod lift;
mod mask;
mod mask_ops;
mod measure;
mod measured_size;
mod min_area_rect;
mod npy;
mod object_size;
mod oriented_box;
mod outlier_filter;
mod outline;
mod output;
mod palette;
mod pcd;
mod plane_fit;
mod ply;
mod poses;
mod probability;
mod report;
mod rle;
mod rle_error;
mod scene_ply;
mod shape_hint;
mod size_config;
mod size_error;
mod support_plane;
mod surface_continuity;
mod surface_depth;
mod transform;
mod transform_error;
mod viewer;
mod visibility;

pub use camera::{Camera, DepthKind, Distortion};
pub use cloud::PointCloud;
pub use color::{ColorImage, RgbView};
pub use config::{DepthRange, LiftConfig};
pub use depth::DepthImage;
pub use depth_noise::DepthNoise;
pub use detections3d::{
    BoundingBox3D, Detection3D, Detection3DArray, Header, Object3D, ObjectHypothesis, ObjectHypothesisWithPose, Pose,
    PoseWithCovariance, Quaternion, Time, Xyz,
};
pub use diameter::DiameterMethod;
pub use error::{LiftError, Result};
pub use extrinsics::Extrinsics;
pub use framed::{FramedMeasurements, measure_in_frame};
pub use label_image::{InstanceLabels, write_mask_png};
pub use lift::{BackgroundCounts, EmptyReason, LiftedFrame, LiftedInstance, Lifter, StepCounts, lift_frame};
pub use mask::{Instance, Mask};
pub use measure::{Aabb, Measurements, Obb, measure};
pub use measured_size::{MEASURED_SIZE_NAME, MeasuredSize};
pub use min_area_rect::{MinAreaRect, convex_hull, min_area_rect};
pub use object_size::{Diameter, Footprint, NoiseSource, ObjectSize, OutlineSummary, SizeEstimate};
pub use oriented_box::OrientedBox;
pub use outlier_filter::{DepthBand, OutlierFilter};
pub use outline::{Outline, OutlinePoint, OutlineSource, trace_outline};
pub use output::write_output_file;
pub use palette::instance_color;
pub use pcd::{PcdFormat, write_pcd, write_pcd_to};
pub use ply::{PlyFormat, write_ply, write_ply_in_frame, write_ply_to};
pub use poses::{
    CameraPoses, DEFAULT_MAX_TIME_DIFFERENCE_S, FrameRef, LogPose, TimedPose, TrajectoryLog, TumTrajectory,
    WORLD_FRAME, timestamp_from_file_name,
};
pub use probability::ProbabilityMap;
pub use report::{BackgroundReport, FrameReport, InstanceReport};
pub use rle::{CocoRle, decode_counts, encode_counts};
pub use rle_error::RleError;
pub use scene_ply::{ScenePart, write_scene_ply};
pub use shape_hint::ShapeHint;
pub use size_config::SizeConfig;
pub use size_error::SizeError;
pub use support_plane::{SupportPlane, fit_support_plane};
pub use transform::RigidTransform;
pub use transform_error::{QUATERNION_NORM_TOLERANCE, ROTATION_TOLERANCE, TransformError};
pub use viewer::{
    InitialView, ViewPoint, ViewerObject, ViewerOptions, ViewerScene, ViewerSummary, viewer_library_bytes,
    write_viewer_html,
};
