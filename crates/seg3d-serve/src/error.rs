//! Why a server could not start or stop cleanly. Requests that fail are
//! [`RequestError`](crate::RequestError)s, answered, never these.

use std::net::SocketAddr;
use std::path::PathBuf;

use seg3d_lift::LiftError;

/// A server that could not start, or did not stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A setting is out of range.
    #[error("{field} = {value} {requirement}")]
    InvalidConfig {
        /// The [`ServeConfig`](crate::ServeConfig) field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        requirement: String,
    },
    /// The lifting configuration is invalid.
    #[error(transparent)]
    Lift(LiftError),
    /// The address cannot be listened on.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// A model could not be loaded or warmed up.
    #[error("model `{name}` ({}): {source}", weights.display())]
    Model {
        /// Its name.
        name: String,
        /// Its weights file.
        weights: PathBuf,
        /// Why.
        source: Box<seg3d::Error>,
    },
    /// The server's runtime could not start or failed.
    #[error("the server's runtime failed: {0}")]
    Runtime(std::io::Error),
    /// The shutdown timeout passed with requests still running; they were abandoned.
    #[error("{abandoned} admitted requests were still running when the shutdown timeout ({timeout_s} s) passed")]
    Abandoned {
        /// How many.
        abandoned: usize,
        /// The timeout, seconds.
        timeout_s: f64,
    },
}
