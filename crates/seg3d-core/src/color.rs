//! Colour images (RGB8) registered to the depth image.

use crate::error::{CoreError, Result};

/// An owned RGB8 image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorImage {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl ColorImage {
    /// Wraps an RGB8 buffer of `width * height * 3` bytes.
    pub fn from_rgb8(width: u32, height: u32, rgb: Vec<u8>) -> Result<ColorImage> {
        RgbView::new(width, height, &rgb)?;
        Ok(ColorImage { width, height, rgb })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The raw RGB8 bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.rgb
    }

    /// A borrowed view, as seg3d-lift's `lift_frame` takes it.
    pub fn view(&self) -> RgbView<'_> {
        RgbView { width: self.width, height: self.height, rgb: &self.rgb }
    }
}

/// A borrowed RGB8 image (e.g. the buffer a segmenter already holds).
#[derive(Clone, Copy, Debug)]
pub struct RgbView<'a> {
    width: u32,
    height: u32,
    rgb: &'a [u8],
}

impl<'a> RgbView<'a> {
    /// Checks that `rgb` holds exactly `width * height * 3` bytes.
    pub fn new(width: u32, height: u32, rgb: &'a [u8]) -> Result<RgbView<'a>> {
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(CoreError::InvalidBuffer(format!(
                "colour buffer has {} bytes but a {width}x{height} RGB8 image needs {expected}",
                rgb.len()
            )));
        }
        Ok(RgbView { width, height, rgb })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The colour of the pixel with row-major index `i`.
    #[inline(always)]
    pub fn at(&self, i: usize) -> [u8; 3] {
        [self.rgb[3 * i], self.rgb[3 * i + 1], self.rgb[3 * i + 2]]
    }
}

/// `v.round() as u8`, the value to the nearest integer with halves away from zero, then
/// saturated to 0..=255 (NaN to 0), without the call into libm that `f64::round` costs on the
/// baseline x86-64 target (no SSE4.1): the colour of every point of a viewer page and every
/// pixel of a depth image goes through it. Exact: for `0 <= v < 256` the truncation `t` has
/// `v / 2 <= t <= v` (or is 0), so `v - t` is the exact fraction (Sterbenz).
#[inline]
pub fn channel_u8(v: f64) -> u8 {
    let t = v as u8;
    if v - t as f64 >= 0.5 { t.saturating_add(1) } else { t }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against `round() as u8` on every quarter from -3 to 260 (the halves are the ties), values
    /// a rounding step either side of each half, infinities and NaN.
    #[test]
    fn a_channel_rounds_as_round_does() {
        let mut values: Vec<f64> = (-12..=1040).map(|q| q as f64 / 4.0).collect();
        for h in 0..=256 {
            let half = h as f64 + 0.5;
            values.extend([half.next_down(), half.next_up(), (h as f64).next_down(), (h as f64).next_up()]);
        }
        values.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300, 0.49999999999999994, -0.0]);
        for v in values {
            assert_eq!(channel_u8(v), v.round() as u8, "{v:?}");
        }
    }
}
