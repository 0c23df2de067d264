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
