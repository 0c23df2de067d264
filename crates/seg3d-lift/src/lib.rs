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
//! 5. back-projects the rest through the [`Camera`](seg3d_core::Camera) (pinhole, optional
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
//!    the 0.5 crossing of its [`ProbabilityMap`](seg3d_core::ProbabilityMap) at sub-pixel precision),
//!    lifted at the object's own surface depth,
//!
//! counting what each step dropped ([`StepCounts`]). The background is every
//! valid pixel outside all (optionally dilated) masks. A [`RigidTransform`](seg3d_core::RigidTransform)
//! (a camera pose, fixed extrinsics) moves the measurements into the world or
//! robot frame ([`measure_in_frame`], [`OrientedBox`]).
//!
//! The types it reads (images, camera, instances, masks, poses) are
//! seg3d-core's; reading and writing files (clouds, reports, poses, label
//! images) is seg3d-io's, and the 3D page is seg3d-viewer's.
//!
//! With [`LiftConfig::raw`] and no instances, the background cloud equals
//! Open3D's `PointCloud.create_from_rgbd_image` point for point.
//!
//! ```
//! use seg3d_core::{Camera, DepthImage, Instance, Mask};
//! use seg3d_lift::{LiftConfig, lift_frame};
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
//!     label: None,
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

mod config;
mod error;
mod lifter;
mod poses;
mod size;

pub use config::{DepthRange, LiftConfig};
pub use error::{LiftError, Result};
pub use lifter::lift::{BackgroundCounts, EmptyReason, LiftedFrame, LiftedInstance, Lifter, StepCounts, lift_frame};
pub use lifter::measure::{Aabb, Measurements, Obb, measure};
pub use lifter::outlier_filter::{DepthBand, OutlierFilter};
pub use poses::framed::{FramedMeasurements, measure_in_frame};
pub use poses::oriented_box::OrientedBox;
pub use size::depth_noise::DepthNoise;
pub use size::diameter::DiameterMethod;
pub use size::measured_size::{MEASURED_SIZE_NAME, MeasuredSize};
pub use size::min_area_rect::{MinAreaRect, convex_hull, min_area_rect};
pub use size::object_size::{
    Diameter, Footprint, IntervalFactors, NoiseSource, ObjectSize, OutlineSummary, SizeEstimate,
};
pub use size::outline::{Outline, OutlinePoint, OutlineSource, trace_outline};
pub use size::shape_hint::ShapeHint;
pub use size::size_calibration::{CalibrationSample, ClassFactors, MIN_MEASUREMENTS, SizeCalibration};
pub use size::size_config::SizeConfig;
pub use size::size_error::SizeError;
pub use size::support_plane::{SupportPlane, fit_support_plane};
