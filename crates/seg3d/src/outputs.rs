//! Writing a frame's results into a folder: one cloud per instance, the background cloud,
//! the labelled `scene.ply`, `report.json`, `detections3d.json`, the masks (`instances.png`,
//! optionally one PNG each), `viewer.html` and the three images; the clouds, scene and boxes
//! again in every [`CoordinateFrame`] asked for. Nothing is replaced unless the caller asked for it.

use std::path::{Path, PathBuf};

use seg3d_core::{CocoRle, Instances, PointCloud, RigidTransform};
use seg3d_io::{Detection3DArray, Object3D, Time};
use seg3d_io::{
    FrameReport, InstanceLabels, PcdFormat, PlyFormat, ScenePart, write_mask_png, write_pcd, write_ply_in_frame,
    write_scene_ply,
};
use seg3d_lift::{FramedMeasurements, LiftedFrame, measure_in_frame};
use seg3d_viewer::{ViewerOptions, ViewerScene, write_viewer_html};
use serde::Serialize;

use crate::boxes::instance_box;
use crate::categories::Categories;
use crate::coordinate_frames::{CAMERA_FRAME_ID, CoordinateFrame};
use crate::error::{Error, OptionField, Result};
use crate::message;
use crate::pipeline::Timings;
use crate::render;

/// Point cloud file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CloudFormat {
    /// PLY (`.ply`).
    #[default]
    Ply,
    /// PCD v0.7 (`.pcd`).
    Pcd,
}

impl CloudFormat {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            CloudFormat::Ply => "ply",
            CloudFormat::Pcd => "pcd",
        }
    }
}

/// How clouds are written.
#[derive(Clone, Copy, Debug, Default)]
pub struct CloudOptions {
    /// File format.
    pub format: CloudFormat,
    /// ASCII instead of binary.
    pub ascii: bool,
}

/// What a frame's folder gets besides the clouds' format.
#[derive(Clone, Debug, Default)]
pub struct FrameOptions {
    /// How clouds are written.
    pub cloud: CloudOptions,
    /// One PNG per instance mask (`mask_XX_<class>.png`) besides `instances.png`.
    pub mask_pngs: bool,
    /// Frames to write the clouds, centroids and boxes in besides the camera's.
    pub frames: Vec<CoordinateFrame>,
    /// The frame's capture time, seconds (the stamp of `detections3d.json`; 0 when unknown).
    pub stamp: Option<f64>,
    /// The category ids of the classes; from the instances' names when `None`.
    pub categories: Option<Categories>,
}

impl From<CloudOptions> for FrameOptions {
    fn from(cloud: CloudOptions) -> FrameOptions {
        FrameOptions { cloud, ..FrameOptions::default() }
    }
}

/// Whether [`write_frame`] (or [`write_coco_results`] as `results.json`) writes files of this name:
/// what `force` may clear from a previous run. A front end that writes files of its own besides
/// adds their names ([`prepare_dir`]).
pub fn is_frame_output(name: &str) -> bool {
    let cloud = name.ends_with(".ply") || name.ends_with(".pcd");
    (cloud && (name.starts_with("object_") || name.starts_with("background.") || name.starts_with("scene.")))
        || (name.starts_with("mask_") && name.ends_with(".png"))
        || (name.starts_with("detections3d.") && name.ends_with(".json"))
        || matches!(
            name,
            "report.json" | "results.json" | "overlay.png" | "depth.png" | "view.png" | "instances.png" | "viewer.html"
        )
}

/// Refuses an existing output folder unless `force` ([`Error::OutputExists`]); a front end
/// checks this before slow work (loading a model), and [`prepare_dir`] checks it again.
pub fn check_output_dir(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() && !force { Err(Error::OutputExists(dir.to_path_buf())) } else { Ok(()) }
}

/// Makes the output folder. An existing folder is refused unless `force`; with `force` the
/// files a previous seg3d run wrote there (those `is_ours` names: [`is_frame_output`] and the
/// front end's own) are removed first, so no stale object files stay behind, and anything else
/// is left alone.
pub fn prepare_dir(dir: &Path, force: bool, is_ours: impl Fn(&str) -> bool) -> Result<()> {
    check_output_dir(dir, force)?;
    if dir.exists() {
        if !dir.is_dir() {
            return Err(Error::InvalidOption(message![
                OptionField::Out,
                format!(" {} exists and is not a folder", dir.display())
            ]));
        }
        let entries = std::fs::read_dir(dir).map_err(|e| write_err(dir, e))?;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().is_file() && is_ours(&name) {
                std::fs::remove_file(e.path()).map_err(|err| write_err(&e.path(), err))?;
            }
        }
        Ok(())
    } else {
        std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e))
    }
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Write { path: path.to_path_buf(), message: e.to_string() }
}

/// A class name made safe for a file name.
pub fn file_safe(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c.to_ascii_lowercase() } else { '_' })
        .collect();
    if s.is_empty() { "object".into() } else { s }
}

/// The PLY encoding `opts` asks for.
pub fn ply_format(opts: CloudOptions) -> PlyFormat {
    if opts.ascii { PlyFormat::Ascii } else { PlyFormat::BinaryLittleEndian }
}

/// Writes one cloud of frame `frame_id` (a PLY says it in a `comment frame_id` header line; a
/// PCD has no place for it, its file name and `report.json` say it). Refuses an existing file.
pub fn write_cloud(path: &Path, cloud: &PointCloud, opts: CloudOptions, frame_id: &str) -> Result<()> {
    match opts.format {
        CloudFormat::Ply => write_ply_in_frame(path, cloud, ply_format(opts), frame_id, false)?,
        CloudFormat::Pcd => {
            write_pcd(path, cloud, if opts.ascii { PcdFormat::Ascii } else { PcdFormat::Binary }, false)?
        }
    }
    Ok(())
}

/// One detection in the JSON outputs.
#[derive(Clone, Debug, Serialize)]
pub struct DetectionRecord {
    /// Position (score order).
    pub index: usize,
    /// Class name.
    pub class_name: String,
    /// Class id as the model numbers it.
    pub label: Option<usize>,
    /// COCO-style category id (what `scene.ply` and the COCO results file use).
    pub category_id: u32,
    /// Score.
    pub score: f32,
    /// Box `[x0, y0, x1, y1]`, pixels.
    pub bbox: Option<[f32; 4]>,
    /// Mask pixels.
    pub mask_area: usize,
    /// The mask, COCO compressed RLE in the original image's pixels (`{"size": [h, w],
    /// "counts": "..."}`, as pycocotools' `mask.encode` writes it).
    pub segmentation: CocoRle,
}

impl DetectionRecord {
    /// The records of `instances`, classes numbered by their names ([`Categories::of_names`]:
    /// right for seg3d's synthetic classes; [`DetectionRecord::all_with`] takes a model's).
    pub fn all(instances: &Instances) -> Vec<DetectionRecord> {
        DetectionRecord::all_with(instances, &Categories::of_names(instances.iter().map(|i| i.class_name.as_str())))
    }

    /// The records of `instances`, classes numbered by `categories`.
    pub fn all_with(instances: &Instances, categories: &Categories) -> Vec<DetectionRecord> {
        instances
            .iter()
            .enumerate()
            .map(|(index, inst)| DetectionRecord {
                index,
                class_name: inst.class_name.clone(),
                label: inst.label,
                category_id: categories.id(&inst.class_name),
                score: inst.score,
                bbox: inst.bbox,
                mask_area: inst.mask.count(),
                segmentation: CocoRle::encode(&inst.mask),
            })
            .collect()
    }
}

/// `instances.png` (16-bit labels: 0 background, `i + 1` instance `i`) and, with
/// `mask_pngs`, `mask_XX_<class>.png` per instance, into `dir`; returns the paths written.
pub fn write_masks(dir: &Path, instances: &Instances, mask_pngs: bool) -> Result<Vec<PathBuf>> {
    let mut written = vec![dir.join("instances.png")];
    let (width, height) = instances.image_size();
    InstanceLabels::from_instances(width, height, instances.as_slice())?.write_png(&written[0], false)?;
    if mask_pngs {
        for (i, inst) in instances.iter().enumerate() {
            let path = dir.join(format!("mask_{i:02}_{}.png", file_safe(&inst.class_name)));
            write_mask_png(&path, &inst.mask, false)?;
            written.push(path);
        }
    }
    Ok(written)
}

/// `report.json` of `seg3d run` / `seg3d lift`.
#[derive(Debug, Serialize)]
pub struct RunReport<'a> {
    /// The frame's name.
    pub frame: &'a str,
    /// Backend the model ran on (absent for `seg3d lift`).
    pub backend: Option<String>,
    /// Weights file (absent for `seg3d lift`).
    pub weights: Option<String>,
    /// The detections (absent for `seg3d lift`).
    pub detections: Option<Vec<DetectionRecord>>,
    /// The frame `lift`'s positions and `instance_files`, `scene_file` and `detections3d_file`
    /// are in: always `camera` (x right, y down, z forward, metres).
    pub frame_id: &'static str,
    /// Files written per instance, same order as `lift.instances`.
    pub instance_files: Vec<String>,
    /// All clouds in one PLY with per-point `instance` and `class`.
    pub scene_file: String,
    /// The boxes as `vision_msgs/Detection3DArray`.
    pub detections3d_file: String,
    /// The same clouds, centroids and boxes in each other frame asked for.
    pub frames: Vec<CoordinateFrameRecord>,
    /// The lift report: camera, config, per-instance counts and measurements, background.
    pub lift: FrameReport,
    /// Stage timings, milliseconds.
    pub timings_ms: Timings,
}

/// A frame's outputs in another frame (world, robot).
#[derive(Debug, Serialize)]
pub struct CoordinateFrameRecord {
    /// The frame's name.
    pub frame_id: String,
    /// Camera to this frame (`p_frame = rotation p_camera + translation`).
    pub camera_to_frame: RigidTransform,
    /// Per instance (order of `lift.instances`): centroid and boxes here; `null` when empty.
    pub instances: Vec<Option<FramedMeasurements>>,
    /// Cloud files per instance, in this frame.
    pub instance_files: Vec<String>,
    /// The background cloud in this frame.
    pub background_file: String,
    /// `scene.ply` in this frame.
    pub scene_file: String,
    /// `detections3d.json` in this frame.
    pub detections3d_file: String,
}

/// The file of one instance in the camera frame: `object_XX_<class>.<ext>` (the name
/// `write_clouds` gives it: both go through [`instance_stem`] and `in_frame`).
pub fn instance_file_name(index: usize, class_name: &str, format: CloudFormat) -> String {
    in_frame(&instance_stem(index, class_name), None, format.extension())
}

/// `object_XX_<class>`: an instance's file name before its frame and extension.
fn instance_stem(index: usize, class_name: &str) -> String {
    format!("object_{index:02}_{}", file_safe(class_name))
}

/// `stem.<ext>` in the camera frame, `stem.<frame>.<ext>` in another.
fn in_frame(stem: &str, frame: Option<&CoordinateFrame>, ext: &str) -> String {
    match frame {
        None => format!("{stem}.{ext}"),
        Some(f) => format!("{stem}.{}.{ext}", file_safe_keep_case(&f.frame_id)),
    }
}

/// Everything about a frame that goes to disk.
pub struct FrameOutputs<'a> {
    /// The frame's name.
    pub name: &'a str,
    /// The colour image (for the overlay).
    pub color: &'a seg3d_core::ColorImage,
    /// The depth image.
    pub depth: &'a seg3d_core::DepthImage,
    /// The instances that were lifted: a model's detections, or masks a user gave.
    pub instances: &'a Instances,
    /// The lifted frame (one lifted instance per instance, same order).
    pub lifted: &'a LiftedFrame,
    /// The model the instances came from, if one ran.
    pub model: Option<ModelRecord>,
}

/// The model behind a frame's instances, as `report.json` names it.
#[derive(Clone, Debug)]
pub struct ModelRecord {
    /// The backend it ran on.
    pub backend: String,
    /// Its weights file.
    pub weights: String,
}

/// The clouds, `scene.ply` and `detections3d.json` of `lifted` in `frame` (`None`: the
/// camera's); returns the instance files, the background file, and the scene and boxes files.
fn write_clouds(
    dir: &Path,
    lifted: &LiftedFrame,
    frame: Option<&CoordinateFrame>,
    opts: &FrameOptions,
    categories: &Categories,
    written: &mut Vec<PathBuf>,
) -> Result<(Vec<String>, String, String, String)> {
    let frame_id = frame.map_or(CAMERA_FRAME_ID, |f| f.frame_id.as_str());
    let moved: Option<(Vec<PointCloud>, PointCloud)> = frame.map(|f| {
        let t = &f.camera_to_frame;
        (lifted.instances.iter().map(|i| t.apply_cloud(&i.cloud)).collect(), t.apply_cloud(&lifted.background))
    });
    let clouds: Vec<&PointCloud> = match &moved {
        Some((inst, _)) => inst.iter().collect(),
        None => lifted.instances.iter().map(|i| &i.cloud).collect(),
    };
    let background = moved.as_ref().map_or(&lifted.background, |m| &m.1);
    let ext = opts.cloud.format.extension();
    let mut files = Vec::new();
    for (inst, cloud) in lifted.instances.iter().zip(&clouds) {
        let name = in_frame(&instance_stem(inst.index, &inst.class_name), frame, ext);
        write_cloud(&dir.join(&name), cloud, opts.cloud, frame_id)?;
        written.push(dir.join(&name));
        files.push(name);
    }
    let bg = in_frame("background", frame, ext);
    write_cloud(&dir.join(&bg), background, opts.cloud, frame_id)?;
    written.push(dir.join(&bg));

    let mut parts = vec![ScenePart { cloud: background, instance: 0, class: 0 }];
    for (inst, cloud) in lifted.instances.iter().zip(&clouds) {
        parts.push(ScenePart { cloud, instance: inst.index as i32 + 1, class: categories.id(&inst.class_name) as i32 });
    }
    let scene = in_frame("scene", frame, "ply");
    write_scene_ply(dir.join(&scene), &parts, frame_id, ply_format(opts.cloud), false)?;
    written.push(dir.join(&scene));

    let boxes = in_frame("detections3d", frame, "json");
    detections3d(lifted, frame, opts.stamp.unwrap_or(0.0))?.write(dir.join(&boxes), false)?;
    written.push(dir.join(&boxes));
    Ok((files, bg, scene, boxes))
}

/// What `detections3d.json` holds for `lifted` in `frame` (`None`: the camera's), stamped
/// `stamp` seconds: one box per lifted instance that has one, its index as id.
pub fn detections3d(lifted: &LiftedFrame, frame: Option<&CoordinateFrame>, stamp: f64) -> Result<Detection3DArray> {
    let objects: Vec<Object3D> = lifted
        .instances
        .iter()
        .filter_map(|inst| {
            let b = instance_box(inst)?;
            Some(Object3D {
                id: inst.index.to_string(),
                class_id: inst.class_name.clone(),
                score: inst.score as f64,
                bbox: frame.map_or(b, |f| b.transformed(&f.camera_to_frame)),
            })
        })
        .collect();
    let frame_id = frame.map_or(CAMERA_FRAME_ID, |f| f.frame_id.as_str());
    Ok(Detection3DArray::new(Time::from_seconds(stamp)?, frame_id, &objects))
}

/// Writes clouds, report, masks, viewer and images into `dir` (which [`prepare_dir`] made).
/// Returns the paths written, the time it took added to `timings.write_ms`.
pub fn write_frame(
    dir: &Path,
    out: &FrameOutputs<'_>,
    opts: &FrameOptions,
    timings: &mut Timings,
) -> Result<Vec<PathBuf>> {
    let t0 = std::time::Instant::now();
    let mut written = Vec::new();
    let categories = match &opts.categories {
        Some(c) => c.clone(),
        None => Categories::of_names(out.lifted.instances.iter().map(|i| i.class_name.as_str())),
    };
    let (instance_files, _, scene_file, detections3d_file) =
        write_clouds(dir, out.lifted, None, opts, &categories, &mut written)?;
    let mut frames = Vec::new();
    for f in &opts.frames {
        let (instance_files, background_file, scene_file, detections3d_file) =
            write_clouds(dir, out.lifted, Some(f), opts, &categories, &mut written)?;
        frames.push(CoordinateFrameRecord {
            frame_id: f.frame_id.clone(),
            camera_to_frame: f.camera_to_frame,
            instances: out
                .lifted
                .instances
                .iter()
                .map(|i| measure_in_frame(&i.cloud, &f.camera_to_frame, f.frame_id.clone()))
                .collect(),
            instance_files,
            background_file,
            scene_file,
            detections3d_file,
        });
    }

    let (w, h) = (out.color.width(), out.color.height());
    written.extend(write_masks(dir, out.instances, opts.mask_pngs)?);
    let items = render::overlay_items(out.instances, out.model.is_some());
    let images = [
        ("overlay.png", render::overlay(w, h, out.color.as_bytes(), &items), Picture::Photo),
        ("depth.png", render::depth_colormap(out.depth), Picture::Photo),
        (
            "view.png",
            render::oblique_view(out.lifted, w * render::VIEW_SCALE, h * render::VIEW_SCALE),
            Picture::Drawing,
        ),
    ];
    for (name, img, picture) in images {
        let path = dir.join(name);
        save_png(&path, &img, picture)?;
        written.push(path);
    }
    let viewer = dir.join("viewer.html");
    let title = if out.name.is_empty() { "seg3d".to_string() } else { format!("seg3d: {}", out.name) };
    write_viewer_html(
        &viewer,
        &ViewerScene::from_frame(out.lifted),
        &ViewerOptions { title, ..ViewerOptions::default() },
        false,
    )?;
    written.push(viewer);
    timings.write_ms += crate::pipeline::ms(t0);
    let report = RunReport {
        frame: out.name,
        backend: out.model.as_ref().map(|m| m.backend.clone()),
        weights: out.model.as_ref().map(|m| m.weights.clone()),
        detections: out.model.as_ref().map(|_| DetectionRecord::all_with(out.instances, &categories)),
        frame_id: CAMERA_FRAME_ID,
        instance_files,
        scene_file,
        detections3d_file,
        frames,
        lift: FrameReport::of(out.lifted),
        timings_ms: *timings,
    };
    let path = dir.join("report.json");
    write_json(&path, &report)?;
    written.push(path);
    Ok(written)
}

/// Writes a COCO results file (one result per line, masks as compressed RLE: what
/// `COCO.loadRes` and `seg3d eval` read), replacing an existing file only with `force`.
pub fn write_coco_results(path: &Path, results: &[seg3d_eval::CocoResult], force: bool) -> Result<()> {
    seg3d_eval::write_results(path, results, force).map_err(|e| match e {
        seg3d_eval::EvalError::OutputExists { path } => Error::FileExists(path),
        other => Error::Write { path: path.to_path_buf(), message: other.to_string() },
    })
}

/// What a picture holds, which picks its PNG rows' filter. The encoder's adaptive choice tries
/// every filter on every row: on a 640x480 frame's pictures it took 28 ms for the three against
/// 8 ms for these, with the same bytes for the view and 2-3 % more (overlay) or 5 % less (depth)
/// for the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Picture {
    /// A photograph or a smooth colour map (the overlay, the depth image): `Sub`.
    Photo,
    /// Flat ground with drawn shapes (the oblique view, a figure): `Paeth`.
    Drawing,
}

/// Writes a PNG to a new file (refuses an existing one).
pub fn save_png(path: &Path, img: &image::RgbImage, picture: Picture) -> Result<()> {
    let file = std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            Error::FileExists(path.to_path_buf())
        } else {
            write_err(path, e)
        }
    })?;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let filter = match picture {
        Picture::Photo => FilterType::Sub,
        Picture::Drawing => FilterType::Paeth,
    };
    let encoder = PngEncoder::new_with_quality(std::io::BufWriter::new(file), CompressionType::Fast, filter);
    img.write_with_encoder(encoder).map_err(|e| write_err(path, e))
}

/// Writes pretty JSON to a new file (refuses an existing one).
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(value).map_err(|e| write_err(path, e))?;
    let mut file =
        std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(|e| write_err(path, e))?;
    use std::io::Write;
    file.write_all(json.as_bytes()).and_then(|_| file.write_all(b"\n")).map_err(|e| write_err(path, e))
}

/// Writes pretty JSON to `path`, replacing an existing file only with `force`
/// ([`Error::FileExists`] otherwise): the evaluation report and the synthetic set's record.
pub fn write_json_replacing(path: &Path, value: &impl Serialize, force: bool) -> Result<()> {
    if path.exists() && !force {
        return Err(Error::FileExists(path.to_path_buf()));
    }
    let mut json = serde_json::to_string_pretty(value).map_err(|e| write_err(path, e))?;
    json.push('\n');
    std::fs::write(path, json).map_err(|e| write_err(path, e))
}

/// A frame name made safe for a folder name, keeping case, digits, `.`, `-` and `_`.
pub fn file_safe_keep_case(name: &str) -> String {
    let s: String =
        name.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' }).collect();
    if s.is_empty() || s.chars().all(|c| c == '.') { "frame".into() } else { s }
}
