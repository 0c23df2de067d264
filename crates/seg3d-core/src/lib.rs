//! # seg3d-core
//!
//! The vocabulary every seg3d crate speaks, with no file IO and no deep-learning dependency:
//! - an RGB-D capture's parts: [`ColorImage`] (and its borrowed [`RgbView`]), [`DepthImage`] in
//!   metres, and the [`Camera`] that took them (pinhole with optional Brown-Conrady
//!   [`Distortion`], `z` or `ray` depth: [`DepthKind`]);
//! - what a segmenter finds in it: [`Instances`], each [`Instance`] with its class, score, box and
//!   [`Mask`], the mask carrying the segmenter's [`ProbabilityMap`] where there is one; masks as
//!   COCO RLE ([`CocoRle`]);
//! - geometry: [`PointCloud`], and the [`RigidTransform`] that poses a camera or moves a cloud,
//!   over nalgebra's vectors (re-exported as [`nalgebra`]).
//!
//! Reading and writing these is seg3d-io's; lifting and measuring them is seg3d-lift's.
#![warn(missing_docs)]

mod camera;
mod cloud;
mod color;
mod depth;
mod error;
mod instances;
mod mask;
mod probability;
mod rle;
mod rle_error;
mod transform;
mod transform_error;
pub mod vec3_serde;

pub use camera::{Camera, DepthKind, Distortion};
pub use cloud::PointCloud;
pub use color::{ColorImage, RgbView, channel_u8};
pub use depth::{DepthImage, check_depth_scale};
pub use error::{CoreError, Result};
pub use instances::{Instance, Instances};
pub use mask::Mask;
pub use nalgebra;
pub use probability::ProbabilityMap;
pub use rle::{CocoRle, decode_counts, encode_counts};
pub use rle_error::RleError;
pub use transform::RigidTransform;
pub use transform_error::{QUATERNION_NORM_TOLERANCE, ROTATION_TOLERANCE, TransformError};
