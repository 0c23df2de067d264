//! How noisy the depth is: the σ(z) that the size uncertainties use.

use serde::{Deserialize, Serialize};

use crate::error::{LiftError, Result};

/// The depth noise model of a disparity-based sensor (structured light or
/// stereo, e.g. Kinect v1), where a disparity error δ moves the depth by
/// `z² δ / (f b)`, so both parts grow as z²:
/// - a random error, σ(z) = `sigma_at_1m_m` · (z / 1 m)², independent from
///   pixel to pixel (it averages out over a fit: standard error σ √leverage);
/// - a quantisation step, q(z) = `step_at_1m_m` · (z / 1 m)² (Kinect v1:
///   1/8 px of disparity at `f b` = 39 px m, 3.2 mm at 1 m), which cuts a
///   surface into terraces and does *not* average out over a window that
///   lies on one terrace: every estimate keeps an error of standard
///   deviation `q / √12`.
///
/// Every field has a default: `{}` estimates σ from the support plane and
/// assumes no quantisation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthNoise {
    /// σ at 1 m, metres; `None` (the default): estimated per object from the
    /// support-plane fit, as the RMS orthogonal residual of its inliers turned
    /// into a depth error by their mean `|n . (x_n, y_n, 1)|` (how much a
    /// depth error moves a point off the plane), less the quantisation's
    /// `q² / 12`, scaled to 1 m by the square of the inliers' median depth. A
    /// flat, noise-free table gives 0.
    pub sigma_at_1m_m: Option<f64>,
    /// Quantisation step at 1 m, metres (default 0: none).
    pub step_at_1m_m: f64,
}

impl DepthNoise {
    /// Rejects negative or non-finite values, naming the field.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("size.depth_noise.sigma_at_1m_m", self.sigma_at_1m_m.unwrap_or(0.0)),
            ("size.depth_noise.step_at_1m_m", self.step_at_1m_m),
        ];
        for (field, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(LiftError::InvalidConfig {
                    field,
                    value: v.to_string(),
                    requirement: "be a finite depth error >= 0 m".into(),
                });
            }
        }
        Ok(())
    }
}

/// σ(z) = `at_1m` · z² and q(z) = `step_at_1m` · z², metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct NoiseModel {
    pub at_1m: f64,
    pub step_at_1m: f64,
}

impl NoiseModel {
    /// The random part, σ(z).
    pub fn random(&self, z: f64) -> f64 {
        self.at_1m * z * z
    }

    /// The standard deviation of one depth, both parts: `√(σ² + q²/12)`.
    pub fn sigma(&self, z: f64) -> f64 {
        self.fitted(z, 1.0)
    }

    /// The standard error of a depth fitted with `leverage`: the random part
    /// averages, the quantisation does not.
    pub fn fitted(&self, z: f64, leverage: f64) -> f64 {
        let q = self.step_at_1m * z * z;
        (self.random(z).powi(2) * leverage + q * q / 12.0).sqrt()
    }
}
