//! `seg3d serve`: the models behind an HTTP server that speaks the Open Inference Protocol,
//! until SIGTERM or SIGINT. What it serves and how is `seg3d_serve`'s; here are its flags, the
//! lines it prints, and its errors as flags and exit codes.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;
use seg3d::{Error, Result};
use seg3d_serve::{ModelSource, ServeConfig, ServeError, StopOn};

use super::errors::describe;
use super::exit_codes::{EXIT_INPUT, EXIT_OK, EXIT_OTHER, exit_code};
use super::flags::{DepthFlags, DetectorFlags};

#[derive(Args)]
pub struct ServeArgs {
    /// A weights file to serve, named by its file stem (models/tv_synth_r18n.safetensors is the
    /// model `tv_synth_r18n`, at /v2/models/tv_synth_r18n).
    #[arg(long, value_name = "FILE", required_unless_present = "models")]
    weights: Option<PathBuf>,
    /// A model to serve under a name of your own, NAME=FILE; repeat for several models.
    #[arg(long = "model", value_name = "NAME=FILE", value_parser = parse_model)]
    models: Vec<ModelSource>,
    #[command(flatten)]
    detector: DetectorFlags,
    /// Keep only these classes (comma-separated names).
    #[arg(long, value_name = "a,b", value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// At most N detections per image (default: the model's).
    #[arg(long, value_name = "N")]
    max_detections: Option<usize>,
    /// How depth is lifted. --depth-scale is the units per metre of 16-bit depth sent without
    /// the request parameter depth_scale (without either such a request is refused).
    #[command(flatten)]
    depth: DepthFlags,
    /// Address to listen on; port 0 picks a free port (the line `listening on` says which).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8000", value_parser = parse_listen)]
    listen: SocketAddr,
    /// Frames each model runs at once. One frame already keeps every core busy, so 1 suits a CPU.
    #[arg(long, value_name = "N", default_value_t = 1)]
    workers: usize,
    /// Requests per model that may wait for a worker; more are refused at once with 503 and
    /// Retry-After.
    #[arg(long, value_name = "N", default_value_t = 16)]
    queue: usize,
    /// The largest request body, MiB (the default takes a 1280x720 RGB-D frame even as JSON).
    #[arg(long, value_name = "MIB", default_value_t = seg3d_serve::DEFAULT_MAX_BODY_BYTES >> 20)]
    max_body_mb: usize,
    /// Seconds a request may take from its admission to its answer (504 past it).
    #[arg(long, value_name = "S", default_value = "60", value_parser = parse_seconds)]
    request_timeout_s: Duration,
    /// Seconds a shutdown waits for admitted requests before exiting anyway (exit code 1).
    #[arg(long, value_name = "S", default_value = "30", value_parser = parse_seconds)]
    shutdown_timeout_s: Duration,
}

fn parse_model(s: &str) -> std::result::Result<ModelSource, String> {
    let (name, file) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=FILE (e.g. maskrcnn=models/tv_synth_r18n.safetensors)"))?;
    Ok(ModelSource { name: name.trim().to_string(), weights: PathBuf::from(file) })
}

fn parse_listen(s: &str) -> std::result::Result<SocketAddr, String> {
    s.parse().map_err(|_| format!("`{s}` is not an address and port, e.g. 127.0.0.1:8000 or 0.0.0.0:8000"))
}

fn parse_seconds(s: &str) -> std::result::Result<Duration, String> {
    let bad = || format!("`{s}` is not a number of seconds >= 0");
    let secs: f64 = s.trim().parse().map_err(|_| bad())?;
    Duration::try_from_secs_f64(secs).map_err(|_| bad())
}

/// The flag that sets the server config field `field`.
fn serve_flag(field: &str) -> &'static str {
    match field {
        "models" | "models.name" => "--model",
        "workers" => "--workers",
        "max_body_bytes" => "--max-body-mb",
        "request_timeout" => "--request-timeout-s",
        "default_depth_scale" => "--depth-scale",
        _ => "a setting",
    }
}

pub fn serve(a: ServeArgs) -> Result<u8> {
    seg3d::allocator::limit_arenas_to_cores();
    let mut models: Vec<ModelSource> = a.weights.iter().map(|w| ModelSource::from_weights(w)).collect();
    models.extend(a.models.iter().cloned());
    let config = ServeConfig {
        backend: a.detector.backend,
        device: a.detector.device.clone(),
        model_options: a.detector.options(a.classes.clone(), a.max_detections),
        lift: a.depth.lift_config()?,
        default_depth_scale: a.depth.depth_scale,
        workers: a.workers,
        queue: a.queue,
        max_body_bytes: a.max_body_mb.saturating_mul(1 << 20),
        request_timeout: a.request_timeout_s,
        shutdown_timeout: a.shutdown_timeout_s,
        ..ServeConfig::new(a.listen, models)
    };
    let print = Arc::new(|event: &seg3d_serve::ServerEvent| eprintln!("seg3d serve: {event}"));
    let outcome = seg3d_serve::start(config, print, StopOn::Signals).and_then(|server| server.wait());
    match outcome {
        Ok(()) => Ok(EXIT_OK),
        Err(e) => failed(e),
    }
}

/// Prints why the server failed; the exit code.
fn failed(e: ServeError) -> Result<u8> {
    let (line, code) = match e {
        ServeError::Model { name, source, .. } => {
            (format!("model `{name}`: {}", describe(&source)), exit_code(&source))
        }
        ServeError::Lift(e) => return Err(Error::Lift(e)),
        ServeError::InvalidConfig { field, value, requirement } => {
            (format!("{} (`{field}` = {value}) {requirement}", serve_flag(field)), EXIT_INPUT)
        }
        ServeError::Bind { addr, source } => {
            (format!("--listen {addr}: cannot listen there ({source}); choose another address or port"), EXIT_INPUT)
        }
        e @ (ServeError::Runtime(_) | ServeError::Abandoned { .. }) => (e.to_string(), EXIT_OTHER),
    };
    eprintln!("seg3d: error: {line}");
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models_addresses_and_seconds_parse_or_say_how_to_write_them() {
        let m = parse_model("a=models/x.safetensors").unwrap();
        assert_eq!((m.name.as_str(), m.weights.to_str().unwrap()), ("a", "models/x.safetensors"));
        assert!(parse_model("models/x.safetensors").unwrap_err().contains("is not NAME=FILE"));
        assert_eq!(parse_listen("127.0.0.1:0").unwrap().port(), 0);
        assert!(parse_listen("localhost").unwrap_err().contains("e.g. 127.0.0.1:8000"));
        assert_eq!(parse_seconds("0.5").unwrap(), Duration::from_millis(500));
        assert!(parse_seconds("-1").unwrap_err().contains("not a number of seconds >= 0"));
        assert_eq!(serve_flag("models.name"), "--model");
    }
}
