//! Options of the gravity-aligned size measurement ([`LiftConfig::size`](crate::LiftConfig)).

use serde::{Deserialize, Serialize};

use crate::error::{LiftError, Result};
use crate::size::depth_noise::DepthNoise;
use crate::size::size_calibration::SizeCalibration;

/// How object sizes on their support plane are measured. Every field has a
/// default, so `{}` is valid JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SizeConfig {
    /// Measure sizes at all. Default true.
    pub enabled: bool,
    /// The support plane is fitted to the background pixels within this many
    /// pixels (Chebyshev) of the object's mask, outside every (dilated)
    /// instance mask. Default 40.
    pub ring_px: u32,
    /// Of those, only the points within this distance (3D) of the object's
    /// bounding sphere (about its centroid) are used, so that the far room
    /// seen past the object's edge (a table seen at grazing reaches the
    /// horizon, with depth noise growing as z²) does not outweigh the
    /// surface around it. Default 0.3.
    pub ring_max_distance_m: f64,
    /// Fewest ring points a plane fit is tried with, and fewest inliers a
    /// plane needs. Default 200.
    pub min_plane_points: usize,
    /// Smallest fraction of the ring points a plane must hold (so that a
    /// plane through scattered clutter is not taken for a table). Default 0.2.
    pub min_plane_fraction: f64,
    /// RANSAC inlier distance, metres; raised to 3σ(z) of the depth noise
    /// model where that is larger. Default 0.005.
    pub plane_threshold_m: f64,
    /// RANSAC hypotheses per plane. Default 300 (a plane holding 30 % of the
    /// ring is missed with probability (1 - 0.3³)^300 < 10⁻³).
    pub ransac_iterations: u32,
    /// Seed of the RANSAC sampler (same seed, same result). Default 0.
    pub seed: u64,
    /// The depth noise model. Default: σ estimated from the plane fit, no quantisation.
    pub depth_noise: DepthNoise,
    /// Radius, pixels, of the local planar fit that re-estimates each object
    /// point's depth (a plane patch is exact; noise falls by about the square
    /// root of the number of pixels in the disc). Default 3.
    pub surface_fit_radius_px: u32,
    /// Error of a mask probability near 0.5, for the sub-pixel outline's
    /// localisation (see [`trace_outline`](crate::trace_outline)). Default 0.02.
    pub probability_sigma: f64,
    /// A pixel just outside the outline that is nearer than the object's
    /// surface there by more than this (plus 3√2 σ(z)), and not on the
    /// support plane, marks the object as occluded. Default 0.01.
    pub occlusion_margin_m: f64,
    /// The calibration that turns each size's stated bound into a calibrated interval (see
    /// [`SizeCalibration`]); `None` (the default): the bound is stated as it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<SizeCalibration>,
}

impl Default for SizeConfig {
    fn default() -> Self {
        SizeConfig {
            enabled: true,
            ring_px: 40,
            ring_max_distance_m: 0.3,
            min_plane_points: 200,
            min_plane_fraction: 0.2,
            plane_threshold_m: 0.005,
            ransac_iterations: 300,
            seed: 0,
            depth_noise: DepthNoise::default(),
            surface_fit_radius_px: 3,
            probability_sigma: 0.02,
            occlusion_margin_m: 0.01,
            calibration: None,
        }
    }
}

impl SizeConfig {
    /// Rejects out-of-range values with a message naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, value: String, want: &str| {
            Err(LiftError::InvalidConfig { field, value, requirement: format!("be {want}") })
        };
        if self.ring_px == 0 {
            return bad("size.ring_px", "0".into(), "at least 1 pixel");
        }
        if !(self.ring_max_distance_m.is_finite() && self.ring_max_distance_m > 0.0) {
            return bad("size.ring_max_distance_m", self.ring_max_distance_m.to_string(), "a finite distance > 0 m");
        }
        if !(0.0..=1.0).contains(&self.min_plane_fraction) {
            return bad("size.min_plane_fraction", self.min_plane_fraction.to_string(), "in [0, 1]");
        }
        if self.min_plane_points < 3 {
            return bad("size.min_plane_points", self.min_plane_points.to_string(), "at least 3");
        }
        if !(self.plane_threshold_m.is_finite() && self.plane_threshold_m > 0.0) {
            return bad("size.plane_threshold_m", self.plane_threshold_m.to_string(), "a finite distance > 0 m");
        }
        if self.ransac_iterations == 0 {
            return bad("size.ransac_iterations", "0".into(), "at least 1");
        }
        if self.surface_fit_radius_px == 0 {
            return bad("size.surface_fit_radius_px", "0".into(), "at least 1 pixel");
        }
        if !(self.probability_sigma.is_finite() && self.probability_sigma >= 0.0) {
            return bad("size.probability_sigma", self.probability_sigma.to_string(), "finite and >= 0");
        }
        if !(self.occlusion_margin_m.is_finite() && self.occlusion_margin_m >= 0.0) {
            return bad("size.occlusion_margin_m", self.occlusion_margin_m.to_string(), "a finite distance >= 0 m");
        }
        if let Some(c) = &self.calibration {
            c.validate()?;
        }
        self.depth_noise.validate()
    }
}
