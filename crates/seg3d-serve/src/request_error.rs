//! What a request that cannot be served gets: an HTTP status and the protocol's JSON error
//! (`{"error": "..."}`), whose text names the input, parameter or header at fault and what to
//! send instead; with `Retry-After` when trying again later will work.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// A refused or failed request.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{status}: {message}")]
pub struct RequestError {
    status: StatusCode,
    message: String,
    retry_after_s: Option<u64>,
    close: bool,
}

impl RequestError {
    fn new(status: StatusCode, message: impl Into<String>) -> RequestError {
        RequestError { status, message: message.into(), retry_after_s: None, close: false }
    }

    /// 400: the request is malformed or its inputs do not fit together.
    pub fn bad_request(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::BAD_REQUEST, message)
    }

    /// 404: no such model, version or endpoint.
    pub fn not_found(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::NOT_FOUND, message)
    }

    /// 405: the endpoint exists but not with this method.
    pub fn method_not_allowed(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::METHOD_NOT_ALLOWED, message)
    }

    /// 413: the body is larger than the server takes.
    pub fn too_large(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::PAYLOAD_TOO_LARGE, message)
    }

    /// 415: a body encoding the server does not read.
    pub fn unsupported_encoding(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::UNSUPPORTED_MEDIA_TYPE, message)
    }

    /// 503 with `Retry-After`: the model is busy or still loading; try again in `retry_after_s`.
    pub fn unavailable(message: impl Into<String>, retry_after_s: u64) -> RequestError {
        RequestError {
            retry_after_s: Some(retry_after_s.max(1)),
            ..RequestError::new(StatusCode::SERVICE_UNAVAILABLE, message)
        }
    }

    /// 503, closing the connection: the server is shutting down (another replica should serve).
    pub fn shutting_down() -> RequestError {
        RequestError {
            close: true,
            ..RequestError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "the server is shutting down; send the request to another replica",
            )
        }
    }

    /// 504: the request did not finish within the server's request timeout.
    pub fn timed_out(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::GATEWAY_TIMEOUT, message)
    }

    /// 500: the server failed (a bug, or the device failing), not the request.
    pub fn internal(message: impl Into<String>) -> RequestError {
        RequestError::new(StatusCode::INTERNAL_SERVER_ERROR, message)
    }

    /// The HTTP status.
    pub fn status(&self) -> StatusCode {
        self.status
    }

    /// The error text.
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl IntoResponse for RequestError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({ "error": self.message }).to_string();
        let mut response = (self.status, [(header::CONTENT_TYPE, "application/json")], body).into_response();
        if let Some(s) = self.retry_after_s {
            response.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if self.close {
            response.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        response
    }
}
