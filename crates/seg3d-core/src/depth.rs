//! Depth images in metres (their files are read by seg3d-io).

use crate::error::{CoreError, Result};

/// A depth image in metres, row-major, `width * height` values.
///
/// Values are stored as they were measured; 0, NaN, infinities and values
/// outside the configured seg3d-lift's `DepthRange` are treated as
/// "no depth" when lifting, so they may be left in place.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    width: u32,
    height: u32,
    metres: Vec<f32>,
}

impl DepthImage {
    /// Wraps depth values already in metres.
    pub fn from_metres(width: u32, height: u32, metres: Vec<f32>) -> Result<DepthImage> {
        let expected = width as usize * height as usize;
        if width == 0 || height == 0 || metres.len() != expected {
            return Err(CoreError::InvalidBuffer(format!(
                "depth buffer has {} values but a {width}x{height} image needs {expected} (and a non-zero size)",
                metres.len()
            )));
        }
        Ok(DepthImage { width, height, metres })
    }

    /// Converts raw 16-bit depth units to metres: `d / depth_scale`, computed
    /// in `f32` exactly as Open3D's `ConvertDepthToFloatImage` does, so that
    /// lifted clouds match Open3D's to the last bit.
    pub fn from_u16(width: u32, height: u32, raw: &[u16], depth_scale: f64) -> Result<DepthImage> {
        check_depth_scale(depth_scale)?;
        let expected = width as usize * height as usize;
        if width == 0 || height == 0 || raw.len() != expected {
            return Err(CoreError::InvalidBuffer(format!(
                "depth buffer has {} values but a {width}x{height} image needs {expected} (and a non-zero size)",
                raw.len()
            )));
        }
        let s = depth_scale as f32;
        let metres = raw.iter().map(|&d| d as f32 / s).collect();
        Ok(DepthImage { width, height, metres })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The depth of pixel `(u, v)` in metres, as stored.
    pub fn get(&self, u: u32, v: u32) -> f32 {
        self.metres[v as usize * self.width as usize + u as usize]
    }

    /// All values, row-major, metres.
    pub fn as_slice(&self) -> &[f32] {
        &self.metres
    }
}

/// Fails unless `depth_scale` (raw depth units per metre) is finite and positive.
pub fn check_depth_scale(depth_scale: f64) -> Result<()> {
    if depth_scale.is_finite() && depth_scale > 0.0 {
        Ok(())
    } else {
        Err(CoreError::InvalidValue(format!(
            "depth_scale = {depth_scale} must be a finite positive number of depth units per metre \
             (1000 for millimetres, 5000 for TUM)"
        )))
    }
}
