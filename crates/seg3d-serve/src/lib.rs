//! seg3d as a service: `seg3d serve`. It speaks KServe's Open Inference Protocol (V2) over
//! HTTP/REST, the protocol NVIDIA Triton, KServe and their clients (`tritonclient`) use, with
//! the binary tensor extension:
//!
//! - `GET /v2/health/live`, `/v2/health/ready`; `GET /v2`; `GET /v2/models/{name}[/versions/1]`
//!   and `.../ready`;
//! - `POST /v2/models/{name}[/versions/1]/infer`: a colour image (UINT8 or an encoded PNG/JPEG),
//!   optionally depth with intrinsics and a pose, in; boxes, scores, labels, classes and masks
//!   (COCO RLE) out, and with depth the 3D instances: what `seg3d detect` and `seg3d run` write,
//!   value for value;
//! - `GET /metrics` for Prometheus.
//!
//! Each model is loaded once and warmed up before the server is ready. Requests are admitted
//! while a worker or a queue place is free, and refused at once (503, `Retry-After`) otherwise;
//! each has a timeout, and bodies have a size limit. Every bad request gets a 4xx and a JSON
//! error naming the input, parameter or header at fault. On SIGTERM or SIGINT readiness turns
//! 503, new requests are refused, admitted ones finish, and the server exits.

mod config;
mod error;
mod events;
mod infer_request;
mod infer_response;
mod lifecycle;
mod request_error;
mod request_frame;
mod routes;
mod served_model;
mod server;
mod server_metrics;
mod signature;
mod tensor;

pub use config::{DEFAULT_MAX_BODY_BYTES, ModelSource, ServeConfig};
pub use error::ServeError;
pub use events::{EventSink, ServerEvent};
pub use request_error::RequestError;
pub use routes::MODEL_VERSION;
pub use server::{RunningServer, StopOn, start};
pub use server_metrics::{
    IN_FLIGHT, INFERENCE_SECONDS, LIFT_SECONDS, MODEL_LOAD_SECONDS, MODEL_WARMUP_SECONDS, QUEUE_DEPTH, QUEUE_SECONDS,
    REQUEST_SECONDS, REQUESTS,
};
pub use signature::{INPUTS, InputSpec, Needs, OUTPUTS, OutputSpec};
pub use tensor::Datatype;
