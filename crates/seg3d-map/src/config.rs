//! How the map associates, fuses, prunes and merges; every threshold is a documented option.

use serde::{Deserialize, Serialize};

use crate::error::{MapError, Result};

/// The map's options. [`MapConfig::default`] is tuned on the paper's setting (a Kinect-class
/// camera 0.5-1.2 m from a table) and documented field by field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Side of an object's voxels, metres (default 0.002). Sizes are measured on the voxels'
    /// point means, so this bounds how finely the fused geometry resolves an edge.
    pub voxel_m: f64,
    /// Side of the background's voxels, metres (default 0.02).
    pub background_voxel_m: f64,
    /// Most voxels one object holds (default 250 000, about 12 MB); points falling in new
    /// voxels beyond it are counted and dropped.
    pub max_voxels_per_object: usize,
    /// Most background voxels (default 2 000 000); beyond it new ones are dropped.
    pub max_background_voxels: usize,
    /// Detections scoring below this are left out of the map (default 0.5): a detector run for
    /// recall (COCO AP) keeps low-score guesses that would each start an object.
    pub min_score: f64,
    /// A detection whose mask overlaps a higher-scoring one's by at least this IoU (any class)
    /// is the same object detected twice and is left out (default 0.5).
    pub max_mask_overlap: f64,
    /// Smallest mask IoU between a detection and an object's rendering for them to match
    /// (default 0.2).
    pub min_iou: f64,
    /// A detection may match an object whose fused class probability of the detection's class
    /// is at least this (default 0.3); the object's most likely class always may.
    pub class_gate: f64,
    /// The rendering used for association is made on cells of this many pixels a side
    /// (default 4: 160x120 cells at 640x480).
    pub render_cell_px: u32,
    /// An object whose rendering covers at least this many pixels, where the frame's depth
    /// does not show something in front of it, is expected to be visible (default 600).
    pub min_visible_px: usize,
    /// A rendered voxel is seen (not hidden) when the frame's depth there is at most this much
    /// nearer than the voxel, metres (default 0.03).
    pub depth_tolerance_m: f64,
    /// An object expected to be visible that no detection matches loses existence; once it has
    /// been expected at least `min_expected` times, it is removed when its existence
    /// (detections / expected views) falls below this (default 0.3).
    pub min_existence: f64,
    /// See `min_existence` (default 4).
    pub min_expected: u32,
    /// Two objects of the same class whose occupied voxels overlap by at least this share of the
    /// smaller one (voxels within one voxel of each other) are merged into the older (default
    /// 0.3).
    pub merge_overlap: f64,
    /// Objects seen in fewer views are left out of the results (default 3).
    pub min_views: u32,
    /// A voxel counts as the object's when points fell in it in at least this many views
    /// (fewer where the object has fewer views) and in at least as many views as it was seen
    /// outside the object's mask (default 2).
    pub min_voxel_views: u32,
    /// ... and in at least this share of the object's views (default 0.05): depth noise puts
    /// a point just outside a surface now and then, so over hundreds of views every voxel beside
    /// the surface would gather a few. Every 50 views, voxels with under half this share that
    /// no view has hit for 50 views are dropped, so an object's grid stays its surface's size.
    pub min_voxel_share: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            voxel_m: 0.002,
            background_voxel_m: 0.02,
            max_voxels_per_object: 250_000,
            max_background_voxels: 2_000_000,
            min_score: 0.5,
            max_mask_overlap: 0.5,
            min_iou: 0.2,
            class_gate: 0.3,
            render_cell_px: 4,
            min_visible_px: 600,
            depth_tolerance_m: 0.03,
            min_existence: 0.3,
            min_expected: 4,
            merge_overlap: 0.3,
            min_views: 3,
            min_voxel_views: 2,
            min_voxel_share: 0.05,
        }
    }
}

fn invalid(field: &'static str, value: impl ToString, requirement: &'static str) -> Result<()> {
    Err(MapError::InvalidConfig { field, value: value.to_string(), requirement })
}

fn positive(field: &'static str, v: f64, max: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 && v <= max { Ok(()) } else { invalid(field, v, "must be positive and finite") }
}

fn fraction(field: &'static str, v: f64) -> Result<()> {
    if (0.0..=1.0).contains(&v) { Ok(()) } else { invalid(field, v, "must be between 0 and 1") }
}

impl MapConfig {
    /// Rejects values that cannot make a map, naming the field.
    pub fn validate(&self) -> Result<()> {
        positive("voxel_m", self.voxel_m, 1.0)?;
        positive("background_voxel_m", self.background_voxel_m, 10.0)?;
        positive("depth_tolerance_m", self.depth_tolerance_m, 10.0)?;
        fraction("min_iou", self.min_iou)?;
        fraction("min_score", self.min_score)?;
        fraction("max_mask_overlap", self.max_mask_overlap)?;
        fraction("class_gate", self.class_gate)?;
        fraction("min_existence", self.min_existence)?;
        fraction("merge_overlap", self.merge_overlap)?;
        fraction("min_voxel_share", self.min_voxel_share)?;
        if self.min_iou == 0.0 {
            return invalid("min_iou", self.min_iou, "must be above 0 (a detection must overlap what it matches)");
        }
        if self.merge_overlap == 0.0 {
            return invalid("merge_overlap", self.merge_overlap, "must be above 0");
        }
        if !(1..=64).contains(&self.render_cell_px) {
            return invalid("render_cell_px", self.render_cell_px, "must be between 1 and 64 pixels");
        }
        if self.max_voxels_per_object == 0 {
            return invalid("max_voxels_per_object", 0, "must be at least 1");
        }
        if self.min_views == 0 || self.min_voxel_views == 0 {
            let field = if self.min_views == 0 { "min_views" } else { "min_voxel_views" };
            return invalid(field, 0, "must be at least 1");
        }
        Ok(())
    }
}
