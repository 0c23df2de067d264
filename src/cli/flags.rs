//! Flag groups shared by the subcommands: how a model runs ([`DetectorFlags`], inside
//! [`ModelFlags`]), how depth is lifted ([`DepthFlags`]) and where clouds go ([`OutFlags`]),
//! with their conversions to the library's options.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use seg3d::coordinate_frames::PoseSources;
use seg3d::outputs::{CloudFormat, CloudOptions};
use seg3d::pipeline::{self, ModelOptions, ms};
use seg3d::{Backend, Error, Result, backend};
use seg3d_core::DepthKind;
use seg3d_lift::{DepthRange, LiftConfig, OutlierFilter};
use seg3d_model::{DigestStatus, MaskRcnn};

#[derive(Args, Debug)]
pub struct ModelFlags {
    /// Weights file (safetensors with the seg3d config in its metadata).
    #[arg(long, value_name = "FILE")]
    pub weights: PathBuf,
    #[command(flatten)]
    pub detector: DetectorFlags,
    /// Keep only these classes (comma-separated names).
    #[arg(long, value_name = "a,b", value_delimiter = ',')]
    pub classes: Option<Vec<String>>,
    /// At most N detections per image (default: the model's).
    #[arg(long, value_name = "N")]
    pub max_detections: Option<usize>,
}

/// How a model runs: `seg3d run`'s and `seg3d eval`'s options.
#[derive(Args, Clone, Debug)]
pub struct DetectorFlags {
    /// Burn backend.
    #[arg(long, default_value = "flex", value_parser = parse_backend)]
    pub backend: Backend,
    /// wgpu device: N (N-th discrete GPU), discrete:N, integrated:N, virtual:N, cpu, default.
    #[arg(long, value_name = "N")]
    pub device: Option<String>,
    /// Minimum detection score (default: the model's).
    #[arg(long, value_name = "X")]
    pub score_thresh: Option<f32>,
    /// PointRend subdivision steps (PointRend models only; default the model's). 0 keeps the
    /// point head's prediction on the coarse 7x7 grid.
    #[arg(long, value_name = "N")]
    pub subdivision_steps: Option<usize>,
    /// Resize the image so that its short side is N px before detection (default: the
    /// model's, 800 for COCO models). Smaller is faster.
    #[arg(long, value_name = "N")]
    pub min_size: Option<usize>,
    /// Cap on the resized long side, px (default: the model's, 1333 for COCO models).
    #[arg(long, value_name = "N")]
    pub max_size: Option<usize>,
}

#[derive(Args, Debug)]
pub struct DepthFlags {
    /// Depth PNG units per metre (overrides the camera file's depth_scale).
    #[arg(long, value_name = "S")]
    pub depth_scale: Option<f64>,
    /// Smallest valid depth, metres.
    #[arg(long, value_name = "M")]
    pub depth_min: Option<f32>,
    /// Largest valid depth, metres.
    #[arg(long, value_name = "M")]
    pub depth_max: Option<f32>,
    /// What depth values measure (default: the camera file's, else z).
    #[arg(long, value_enum)]
    pub depth_kind: Option<DepthKindArg>,
    /// Erode each mask by N pixels before lifting (default 2).
    #[arg(long, value_name = "N")]
    pub erode: Option<u32>,
    /// Dilate the union of the masks by N pixels before taking the background (default 3).
    #[arg(long, value_name = "N")]
    pub dilate: Option<u32>,
    /// Do not fill holes inside the masks.
    #[arg(long)]
    pub no_fill_holes: bool,
    /// Depth outlier filter (default mad).
    #[arg(long, value_enum)]
    pub filter: Option<FilterArg>,
    /// Half-width of the mad filter in MADs (default 8).
    #[arg(long, value_name = "K")]
    pub k: Option<f32>,
    /// Half-width of the mean-band filter, metres (default 0.3).
    #[arg(long, value_name = "M")]
    pub band: Option<f32>,
    /// A size calibration (`seg3d demo --calibrate-sizes` makes one): each measured size's ±
    /// becomes its calibrated 90 % interval. Default: the weights file's own
    /// (`<weights>.size-calibration.json` beside it), if it has one.
    #[arg(long, value_name = "FILE", conflicts_with = "no_size_calibration")]
    pub size_calibration: Option<PathBuf>,
    /// State each size's ± as the bound from the outline and the depth noise, even where the
    /// weights have a size calibration.
    #[arg(long)]
    pub no_size_calibration: bool,
}

#[derive(Args, Debug)]
pub struct OutFlags {
    /// Output folder (refused if it exists, unless --force).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Point cloud format.
    #[arg(long, value_enum, default_value = "ply")]
    pub format: FormatArg,
    /// Write clouds as ASCII instead of binary.
    #[arg(long)]
    pub ascii: bool,
    /// Write into an existing output folder, replacing seg3d's files there.
    #[arg(long)]
    pub force: bool,
}

/// What `detect` and `run` write besides each image's own files.
#[derive(Args, Debug)]
pub struct MaskFlags {
    /// Also write one COCO results file for the whole set, `results.json` in --out
    /// (image_id = the image's position in the set from 0, category_id, bbox x y w h, score,
    /// segmentation as compressed RLE: what pycocotools' COCO.loadRes and `seg3d eval` read).
    #[arg(long, value_enum, value_name = "FORMAT")]
    pub results: Option<ResultsFormat>,
    /// Also write one PNG per instance mask, mask_XX_<class>.png (255 inside), besides the
    /// 16-bit label image instances.png.
    #[arg(long)]
    pub mask_pngs: bool,
}

/// Results file formats.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ResultsFormat {
    /// COCO results JSON.
    Coco,
}

/// Frames to write outputs in besides the camera's.
#[derive(Args, Debug)]
pub struct PoseFlags {
    /// Camera poses per frame, camera to world: TUM groundtruth.txt (`timestamp tx ty tz qx qy
    /// qz qw`, matched to each frame by nearest timestamp, the frame's time taken from its
    /// colour file's name or the associations file) or Open3D trajectory.log (*.log, one pose
    /// per frame in order). Clouds, scene, boxes and centroids are written in the world frame
    /// too.
    #[arg(long, value_name = "FILE")]
    pub poses: Option<PathBuf>,
    /// Largest time difference, seconds, between a frame and its TUM pose.
    #[arg(long, value_name = "S", default_value_t = seg3d_io::DEFAULT_MAX_TIME_DIFFERENCE_S)]
    pub max_time_difference_s: f64,
    /// A fixed camera-to-robot transform (JSON: frame_id and translation_m + quaternion_xyzw,
    /// or a 4x4 matrix): everything is written in that frame too.
    #[arg(long, value_name = "FILE")]
    pub extrinsics: Option<PathBuf>,
}

impl PoseFlags {
    /// The frames these flags ask for, their files read.
    pub fn sources(&self) -> Result<PoseSources> {
        PoseSources::load(self.poses.as_deref(), self.extrinsics.as_deref(), self.max_time_difference_s)
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum DepthKindArg {
    Z,
    Ray,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FilterArg {
    Mad,
    MeanBand,
    None,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FormatArg {
    Ply,
    Pcd,
}

/// Parses `WxH`, e.g. `640x480`.
pub fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("`{s}` is not an image size; write WxH, e.g. 640x480");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h) = (w.trim().parse::<u32>().map_err(|_| bad())?, h.trim().parse::<u32>().map_err(|_| bad())?);
    Ok((w, h))
}

/// Parses `MIN..MAX` (inclusive) or a single `N`.
pub fn parse_count_range(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("`{s}` is not an object count; write MIN..MAX (e.g. 1..8) or N");
    match s.split_once("..") {
        Some((a, b)) => {
            let b = b.strip_prefix('=').unwrap_or(b);
            Ok((a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?))
        }
        None => {
            let n = s.trim().parse().map_err(|_| bad())?;
            Ok((n, n))
        }
    }
}

pub fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse()
}

impl DetectorFlags {
    /// The model options these flags give, with a class filter and a detection cap.
    pub fn options(&self, classes: Option<Vec<String>>, max_detections: Option<usize>) -> ModelOptions {
        ModelOptions {
            score_thresh: self.score_thresh,
            max_detections,
            subdivision_steps: self.subdivision_steps,
            classes,
            min_size: self.min_size,
            max_size: self.max_size,
        }
    }
}

impl DepthFlags {
    /// [`DepthFlags::lift_config`] for masks of the model `weights`: with the size calibration
    /// beside them unless --size-calibration or --no-size-calibration says otherwise.
    pub fn lift_config_for(&self, weights: &Path) -> Result<LiftConfig> {
        let mut c = self.lift_config()?;
        if self.size_calibration.is_none() && !self.no_size_calibration {
            c.size.calibration = seg3d::size_calibrations::for_weights(weights)?;
        }
        Ok(c)
    }

    /// The lifting options these flags give (a size calibration only from --size-calibration).
    pub fn lift_config(&self) -> Result<LiftConfig> {
        let mut c = LiftConfig::default();
        if let Some(path) = &self.size_calibration {
            c.size.calibration = Some(seg3d::size_calibrations::read(path)?);
        }
        if let Some(e) = self.erode {
            c.erosion_px = e;
        }
        if let Some(d) = self.dilate {
            c.background_dilation_px = d;
        }
        c.fill_holes = !self.no_fill_holes;
        let range = DepthRange::default();
        c.depth_range =
            DepthRange { min_m: self.depth_min.unwrap_or(range.min_m), max_m: self.depth_max.unwrap_or(range.max_m) };
        c.depth_kind = self.depth_kind.map(|k| match k {
            DepthKindArg::Z => DepthKind::Z,
            DepthKindArg::Ray => DepthKind::Ray,
        });
        let filter = self.filter.unwrap_or(FilterArg::Mad);
        if self.k.is_some() && !matches!(filter, FilterArg::Mad) {
            return Err(Error::invalid_option("--k sets the mad filter's width; it needs --filter mad"));
        }
        if self.band.is_some() && !matches!(filter, FilterArg::MeanBand) {
            return Err(Error::InvalidOption(
                "--band sets the mean-band filter's width; it needs --filter mean-band".into(),
            ));
        }
        c.filter = match filter {
            FilterArg::Mad => match OutlierFilter::default() {
                OutlierFilter::Mad { k, min_half_width_m } => {
                    OutlierFilter::Mad { k: self.k.unwrap_or(k), min_half_width_m }
                }
                other => other,
            },
            FilterArg::MeanBand => OutlierFilter::MeanBand { half_width_m: self.band.unwrap_or(0.3) },
            FilterArg::None => OutlierFilter::None,
        };
        c.validate()?;
        Ok(c)
    }
}

impl OutFlags {
    /// The cloud format these flags give.
    pub fn cloud_options(&self) -> CloudOptions {
        let format = match self.format {
            FormatArg::Ply => CloudFormat::Ply,
            FormatArg::Pcd => CloudFormat::Pcd,
        };
        CloudOptions { format, ascii: self.ascii }
    }
}

impl ModelFlags {
    /// These flags for `weights` with `detector` and no class or count limits.
    pub fn for_weights(weights: PathBuf, detector: DetectorFlags) -> ModelFlags {
        ModelFlags { weights, detector, classes: None, max_detections: None }
    }

    fn options(&self) -> ModelOptions {
        self.detector.options(self.classes.clone(), self.max_detections)
    }

    /// The device, then the model on it; says what was loaded, where and how fast.
    pub fn load(&self) -> Result<MaskRcnn> {
        let t0 = Instant::now();
        let device = backend::device(self.detector.backend, self.detector.device.as_deref())?;
        let model = pipeline::load_model(&self.weights, &device, &self.options())?;
        if model.weights_digests() == DigestStatus::NotRecorded {
            eprintln!("{}", super::errors::no_digests_warning(&self.weights));
        }
        eprintln!("loaded {} on {} in {:.0} ms", self.weights.display(), self.detector.backend, ms(t0));
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_count_ranges_parse_or_say_how_to_write_them() {
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert_eq!(parse_size(" 320 X 240 "), Ok((320, 240)));
        assert!(parse_size("640").unwrap_err().contains("write WxH, e.g. 640x480"));
        assert!(parse_size("ax480").unwrap_err().contains("`ax480` is not an image size"));
        assert_eq!(parse_count_range("1..8"), Ok((1, 8)));
        assert_eq!(parse_count_range("2..=4"), Ok((2, 4)));
        assert_eq!(parse_count_range("3"), Ok((3, 3)));
        assert!(parse_count_range("1-8").unwrap_err().contains("write MIN..MAX (e.g. 1..8) or N"));
    }
}
