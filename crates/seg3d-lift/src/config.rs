//! Lifting options, serialisable so that a CLI or a JSON file can set them.

use serde::{Deserialize, Serialize};

use crate::error::{LiftError, Result};
use crate::lifter::outlier_filter::OutlierFilter;
use crate::size::size_config::SizeConfig;
use seg3d_core::DepthKind;

/// The depths that count as measurements, metres, inclusive. 0, NaN and
/// infinities are always invalid. The range applies to the depth as stored
/// (z or ray distance).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthRange {
    /// Smallest valid depth, metres (default 0: anything above zero).
    pub min_m: f32,
    /// Largest valid depth, metres (default 1000, Open3D's `depth_trunc`).
    pub max_m: f32,
}

impl Default for DepthRange {
    fn default() -> Self {
        DepthRange { min_m: 0.0, max_m: 1000.0 }
    }
}

impl DepthRange {
    /// Whether a stored depth is a valid measurement.
    #[inline(always)]
    pub fn is_valid(&self, d: f32) -> bool {
        d > 0.0 && d >= self.min_m && d <= self.max_m
    }
}

/// How instances and the background are lifted. Every field has a default,
/// so `{}` is a valid JSON config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiftConfig {
    /// Fill holes inside each mask's outer contour before anything else (the
    /// paper's contour step). Default true.
    pub fill_holes: bool,
    /// Erode each mask by this many pixels (square structuring element,
    /// Chebyshev radius) to drop edge pixels whose depth mixes object and
    /// background. The image border does not erode. Default 2. Erosion
    /// shrinks measured extents by up to `2 * erosion_px * z / f`.
    pub erosion_px: u32,
    /// Depth outlier filter applied per instance. Default: median ± 8 MAD (see [`OutlierFilter::Mad`]).
    pub filter: OutlierFilter,
    /// Dilate the union of the (hole-filled) masks by this many pixels
    /// before taking the background, so object edges do not smear into it.
    /// Default 3.
    pub background_dilation_px: u32,
    /// Valid depth range.
    pub depth_range: DepthRange,
    /// What depth values measure; `None` takes the camera's `depth_kind`,
    /// and `z` when the camera does not say.
    pub depth_kind: Option<DepthKind>,
    /// Gravity-aligned sizes on the support plane, with uncertainties
    /// ([`ObjectSize`](crate::ObjectSize)). Default on.
    pub size: SizeConfig,
}

impl Default for LiftConfig {
    fn default() -> Self {
        LiftConfig {
            fill_holes: true,
            erosion_px: 2,
            filter: OutlierFilter::default(),
            background_dilation_px: 3,
            depth_range: DepthRange::default(),
            depth_kind: None,
            size: SizeConfig::default(),
        }
    }
}

impl LiftConfig {
    /// Every valid pixel, no mask processing, no filtering and no size
    /// measurement: the configuration under which a background-only lift
    /// equals Open3D's `create_from_rgbd_image` point for point.
    pub fn raw() -> Self {
        LiftConfig {
            fill_holes: false,
            erosion_px: 0,
            filter: OutlierFilter::None,
            background_dilation_px: 0,
            depth_range: DepthRange::default(),
            depth_kind: None,
            size: SizeConfig { enabled: false, ..SizeConfig::default() },
        }
    }

    /// Rejects out-of-range values with a message naming the field.
    pub fn validate(&self) -> Result<()> {
        self.filter.validate()?;
        self.size.validate()?;
        let r = self.depth_range;
        if r.min_m.is_nan() || r.max_m.is_nan() || r.min_m < 0.0 || r.min_m > r.max_m {
            return Err(LiftError::InvalidConfig {
                field: "depth_range",
                value: format!("[{}, {}] m", r.min_m, r.max_m),
                requirement: "satisfy 0 <= min_m <= max_m".into(),
            });
        }
        Ok(())
    }
}
