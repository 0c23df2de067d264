//! Reading image files (colour, masks, labels) with errors that name the file.

use std::path::Path;

use image::DynamicImage;
use seg3d_core::{ColorImage, Mask};

use crate::error::{IoError, Result};

/// Reads and decodes any image `image` knows; `what` says in the error
/// what the file should have been (e.g. "PNG, JPEG or TIFF colour image").
pub(crate) fn read_image(path: &Path, what: &str) -> Result<DynamicImage> {
    let bytes = std::fs::read(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
    image::load_from_memory(&bytes)
        .map_err(|e| IoError::ImageFile { path: path.to_path_buf(), message: format!("not a readable {what} ({e})") })
}

/// Decodes a PNG, JPEG or TIFF file; grey, RGBA and 16-bit images are
/// converted to RGB8.
pub fn read_color(path: impl AsRef<Path>) -> Result<ColorImage> {
    let path = path.as_ref();
    rgb_of(read_image(path, COLOR_FORMATS)?)
}

/// Decodes a PNG, JPEG or TIFF colour image held in memory, converted as [`read_color`]
/// converts a file; `what` names it in the error (e.g. "input `image`").
pub fn decode_color(bytes: &[u8], what: &str) -> Result<ColorImage> {
    let img = image::load_from_memory(bytes).map_err(|e| IoError::Encoded {
        what: what.to_string(),
        message: format!("not a readable {COLOR_FORMATS} ({e})"),
    })?;
    rgb_of(img)
}

/// What a colour image may be.
const COLOR_FORMATS: &str = "PNG, JPEG or TIFF colour image";

fn rgb_of(img: DynamicImage) -> Result<ColorImage> {
    let rgb = img.to_rgb8();
    let (width, height) = rgb.dimensions();
    Ok(ColorImage::from_rgb8(width, height, rgb.into_raw())?)
}

/// Reads a mask image (PNG or any format `image` decodes); a pixel whose
/// grey value (after conversion to 8-bit luma) is non-zero is inside.
pub fn read_mask_png(path: impl AsRef<Path>) -> Result<Mask> {
    let path = path.as_ref();
    let img = read_image(path, "mask image")?;
    let luma = img.to_luma8();
    let (w, h) = luma.dimensions();
    Ok(Mask::from_bytes(w, h, luma.as_raw())?)
}
