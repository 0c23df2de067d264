//! `seg3d synth`: a folder of seeded synthetic scenes with ground truth ([`seg3d_synth`]), one
//! sub-folder per scene, and the option parsing it needs.

use std::path::PathBuf;
use std::time::Instant;

use seg3d_synth::{NoiseConfig, ObjectClass, SceneConfig, SizeMode, SynthConfig, synthesize, write_scene};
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
}

/// The name of scene `index`'s folder.
pub fn scene_dir_name(index: u64) -> String {
    format!("scene_{index:04}")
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
}

/// `synth.json` at the top of the output folder: how to make the folder again.
#[derive(Serialize)]
struct SetRecord<'a> {
    generator: &'static str,
    seed: u64,
    first: u64,
    count: u64,
    scenes: Vec<String>,
    scene: &'a SceneConfig,
    noise: Option<NoiseConfig>,
}

/// Generates the scenes and writes them; prints one line per scene. Returns the scene folders.
pub fn run(opts: &SynthOptions) -> Result<Vec<PathBuf>> {
    let config = opts.config()?;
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
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::Write { path: opts.out.clone(), message: e.to_string() })?;
    let start = Instant::now();
    let mut dirs = Vec::new();
    for index in opts.first..opts.first + opts.count {
        let t0 = Instant::now();
        let frame = synthesize(&config, opts.seed, index)?;
        let gen_ms = t0.elapsed().as_secs_f64() * 1e3;
        let dir = opts.out.join(scene_dir_name(index));
        write_scene(&dir, &frame, opts.force)?;
        let gt = &frame.ground_truth;
        println!(
            "{}: {} object{} ({}) at {:.2} m, {:.0} ms",
            scene_dir_name(index),
            gt.objects.len(),
            if gt.objects.len() == 1 { "" } else { "s" },
            gt.class_names.join(", "),
            gt.camera_pose.distance_m,
            gen_ms
        );
        dirs.push(dir);
    }
    let record = SetRecord {
        generator: concat!("seg3d-synth ", env!("CARGO_PKG_VERSION")),
        seed: opts.seed,
        first: opts.first,
        count: opts.count,
        scenes: dirs.iter().filter_map(|d| d.file_name()).map(|n| n.to_string_lossy().into_owned()).collect(),
        scene: &config.scene,
        noise: config.noise,
    };
    crate::outputs::write_json_replacing(&opts.out.join("synth.json"), &record, opts.force)?;
    eprintln!("wrote {} scenes to {} in {:.1} s", dirs.len(), opts.out.display(), start.elapsed().as_secs_f64());
    Ok(dirs)
}
