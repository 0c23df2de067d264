//! Binary instance masks over the whole image, optionally carrying their probabilities.

use crate::error::{CoreError, Result};
use crate::probability::ProbabilityMap;

/// A binary instance mask over the whole image, row-major, optionally with
/// the segmenter's per-pixel probabilities ([`Mask::with_probability`]),
/// from which the object's outline is traced at sub-pixel precision.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    width: u32,
    height: u32,
    data: Vec<bool>,
    probability: Option<Box<ProbabilityMap>>,
}

impl Mask {
    /// Wraps `width * height` booleans.
    pub fn new(width: u32, height: u32, data: Vec<bool>) -> Result<Mask> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(CoreError::InvalidBuffer(format!(
                "mask has {} values but a {width}x{height} mask needs {expected}",
                data.len()
            )));
        }
        Ok(Mask { width, height, data, probability: None })
    }

    /// From one byte per pixel; any non-zero byte is inside the mask.
    pub fn from_bytes(width: u32, height: u32, bytes: &[u8]) -> Result<Mask> {
        Mask::new(width, height, bytes.iter().map(|&b| b != 0).collect())
    }

    /// From a predicate on `(u, v)` = (column, row).
    pub fn from_fn(width: u32, height: u32, mut inside: impl FnMut(u32, u32) -> bool) -> Mask {
        let mut data = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height {
            for u in 0..width {
                data.push(inside(u, v));
            }
        }
        Mask { width, height, data, probability: None }
    }

    /// The mask `p >= 0.5` of a probability map, keeping the map for the
    /// sub-pixel outline.
    pub fn from_probability(map: ProbabilityMap) -> Mask {
        let data = map.as_slice().iter().map(|&p| p >= 0.5).collect();
        Mask { width: map.width(), height: map.height(), data, probability: Some(Box::new(map)) }
    }

    /// Attaches the segmenter's probabilities to this mask (which keeps its
    /// own pixels; the outline is taken where both agree, see
    /// seg3d-lift's `trace_outline`). The map must have the mask's size.
    pub fn with_probability(mut self, map: ProbabilityMap) -> Result<Mask> {
        if (map.width(), map.height()) != (self.width, self.height) {
            return Err(CoreError::SizeMismatch {
                what: "the probability map".to_string(),
                found: (map.width(), map.height()),
                reference: "its mask".to_string(),
                expected: (self.width, self.height),
                hint: "paste the mask probabilities into the full image, as the binary mask is".to_string(),
            });
        }
        self.probability = Some(Box::new(map));
        Ok(self)
    }

    /// The probabilities, if the mask has them.
    pub fn probability(&self) -> Option<&ProbabilityMap> {
        self.probability.as_deref()
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Whether pixel `(u, v)` is inside.
    pub fn get(&self, u: u32, v: u32) -> bool {
        self.data[v as usize * self.width as usize + u as usize]
    }

    /// Number of pixels inside.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[bool] {
        &self.data
    }
}

/// Here rather than in `probability.rs`, so that the map does not depend on the mask that
/// carries it.
impl ProbabilityMap {
    /// The binary mask `p >= 0.5`, carrying this map (see [`Mask::from_probability`]).
    pub fn to_mask(self) -> Mask {
        Mask::from_probability(self)
    }
}
