//! The way a sequence's camera goes round the table: an `orbit` (a full circle at one distance
//! and elevation) or a `handheld` sweep (an arc whose distance and elevation drift smoothly
//! within the configuration's ranges, the look-at point wobbling by a few centimetres).
//!
//! Angles follow [`crate::scene`]: azimuth 0 looks from the table's front (-y), growing
//! counter-clockwise seen from above; elevation is above the table plane. Every value comes
//! from the seeded [`Rng`] and [`sin_cos_deg`], so a seed gives the same path everywhere.

use std::fmt;
use std::str::FromStr;

use seg3d_core::nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::exact::sin_cos_deg;
use crate::rng::Rng;
use crate::scene::{CameraPose, Scene, SceneConfig};

/// The sweep of a hand-held arc, degrees (drawn uniformly).
pub const HANDHELD_SWEEP_DEG: [f64; 2] = [150.0, 220.0];

/// Which path to draw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathKind {
    /// A full 360° circle round the table at the scene's distance and elevation.
    #[default]
    Orbit,
    /// A hand-held sweep: an arc of 150-220° with smoothly varying distance and elevation.
    Handheld,
}

impl PathKind {
    /// Its name (`orbit`, `handheld`).
    pub fn name(self) -> &'static str {
        match self {
            PathKind::Orbit => "orbit",
            PathKind::Handheld => "handheld",
        }
    }
}

impl fmt::Display for PathKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PathKind {
    type Err = String;
    fn from_str(s: &str) -> Result<PathKind, String> {
        match s {
            "orbit" => Ok(PathKind::Orbit),
            "handheld" => Ok(PathKind::Handheld),
            _ => Err(format!("unknown camera path `{s}`; use orbit or handheld")),
        }
    }
}

/// A smooth value over the sequence, `t` from 0 (first frame) to 1 (last):
/// `mean + amplitude · (0.6 sin(360° cycles[0] t + phase[0]) + 0.4 sin(360° cycles[1] t + phase[1]))`,
/// so within `mean ± amplitude`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wave {
    /// Centre value.
    pub mean: f64,
    /// Largest departure from the centre.
    pub amplitude: f64,
    /// Periods of the two sines over the whole sequence.
    pub cycles: [f64; 2],
    /// Phases of the two sines, degrees.
    pub phase_deg: [f64; 2],
}

impl Wave {
    /// A wave within `[lo, hi]` with an amplitude of 30-100 % of the half range.
    fn within(rng: &mut Rng, lo: f64, hi: f64) -> Wave {
        let amplitude = (hi - lo) / 2.0 * rng.range(0.3, 1.0);
        let mean = rng.range(lo + amplitude, hi - amplitude);
        Wave::around(rng, mean, amplitude)
    }

    /// A wave about `mean` with this amplitude.
    fn around(rng: &mut Rng, mean: f64, amplitude: f64) -> Wave {
        let cycles = [rng.range(0.3, 1.0), rng.range(1.0, 2.0)];
        let phase_deg = [rng.range(0.0, 360.0), rng.range(0.0, 360.0)];
        Wave { mean, amplitude, cycles, phase_deg }
    }

    /// The value at `t`, clamped to `mean ± amplitude` (against rounding).
    pub fn at(&self, t: f64) -> f64 {
        let (s0, _) = sin_cos_deg(360.0 * self.cycles[0] * t + self.phase_deg[0]);
        let (s1, _) = sin_cos_deg(360.0 * self.cycles[1] * t + self.phase_deg[1]);
        let v = self.mean + self.amplitude * (0.6 * s0 + 0.4 * s1);
        v.clamp(self.mean - self.amplitude, self.mean + self.amplitude)
    }
}

/// A camera path and its parameters (what `ground_truth.json` records under `path`).
// One per sequence, made once: the hand-held variant's size costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraPath {
    /// A full circle: frame `k` of `n` at azimuth `start + 360° k / n`.
    Orbit {
        /// The point looked at, on the table top, world frame.
        target_world_m: [f64; 3],
        /// Camera-to-target distance, metres.
        distance_m: f64,
        /// Elevation above the table plane, degrees.
        elevation_deg: f64,
        /// Azimuth of the first frame, degrees.
        start_azimuth_deg: f64,
    },
    /// An arc at azimuth `start + sweep t` (`t` from 0 to 1 over the frames), the camera at
    /// `distance_m(t)` and `elevation_deg(t)` from `target_world_m`, looking at
    /// `target_world_m + wobble_m(t)`.
    Handheld {
        /// The centre of the arc, on the table top, world frame.
        target_world_m: [f64; 3],
        /// Azimuth of the first frame, degrees.
        start_azimuth_deg: f64,
        /// Azimuth swept from the first frame to the last, degrees.
        sweep_deg: f64,
        /// Camera-to-target distance, metres.
        distance_m: Wave,
        /// Elevation above the table plane, degrees.
        elevation_deg: Wave,
        /// Offset of the look-at point (world x, y, z), metres.
        wobble_m: [Wave; 3],
    },
}

/// Where the camera is at one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPose {
    /// The camera (world z up in the image).
    pub pose: CameraPose,
    /// The point looked at, world frame.
    pub look_at: Vector3<f64>,
    /// Distance from the path's target (the table-top centre of the path), metres.
    pub distance_m: f64,
    /// Azimuth about the path's target, degrees.
    pub azimuth_deg: f64,
    /// Elevation above the table plane, degrees.
    pub elevation_deg: f64,
}

/// The unit vector from a target towards a camera at this azimuth and elevation.
pub fn eye_direction(azimuth_deg: f64, elevation_deg: f64) -> Vector3<f64> {
    let (se, ce) = sin_cos_deg(elevation_deg);
    let (sa, ca) = sin_cos_deg(azimuth_deg);
    Vector3::new(sa * ce, -ca * ce, se)
}

impl PathPose {
    /// The camera `distance_m` from `target` at `azimuth_deg` and `elevation_deg`, looking at
    /// `look_at`.
    fn around(
        target: Vector3<f64>,
        look_at: Vector3<f64>,
        distance_m: f64,
        azimuth_deg: f64,
        elevation_deg: f64,
    ) -> PathPose {
        let eye = target + eye_direction(azimuth_deg, elevation_deg) * distance_m;
        PathPose { pose: CameraPose::look_at(eye, look_at), look_at, distance_m, azimuth_deg, elevation_deg }
    }
}

impl CameraPath {
    /// Draws a path of `kind` round `scene`'s target. The orbit keeps the scene's own distance
    /// and elevation (drawn from `config`'s ranges) and starts at its azimuth, so its first
    /// frame is the scene's view; the hand-held arc passes through the scene's azimuth and
    /// keeps distance and elevation within `config`'s ranges.
    pub fn draw(kind: PathKind, scene: &Scene, config: &SceneConfig, rng: &mut Rng) -> CameraPath {
        CameraPath::draw_sweep(kind, scene, config, HANDHELD_SWEEP_DEG, rng)
    }

    /// [`CameraPath::draw`] with the hand-held arc's sweep drawn from `sweep_deg` (degrees,
    /// inclusive range) instead of [`HANDHELD_SWEEP_DEG`] (occluded sequences sweep less).
    pub fn draw_sweep(
        kind: PathKind,
        scene: &Scene,
        config: &SceneConfig,
        sweep_deg: [f64; 2],
        rng: &mut Rng,
    ) -> CameraPath {
        let target_world_m: [f64; 3] = scene.target.into();
        match kind {
            PathKind::Orbit => CameraPath::Orbit {
                target_world_m,
                distance_m: scene.distance_m,
                elevation_deg: scene.elevation_deg,
                start_azimuth_deg: scene.azimuth_deg,
            },
            PathKind::Handheld => {
                let sweep_deg = rng.range(sweep_deg[0], sweep_deg[1]);
                let start_azimuth_deg = scene.azimuth_deg - sweep_deg * rng.unit();
                let [d0, d1] = config.distance_m;
                let [e0, e1] = config.elevation_deg;
                let distance_m = Wave::within(rng, d0, d1);
                let elevation_deg = Wave::within(rng, e0, e1);
                let wobble_m = [(); 3].map(|_| {
                    let amplitude = rng.range(0.01, 0.03);
                    Wave::around(rng, 0.0, amplitude)
                });
                CameraPath::Handheld {
                    target_world_m,
                    start_azimuth_deg,
                    sweep_deg,
                    distance_m,
                    elevation_deg,
                    wobble_m,
                }
            }
        }
    }

    /// The azimuth of the middle of the path, degrees (an orbit's first frame).
    pub fn middle_azimuth_deg(&self) -> f64 {
        match self {
            CameraPath::Orbit { start_azimuth_deg, .. } => *start_azimuth_deg,
            CameraPath::Handheld { start_azimuth_deg, sweep_deg, .. } => start_azimuth_deg + sweep_deg / 2.0,
        }
    }

    /// Which kind of path this is.
    pub fn kind(&self) -> PathKind {
        match self {
            CameraPath::Orbit { .. } => PathKind::Orbit,
            CameraPath::Handheld { .. } => PathKind::Handheld,
        }
    }

    /// The camera at frame `frame` of `frames`.
    pub fn at(&self, frame: u32, frames: u32) -> PathPose {
        match self {
            CameraPath::Orbit { target_world_m, distance_m, elevation_deg, start_azimuth_deg } => {
                let azimuth_deg = start_azimuth_deg + 360.0 * frame as f64 / frames as f64;
                let target = Vector3::from(*target_world_m);
                PathPose::around(target, target, *distance_m, azimuth_deg, *elevation_deg)
            }
            CameraPath::Handheld {
                target_world_m,
                start_azimuth_deg,
                sweep_deg,
                distance_m,
                elevation_deg,
                wobble_m,
            } => {
                let t = if frames > 1 { frame as f64 / (frames - 1) as f64 } else { 0.0 };
                let azimuth_deg = start_azimuth_deg + sweep_deg * t;
                let (distance_m, elevation_deg) = (distance_m.at(t), elevation_deg.at(t));
                let target = Vector3::from(*target_world_m);
                let look_at = target + Vector3::new(wobble_m[0].at(t), wobble_m[1].at(t), wobble_m[2].at(t));
                PathPose::around(target, look_at, distance_m, azimuth_deg, elevation_deg)
            }
        }
    }
}
