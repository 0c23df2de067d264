//! Instance masks and the instances a segmenter hands over.

use std::path::Path;

use crate::error::{LiftError, Result};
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
            return Err(LiftError::InvalidBuffer(format!(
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
    /// [`trace_outline`](crate::trace_outline)). The map must have the mask's size.
    pub fn with_probability(mut self, map: ProbabilityMap) -> Result<Mask> {
        if (map.width(), map.height()) != (self.width, self.height) {
            return Err(LiftError::SizeMismatch {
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

    /// Reads a mask image (PNG or any format `image` decodes); a pixel whose
    /// grey value (after conversion to 8-bit luma) is non-zero is inside.
    pub fn from_png(path: impl AsRef<Path>) -> Result<Mask> {
        let path = path.as_ref();
        let img = crate::image_file::read_image(path, "mask image")?;
        let luma = img.to_luma8();
        let (w, h) = luma.dimensions();
        Mask::from_bytes(w, h, luma.as_raw())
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

/// One detected object instance, as any instance segmenter reports it.
#[derive(Clone, Debug)]
pub struct Instance {
    /// The object's pixels; must have the depth image's size. A mask made
    /// with [`Mask::from_probability`] or [`Mask::with_probability`] also
    /// carries the segmenter's probabilities, for a sub-pixel outline.
    pub mask: Mask,
    /// Class label, e.g. `"cup"`.
    pub class_name: String,
    /// Detection confidence in [0, 1].
    pub score: f32,
    /// The detector's 2D box `[x0, y0, x1, y1]` in pixels, if it has one
    /// (carried into the report unchanged).
    pub bbox: Option<[f32; 4]>,
}

/// Here rather than in `probability.rs`, so that the map does not depend on the mask that
/// carries it.
impl ProbabilityMap {
    /// The binary mask `p >= 0.5`, carrying this map (see [`Mask::from_probability`]).
    pub fn to_mask(self) -> Mask {
        Mask::from_probability(self)
    }
}
