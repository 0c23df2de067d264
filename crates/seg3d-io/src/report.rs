//! The JSON report of a lifted frame.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use seg3d_core::{Camera, DepthKind};
use seg3d_lift::DepthBand;
use seg3d_lift::LiftConfig;
use seg3d_lift::MeasuredSize;
use seg3d_lift::ObjectSize;
use seg3d_lift::SizeError;
use seg3d_lift::{BackgroundCounts, EmptyReason, LiftedFrame, StepCounts};
use seg3d_lift::{Measurements, measure};

/// Everything about one frame except the points themselves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameReport {
    /// The camera used.
    pub camera: Camera,
    /// The configuration used.
    pub config: LiftConfig,
    /// The depth kind used.
    pub depth_kind: DepthKind,
    /// One entry per input instance, in input order.
    pub instances: Vec<InstanceReport>,
    /// The background.
    pub background: BackgroundReport,
}

/// One instance in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstanceReport {
    /// Position in the input.
    pub index: usize,
    /// Class label.
    pub class_name: String,
    /// Detection score.
    pub score: f32,
    /// The detector's 2D box `[x0, y0, x1, y1]`, pixels.
    pub bbox: Option<[f32; 4]>,
    /// What each step dropped.
    pub counts: StepCounts,
    /// The depth band kept.
    pub band: Option<DepthBand>,
    /// Why the instance is empty, if it is.
    pub empty: Option<EmptyReason>,
    /// Measurements of the kept points: count, centroid, median depth and the
    /// *visible-surface box* (axis-aligned and PCA boxes of the points the
    /// camera sees, not the object's size).
    pub measurements: Option<Measurements>,
    /// The object's gravity-aligned size on its support plane, with
    /// uncertainties and truncation/occlusion flags (see [`ObjectSize`]);
    /// absent when size measurement is off or failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<ObjectSize>,
    /// `size` as width x height x depth with the uncertainty of each and the lower-bound flag:
    /// the numbers the viewer's label, the box of `detections3d.json` and the demo's table show
    /// ([`ObjectSize::measured`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_size: Option<MeasuredSize>,
    /// Why `size` is absent although size measurement is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_error: Option<SizeError>,
    /// The object map's stable id of the object this detection was fused into (`seg3d map`);
    /// absent outside a map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_id: Option<u64>,
}

/// The background in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BackgroundReport {
    /// How the background was formed.
    pub counts: BackgroundCounts,
    /// Measurements of the background cloud.
    pub measurements: Option<Measurements>,
}

impl FrameReport {
    /// The report of `frame` (measures the background cloud).
    pub fn of(frame: &LiftedFrame) -> FrameReport {
        let this = frame;
        FrameReport {
            camera: this.camera.clone(),
            config: this.config.clone(),
            depth_kind: this.depth_kind,
            instances: this
                .instances
                .iter()
                .map(|i| InstanceReport {
                    index: i.index,
                    class_name: i.class_name.clone(),
                    score: i.score,
                    bbox: i.bbox,
                    counts: i.counts,
                    band: i.band,
                    empty: i.empty,
                    measurements: i.measurements,
                    size: i.size.clone(),
                    measured_size: i.size.as_ref().and_then(ObjectSize::measured),
                    size_error: i.size_error.clone(),
                    object_id: None,
                })
                .collect(),
            background: BackgroundReport { counts: this.background_counts, measurements: measure(&this.background) },
        }
    }

    /// Pretty-printed JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Writes the JSON to a new file; with `overwrite = false` an existing
    /// file is an error and is left untouched.
    pub fn write(&self, path: impl AsRef<Path>, overwrite: bool) -> Result<()> {
        crate::output_file::write_json(path.as_ref(), &self.to_json()?, overwrite)
    }
}
