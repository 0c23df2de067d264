//! # seg3d-synth
//!
//! Synthetic RGB-D tabletop scenes with exact ground truth, for testing and training seg3d on
//! data anyone can regenerate: a room (floor, walls, ceiling), a table, and 1 to 8 objects of
//! the classes box, book, cup, bottle, ball and clock with real-world sizes ([`ObjectClass`]),
//! built from boxes, cylinders (upright or on their side), cone frustums and spheres
//! ([`Primitive`]), resting on the table at random positions and yaw, with random colours and
//! simple textures ([`Material`]), seen by a pinhole camera from 0.5 to 4 m ([`SceneConfig`]).
//!
//! Each pixel is one ray through its centre ([`render()`]): z depth, instance label and a
//! Lambert-shaded colour with hard shadows. Optional sensor noise ([`NoiseConfig`]) mimics a
//! stereo depth camera: error growing as z², holes beside depth edges, flying pixels at
//! object borders, dropout; or a structured-light one ([`NoiseConfig::kinect`]), whose
//! quantised disparity ([`Disparity`]) makes the error grow as z².
//!
//! The paper's setting is a preset: [`SceneConfig::paper`] (640x480, f = 525 px, the table
//! 0.5-1.2 m away, its four objects book, bottle, cup and clock, at random sizes or, with
//! [`SizeMode::Paper`], at the sizes it measured) with [`NoiseConfig::kinect`].
//!
//! Determinism: all randomness comes from a seeded PCG32 ([`Rng`]) and all geometry uses only
//! exact IEEE operations (no `sin`/`cos`/`ln`/`powf` from the platform library, see
//! [`exact::sin_cos_deg`]), so a seed gives the same bytes on every platform. The scene and the
//! noise use separate streams: turning noise on does not move the objects.
//!
//! A scene folder ([`write_scene`]) holds `color.png`, `depth.png` (16-bit, millimetres by
//! default), `labels.png` (16-bit, 0 = background, value `id` = object `id`), `camera.json`
//! (seg3d's camera layout) and `ground_truth.json` ([`GroundTruth`]). `seg3d lift` reads
//! the first four as they are.
//!
//! A sequence ([`Sequence`], [`write_sequence`]) is one scene seen from many poses along an
//! orbit or a hand-held path ([`CameraPath`]): `color/`, `depth/` and `labels/` hold one PNG
//! per frame (`000000.png`, ...; label values are the same object ids in every frame),
//! `poses.txt` the camera-to-world poses in TUM's format (with optional error,
//! [`PoseErrorConfig`]; the true ones then in `poses_true.txt`), `ground_truth.json` the
//! objects in the world frame and per frame the true pose and each object's visibility
//! ([`SequenceGroundTruth`]). `seg3d run --sequence DIR --poses DIR/poses.txt` reads it.
//!
//! ```
//! use seg3d_synth::{SceneConfig, SynthConfig, synthesize};
//!
//! let config = SynthConfig { scene: SceneConfig { width: 160, height: 120, ..SceneConfig::default() }, noise: None };
//! let frame = synthesize(&config, 42, 0)?;
//! assert!(!frame.ground_truth.objects.is_empty());
//! let again = synthesize(&config, 42, 0)?;
//! assert_eq!(frame.depth_u16, again.depth_u16);
//! # Ok::<(), seg3d_synth::SynthError>(())
//! ```
#![warn(missing_docs)]

pub mod camera_path;
pub mod classes;
pub mod disparity;
pub mod error;
pub mod exact;
pub mod ground_truth;
mod layout;
pub mod noise;
pub mod occluder;
pub mod pose_error;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sequence;
pub mod sequence_ground_truth;
pub mod sequence_writer;
pub mod shapes;
pub mod texture;
pub mod writer;

pub use camera_path::{CameraPath, PathKind};
pub use classes::{Axis, Diameter, Dimensions, ObjectClass, SizeMode};
pub use disparity::Disparity;
pub use error::{Result, SynthError};
pub use ground_truth::GroundTruth;
pub use noise::NoiseConfig;
pub use pose_error::PoseErrorConfig;
pub use render::{Render, render};
pub use rng::Rng;
pub use scene::{Scene, SceneConfig};
pub use sequence::{Sequence, SequenceConfig};
pub use sequence_ground_truth::SequenceGroundTruth;
pub use sequence_writer::write_sequence;
pub use shapes::Primitive;
pub use texture::Material;
pub use writer::write_scene;

/// What to generate: the scenes and, optionally, sensor noise.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SynthConfig {
    /// Scene parameters.
    pub scene: SceneConfig,
    /// Sensor noise; `None` for exact depth and colour.
    pub noise: Option<NoiseConfig>,
}

/// One generated scene: the scene, its noise-free render and what is written.
#[derive(Clone, Debug)]
pub struct SynthFrame {
    /// The scene.
    pub scene: Scene,
    /// The noise-free render (labels are always exact).
    pub clean: Render,
    /// The written depth, metres (noisy when noise is on).
    pub depth_m: Vec<f64>,
    /// The written depth in PNG units (`depth_scale` per metre, 0 = none).
    pub depth_u16: Vec<u16>,
    /// The written colour, 8-bit RGB (noisy when noise is on).
    pub color: Vec<u8>,
    /// The ground truth.
    pub ground_truth: GroundTruth,
}

/// Generates and renders scene `index` for `seed`.
pub fn synthesize(config: &SynthConfig, seed: u64, index: u64) -> Result<SynthFrame> {
    if let Some(n) = &config.noise {
        n.validate()?;
    }
    let scene = Scene::generate(&config.scene, seed, index)?;
    Ok(frame_of(scene, config.noise, seed, index))
}

/// Renders a given (e.g. hand-built) scene, adds the noise, and forms its ground truth.
pub fn frame_of(scene: Scene, noise: Option<NoiseConfig>, seed: u64, index: u64) -> SynthFrame {
    let clean = render(&scene);
    let (depth_m, color) = match &noise {
        None => (clean.depth_m.clone(), clean.color.clone()),
        Some(n) => {
            let mut rng = Rng::new(seed, 2 * index + 1);
            noise::apply(n, clean.width, clean.height, &clean.depth_m, &clean.color, &mut rng)
        }
    };
    let scale = scene.camera.depth_scale.unwrap_or(1000.0);
    let depth_u16 = writer::quantize_depth(&depth_m, scale);
    let ground_truth = GroundTruth::new(&scene, &clean, seed, index, noise);
    SynthFrame { scene, clean, depth_m, depth_u16, color, ground_truth }
}
