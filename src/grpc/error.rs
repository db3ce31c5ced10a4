//! `AppError` → `tonic::Status`: the code comes from the [`ErrorKind`] alone. Invalid input
//! carries a `google.rpc.BadRequest` field violation naming the field; internal errors carry
//! a generic message (the cause is logged).

use crate::app::{AppError, ErrorKind};
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// The gRPC code of each kind.
pub fn code_of(kind: ErrorKind) -> Code {
    match kind {
        ErrorKind::InvalidInput => Code::InvalidArgument,
        ErrorKind::NotFound => Code::NotFound,
        ErrorKind::Conflict => Code::AlreadyExists,
        ErrorKind::Infeasible => Code::FailedPrecondition,
        ErrorKind::Busy => Code::Unavailable,
        ErrorKind::TooLarge => Code::ResourceExhausted,
        ErrorKind::Unauthenticated => Code::Unauthenticated,
        ErrorKind::PermissionDenied => Code::PermissionDenied,
        ErrorKind::RateLimited => Code::ResourceExhausted,
        ErrorKind::MethodNotAllowed => Code::Unimplemented,
        ErrorKind::Timeout => Code::DeadlineExceeded,
        ErrorKind::Internal => Code::Internal,
    }
}

/// Converts an application error into a status.
pub fn status_of(e: AppError) -> Status {
    let kind = e.kind();
    if kind == ErrorKind::Internal {
        tracing::error!(error = %e, "rpc failed");
    }
    let code = code_of(kind);
    let message = match e.field() {
        Some(f) => format!("{f}: {}", e.public_message()),
        None => e.public_message(),
    };
    match (&e, kind) {
        (AppError::InvalidInput { .. }, _) => Status::with_error_details(
            code,
            message,
            ErrorDetails::with_bad_request_violation(
                e.field().unwrap_or_default(),
                e.public_message(),
            ),
        ),
        (AppError::Busy { .. } | AppError::RateLimited { .. }, _) => Status::with_error_details(
            code,
            message,
            ErrorDetails::with_retry_info(
                e.retry_after_secs()
                    .map(|s| std::time::Duration::from_secs(u64::from(s))),
            ),
        ),
        _ => Status::new(code, message),
    }
}

/// Tonic answers a message over `max_decoding_message_size` with OUT_OF_RANGE; the service's
/// error table maps `too_large` to RESOURCE_EXHAUSTED (what gRPC's own guidance uses for
/// size limits), so the response's status is rewritten. Only the size error is touched
/// (it is the one OUT_OF_RANGE tonic produces; the service itself never answers it).
pub fn oversize_is_resource_exhausted<B>(
    mut resp: tonic::codegen::http::Response<B>,
) -> tonic::codegen::http::Response<B> {
    let oversize = resp
        .headers()
        .get("grpc-status")
        .is_some_and(|v| v.as_bytes() == b"11")
        && resp
            .headers()
            .get("grpc-message")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|m| m.contains("too%20large") || m.contains("too large"));
    if oversize {
        resp.headers_mut().insert(
            "grpc-status",
            tonic::codegen::http::HeaderValue::from_static("8"),
        );
    }
    resp
}
