//! # seg3d-viewer
//!
//! A lifted frame as one self-contained 3D page ([`write_viewer_html`]): the vendored three.js
//! modules inlined (no network at all), each object's cloud in its [`instance_color`], the boxes
//! and their measured sizes as labels, orbit, zoom and pan, toggles for the background, the boxes,
//! the labels and each object, and a click that names the picked point.
#![warn(missing_docs)]

mod error;
mod palette;
mod three_modules;
mod viewer;

pub use error::{Result, ViewerError};
pub use palette::instance_color;
pub use viewer::{
    InitialView, ViewPoint, ViewerObject, ViewerOptions, ViewerScene, ViewerSummary, viewer_library_bytes,
    write_viewer_html,
};
