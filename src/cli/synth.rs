//! `seg3d synth`: seeded synthetic tabletop scenes with ground truth.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use seg3d::Result;
use seg3d::synth::{Preset, SynthOptions};
use seg3d_synth::{PathKind, SizeMode};

use super::flags::{parse_count_range, parse_size};

#[derive(Args)]
pub struct SynthArgs {
    /// Output folder; scene i goes to DIR/scene_iiii, sequence i to DIR/sequence_iiii (refused if
    /// DIR exists, unless --force).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seed: the same seed (and options) gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of scenes.
    #[arg(long, default_value_t = 1, value_name = "N")]
    count: u64,
    /// Index of the first scene (scenes FIRST .. FIRST+N; a set can be extended).
    #[arg(long, default_value_t = 0, value_name = "I")]
    first: u64,
    /// Scene and noise defaults: `tabletop` (0.5-4 m, the five everyday classes, stereo-like
    /// noise) or `paper` (the paper's setting: 640x480, f = 525, 0.5-1.2 m, 30-60 degrees above
    /// the table, book, bottle, cup and clock, Kinect-like structured-light noise). The options
    /// below override the preset's values.
    #[arg(long, value_enum, default_value = "tabletop")]
    preset: PresetArg,
    /// Image size (default 640x480).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Focal length, pixels (default 525 * W / 640, a Kinect's field of view).
    #[arg(long, value_name = "PX")]
    focal: Option<f64>,
    /// Objects per scene: MIN..MAX (inclusive) or N (default 1..8; paper 1..4).
    #[arg(long, value_name = "MIN..MAX", value_parser = parse_count_range)]
    objects: Option<(u32, u32)>,
    /// Camera-to-table distance range, metres (default 0.5 4; paper 0.5 1.2).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"])]
    distance: Option<Vec<f64>>,
    /// Draw only these classes (comma-separated: box, book, cup, bottle, ball, clock; default the
    /// first five, paper book, bottle, cup, clock).
    #[arg(long, value_name = "a,b", value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// Object sizes: `random` (each class's range) or `paper` (the paper's book 203 mm wide,
    /// bottle 126 mm high, cup 76 mm wide, clock 228 mm across; for those four classes only).
    #[arg(long, value_enum, default_value = "random")]
    sizes: SizesArg,
    /// Add sensor noise: the preset's model (tabletop: z² depth error, holes beside depth
    /// edges, flying pixels, dropout, colour noise; paper: the same with quantised disparity
    /// instead of the z² error).
    #[arg(long)]
    noise: bool,
    /// Write into an existing folder, replacing the scenes' files.
    #[arg(long)]
    force: bool,
    /// Write posed RGB-D sequences instead of single scenes: each scene seen from --frames
    /// poses along a camera path, `orbit` (a full circle at one distance and elevation) or
    /// `handheld` (a 150-220 degree arc, distance and elevation drifting within their ranges,
    /// the look-at point wobbling by a few cm); color/, depth/, labels/, poses.txt (TUM),
    /// camera.json and ground_truth.json per sequence.
    #[arg(long, value_enum, value_name = "PATH")]
    sequence: Option<SequenceArg>,
    /// Frames per sequence (default 60).
    #[arg(long, value_name = "N")]
    frames: Option<u32>,
    /// Error on the poses written to poses.txt (the frames are rendered from the true ones,
    /// written to poses_true.txt): per-frame noise, σ per axis in metres and σ per rotation
    /// axis in degrees.
    #[arg(long, num_args = 2, value_names = ["M", "DEG"], allow_negative_numbers = true)]
    pose_noise: Option<Vec<f64>>,
    /// Drift of the written poses: frame k is k times M metres and DEG degrees off (a random
    /// direction and axis per sequence).
    #[arg(long, num_args = 2, value_names = ["M", "DEG"], allow_negative_numbers = true)]
    pose_drift: Option<Vec<f64>>,
    /// With --sequence handheld: stand one object behind two upright occluders (books or
    /// boxes) that hide at least 30 % of it in every frame that shows it, while the frames
    /// together show all of it; the arc narrows to 60-80 degrees and ground_truth.json names
    /// the object (occluded_target) and its occluders.
    #[arg(long)]
    occluded: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SequenceArg {
    Orbit,
    Handheld,
}

impl From<SequenceArg> for PathKind {
    fn from(s: SequenceArg) -> PathKind {
        match s {
            SequenceArg::Orbit => PathKind::Orbit,
            SequenceArg::Handheld => PathKind::Handheld,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PresetArg {
    Tabletop,
    Paper,
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Preset {
        match p {
            PresetArg::Tabletop => Preset::Tabletop,
            PresetArg::Paper => Preset::Paper,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SizesArg {
    Random,
    Paper,
}

impl From<SizesArg> for SizeMode {
    fn from(s: SizesArg) -> SizeMode {
        match s {
            SizesArg::Random => SizeMode::Random,
            SizesArg::Paper => SizeMode::Paper,
        }
    }
}

pub fn synth(a: SynthArgs) -> Result<()> {
    let opts = SynthOptions {
        out: a.out,
        seed: a.seed,
        count: a.count,
        first: a.first,
        preset: a.preset.into(),
        size: a.size,
        focal: a.focal,
        objects: a.objects,
        distance: a.distance.map(|d| (d[0], d[1])),
        classes: a.classes,
        sizes: a.sizes.into(),
        noise: a.noise,
        force: a.force,
        sequence: a.sequence.map(PathKind::from),
        frames: a.frames,
        pose_noise: a.pose_noise.map(|v| (v[0], v[1])),
        pose_drift: a.pose_drift.map(|v| (v[0], v[1])),
        occluded: a.occluded,
    };
    seg3d::synth::run(&opts).map(|_| ())
}
