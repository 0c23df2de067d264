//! `seg3d synth`: a folder of seeded synthetic scenes with ground truth ([`seg3d_synth`]), one
//! sub-folder per scene, or of posed sequences (one scene seen along a camera path), one
//! sub-folder per sequence, and the option parsing it needs.

use std::path::PathBuf;
use std::time::Instant;

use seg3d_synth::{
    NoiseConfig, ObjectClass, PathKind, PoseErrorConfig, SceneConfig, Sequence, SequenceConfig, SizeMode, SynthConfig,
    SynthError, synthesize, write_scene, write_sequence,
};
use serde::Serialize;

use crate::error::{Error, OptionField, Result};
use crate::message;

/// A named set of scene and noise defaults.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Preset {
    /// Tabletops at 0.5-4 m, 640x480, the five everyday classes, stereo-like noise
    /// ([`SceneConfig::default`], [`NoiseConfig::default`]).
    #[default]
    Tabletop,
    /// The paper's setting: a Kinect-class camera (640x480, f = 525) 0.5-1.2 m from a table
    /// with a book, bottle, cup and clock, and structured-light noise ([`SceneConfig::paper`],
    /// [`NoiseConfig::kinect`]).
    Paper,
}

/// What `seg3d synth` was asked for. Options left `None` take the preset's values.
#[derive(Clone, Debug, Default)]
pub struct SynthOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Seed.
    pub seed: u64,
    /// Number of scenes.
    pub count: u64,
    /// Index of the first scene (scenes `first .. first + count`).
    pub first: u64,
    /// The scene and noise defaults.
    pub preset: Preset,
    /// Image size.
    pub size: Option<(u32, u32)>,
    /// Focal length, px (default the preset's; for the tabletop 525 * width / 640).
    pub focal: Option<f64>,
    /// Objects per scene, inclusive.
    pub objects: Option<(u32, u32)>,
    /// Camera-to-target distance range, metres.
    pub distance: Option<(f64, f64)>,
    /// Classes to draw from (default the preset's).
    pub classes: Option<Vec<String>>,
    /// Object sizes: drawn from each class's range, or the paper's (book, bottle, cup, clock).
    pub sizes: SizeMode,
    /// Add sensor noise (the preset's model).
    pub noise: bool,
    /// Write into an existing folder, replacing the scenes' files.
    pub force: bool,
    /// Write posed sequences along this camera path instead of single scenes.
    pub sequence: Option<PathKind>,
    /// Frames per sequence (default [`DEFAULT_FRAMES`]); sequences only.
    pub frames: Option<u32>,
    /// Per-frame noise of the written poses: translation σ (metres) and rotation σ
    /// (degrees); sequences only ([`PoseErrorConfig`]).
    pub pose_noise: Option<(f64, f64)>,
    /// Drift of the written poses per frame (metres, degrees); sequences only.
    pub pose_drift: Option<(f64, f64)>,
    /// One object hidden by at least 30 % behind two occluders in every frame that shows it
    /// ([`SequenceConfig::occluder`]); hand-held sequences only.
    pub occluded: bool,
}

/// Frames per sequence when not given.
pub const DEFAULT_FRAMES: u32 = 60;

/// The name of scene `index`'s folder.
pub fn scene_dir_name(index: u64) -> String {
    format!("scene_{index:04}")
}

/// The name of sequence `index`'s folder.
pub fn sequence_dir_name(index: u64) -> String {
    format!("sequence_{index:04}")
}

/// The option that sets a sequence configuration field.
fn sequence_field(field: &str) -> Option<OptionField> {
    match field {
        "frames" => Some(OptionField::Frames),
        "occluder" => Some(OptionField::Occluded),
        "pose_error.noise_m" | "pose_error.noise_deg" => Some(OptionField::PoseNoise),
        "pose_error.drift_m_per_frame" | "pose_error.drift_deg_per_frame" => Some(OptionField::PoseDrift),
        _ => None,
    }
}

impl SynthOptions {
    /// The generator configuration, or a usage error naming the option at fault.
    pub fn config(&self) -> Result<SynthConfig> {
        let (mut scene, noise) = match self.preset {
            Preset::Tabletop => (SceneConfig::default(), NoiseConfig::default()),
            Preset::Paper => (SceneConfig::paper(), NoiseConfig::kinect()),
        };
        if let Some(names) = &self.classes {
            scene.classes = names
                .iter()
                .map(|n| {
                    n.parse::<ObjectClass>()
                        .map_err(|e| Error::InvalidOption(message![OptionField::Classes, format!(": {e}")]))
                })
                .collect::<Result<Vec<_>>>()?;
        }
        if let Some((w, h)) = self.size {
            (scene.width, scene.height) = (w, h);
        }
        if self.focal.is_some() {
            scene.focal_px = self.focal;
        }
        if let Some((a, b)) = self.distance {
            scene.distance_m = [a, b];
        }
        if let Some((a, b)) = self.objects {
            scene.objects = [a, b];
        }
        scene.sizes = self.sizes;
        scene.validate().map_err(|e| Error::invalid_option(e.to_string()))?;
        if self.count == 0 {
            return Err(Error::InvalidOption(message![OptionField::Count, " 0: ask for at least one scene"]));
        }
        Ok(SynthConfig { scene, noise: self.noise.then_some(noise) })
    }

    /// The sequence configuration when [`SynthOptions::sequence`] is set, or a usage error
    /// naming the option at fault (a sequence option without a sequence among them).
    pub fn sequence_config(&self, base: &SynthConfig) -> Result<Option<SequenceConfig>> {
        let Some(path) = self.sequence else {
            let given = [
                (self.frames.is_some(), OptionField::Frames),
                (self.pose_noise.is_some(), OptionField::PoseNoise),
                (self.pose_drift.is_some(), OptionField::PoseDrift),
                (self.occluded, OptionField::Occluded),
            ];
            return match given.iter().find(|(set, _)| *set) {
                Some((_, f)) => Err(Error::InvalidOption(message![
                    *f,
                    " applies to sequences only; add ",
                    OptionField::Sequence,
                    " orbit or handheld"
                ])),
                None => Ok(None),
            };
        };
        let pose_error = (self.pose_noise.is_some() || self.pose_drift.is_some()).then(|| {
            let (noise_m, noise_deg) = self.pose_noise.unwrap_or_default();
            let (drift_m_per_frame, drift_deg_per_frame) = self.pose_drift.unwrap_or_default();
            PoseErrorConfig { noise_m, noise_deg, drift_m_per_frame, drift_deg_per_frame }
        });
        let config = SequenceConfig {
            scene: base.scene.clone(),
            noise: base.noise,
            path,
            frames: self.frames.unwrap_or(DEFAULT_FRAMES),
            pose_error,
            occluder: self.occluded,
        };
        config.validate().map_err(|e| match &e {
            SynthError::InvalidField { field, value, requirement } => match sequence_field(field) {
                Some(f) => Error::InvalidOption(message![f, format!(" (`{field}`) = {value} must {requirement}")]),
                None => Error::Synth(e),
            },
            _ => Error::Synth(e),
        })?;
        Ok(Some(config))
    }
}

/// `synth.json` at the top of the output folder: how to make the folder again.
#[derive(Serialize)]
struct SetRecord<'a> {
    generator: &'static str,
    seed: u64,
    first: u64,
    count: u64,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    scenes: Vec<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    sequences: Vec<String>,
    scene: &'a SceneConfig,
    noise: Option<NoiseConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sequence: Option<SequenceRecord>,
}

/// What a set of sequences adds to `synth.json`.
#[derive(Serialize)]
struct SequenceRecord {
    path: PathKind,
    frames: u32,
    pose_error: Option<PoseErrorConfig>,
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    occluder: bool,
}

/// Refuses an existing output folder without `force` and creates it.
fn prepare_out(opts: &SynthOptions) -> Result<()> {
    if opts.out.exists() {
        if !opts.force {
            return Err(Error::OutputExists(opts.out.clone()));
        }
        if !opts.out.is_dir() {
            return Err(Error::InvalidOption(message![
                OptionField::Out,
                format!(" {} exists and is not a folder", opts.out.display())
            ]));
        }
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::Write { path: opts.out.clone(), message: e.to_string() })
}

/// `n object(s) (a, b)`.
fn objects_phrase(names: &[String]) -> String {
    format!("{} object{} ({})", names.len(), if names.len() == 1 { "" } else { "s" }, names.join(", "))
}

/// Writes the single scenes; one line per scene.
fn write_scenes(opts: &SynthOptions, config: &SynthConfig) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::new();
    for index in opts.first..opts.first + opts.count {
        let t0 = Instant::now();
        let frame = synthesize(config, opts.seed, index)?;
        let gen_ms = t0.elapsed().as_secs_f64() * 1e3;
        let dir = opts.out.join(scene_dir_name(index));
        write_scene(&dir, &frame, opts.force)?;
        let gt = &frame.ground_truth;
        println!(
            "{}: {} at {:.2} m, {:.0} ms",
            scene_dir_name(index),
            objects_phrase(&gt.class_names),
            gt.camera_pose.distance_m,
            gen_ms
        );
        dirs.push(dir);
    }
    Ok(dirs)
}

/// Writes the sequences; one line per sequence.
fn write_sequences(opts: &SynthOptions, config: &SequenceConfig) -> Result<Vec<PathBuf>> {
    let mut dirs = Vec::new();
    for index in opts.first..opts.first + opts.count {
        let t0 = Instant::now();
        let seq = Sequence::generate(config, opts.seed, index)?;
        let dir = opts.out.join(sequence_dir_name(index));
        let gt = write_sequence(&dir, &seq, opts.force)?;
        println!(
            "{}: {} of {} frames, {}, {:.1} s",
            sequence_dir_name(index),
            config.path,
            config.frames,
            objects_phrase(&gt.class_names),
            t0.elapsed().as_secs_f64()
        );
        dirs.push(dir);
    }
    Ok(dirs)
}

/// Generates the scenes (or sequences) and writes them; prints one line per scene. Returns
/// their folders.
pub fn run(opts: &SynthOptions) -> Result<Vec<PathBuf>> {
    let config = opts.config()?;
    let sequence = opts.sequence_config(&config)?;
    prepare_out(opts)?;
    let start = Instant::now();
    let dirs = match &sequence {
        None => write_scenes(opts, &config)?,
        Some(s) => write_sequences(opts, s)?,
    };
    let names: Vec<String> =
        dirs.iter().filter_map(|d| d.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
    let (scenes, sequences) = if sequence.is_some() { (Vec::new(), names) } else { (names, Vec::new()) };
    let record = SetRecord {
        generator: concat!("seg3d-synth ", env!("CARGO_PKG_VERSION")),
        seed: opts.seed,
        first: opts.first,
        count: opts.count,
        scenes,
        sequences,
        scene: &config.scene,
        noise: config.noise,
        sequence: sequence.as_ref().map(|s| SequenceRecord {
            path: s.path,
            frames: s.frames,
            pose_error: s.pose_error,
            occluder: s.occluder,
        }),
    };
    crate::outputs::write_json_replacing(&opts.out.join("synth.json"), &record, opts.force)?;
    let what = if sequence.is_some() { "sequences" } else { "scenes" };
    eprintln!("wrote {} {what} to {} in {:.1} s", dirs.len(), opts.out.display(), start.elapsed().as_secs_f64());
    Ok(dirs)
}
