//! A posed RGB-D sequence of one static scene: the scene of `(seed, index)` seen from
//! `frames` camera poses along a [`CameraPath`], each frame rendered from its true pose with
//! its own noise stream, and the poses as written (with [`PoseErrorConfig`]'s error, if any).
//!
//! The objects, table, room and light are the scene's ([`Scene::generate`], objects kept as
//! they are, labels the same object ids in every frame); only the room grows where the path
//! needs space (every camera at least 0.8 m from the walls and 0.4 m below the ceiling).
//!
//! Streams: the scene uses the generator's streams `2·index` and `2·index + 1` as a single
//! scene does (so it is the very scene `seg3d synth` writes for that index, room aside); the
//! path, the pose error and each frame's noise use streams of their own.

use seg3d_core::nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::camera_path::{CameraPath, PathKind, PathPose};
use crate::error::{Result, SynthError};
use crate::noise::{self, NoiseConfig};
use crate::occluder::{self, Occlusion};
use crate::pose_error::{CameraToWorld, PoseError, PoseErrorConfig};
use crate::render::{Render, render};
use crate::rng::{Rng, splitmix64};
use crate::scene::{Scene, SceneConfig};
use crate::writer::quantize_depth;

/// The most frames a sequence may have (file names are six digits).
pub const MAX_FRAMES: u32 = 1_000_000;

/// What sequence to make. [`SequenceConfig::default`]: default scenes, no noise, an orbit of
/// 60 frames, exact poses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SequenceConfig {
    /// The scene's parameters (the hand-held path keeps within its distance and elevation).
    pub scene: SceneConfig,
    /// Sensor noise of every frame; `None` for exact depth and colour.
    pub noise: Option<NoiseConfig>,
    /// The camera path.
    pub path: PathKind,
    /// Number of frames, 1 to [`MAX_FRAMES`].
    pub frames: u32,
    /// Error on the written poses; `None` writes the true poses.
    pub pose_error: Option<PoseErrorConfig>,
    /// Stand one object (the target) behind two occluders that hide at least 30 % of it in
    /// every frame that shows it, the frames together showing all of it ([`crate::occluder`]);
    /// hand-held paths only, their arc narrowed to 60-80°. Left out of the JSON when off.
    #[serde(skip_serializing_if = "is_false")]
    pub occluder: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for SequenceConfig {
    fn default() -> Self {
        SequenceConfig {
            scene: SceneConfig::default(),
            noise: None,
            path: PathKind::Orbit,
            frames: 60,
            pose_error: None,
            occluder: false,
        }
    }
}

impl SequenceConfig {
    /// Rejects values that cannot make a sequence, naming the field.
    pub fn validate(&self) -> Result<()> {
        self.scene.validate()?;
        if let Some(n) = &self.noise {
            n.validate()?;
        }
        if !(1..=MAX_FRAMES).contains(&self.frames) {
            return Err(SynthError::InvalidField {
                field: "frames",
                value: self.frames.to_string(),
                requirement: "be between 1 and 1000000",
            });
        }
        if let Some(e) = &self.pose_error {
            e.validate()?;
        }
        if self.occluder {
            if self.path != PathKind::Handheld {
                return Err(SynthError::InvalidField {
                    field: "occluder",
                    value: "true".into(),
                    requirement: "go with the handheld path (no occluder hides an object from every side of an orbit)",
                });
            }
            if !occluder::classes_allow(&self.scene.classes) {
                return Err(SynthError::InvalidField {
                    field: "occluder",
                    value: "true".into(),
                    requirement: "have a cup, bottle or box (the target) and a book or box (the occluders) among the classes",
                });
            }
        }
        Ok(())
    }
}

/// What a stream of a sequence is for.
#[derive(Clone, Copy)]
enum Purpose {
    Path = 1,
    PoseError = 2,
    Noise = 3,
    Occluder = 4,
}

/// The generator stream of `purpose` for sequence `index` (apart from the scenes' small ones).
fn stream(purpose: Purpose, index: u64) -> u64 {
    const SEQUENCE: u64 = 0x5e90_e9ce_0000_0000;
    splitmix64(splitmix64(SEQUENCE ^ purpose as u64) ^ index)
}

/// A sequence: its scene, its path and every frame's true and written pose. Frames are
/// rendered one at a time ([`Sequence::render_frame`]).
#[derive(Clone, Debug)]
pub struct Sequence {
    /// What it was made from.
    pub config: SequenceConfig,
    /// The seed.
    pub seed: u64,
    /// The sequence's (and its scene's) index.
    pub index: u64,
    /// The scene, its room fitted to the path (its `pose` is the scene's own view).
    pub scene: Scene,
    /// The path.
    pub path: CameraPath,
    /// The true camera of each frame.
    pub poses: Vec<PathPose>,
    /// The pose of each frame as written to `poses.txt` (the true one without pose error).
    pub written: Vec<CameraToWorld>,
    /// With [`SequenceConfig::occluder`]: which objects are the target and its occluders.
    pub occlusion: Option<Occlusion>,
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct SequenceFrame {
    /// Frame number, from 0.
    pub frame: u32,
    /// The noise-free render from the true pose (labels are always exact).
    pub clean: Render,
    /// The written depth in PNG units (noisy when noise is on).
    pub depth_u16: Vec<u16>,
    /// The written colour, 8-bit RGB (noisy when noise is on).
    pub color: Vec<u8>,
}

/// The camera-to-world pose of a camera.
pub fn camera_to_world(p: &PathPose) -> CameraToWorld {
    CameraToWorld { position: p.pose.position, rotation: p.pose.rotation.transpose() }
}

/// Grows the room so that every camera is 0.8 m inside the walls and 0.4 m below the ceiling.
fn fit_room(scene: &mut Scene, eyes: impl Iterator<Item = Vector3<f64>>) {
    let room = &mut scene.room;
    for e in eyes {
        room.min.x = room.min.x.min(e.x - 0.8);
        room.min.y = room.min.y.min(e.y - 0.8);
        room.max.x = room.max.x.max(e.x + 0.8);
        room.max.y = room.max.y.max(e.y + 0.8);
        room.max.z = room.max.z.max(e.z + 0.4);
    }
}

impl Sequence {
    /// Sequence `index` for `seed`: same seed, index and configuration, same sequence.
    pub fn generate(config: &SequenceConfig, seed: u64, index: u64) -> Result<Sequence> {
        config.validate()?;
        let mut scene = Scene::generate(&config.scene, seed, index)?;
        let mut path_rng = Rng::new(seed, stream(Purpose::Path, index));
        let path = if config.occluder {
            CameraPath::draw_sweep(config.path, &scene, &config.scene, occluder::OCCLUDED_SWEEP_DEG, &mut path_rng)
        } else {
            CameraPath::draw(config.path, &scene, &config.scene, &mut path_rng)
        };
        let poses: Vec<PathPose> = (0..config.frames).map(|k| path.at(k, config.frames)).collect();
        let occlusion = if config.occluder {
            let mut rng = Rng::new(seed, stream(Purpose::Occluder, index));
            Some(occluder::place(&mut scene, &config.scene, &path, &poses, &mut rng)?)
        } else {
            None
        };
        fit_room(&mut scene, poses.iter().map(|p| p.pose.position));
        let written = match &config.pose_error {
            None => poses.iter().map(camera_to_world).collect(),
            Some(e) => {
                let error = PoseError::new(*e, seed, stream(Purpose::PoseError, index));
                poses.iter().enumerate().map(|(k, p)| error.perturb(k as u32, &camera_to_world(p))).collect()
            }
        };
        Ok(Sequence { config: config.clone(), seed, index, scene, path, poses, written, occlusion })
    }

    /// The number of frames.
    pub fn frames(&self) -> u32 {
        self.poses.len() as u32
    }

    /// The scene as frame `frame` sees it (the scene with that frame's true pose).
    pub fn scene_at(&self, frame: u32) -> Scene {
        Scene { pose: self.poses[frame as usize].pose, ..self.scene.clone() }
    }

    /// Renders frame `frame` (below [`Sequence::frames`]) and adds its noise.
    pub fn render_frame(&self, frame: u32) -> SequenceFrame {
        let clean = render(&self.scene_at(frame));
        let (depth_m, color) = match &self.config.noise {
            None => (clean.depth_m.clone(), clean.color.clone()),
            Some(n) => {
                let s = stream(Purpose::Noise, self.index).wrapping_add(frame as u64);
                noise::apply(n, clean.width, clean.height, &clean.depth_m, &clean.color, &mut Rng::new(self.seed, s))
            }
        };
        let depth_u16 = quantize_depth(&depth_m, self.scene.camera.depth_scale.unwrap_or(1000.0));
        SequenceFrame { frame, clean, depth_u16, color }
    }
}
