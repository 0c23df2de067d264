//! Writing a scene's folder: `color.png`, `depth.png`, `labels.png`, `camera.json`,
//! `ground_truth.json`. No file is replaced unless asked.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::ImageEncoder;
use image::codecs::png::PngEncoder;

use crate::SynthFrame;
use crate::error::{Result, SynthError};

/// The file names a scene folder holds, in the order they are written.
pub const FILE_NAMES: [&str; 5] = ["color.png", "depth.png", "labels.png", "camera.json", "ground_truth.json"];

/// Depth in metres to 16-bit units: `round(z * scale)`, 0 for no depth or beyond the range.
pub fn quantize_depth(depth_m: &[f64], scale: f64) -> Vec<u16> {
    depth_m
        .iter()
        .map(|&z| {
            let q = (z * scale).round();
            if q >= 1.0 && q <= u16::MAX as f64 { q as u16 } else { 0 }
        })
        .collect()
}

pub(crate) fn png(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &[u8],
    color: image::ExtendedColorType,
) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    PngEncoder::new(&mut buf)
        .write_image(bytes, width, height, color)
        .map_err(|e| SynthError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(buf)
}

pub(crate) fn u16_bytes(v: &[u16]) -> Vec<u8> {
    // `image` takes 16-bit samples as native-endian bytes and writes big-endian PNG.
    v.iter().flat_map(|x| x.to_ne_bytes()).collect()
}

/// The encoded files of a frame, `(name, bytes)`, in [`FILE_NAMES`] order.
pub fn encode(frame: &SynthFrame) -> Result<Vec<(&'static str, Vec<u8>)>> {
    let (w, h) = (frame.scene.camera.width, frame.scene.camera.height);
    let p = |n: &str| PathBuf::from(n);
    let mut camera = serde_json::to_string_pretty(&frame.scene.camera)?;
    camera.push('\n');
    let mut gt = frame.ground_truth.to_json()?;
    gt.push('\n');
    Ok(vec![
        ("color.png", png(&p("color.png"), w, h, &frame.color, image::ExtendedColorType::Rgb8)?),
        ("depth.png", png(&p("depth.png"), w, h, &u16_bytes(&frame.depth_u16), image::ExtendedColorType::L16)?),
        ("labels.png", png(&p("labels.png"), w, h, &u16_bytes(&frame.clean.labels), image::ExtendedColorType::L16)?),
        ("camera.json", camera.into_bytes()),
        ("ground_truth.json", gt.into_bytes()),
    ])
}

/// Writes the frame's files into `dir` (created if missing). With `overwrite = false` nothing
/// is written when any of the files exists. Returns the paths written.
pub fn write_scene(dir: &Path, frame: &SynthFrame, overwrite: bool) -> Result<Vec<PathBuf>> {
    let files = encode(frame)?;
    if !overwrite && let Some(existing) = FILE_NAMES.iter().map(|n| dir.join(n)).find(|p| p.exists()) {
        return Err(SynthError::OutputExists { path: existing });
    }
    std::fs::create_dir_all(dir).map_err(|source| SynthError::Write { path: dir.to_path_buf(), source })?;
    let mut written = Vec::new();
    for (name, bytes) in files {
        let path = dir.join(name);
        write_file(&path, &bytes, overwrite)?;
        written.push(path);
    }
    Ok(written)
}

/// Writes `bytes` to `path`: replacing it with `overwrite`, else only if it does not exist
/// ([`SynthError::OutputExists`]).
pub fn write_file(path: &Path, bytes: &[u8], overwrite: bool) -> Result<()> {
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true);
    if overwrite {
        opts.create(true).truncate(true);
    } else {
        opts.create_new(true);
    }
    let mut f = opts.open(path).map_err(|source| match source.kind() {
        std::io::ErrorKind::AlreadyExists => SynthError::OutputExists { path: path.to_path_buf() },
        _ => SynthError::Write { path: path.to_path_buf(), source },
    })?;
    f.write_all(bytes).map_err(|source| SynthError::Write { path: path.to_path_buf(), source })
}
