//! Reading frames (colour, depth, camera), sequences of frames and user masks, with every
//! inconsistency reported before any work is done.

use std::path::{Path, PathBuf};

use seg3d_core::{Camera, ColorImage, DepthImage, Instance, Instances, Mask};

use crate::error::{Error, Message, OptionField, Piece, Result};
use crate::message;

/// One aligned RGB-D frame and its camera.
#[derive(Clone, Debug)]
pub struct Frame {
    /// A name for outputs and messages (the colour file's stem).
    pub name: String,
    /// The colour image.
    pub color: ColorImage,
    /// The depth image, metres.
    pub depth: DepthImage,
    /// The camera.
    pub camera: Camera,
}

/// Reads the camera file, failing with the file's name.
pub fn read_camera(path: &Path) -> Result<Camera> {
    exists(path, "camera file")?;
    Ok(seg3d_io::read_camera(path)?)
}

/// Fails with a clear message when `path` is not a file.
pub fn exists(path: &Path, what: impl Into<Message>) -> Result<()> {
    let why = if path.is_file() {
        return Ok(());
    } else if path.exists() {
        "is not a file"
    } else {
        "does not exist"
    };
    let mut message = what.into();
    message.0.push(Piece::Text(format!(" {} {why}", path.display())));
    Err(Error::Input(message))
}

/// Reads the JSON file at `path` (`what` it should be, e.g. "size calibration"): a missing
/// file, an unreadable one and one that is not that JSON are each an input error naming the
/// file, the last with `fix` (how to make a good one).
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str, fix: &str) -> Result<T> {
    exists(path, what.to_string())?;
    let text = std::fs::read_to_string(path).map_err(|e| Error::input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Error::input(format!("{} is not a {what} ({e}); {fix}", path.display())))
}

/// Reads the colour image and checks it against the camera.
pub fn read_color(path: &Path, camera: &Camera) -> Result<ColorImage> {
    exists(path, "colour image")?;
    let color = seg3d_io::read_color(path)?;
    camera.check_size(&format!("colour image {}", path.display()), color.width(), color.height())?;
    Ok(color)
}

/// Reads one frame. `depth_scale` (units per metre) overrides the camera's.
pub fn read_frame(color: &Path, depth: &Path, camera: &Camera, depth_scale: Option<f64>) -> Result<Frame> {
    let color_img = read_color(color, camera)?;
    exists(depth, "depth image")?;
    let scale = depth_scale.or(camera.depth_scale);
    let depth_img = seg3d_io::read_depth(depth, scale)?;
    camera.check_size(&format!("depth image {}", depth.display()), depth_img.width(), depth_img.height())?;
    let name = color.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "frame".into());
    Ok(Frame { name, color: color_img, depth: depth_img, camera: camera.clone() })
}

/// A (colour, depth) file pair of a sequence.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FramePaths {
    /// Name of the frame's output folder.
    pub name: String,
    /// Colour file.
    pub color: PathBuf,
    /// Depth file.
    pub depth: PathBuf,
}

fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        Error::input(format!("cannot list {}: {e} (a sequence folder needs color/ and depth/)", dir.display()))
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg" | "tif" | "tiff" | "npy")
                })
        })
        .collect();
    files.sort();
    Ok(files)
}

/// The images (PNG, JPEG, TIFF) of a folder, sorted by name; an error for a folder that does
/// not exist or holds none.
pub fn images_in(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Err(Error::input(format!("image folder {} does not exist", dir.display())));
    }
    let files: Vec<PathBuf> = image_files(dir)?
        .into_iter()
        .filter(|p| !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy")))
        .collect();
    if files.is_empty() {
        return Err(Error::input(format!(
            "image folder {} holds no images (.png, .jpg, .jpeg, .tif, .tiff)",
            dir.display()
        )));
    }
    Ok(files)
}

/// The output folder names of a list of images: their file stems, or, when two stems are
/// the same (`scene_0000/color.png`, `scene_0001/color.png`), `<folder>_<stem>`; an error when
/// those are not all different either.
pub fn frame_names(paths: &[PathBuf]) -> Result<Vec<String>> {
    let stems: Vec<String> = paths.iter().map(|p| stem(p)).collect();
    let with_folder = |p: &PathBuf| {
        let folder = p.parent().and_then(|d| d.file_name()).map(|d| d.to_string_lossy().into_owned());
        folder.map_or_else(|| stem(p), |d| format!("{d}_{}", stem(p)))
    };
    let names = if first_repeat(&stems).is_some() { paths.iter().map(with_folder).collect() } else { stems };
    if let Some((j, i)) = first_repeat(&names) {
        return Err(Error::input(format!(
            "{} and {} would both write to the output folder `{}` (each image gets a folder of its \
             name); rename one",
            paths[j].display(),
            paths[i].display(),
            names[i]
        )));
    }
    Ok(names)
}

/// The first `(j, i)`, `j < i`, with `names[j] == names[i]`.
fn first_repeat(names: &[String]) -> Option<(usize, usize)> {
    names.iter().enumerate().find_map(|(i, n)| names[..i].iter().position(|m| m == n).map(|j| (j, i)))
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The frames of a sequence folder with `color/` (or `rgb/`) and `depth/` subfolders, matched
/// by sorted file name.
pub fn sequence_dir(dir: &Path) -> Result<Vec<FramePaths>> {
    if !dir.is_dir() {
        return Err(Error::input(format!("sequence folder {} does not exist", dir.display())));
    }
    let color_dir =
        ["color", "rgb"].iter().map(|d| dir.join(d)).find(|d| d.is_dir()).ok_or_else(|| {
            Error::input(format!("sequence folder {} has no color/ (or rgb/) subfolder", dir.display()))
        })?;
    let depth_dir = dir.join("depth");
    if !depth_dir.is_dir() {
        return Err(Error::input(format!("sequence folder {} has no depth/ subfolder", dir.display())));
    }
    let colors = image_files(&color_dir)?;
    let depths = image_files(&depth_dir)?;
    if colors.is_empty() {
        return Err(Error::input(format!("{} holds no images", color_dir.display())));
    }
    if colors.len() != depths.len() {
        return Err(Error::Input(message![
            format!(
                "{} holds {} images but {} holds {}; a sequence needs one depth image per colour image \
                 (or pair them with an associations file, ",
                color_dir.display(),
                colors.len(),
                depth_dir.display(),
                depths.len()
            ),
            OptionField::Associations,
            ")",
        ]));
    }
    Ok(colors.into_iter().zip(depths).map(|(color, depth)| FramePaths { name: stem(&color), color, depth }).collect())
}

/// The frames of a TUM-style associations file: lines `t_rgb rgb/x.png t_depth depth/y.png`
/// (paths relative to the file's folder; `#` starts a comment).
pub fn associations(file: &Path) -> Result<Vec<FramePaths>> {
    exists(file, "associations file")?;
    let text = std::fs::read_to_string(file)
        .map_err(|e| Error::input(format!("cannot read associations file {}: {e}", file.display())))?;
    let base = file.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 4 {
            return Err(Error::input(format!(
                "{} line {}: expected `t_rgb rgb/file.png t_depth depth/file.png`, got `{line}`",
                file.display(),
                n + 1
            )));
        }
        out.push(FramePaths { name: f[0].to_string(), color: base.join(f[1]), depth: base.join(f[3]) });
    }
    if out.is_empty() {
        return Err(Error::input(format!("associations file {} lists no frames", file.display())));
    }
    Ok(out)
}

/// Instances from a label image: 0 is background, value `i > 0` is instance `i` (in increasing
/// order of value). `class_names[k]` names the k-th instance (default `object`).
pub fn masks_from_label_png(path: &Path, camera: &Camera, class_names: &[String]) -> Result<Instances> {
    let labels = read_label_image(path, camera)?;
    let instances = instances_of_labels(&labels, camera, |k, _| class_names.get(k).cloned(), false)?;
    if instances.is_empty() {
        return Err(Error::input(format!("label image {} has no instance (every pixel is 0)", path.display())));
    }
    Ok(instances)
}

/// A label image's values, row-major, the camera's size: 16-bit images keep their values;
/// 8-bit ones are read as 8-bit (`to_luma16` would scale them by 257).
pub fn read_label_image(path: &Path, camera: &Camera) -> Result<Vec<u16>> {
    exists(path, "label image")?;
    let img = image::open(path)
        .map_err(|e| Error::input(format!("label image {}: not a readable image ({e})", path.display())))?;
    camera.check_size(&format!("label image {}", path.display()), img.width(), img.height())?;
    Ok(match img.color() {
        image::ColorType::L16 | image::ColorType::La16 | image::ColorType::Rgb16 | image::ColorType::Rgba16 => {
            img.to_luma16().into_raw()
        }
        _ => img.to_luma8().into_raw().into_iter().map(u16::from).collect(),
    })
}

/// One instance per value > 0 of `labels`, in increasing order of value, scores 1; the k-th
/// (value `v`) is named `name(k, v)`, `object` where that gives none, and has `v` as its label
/// when `value_as_label`.
pub fn instances_of_labels(
    labels: &[u16],
    camera: &Camera,
    name: impl Fn(usize, u16) -> Option<String>,
    value_as_label: bool,
) -> Result<Instances> {
    let mut values: Vec<u16> = labels.iter().copied().filter(|&v| v > 0).collect();
    values.sort_unstable();
    values.dedup();
    let (w, h) = (camera.width, camera.height);
    let items = values
        .iter()
        .enumerate()
        .map(|(k, &value)| {
            Ok(Instance {
                mask: Mask::new(w, h, labels.iter().map(|&v| v == value).collect())?,
                class_name: name(k, value).unwrap_or_else(|| "object".into()),
                score: 1.0,
                bbox: None,
                label: value_as_label.then_some(value as usize),
            })
        })
        .collect::<Result<_>>()?;
    Ok(Instances::new(w, h, items)?)
}

/// One instance per mask image (non-zero = inside); the class is `class_names[k]` or the file's
/// stem.
pub fn masks_from_files(paths: &[PathBuf], camera: &Camera, class_names: &[String]) -> Result<Instances> {
    let items = paths
        .iter()
        .enumerate()
        .map(|(k, p)| {
            exists(p, "mask image")?;
            let mask = seg3d_io::read_mask_png(p)?;
            camera.check_size(&format!("mask image {}", p.display()), mask.width(), mask.height())?;
            Ok(Instance {
                mask,
                class_name: class_names.get(k).cloned().unwrap_or_else(|| stem(p)),
                score: 1.0,
                bbox: None,
                label: None,
            })
        })
        .collect::<Result<_>>()?;
    Ok(Instances::new(camera.width, camera.height, items)?)
}
