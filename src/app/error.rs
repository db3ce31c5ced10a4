//! The application error and its one classification.
//!
//! Every failure of a use case is an [`AppError`]; [`AppError::kind`] classifies it once into an
//! [`ErrorKind`], and each transport maps the kind (never the variant) to its status: HTTP in
//! `http::error`, gRPC in `grpc::error`. Internal errors keep their cause for the log but
//! never show it to a client.

use crate::core::spec::SpecError;
use crate::store::StoreError;

/// The classes of failure a client can see.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The request is malformed: bad JSON, bad shape, non-finite values, unknown names.
    InvalidInput,
    /// A motor, fleet or job that does not exist.
    NotFound,
    /// The request contradicts stored state (a cycle re-uploaded with different samples, a
    /// retired motor, cancelling a finished job).
    Conflict,
    /// Valid input on which the numerics cannot produce an answer (covariance not positive
    /// definite, no estimates to fit, threshold never reached).
    Infeasible,
    /// Over capacity (job queue full); retry later.
    Busy,
    /// The request is larger than the configured limit (body, message, batch).
    TooLarge,
    /// No valid credentials: the bearer token is missing, malformed, unknown or revoked.
    Unauthenticated,
    /// The token is valid but its role does not allow the operation.
    PermissionDenied,
    /// The token's request rate is over its limit; retry after the given time.
    RateLimited,
    /// The operation does not exist for this method (REST: a wrong HTTP method on a known
    /// path).
    MethodNotAllowed,
    /// The client did not send its request in time (REST: body-read or request timeout).
    Timeout,
    /// A bug or an infrastructure failure; details are logged, not returned.
    Internal,
}

impl ErrorKind {
    /// Every kind, for tests that walk the mappings.
    pub const ALL: [ErrorKind; 12] = [
        Self::InvalidInput,
        Self::NotFound,
        Self::Conflict,
        Self::Infeasible,
        Self::Busy,
        Self::TooLarge,
        Self::Unauthenticated,
        Self::PermissionDenied,
        Self::RateLimited,
        Self::MethodNotAllowed,
        Self::Timeout,
        Self::Internal,
    ];

    /// Stable snake_case name used in error bodies (`invalid_input`, …).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::InvalidInput => "invalid_input",
            Self::NotFound => "not_found",
            Self::Conflict => "conflict",
            Self::Infeasible => "infeasible",
            Self::Busy => "busy",
            Self::TooLarge => "too_large",
            Self::Unauthenticated => "unauthenticated",
            Self::PermissionDenied => "permission_denied",
            Self::RateLimited => "rate_limited",
            Self::MethodNotAllowed => "method_not_allowed",
            Self::Timeout => "timeout",
            Self::Internal => "internal",
        }
    }
}

/// A failed use case.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// Bad input; `field` is the JSON path of the offending value (`speed[12]`, `model.dt`,
    /// `line 7`), `reason` what is wrong with it.
    #[error("{field}: {reason}")]
    InvalidInput {
        /// Offending field.
        field: String,
        /// Problem.
        reason: String,
    },
    /// Unknown resource.
    #[error("{what} {id} not found{}", hint_suffix(.hint.as_deref()))]
    NotFound {
        /// Resource type (`motor`, `fleet`, `job`).
        what: &'static str,
        /// Its id.
        id: String,
        /// What the client can do about it, if anything.
        hint: Option<String>,
    },
    /// Contradicts stored state.
    #[error("{reason}")]
    Conflict {
        /// Field the conflict is about, if any.
        field: Option<String>,
        /// Explanation.
        reason: String,
    },
    /// The numerics cannot answer.
    #[error("{reason}")]
    Infeasible {
        /// Explanation.
        reason: String,
    },
    /// Over capacity.
    #[error("{reason}")]
    Busy {
        /// Explanation.
        reason: String,
        /// Suggested wait before retrying (s).
        retry_after_secs: u32,
    },
    /// The request exceeds a configured limit.
    #[error("{what} exceeds the limit of {limit}")]
    TooLarge {
        /// What is too large (`request body`, `upload`).
        what: String,
        /// The limit, with its unit.
        limit: String,
    },
    /// No valid credentials.
    #[error("{reason}")]
    Unauthenticated {
        /// What is wrong with the credentials (never which part of a token failed).
        reason: String,
    },
    /// The caller's role does not allow the operation.
    #[error("{reason}")]
    PermissionDenied {
        /// Which role the operation needs.
        reason: String,
    },
    /// Over the caller's request rate.
    #[error("request rate over the token's limit; retry after {retry_after_secs} s")]
    RateLimited {
        /// Wait before the next request is allowed (s).
        retry_after_secs: u32,
    },
    /// A method the path does not support.
    #[error("method {method} is not allowed on this path")]
    MethodNotAllowed {
        /// The method used.
        method: String,
    },
    /// The client was too slow.
    #[error("{what} was not received within the configured time limit")]
    Timeout {
        /// What was late (`the request body`, `the request`).
        what: String,
    },
    /// Internal failure. The text is for the log only.
    #[error("internal error: {0}")]
    Internal(String),
}

fn hint_suffix(hint: Option<&str>) -> String {
    hint.map_or_else(String::new, |h| format!(": {h}"))
}

/// Longest client-visible message or field name (bytes). Errors quote bad input (an unknown
/// field name, a bad value); a 1 MB field name must not become a 2 MB reply.
pub const MAX_ECHO: usize = 256;

/// `s` cut to at most [`MAX_ECHO`] bytes at a character boundary.
pub fn clip(s: &str) -> &str {
    if s.len() <= MAX_ECHO {
        return s;
    }
    let mut end = MAX_ECHO;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

fn clip_owned(s: &str) -> String {
    if s.len() <= MAX_ECHO {
        s.to_owned()
    } else {
        format!("{}… ({} bytes, cut)", clip(s), s.len())
    }
}

impl AppError {
    /// Classifies the error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::InvalidInput { .. } => ErrorKind::InvalidInput,
            Self::NotFound { .. } => ErrorKind::NotFound,
            Self::Conflict { .. } => ErrorKind::Conflict,
            Self::Infeasible { .. } => ErrorKind::Infeasible,
            Self::Busy { .. } => ErrorKind::Busy,
            Self::TooLarge { .. } => ErrorKind::TooLarge,
            Self::Unauthenticated { .. } => ErrorKind::Unauthenticated,
            Self::PermissionDenied { .. } => ErrorKind::PermissionDenied,
            Self::RateLimited { .. } => ErrorKind::RateLimited,
            Self::MethodNotAllowed { .. } => ErrorKind::MethodNotAllowed,
            Self::Timeout { .. } => ErrorKind::Timeout,
            Self::Internal(_) => ErrorKind::Internal,
        }
    }

    /// Bad input on `field`.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidInput {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Unknown resource.
    pub fn not_found(what: &'static str, id: impl ToString) -> Self {
        Self::NotFound {
            what,
            id: id.to_string(),
            hint: None,
        }
    }

    /// Unknown resource, with what the client can do about it.
    pub fn not_found_hint(what: &'static str, id: impl ToString, hint: impl Into<String>) -> Self {
        Self::NotFound {
            what,
            id: id.to_string(),
            hint: Some(hint.into()),
        }
    }

    /// Conflict with stored state.
    pub fn conflict(field: Option<&str>, reason: impl Into<String>) -> Self {
        Self::Conflict {
            field: field.map(str::to_owned),
            reason: reason.into(),
        }
    }

    /// The numerics cannot answer.
    pub fn infeasible(reason: impl Into<String>) -> Self {
        Self::Infeasible {
            reason: reason.into(),
        }
    }

    /// Missing or bad credentials.
    pub fn unauthenticated(reason: impl Into<String>) -> Self {
        Self::Unauthenticated {
            reason: reason.into(),
        }
    }

    /// The caller may not do this.
    pub fn permission_denied(reason: impl Into<String>) -> Self {
        Self::PermissionDenied {
            reason: reason.into(),
        }
    }

    /// Seconds a client should wait before retrying, for the kinds that have one.
    pub fn retry_after_secs(&self) -> Option<u32> {
        match self {
            Self::Busy {
                retry_after_secs, ..
            }
            | Self::RateLimited { retry_after_secs } => Some(*retry_after_secs),
            _ => None,
        }
    }

    /// Internal failure (logged, never shown).
    pub fn internal(cause: impl std::fmt::Display) -> Self {
        Self::Internal(cause.to_string())
    }

    /// The field the error is about, if any, cut to [`MAX_ECHO`] bytes.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::InvalidInput { field, .. } => Some(clip(field)),
            Self::Conflict { field, .. } => field.as_deref().map(clip),
            _ => None,
        }
    }

    /// The message a client may see: the reason for client errors, a generic text for
    /// internal ones; cut to [`MAX_ECHO`] bytes (plus a note of the original length).
    pub fn public_message(&self) -> String {
        match self {
            Self::InvalidInput { reason, .. } => clip_owned(reason),
            Self::Internal(_) => "internal error".to_owned(),
            other => clip_owned(&other.to_string()),
        }
    }
}

impl From<SpecError> for AppError {
    fn from(e: SpecError) -> Self {
        Self::InvalidInput {
            field: e.field,
            reason: e.reason,
        }
    }
}

impl From<StoreError> for AppError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Duplicate(what) => Self::conflict(None, format!("{what} already exists")),
            StoreError::CycleConflict { cycle, .. } => Self::conflict(
                Some("cycle"),
                format!("cycle {cycle} is already stored with different samples"),
            ),
            StoreError::QueueFull { capacity } => Self::Busy {
                reason: format!("the job queue is full ({capacity} jobs queued); retry later"),
                retry_after_secs: 5,
            },
            other => Self::internal(other),
        }
    }
}

impl From<tokio::task::JoinError> for AppError {
    fn from(e: tokio::task::JoinError) -> Self {
        Self::internal(format!("worker task failed: {e}"))
    }
}
