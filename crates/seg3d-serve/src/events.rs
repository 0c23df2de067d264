//! What a server tells its operator: the lines `seg3d serve` prints. The library only emits
//! them; the caller decides where they go.

use std::fmt;
use std::net::SocketAddr;
use std::sync::Arc;

/// Something the operator should know.
#[derive(Clone, Debug, PartialEq)]
pub enum ServerEvent {
    /// The server listens (health and metrics answer; readiness waits for the models).
    Listening {
        /// The address, with the port chosen when 0 was asked for.
        addr: SocketAddr,
    },
    /// A model was loaded and warmed up.
    Loaded {
        /// Its name.
        model: String,
        /// Its weights file.
        weights: String,
        /// The backend it runs on.
        backend: String,
        /// Loading, seconds.
        load_s: f64,
        /// The warm-up pass, seconds.
        warmup_s: f64,
    },
    /// Every model is loaded: readiness answers 200.
    Ready,
    /// A shutdown began: readiness answers 503, new requests are refused.
    Draining {
        /// Admitted requests still to finish.
        in_flight: usize,
    },
    /// Every admitted request was answered; the server stops.
    Drained,
    /// A request failed on the server's side (500).
    Failed {
        /// The model.
        model: String,
        /// What happened.
        message: String,
    },
}

impl fmt::Display for ServerEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ServerEvent::Listening { addr } => write!(f, "listening on http://{addr} (loading models)"),
            ServerEvent::Loaded { model, weights, backend, load_s, warmup_s } => write!(
                f,
                "loaded model `{model}` ({weights}) on {backend} in {:.0} ms, warm-up pass {:.0} ms",
                load_s * 1e3,
                warmup_s * 1e3
            ),
            ServerEvent::Ready => write!(f, "ready"),
            ServerEvent::Draining { in_flight } => {
                write!(f, "shutting down: refusing new requests, finishing {in_flight} admitted")
            }
            ServerEvent::Drained => write!(f, "every admitted request answered; stopped"),
            ServerEvent::Failed { model, message } => write!(f, "request to `{model}` failed: {message}"),
        }
    }
}

/// Where events go.
pub type EventSink = Arc<dyn Fn(&ServerEvent) + Send + Sync>;
