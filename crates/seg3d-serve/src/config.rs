//! What a server serves and how: its models, where it listens, its limits.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use seg3d::Backend;
use seg3d::pipeline::ModelOptions;
use seg3d_lift::LiftConfig;

use crate::error::ServeError;

/// The default body limit: a 1280x720 RGB-D frame sent as JSON numbers (the colour image
/// up to 11 MB, FP32 depth up to 11 MB) fits, with room; sent binary it is 6.5 MB.
pub const DEFAULT_MAX_BODY_BYTES: usize = 32 << 20;

/// One model to serve.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelSource {
    /// Its name in the protocol's URLs (`/v2/models/{name}`).
    pub name: String,
    /// Its weights file.
    pub weights: PathBuf,
}

impl ModelSource {
    /// The model of `weights`, named by the file's stem (`models/tv_synth_r18n.safetensors`
    /// is `tv_synth_r18n`).
    pub fn from_weights(weights: &Path) -> ModelSource {
        let name = weights.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        ModelSource { name, weights: weights.to_path_buf() }
    }
}

/// A server's configuration.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// The address to listen on (port 0: any free port).
    pub listen: SocketAddr,
    /// The models, each loaded once.
    pub models: Vec<ModelSource>,
    /// The backend every model runs on.
    pub backend: Backend,
    /// The wgpu device, when the backend is wgpu.
    pub device: Option<String>,
    /// Options applied to every model (score threshold, detections, sizes).
    pub model_options: ModelOptions,
    /// How depth is lifted.
    pub lift: LiftConfig,
    /// Depth units per metre of 16-bit depth sent without the request parameter `depth_scale`
    /// (`None`: such a request is refused).
    pub default_depth_scale: Option<f64>,
    /// Frames run at once per model. Each frame already runs on every core (the backend's
    /// thread pool), so 1 keeps a CPU busy; more helps a GPU hide the host's share.
    pub workers: usize,
    /// Requests per model that may wait for a worker; one more is refused at once with 503
    /// and `Retry-After`.
    pub queue: usize,
    /// The largest request body, bytes.
    pub max_body_bytes: usize,
    /// How long a request may take from its admission to its answer.
    pub request_timeout: Duration,
    /// How long a shutdown waits for admitted requests before the server exits anyway.
    pub shutdown_timeout: Duration,
}

impl ServeConfig {
    /// A configuration serving `models` on `listen`, every other setting its default.
    pub fn new(listen: SocketAddr, models: Vec<ModelSource>) -> ServeConfig {
        ServeConfig {
            listen,
            models,
            backend: Backend::Flex,
            device: None,
            model_options: ModelOptions::default(),
            lift: LiftConfig::default(),
            default_depth_scale: None,
            workers: 1,
            queue: 16,
            max_body_bytes: DEFAULT_MAX_BODY_BYTES,
            request_timeout: Duration::from_secs(60),
            shutdown_timeout: Duration::from_secs(30),
        }
    }

    /// Checks every setting, naming the field at fault.
    pub fn validate(&self) -> Result<(), ServeError> {
        let invalid = |field: &'static str, value: String, requirement: &str| {
            Err(ServeError::InvalidConfig { field, value, requirement: requirement.to_string() })
        };
        if self.models.is_empty() {
            return invalid("models", "none".into(), "must name at least one model");
        }
        for (i, m) in self.models.iter().enumerate() {
            let url_safe = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
            if m.name.is_empty() || !m.name.chars().all(url_safe) || m.name.starts_with('.') {
                return invalid(
                    "models.name",
                    format!("`{}`", m.name),
                    "must be letters, digits, '_', '-' and '.' (it is part of the URL), not starting with '.'",
                );
            }
            if self.models[..i].iter().any(|o| o.name == m.name) {
                return invalid("models.name", format!("`{}`", m.name), "is given twice; name each model once");
            }
        }
        if self.workers == 0 {
            return invalid("workers", "0".into(), "must be at least 1");
        }
        if self.max_body_bytes < 1024 {
            return invalid("max_body_bytes", self.max_body_bytes.to_string(), "must be at least 1024 bytes");
        }
        if self.request_timeout.is_zero() {
            return invalid("request_timeout", "0 s".into(), "must be longer than 0 s");
        }
        if let Some(s) = self.default_depth_scale
            && !(s.is_finite() && s > 0.0)
        {
            return invalid(
                "default_depth_scale",
                s.to_string(),
                "must be a finite positive number of units per metre",
            );
        }
        self.lift.validate().map_err(ServeError::Lift)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models_are_named_by_their_file_and_settings_are_checked_by_field() {
        let m = ModelSource::from_weights(Path::new("models/tv_synth_r18n.safetensors"));
        assert_eq!(m.name, "tv_synth_r18n");
        let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
        assert!(ServeConfig::new(addr, vec![m.clone()]).validate().is_ok());
        let field = |c: ServeConfig| match c.validate() {
            Err(ServeError::InvalidConfig { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(ServeConfig::new(addr, vec![])), "models");
        assert_eq!(field(ServeConfig::new(addr, vec![m.clone(), m.clone()])), "models.name");
        let slash = ModelSource { name: "a/b".into(), weights: m.weights.clone() };
        assert_eq!(field(ServeConfig::new(addr, vec![slash])), "models.name");
        assert_eq!(field(ServeConfig { workers: 0, ..ServeConfig::new(addr, vec![m.clone()]) }), "workers");
        let zero = ServeConfig { request_timeout: Duration::ZERO, ..ServeConfig::new(addr, vec![m.clone()]) };
        assert_eq!(field(zero), "request_timeout");
        let scale = ServeConfig { default_depth_scale: Some(-1.0), ..ServeConfig::new(addr, vec![m]) };
        assert_eq!(field(scale), "default_depth_scale");
    }
}
