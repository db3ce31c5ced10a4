//! `AppError` → HTTP: the status comes from the [`ErrorKind`] alone, the body is always
//! `{"error": {"kind": "...", "message": "...", "field": "..."}}`.

use crate::app::{AppError, ErrorKind};
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// The HTTP status of each kind.
pub fn status_of(kind: ErrorKind) -> StatusCode {
    match kind {
        ErrorKind::InvalidInput => StatusCode::BAD_REQUEST,
        ErrorKind::NotFound => StatusCode::NOT_FOUND,
        ErrorKind::Conflict => StatusCode::CONFLICT,
        ErrorKind::Infeasible => StatusCode::UNPROCESSABLE_ENTITY,
        ErrorKind::Busy => StatusCode::SERVICE_UNAVAILABLE,
        ErrorKind::TooLarge => StatusCode::PAYLOAD_TOO_LARGE,
        ErrorKind::Unauthenticated => StatusCode::UNAUTHORIZED,
        ErrorKind::PermissionDenied => StatusCode::FORBIDDEN,
        ErrorKind::RateLimited => StatusCode::TOO_MANY_REQUESTS,
        ErrorKind::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
        ErrorKind::Timeout => StatusCode::REQUEST_TIMEOUT,
        ErrorKind::Internal => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// The error body.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// What went wrong.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// `invalid_input`, `not_found`, `conflict`, `infeasible`, `busy`, `too_large`,
    /// `unauthenticated`, `permission_denied`, `rate_limited`, `method_not_allowed`,
    /// `timeout`, `internal`.
    pub kind: &'static str,
    /// Human-readable explanation (generic for internal errors).
    pub message: String,
    /// The offending field (`speed[3]`, `line 7`, `model.resistance`), when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// An [`AppError`] on its way out as a response.
#[derive(Debug)]
pub struct HttpError(pub AppError);

impl From<AppError> for HttpError {
    fn from(e: AppError) -> Self {
        Self(e)
    }
}

impl IntoResponse for HttpError {
    fn into_response(self) -> Response {
        let e = self.0;
        let kind = e.kind();
        if kind == ErrorKind::Internal {
            // The cause goes to the log, never to the client.
            tracing::error!(error = %e, "request failed");
        }
        let body = ErrorBody {
            error: ErrorDetail {
                kind: kind.as_str(),
                message: e.public_message(),
                field: e.field().map(str::to_owned),
            },
        };
        let mut resp = (status_of(kind), Json(body)).into_response();
        if let Some(secs) = e.retry_after_secs() {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if kind == ErrorKind::Unauthenticated {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"motor-phm\""),
            );
        }
        resp
    }
}

/// Handler result.
pub type HttpResult<T> = Result<T, HttpError>;

/// The last layer of the router: a 4xx or 5xx response that is not JSON (axum's own
/// extractor rejections, the request timeout's empty 408, a 405) gets the service's error
/// body, with the kind from its status and the original text (cut) as the message, so every
/// error a client sees has one format.
pub async fn json_errors(req: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let method = req.method().clone();
    let resp = next.run(req).await;
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| ct.starts_with("application/json"));
    if is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, 64 * 1024)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_owned())
        .unwrap_or_default();
    let kind_and_default = match status {
        StatusCode::NOT_FOUND => ("not_found", "no such resource"),
        StatusCode::METHOD_NOT_ALLOWED => (
            "method_not_allowed",
            "this method is not allowed on this path",
        ),
        StatusCode::REQUEST_TIMEOUT => ("timeout", "the request was not completed in time"),
        StatusCode::PAYLOAD_TOO_LARGE => (
            "too_large",
            "the request is larger than the configured limit",
        ),
        StatusCode::UNAUTHORIZED => ("unauthenticated", "authentication required"),
        StatusCode::FORBIDDEN => ("permission_denied", "not allowed"),
        StatusCode::TOO_MANY_REQUESTS => ("rate_limited", "too many requests"),
        StatusCode::SERVICE_UNAVAILABLE => ("busy", "the service is busy; retry later"),
        s if s.is_server_error() => ("internal", "internal error"),
        _ => ("invalid_input", "the request is malformed"),
    };
    let (kind, default) = kind_and_default;
    let message = if text.is_empty() || kind == "internal" {
        if status == StatusCode::METHOD_NOT_ALLOWED {
            format!("method {method} is not allowed on this path")
        } else {
            default.to_owned()
        }
    } else {
        AppError::invalid(".", text).public_message()
    };
    let body = ErrorBody {
        error: ErrorDetail {
            kind,
            message,
            field: None,
        },
    };
    let mut out = (status, Json(body)).into_response();
    for (name, value) in &parts.headers {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}
