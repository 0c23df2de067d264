//! seg3d: aligned RGB-D frames to 3D object instances. Mask R-CNN / PointRend on Burn
//! ([`seg3d_model`]) finds the 2D masks; [`seg3d_lift`] lifts each mask through the depth image
//! into a coloured point cloud with measurements. This crate ties the two together: the
//! [`pipeline`], the choice of [`backend`], reading [`inputs`] and writing [`outputs`]; the
//! `seg3d` binary is its command line.

pub mod allocator;
pub mod backend;
pub mod boxes;
pub mod categories;
pub mod coordinate_frames;
pub mod demo;
pub mod error;
pub mod eval;
pub mod font;
pub mod inputs;
pub mod manifest;
pub mod map_options;
pub mod map_outputs;
pub mod map_scoring;
pub mod mapping;
pub mod models;
pub mod outputs;
pub mod pipeline;
pub mod render;
pub mod sharding;
pub mod size_calibrations;
pub mod size_figure;
pub mod synth;
pub mod unit_outputs;

/// seg3d's version, as manifests and done markers record it.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

pub use backend::Backend;
pub use error::{Error, Result};
pub use inputs::Frame;
pub use pipeline::{FrameResult, ModelOptions, Pipeline, Timings};
