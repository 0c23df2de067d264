//! Error on a sequence's *written* poses, as odometry or a tracker would report them (the
//! frames are always rendered from the true poses).
//!
//! At frame `k` the written camera-to-world pose is the true one moved in the world frame:
//! position `p + k·drift_m_per_frame·u + noise_m·(n₁, n₂, n₃)`, rotation
//! `R_noise · R_drift(k) · R`, where `u` and the drift axis `a` are random unit vectors drawn
//! once per sequence, `R_drift(k)` turns `k·drift_deg_per_frame` degrees about `a`, and
//! `R_noise` turns about the rotation vector `noise_deg·(n₄, n₅, n₆)` (degrees). The `nᵢ` are
//! the generator's unit-variance normals ([`Rng::normal`]), fresh for every frame: each axis
//! of the translation noise has standard deviation `noise_m`, so its mean square length is
//! `3·noise_m²`, and likewise the rotation noise's angle `3·noise_deg²`. The drift grows
//! linearly: frame `k` is `k·drift_m_per_frame` metres and `k·drift_deg_per_frame` degrees off
//! before the noise.

use seg3d_core::nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::exact::{mat_mul, normalized, rotation_vector_deg};
use crate::rng::Rng;

/// How wrong the written poses are; all zero is exact poses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseErrorConfig {
    /// Standard deviation of the per-frame translation error along each world axis, metres.
    pub noise_m: f64,
    /// Standard deviation of each component of the per-frame rotation error's rotation
    /// vector, degrees.
    pub noise_deg: f64,
    /// Drift of the position per frame, metres (frame `k` is `k` times it off).
    pub drift_m_per_frame: f64,
    /// Drift of the rotation per frame, degrees.
    pub drift_deg_per_frame: f64,
}

impl PoseErrorConfig {
    /// Rejects negative, non-finite or absurd values, naming the field.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("pose_error.noise_m", self.noise_m, 1.0, "be finite, >= 0 and at most 1 (metres)"),
            ("pose_error.noise_deg", self.noise_deg, 30.0, "be finite, >= 0 and at most 30 (degrees)"),
            ("pose_error.drift_m_per_frame", self.drift_m_per_frame, 0.1, "be finite, >= 0 and at most 0.1 (metres)"),
            (
                "pose_error.drift_deg_per_frame",
                self.drift_deg_per_frame,
                5.0,
                "be finite, >= 0 and at most 5 (degrees)",
            ),
        ];
        for (field, value, max, requirement) in fields {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(SynthError::InvalidField { field, value: value.to_string(), requirement });
            }
        }
        Ok(())
    }
}

/// A camera-to-world pose: the camera centre and the rotation taking camera axes to world ones.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraToWorld {
    /// Camera centre, world frame, metres.
    pub position: Vector3<f64>,
    /// Camera-to-world rotation (its columns are the camera's x, y, z axes in the world).
    pub rotation: Matrix3<f64>,
}

/// The error draws of one sequence: the drift directions from its first stream, each frame's
/// noise from a stream of its own (so a frame's error does not depend on the others').
#[derive(Clone, Debug)]
pub struct PoseError {
    config: PoseErrorConfig,
    drift_direction: Vector3<f64>,
    drift_axis: Vector3<f64>,
    seed: u64,
    stream: u64,
}

fn random_unit(rng: &mut Rng) -> Vector3<f64> {
    let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
    if v.norm() < 1e-6 { Vector3::z() } else { normalized(&v) }
}

impl PoseError {
    /// The error of a sequence drawn from `seed` on streams `stream`, `stream + 1 + frame`.
    pub fn new(config: PoseErrorConfig, seed: u64, stream: u64) -> PoseError {
        let mut rng = Rng::new(seed, stream);
        let drift_direction = random_unit(&mut rng);
        let drift_axis = random_unit(&mut rng);
        PoseError { config, drift_direction, drift_axis, seed, stream }
    }

    /// The written pose of frame `frame` given its true pose.
    pub fn perturb(&self, frame: u32, truth: &CameraToWorld) -> CameraToWorld {
        let c = self.config;
        let mut rng = Rng::new(self.seed, self.stream.wrapping_add(1 + frame as u64));
        let k = frame as f64;
        let dt = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * c.noise_m;
        let dw = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * c.noise_deg;
        let drift = rotation_vector_deg(&(self.drift_axis * (k * c.drift_deg_per_frame)));
        let rotation = mat_mul(&rotation_vector_deg(&dw), &mat_mul(&drift, &truth.rotation));
        let position = truth.position + self.drift_direction * (k * c.drift_m_per_frame) + dt;
        CameraToWorld { position, rotation }
    }
}
