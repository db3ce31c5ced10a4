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
        (AppError::InvalidInput { field, reason }, _) => Status::with_error_details(
            code,
            message,
            ErrorDetails::with_bad_request_violation(field.clone(), reason.clone()),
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
