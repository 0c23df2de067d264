//! Depth files: 16-bit PNG with a depth scale, 32-bit float TIFF and NumPy `.npy` in metres.

use std::path::Path;

use seg3d_core::{DepthImage, check_depth_scale};

use crate::error::{IoError, Result};
use crate::npy;

/// Reads a 16-bit single-channel PNG whose values are `depth_scale`
/// units per metre (1000 for millimetres, 5000 for TUM); 0 means no depth.
pub fn read_depth_png(path: impl AsRef<Path>, depth_scale: f64) -> Result<DepthImage> {
    let path = path.as_ref();
    check_depth_scale(depth_scale)?;
    let bytes = std::fs::read(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
    depth_of_png(&bytes, depth_scale).map_err(|message| IoError::DepthFile { path: path.to_path_buf(), message })
}

/// Decodes a 16-bit single-channel depth PNG held in memory as [`read_depth_png`] decodes a
/// file; `what` names it in the error (e.g. "input `depth`").
pub fn decode_depth_png(bytes: &[u8], depth_scale: f64, what: &str) -> Result<DepthImage> {
    check_depth_scale(depth_scale)?;
    depth_of_png(bytes, depth_scale).map_err(|message| IoError::Encoded { what: what.to_string(), message })
}

/// The depth in a PNG's bytes, or what is wrong with them.
fn depth_of_png(bytes: &[u8], depth_scale: f64) -> std::result::Result<DepthImage, String> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| format!("not a readable PNG ({e})"))?;
    match img {
        image::DynamicImage::ImageLuma16(buf) => {
            let (w, h) = buf.dimensions();
            DepthImage::from_u16(w, h, buf.as_raw(), depth_scale).map_err(|e| e.to_string())
        }
        other => Err(format!(
            "depth PNGs must be 16-bit single-channel, this one is {:?}; an 8-bit or colour \
             PNG is a visualisation, not depth",
            other.color()
        )),
    }
}

/// Reads a single-channel 32-bit (or 64-bit) float TIFF of depth in metres.
pub fn read_depth_tiff(path: impl AsRef<Path>) -> Result<DepthImage> {
    use tiff::decoder::{Decoder, DecodingResult};
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
    let bad = |message: String| IoError::DepthFile { path: path.to_path_buf(), message };
    let mut dec = Decoder::new(std::io::BufReader::new(file)).map_err(|e| bad(format!("not a readable TIFF ({e})")))?;
    let (w, h) = dec.dimensions().map_err(|e| bad(format!("not a readable TIFF ({e})")))?;
    let color = dec.colortype().map_err(|e| bad(format!("not a readable TIFF ({e})")))?;
    if !matches!(color, tiff::ColorType::Gray(32) | tiff::ColorType::Gray(64)) {
        return Err(bad(format!("depth TIFFs must be single-channel 32-bit float metres, this one is {color:?}")));
    }
    let data = dec.read_image().map_err(|e| bad(format!("cannot decode the TIFF data ({e})")))?;
    let metres: Vec<f32> = match data {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => {
            return Err(bad(
                "depth TIFFs must hold floating-point samples (metres); this one holds integers".to_string()
            ));
        }
    };
    DepthImage::from_metres(w, h, metres).map_err(|e| bad(e.to_string()))
}

/// Reads a NumPy `.npy` array of shape `(height, width)` or
/// `(height, width, 1)`, dtype `float32` or `float64`, in metres.
pub fn read_depth_npy(path: impl AsRef<Path>) -> Result<DepthImage> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| IoError::Read { path: path.to_path_buf(), source })?;
    let bad = |message: String| IoError::DepthFile { path: path.to_path_buf(), message };
    let arr = npy::parse_f32_image(&bytes).map_err(bad)?;
    DepthImage::from_metres(arr.width, arr.height, arr.values).map_err(|e| bad(e.to_string()))
}

/// Reads a depth file by extension: `.png` (needs `depth_scale`),
/// `.tif`/`.tiff` or `.npy` (metres; `depth_scale` ignored).
pub fn read_depth(path: impl AsRef<Path>, depth_scale: Option<f64>) -> Result<DepthImage> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("png") => {
            let scale = depth_scale.ok_or_else(|| IoError::DepthFile {
                path: path.to_path_buf(),
                message: "a 16-bit depth PNG needs a depth scale (units per metre); give it \
                          in the camera file or as an option"
                    .to_string(),
            })?;
            read_depth_png(path, scale)
        }
        Some("tif") | Some("tiff") => read_depth_tiff(path),
        Some("npy") => read_depth_npy(path),
        _ => Err(IoError::DepthFile {
            path: path.to_path_buf(),
            message: "unknown depth file type; use .png (16-bit), .tif/.tiff (32-bit float \
                      metres) or .npy (float metres)"
                .to_string(),
        }),
    }
}
