//! Per-pixel mask probabilities at full image resolution: what PointRend gives
//! once its mask is pasted into the image, before it is thresholded.

use crate::error::{CoreError, Result};

/// A mask probability map over the whole image, row-major, every value in
/// `[0, 1]`. The object's outline is its 0.5 iso-contour (see
/// seg3d-lift's `trace_outline`); a pixel is inside where `p >= 0.5`,
/// as detectron2's `paste_masks_in_image` thresholds.
///
/// The sub-pixel outline assumes the map is *calibrated near 0.5*: a pixel
/// the object half covers reads about 0.5, as an anti-aliased (area-coverage)
/// mask or a bilinearly upsampled mask head gives. A map already thresholded
/// to 0/1 carries no sub-pixel information; the outline then falls back to
/// pixel edges (see seg3d-lift's `OutlinePoint::localisation_px`).
#[derive(Clone, Debug)]
pub struct ProbabilityMap {
    width: u32,
    height: u32,
    data: Vec<f32>,
}

impl ProbabilityMap {
    /// Wraps `width * height` probabilities; each must be finite and in `[0, 1]`.
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<ProbabilityMap> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(CoreError::InvalidBuffer(format!(
                "probability map has {} values but a {width}x{height} map needs {expected}",
                data.len()
            )));
        }
        if let Some((i, p)) = data.iter().enumerate().find(|(_, p)| !(0.0..=1.0).contains(*p)) {
            return Err(CoreError::InvalidBuffer(format!(
                "probability map value {p} at pixel ({}, {}) is not in [0, 1]; pass probabilities \
                 (sigmoid of the mask logits), not logits",
                i % width as usize,
                i / width as usize
            )));
        }
        Ok(ProbabilityMap { width, height, data })
    }

    /// From a function of `(u, v)` = (column, row); fails like [`ProbabilityMap::new`].
    pub fn from_fn(width: u32, height: u32, mut p: impl FnMut(u32, u32) -> f32) -> Result<ProbabilityMap> {
        let data = (0..height).flat_map(|v| (0..width).map(move |u| (u, v))).map(|(u, v)| p(u, v)).collect();
        ProbabilityMap::new(width, height, data)
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The probability at pixel `(u, v)`.
    pub fn get(&self, u: u32, v: u32) -> f32 {
        self.data[v as usize * self.width as usize + u as usize]
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }
}

/// Maps are equal when every value has the same bits, which makes equality
/// an equivalence (values are never NaN).
impl PartialEq for ProbabilityMap {
    fn eq(&self, other: &Self) -> bool {
        self.width == other.width
            && self.height == other.height
            && self.data.iter().zip(&other.data).all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

impl Eq for ProbabilityMap {}
