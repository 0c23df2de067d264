//! The HTTP endpoints: the Open Inference Protocol's health, metadata and inference, and
//! Prometheus' `/metrics`. Every error is the protocol's JSON error with a 4xx or 5xx status.

use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, FailedToBufferBody};
use axum::extract::{DefaultBodyLimit, FromRequest, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use seg3d::coordinate_frames::CoordinateFrame;
use seg3d_io::WORLD_FRAME_ID;
use serde_json::{Value, json};

use crate::config::ServeConfig;
use crate::events::{EventSink, ServerEvent};
use crate::infer_request;
use crate::infer_response::{self, Answer, Results};
use crate::lifecycle::Lifecycle;
use crate::request_error::RequestError;
use crate::request_frame;
use crate::served_model::ServedModel;
use crate::server_metrics::{REQUEST_SECONDS, ServerMetrics};
use crate::signature::{INPUTS, OUTPUTS};

/// The one version each model has.
pub const MODEL_VERSION: &str = "1";

/// The header of the binary tensor extension.
const HEADER_LENGTH: &str = "inference-header-content-length";

/// What the handlers share.
pub struct AppState {
    /// The models.
    pub models: Vec<Arc<ServedModel>>,
    /// The metrics.
    pub metrics: Arc<ServerMetrics>,
    /// The configuration.
    pub config: ServeConfig,
    /// Loading, ready or draining.
    pub lifecycle: Arc<Lifecycle>,
    /// Where events go.
    pub events: EventSink,
}

type App = State<Arc<AppState>>;

/// The router of every endpoint.
pub fn router(app: Arc<AppState>) -> Router {
    let limit = app.config.max_body_bytes;
    Router::new()
        .route("/v2", get(server_metadata))
        .route("/v2/health/live", get(live))
        .route("/v2/health/ready", get(ready))
        .route("/v2/models/{name}", get(model_metadata))
        .route("/v2/models/{name}/versions/{version}", get(model_version_metadata))
        .route("/v2/models/{name}/ready", get(model_ready))
        .route("/v2/models/{name}/versions/{version}/ready", get(model_version_ready))
        .route("/v2/models/{name}/infer", post(infer))
        .route("/v2/models/{name}/versions/{version}/infer", post(infer_version))
        .route("/metrics", get(metrics))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(|_| {
            RequestError::internal("the server failed on this request (a bug); it goes on serving others")
                .into_response()
        }))
        .with_state(app)
}

fn ok_json(value: Value) -> Response {
    (StatusCode::OK, [(header::CONTENT_TYPE, "application/json")], value.to_string()).into_response()
}

impl AppState {
    /// The model `name` (at `version`, if given), or the 404 that lists what there is.
    fn model(&self, name: &str, version: Option<&str>) -> Result<&Arc<ServedModel>, RequestError> {
        let model = self.models.iter().find(|m| m.name == name).ok_or_else(|| {
            RequestError::not_found(format!(
                "unknown model `{name}`; this server serves {}",
                self.models.iter().map(|m| format!("`{}`", m.name)).collect::<Vec<_>>().join(", ")
            ))
        })?;
        match version {
            Some(v) if v != MODEL_VERSION => Err(RequestError::not_found(format!(
                "model `{name}` has no version `{v}`; its one version is {MODEL_VERSION}"
            ))),
            _ => Ok(model),
        }
    }

    /// Why the server or `model` is not ready, if it is not.
    fn not_ready(&self, model: Option<&ServedModel>) -> Option<String> {
        if self.lifecycle.is_draining() {
            return Some("the server is shutting down".into());
        }
        match model {
            Some(m) if m.loaded().is_none() => Some(format!("model `{}` is still loading", m.name)),
            Some(_) => None,
            None if !self.lifecycle.is_ready() => Some("the models are still loading".into()),
            None => None,
        }
    }
}

async fn live() -> Response {
    ok_json(json!({ "live": true }))
}

async fn ready(State(app): App) -> Response {
    match app.not_ready(None) {
        None => ok_json(json!({ "ready": true })),
        Some(why) => (
            StatusCode::SERVICE_UNAVAILABLE,
            [(header::CONTENT_TYPE, "application/json")],
            json!({ "ready": false, "error": why }).to_string(),
        )
            .into_response(),
    }
}

async fn server_metadata() -> Response {
    ok_json(json!({ "name": "seg3d", "version": env!("CARGO_PKG_VERSION"), "extensions": ["binary_tensor_data"] }))
}

fn metadata_of(app: &AppState, name: &str, version: Option<&str>) -> Result<Response, RequestError> {
    let m = app.model(name, version)?;
    let tensors = |specs: Vec<(&str, &str, &[i64])>| -> Vec<Value> {
        specs
            .into_iter()
            .map(|(name, datatype, shape)| json!({ "name": name, "datatype": datatype, "shape": shape }))
            .collect()
    };
    let inputs = tensors(INPUTS.iter().map(|i| (i.name, i.datatypes[0].name(), i.shape)).collect());
    let outputs = tensors(OUTPUTS.iter().map(|o| (o.name, o.datatype.name(), o.shape)).collect());
    let about = |pairs: Vec<(&str, String)>| {
        pairs.into_iter().map(|(k, v)| (k.to_string(), Value::String(v))).collect::<serde_json::Map<_, _>>()
    };
    let input_about = about(
        INPUTS.iter().map(|i| (i.name, format!("{}{}", if i.optional { "optional: " } else { "" }, i.about))).collect(),
    );
    let output_about = about(OUTPUTS.iter().map(|o| (o.name, o.about.to_string())).collect());
    let loaded = m.loaded();
    Ok(ok_json(json!({
        "name": m.name,
        "versions": [MODEL_VERSION],
        "platform": "seg3d",
        "inputs": inputs,
        "outputs": outputs,
        "parameters": {
            "ready": loaded.is_some() && !app.lifecycle.is_draining(),
            "weights": m.weights,
            "backend": loaded.map(|l| l.backend.clone()),
            "class_names": loaded.map(|l| l.class_names.clone()),
            "inputs": input_about,
            "outputs": output_about,
        },
    })))
}

async fn model_metadata(State(app): App, Path(name): Path<String>) -> Response {
    metadata_of(&app, &name, None).unwrap_or_else(IntoResponse::into_response)
}

async fn model_version_metadata(State(app): App, Path((name, version)): Path<(String, String)>) -> Response {
    metadata_of(&app, &name, Some(&version)).unwrap_or_else(IntoResponse::into_response)
}

fn ready_of(app: &AppState, name: &str, version: Option<&str>) -> Response {
    let m = match app.model(name, version) {
        Ok(m) => m,
        Err(e) => return e.into_response(),
    };
    match app.not_ready(Some(m)) {
        None => ok_json(json!({ "name": m.name, "ready": true })),
        Some(why) => (
            StatusCode::SERVICE_UNAVAILABLE,
            [(header::CONTENT_TYPE, "application/json")],
            json!({ "name": m.name, "ready": false, "error": why }).to_string(),
        )
            .into_response(),
    }
}

async fn model_ready(State(app): App, Path(name): Path<String>) -> Response {
    ready_of(&app, &name, None)
}

async fn model_version_ready(State(app): App, Path((name, version)): Path<(String, String)>) -> Response {
    ready_of(&app, &name, Some(&version))
}

async fn infer(State(app): App, Path(name): Path<String>, request: Request) -> Response {
    infer_counted(app, name, None, request).await
}

async fn infer_version(State(app): App, Path((name, version)): Path<(String, String)>, request: Request) -> Response {
    infer_counted(app, name, Some(version), request).await
}

/// Answers one inference request and counts it in the metrics.
async fn infer_counted(app: Arc<AppState>, name: String, version: Option<String>, request: Request) -> Response {
    let arrived = Instant::now();
    let (label, result) = match app.model(&name, version.as_deref()) {
        // Unknown names are counted together: a client must not be able to add label values.
        Err(e) => ("unknown".to_string(), Err(e)),
        Ok(model) => {
            let model = model.clone();
            (model.name.clone(), infer_admitted(&app, model, request).await)
        }
    };
    let response = match result {
        Ok(response) => response,
        Err(e) => {
            if e.status().is_server_error() && e.status() != StatusCode::SERVICE_UNAVAILABLE {
                (app.events)(&ServerEvent::Failed { model: label.clone(), message: e.message().to_string() });
            }
            e.into_response()
        }
    };
    app.metrics.request(&label, response.status().as_u16());
    app.metrics.observe(REQUEST_SECONDS, &label, arrived.elapsed().as_secs_f64());
    response
}

/// Admits a request to `model` (or refuses it at once), then serves it within the timeout.
async fn infer_admitted(
    app: &Arc<AppState>,
    model: Arc<ServedModel>,
    request: Request,
) -> Result<Response, RequestError> {
    if app.lifecycle.is_draining() {
        return Err(RequestError::shutting_down());
    }
    if model.loaded().is_none() {
        return Err(RequestError::unavailable(format!("model `{}` is still loading", model.name), 1));
    }
    let _slot = model.admit()?;
    let _in_flight = app.lifecycle.enter(&app.metrics, &model.name);
    let timeout = app.config.request_timeout;
    tokio::time::timeout(timeout, serve(app.clone(), model, request)).await.unwrap_or_else(|_| {
        Err(RequestError::timed_out(format!(
            "the request did not finish within the server's request timeout ({} s)",
            timeout.as_secs_f64()
        )))
    })
}

/// Reads, runs and answers an admitted request.
async fn serve(app: Arc<AppState>, model: Arc<ServedModel>, request: Request) -> Result<Response, RequestError> {
    let headers = request.headers().clone();
    if let Some(encoding) = headers.get(header::CONTENT_ENCODING).filter(|e| e.as_bytes() != b"identity") {
        return Err(RequestError::unsupported_encoding(format!(
            "header Content-Encoding is {encoding:?}; seg3d reads uncompressed bodies: send the request without \
             compression (the binary tensor extension keeps images compact)"
        )));
    }
    let body = Bytes::from_request(request, &()).await.map_err(|e| body_error(e, app.config.max_body_bytes))?;
    let header_length = match headers.get(HEADER_LENGTH) {
        None => None,
        Some(v) => Some(
            v.to_str()
                .map_err(|_| RequestError::bad_request("header Inference-Header-Content-Length is not text"))?
                .to_string(),
        ),
    };
    let default_scale = app.config.default_depth_scale;
    let decoded = tokio::task::spawn_blocking(move || {
        let mut request = infer_request::parse(&body, header_length.as_deref())?;
        drop(body);
        let frame = request_frame::frame_of(&mut request, default_scale)?;
        let selected = infer_response::select(&request, frame.depth.is_some(), frame.pose.is_some())?;
        Ok::<_, RequestError>((request.id, selected, frame))
    })
    .await
    .map_err(|e| RequestError::internal(format!("decoding the request failed: {e}")))?;
    let (id, selected, frame) = decoded?;
    let (pose, stamp) = (frame.pose, frame.stamp);
    let answer = model.submit(frame, &app.metrics)?;
    let inference = answer
        .await
        .map_err(|_| RequestError::internal(format!("model `{}` stopped before answering", model.name)))??;

    let name = model.name.clone();
    let encoded = tokio::task::spawn_blocking(move || {
        let world = pose.map(|p| CoordinateFrame { frame_id: WORLD_FRAME_ID.to_string(), camera_to_frame: p });
        let mut parameters = serde_json::Map::new();
        for (key, seconds) in
            [("queue_ms", inference.queue_s), ("detect_ms", inference.detect_s), ("lift_ms", inference.lift_s)]
        {
            parameters.insert(key.into(), json!(seconds * 1e3));
        }
        let answer = Answer { model: &name, version: MODEL_VERSION, id: id.as_deref(), parameters };
        let results = Results {
            instances: &inference.instances,
            lifted: inference.lifted.as_ref(),
            world: world.as_ref(),
            stamp,
        };
        infer_response::encode(answer, &selected, &results)
    })
    .await
    .map_err(|e| RequestError::internal(format!("encoding the response failed: {e}")))??;

    let mut response = encoded.body.into_response();
    let h = response.headers_mut();
    match encoded.header_length {
        None => {
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
        }
        Some(n) => {
            h.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/octet-stream"));
            h.insert(HEADER_LENGTH, HeaderValue::from(n));
        }
    }
    Ok(response)
}

/// The error for a body that could not be read.
fn body_error(e: BytesRejection, limit: usize) -> RequestError {
    match e {
        BytesRejection::FailedToBufferBody(FailedToBufferBody::LengthLimitError(_)) => {
            RequestError::too_large(format!(
                "the request body is larger than this server takes ({limit} bytes); send the tensors binary \
             (the binary tensor extension), or start the server with a larger body limit"
            ))
        }
        other => RequestError::bad_request(format!("cannot read the request body: {other}")),
    }
}

async fn metrics(State(app): App) -> Response {
    (StatusCode::OK, [(header::CONTENT_TYPE, "text/plain; version=0.0.4")], app.metrics.render()).into_response()
}

async fn not_found(request: Request) -> Response {
    RequestError::not_found(format!(
        "no endpoint {} {}; this server has GET /v2, /v2/health/live, /v2/health/ready, /v2/models/{{name}}[/versions/1], \
         /v2/models/{{name}}[/versions/1]/ready, /metrics and POST /v2/models/{{name}}[/versions/1]/infer",
        request.method(),
        request.uri().path()
    ))
    .into_response()
}

async fn method_not_allowed(request: Request) -> Response {
    let allowed = if request.uri().path().ends_with("/infer") { "POST" } else { "GET" };
    let mut response = RequestError::method_not_allowed(format!(
        "{} {} is not served; use {allowed}",
        request.method(),
        request.uri().path()
    ))
    .into_response();
    response.headers_mut().insert(header::ALLOW, HeaderValue::from_static(allowed));
    response
}
