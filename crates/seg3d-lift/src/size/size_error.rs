//! Why an object's size could not be measured.

use serde::{Deserialize, Serialize};

/// Why an instance has no [`ObjectSize`](crate::ObjectSize). Not a frame
/// error: the instance's other results stand, and the report says which of
/// these happened.
#[derive(Clone, Debug, PartialEq, thiserror::Error, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum SizeError {
    /// The instance has no points (see its `empty` reason).
    #[error("the instance has no points to measure")]
    NoPoints,
    /// Too few background points around the object for a plane fit.
    #[error(
        "only {found} valid background points within {ring_px} px (and size.ring_max_distance_m) of the \
         object, a support plane fit needs {needed}; raise size.ring_px, lower size.min_plane_points, or check \
         the depth around the object"
    )]
    TooFewPlanePoints {
        /// Points in the ring.
        found: usize,
        /// `size.min_plane_points`.
        needed: usize,
        /// `size.ring_px`.
        ring_px: u32,
    },
    /// A size came out non-finite from degenerate geometry.
    #[error("the object's {what} came out non-finite (degenerate geometry: too few or collinear points)")]
    Degenerate {
        /// Which size.
        what: String,
    },
    /// No plane with enough inliers holds the object on one side.
    #[error(
        "no support plane: {planes} plane(s) with at least {needed} inliers (size.min_plane_points, \
         size.min_plane_fraction) among {points} background points around the object, none with the object \
         standing on it; raise size.plane_threshold_m for noisier depth, or the object is not on a flat surface"
    )]
    NoSupportPlane {
        /// Ring points.
        points: usize,
        /// Planes found with enough inliers.
        planes: usize,
        /// Inliers a plane needed.
        needed: usize,
    },
}
