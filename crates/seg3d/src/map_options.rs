//! What `seg3d map` is asked for ([`MapOptions`]) and the stage times it records per frame
//! ([`MapTimings`]): shared by the mapping loop and the writer of its files.

use std::path::PathBuf;

use seg3d_lift::LiftConfig;
use seg3d_map::MapConfig;
use serde::Serialize;

use crate::outputs::CloudOptions;

/// What `seg3d map` writes and how.
#[derive(Clone, Debug)]
pub struct MapOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Replace a previous map's files there.
    pub force: bool,
    /// The map's options.
    pub config: MapConfig,
    /// Lifting options.
    pub lift: LiftConfig,
    /// How clouds are written.
    pub cloud: CloudOptions,
}

/// Milliseconds per stage of one frame.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MapTimings {
    /// Detection (0 with label images).
    pub detect_ms: f64,
    /// Lifting.
    pub lift_ms: f64,
    /// Association and fusion: the map's own cost.
    pub map_ms: f64,
    /// Writing the frame's report.
    pub write_ms: f64,
}
