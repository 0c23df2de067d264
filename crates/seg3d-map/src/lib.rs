//! # seg3d-map
//!
//! An object map that persists across posed RGB-D views: one object per physical object,
//! with a stable id, fused geometry and a size that sharpens as views accumulate. It follows
//! the projective association of ETH's panoptic_mapping (Schmid et al., 2022): for each frame,
//!
//! 1. every map object's occupied voxels are **rendered** into the frame with the frame's pose,
//!    z-buffered over all objects, on cells of [`MapConfig::render_cell_px`] pixels, leaving out
//!    what the frame's depth shows something nearer in front of ([`render`]);
//! 2. each detection is **associated** with those renderings by mask IoU, with class gating
//!    ([`MapConfig::class_gate`]) and a one-to-one assignment of least total `1 - IoU`
//!    (Hungarian, [`assign`]); pairs below [`MapConfig::min_iou`] never match;
//! 3. matched detections are **fused**: their lifted points (seg3d-lift's, after erosion and
//!    the depth filter) go into the object's [`VoxelGrid`] in the world frame, sized to the
//!    object (a sparse grid of [`MapConfig::voxel_m`] voxels, each the mean of its points), with
//!    their class score, support plane and single-frame size; voxels of the object that the
//!    frame sees clearly outside the detection's mask count a miss, so a mask that bled onto
//!    something else in one view is outvoted by the others;
//! 4. unmatched detections **start** new objects; objects expected visible (a rendering of at
//!    least [`MapConfig::min_visible_px`] pixels) that nothing matched **lose existence**, and
//!    are removed once it falls below [`MapConfig::min_existence`];
//! 5. objects of one class whose occupied voxels overlap are **merged** into the older
//!    ([`MapConfig::merge_overlap`]).
//!
//! Each object's [size](FusedSize) is measured on its fused geometry as single frames are,
//! gravity-aligned on its support plane (each view's plane moved to the world frame and
//! averaged), so an object hidden in part in every view gets its whole size once the views
//! together cover it. Memory is bounded by the surfaces' area, not the number of frames.
//!
//! ```
//! use seg3d_map::{MapConfig, ObjectMap};
//!
//! let map = ObjectMap::new(MapConfig::default())?;
//! assert_eq!(map.objects().len(), 0);
//! assert!(ObjectMap::new(MapConfig { voxel_m: 0.0, ..MapConfig::default() }).is_err());
//! # Ok::<(), seg3d_map::MapError>(())
//! ```
#![warn(missing_docs)]

mod association;
mod config;
mod error;
mod fused_size;
mod hungarian;
mod map_object;
mod merging;
mod object_map;
mod rendering;
mod support_plane_sum;
mod voxel_grid;

pub use association::{Candidate, Match, associate, class_allows};
pub use config::MapConfig;
pub use error::{MapError, Result};
pub use fused_size::{FusedSize, ViewSpread};
pub use hungarian::assign;
pub use map_object::{DIRECTION_BINS, MapObject, ObjectSummary, SIZE_MILESTONES, ViewEvidence};
pub use merging::{merge_duplicates, overlap};
pub use object_map::{FrameAssociation, MapFrame, ObjectMap};
pub use rendering::{Cells, Rendering, View, iou, render};
pub use support_plane_sum::{PlaneSum, WorldPlane};
pub use voxel_grid::{KeyHasher, KeyMap, Voxel, VoxelGrid, VoxelKey};
