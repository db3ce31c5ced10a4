//! REST side of authentication and browser safety.
//!
//! - [`require_auth`] (a route layer, so it knows the matched route): maps the route to its
//!   [`Operation`] through [`OPERATIONS`] and calls [`Authenticator::check`] with the
//!   `Authorization` header; the [`Principal`] goes into the request's extensions.
//! - [`browser_guard`] (outermost): a state-changing method must carry a JSON or CSV
//!   `Content-Type` (a browser sends other types cross-origin without a CORS preflight); a
//!   request whose `Origin` is neither this server nor a configured CORS origin is refused; when
//!   the server listens on loopback, the `Host` must be one of the configured names (a page of
//!   `evil.example` whose name was rebound to 127.0.0.1 sends `Host: evil.example`).

use super::error::HttpError;
use crate::app::AppError;
use crate::app::auth::{Authenticator, Operation, Principal, TENANT_HEADER};
use axum::extract::{MatchedPath, Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Every REST route (method, path as in [`super::ROUTES`]) and the operation it runs.
pub const OPERATIONS: &[(&str, &str, Operation)] = &[
    ("get", "/healthz", Operation::Health),
    ("get", "/v1/fleets", Operation::ListFleets),
    ("put", "/v1/fleets/{fleet_id}", Operation::PutFleet),
    ("get", "/v1/fleets/{fleet_id}", Operation::GetFleet),
    ("get", "/v1/fleets/{fleet_id}/rul", Operation::ListRul),
    (
        "post",
        "/v1/fleets/{fleet_id}/maintenance-plan",
        Operation::PlanMaintenance,
    ),
    ("post", "/v1/motors", Operation::CreateMotor),
    ("get", "/v1/motors", Operation::ListMotors),
    ("get", "/v1/motors/{motor_id}", Operation::GetMotor),
    (
        "post",
        "/v1/motors/{motor_id}/retire",
        Operation::RetireMotor,
    ),
    (
        "post",
        "/v1/motors/{motor_id}/cycles",
        Operation::UploadCycles,
    ),
    (
        "get",
        "/v1/motors/{motor_id}/estimates",
        Operation::ListEstimates,
    ),
    (
        "post",
        "/v1/motors/{motor_id}/prognoses",
        Operation::StartPrognosis,
    ),
    (
        "get",
        "/v1/motors/{motor_id}/prognoses",
        Operation::ListJobs,
    ),
    ("get", "/v1/jobs/{job_id}", Operation::GetJob),
    ("post", "/v1/jobs/{job_id}/cancel", Operation::CancelJob),
    ("get", "/v1/motors/{motor_id}/rul", Operation::GetRul),
    ("get", "/v1/rul", Operation::ListRul),
    ("post", "/v1/motors/{motor_id}/what-if", Operation::WhatIf),
    (
        "get",
        "/v1/motors/{motor_id}/plots/{file}",
        Operation::GetRul,
    ),
    (
        "get",
        "/v1/motors/{motor_id}/rul/history",
        Operation::GetRul,
    ),
    ("get", "/v1/jobs/{job_id}/events", Operation::GetJob),
    // Systems and vehicles reuse the motor operations' roles: defining a system or a vehicle
    // and uploading flights is ingest, reading them and their RUL is read, a vehicle
    // prognosis is plan; a characteristic is estimate data, a decision trace job data.
    ("post", "/v1/systems", Operation::CreateMotor),
    ("get", "/v1/systems", Operation::ListMotors),
    ("get", "/v1/systems/{system_id}", Operation::GetMotor),
    ("get", "/v1/systems/{system_id}/rul", Operation::GetRul),
    (
        "post",
        "/v1/systems/maintenance-plan",
        Operation::PlanMaintenance,
    ),
    ("post", "/v1/vehicles", Operation::CreateMotor),
    ("get", "/v1/vehicles", Operation::ListMotors),
    ("get", "/v1/vehicles/{vehicle_id}", Operation::GetMotor),
    (
        "post",
        "/v1/vehicles/{vehicle_id}/flights",
        Operation::UploadCycles,
    ),
    (
        "get",
        "/v1/vehicles/{vehicle_id}/estimates",
        Operation::ListEstimates,
    ),
    (
        "get",
        "/v1/vehicles/{vehicle_id}/rotors/{rotor}/estimates",
        Operation::ListEstimates,
    ),
    (
        "post",
        "/v1/vehicles/{vehicle_id}/prognoses",
        Operation::StartPrognosis,
    ),
    ("get", "/v1/vehicle-jobs/{job_id}", Operation::GetJob),
    ("get", "/v1/vehicles/{vehicle_id}/rul", Operation::GetRul),
    (
        "get",
        "/v1/motors/{motor_id}/cycles/{cycle}/characteristic",
        Operation::ListEstimates,
    ),
    ("get", "/v1/jobs/{job_id}/decision", Operation::GetJob),
    // The dashboard pages and the metrics show what the RUL reads show.
    ("get", "/", Operation::ListRul),
    ("get", "/motors/{motor_id}", Operation::GetRul),
    ("get", "/metrics", Operation::ListRul),
];

/// The operation of a matched route (`None` for a route missing from [`OPERATIONS`], which a
/// test rules out; such a route is refused rather than left open).
pub fn operation_of(method: &Method, route: &str) -> Option<Operation> {
    OPERATIONS
        .iter()
        .find(|(m, p, _)| *p == route && method.as_str().eq_ignore_ascii_case(m))
        .map(|(_, _, op)| *op)
}

/// Route layer: authenticate and authorize the matched route's operation.
pub async fn require_auth(
    State(auth): State<Authenticator>,
    matched: Option<MatchedPath>,
    mut req: Request,
    next: Next,
) -> Response {
    let route = matched.as_ref().map(MatchedPath::as_str).unwrap_or("");
    let op = operation_of(req.method(), route);
    let principal = match op {
        Some(op) if op.required_role().is_none() => None,
        Some(op) => {
            let value = req
                .headers()
                .get(header::AUTHORIZATION)
                .map(|v| v.to_str().unwrap_or("\u{0}"));
            let tenant = req
                .headers()
                .get(TENANT_HEADER)
                .map(|v| v.to_str().unwrap_or("\u{0}"));
            match auth.check(op, value, tenant).await {
                Ok(p) => Some(p),
                Err(e) => return HttpError(e).into_response(),
            }
        }
        None => {
            return HttpError(AppError::internal(format!(
                "route {} {route} has no operation in the rule table",
                req.method()
            )))
            .into_response();
        }
    };
    if let Some(p) = principal {
        req.extensions_mut().insert::<Principal>(p);
    }
    next.run(req).await
}

/// Browser-safety settings of the REST listener.
#[derive(Clone, Debug, Default)]
pub struct BrowserPolicy {
    /// Origins (`scheme://host[:port]`) allowed to call the API cross-origin (CORS).
    pub cors_origins: Vec<String>,
    /// Host names (without port) accepted in `Host`; empty: any (the server is not on
    /// loopback and no names were configured).
    pub allowed_hosts: Vec<String>,
}

impl BrowserPolicy {
    fn host_allowed(&self, host: &str) -> bool {
        self.allowed_hosts.is_empty()
            || self
                .allowed_hosts
                .iter()
                .any(|h| h.eq_ignore_ascii_case(host_name(host)))
    }
}

/// The host part of a `Host` value (`[::1]:8080` → `[::1]`, `localhost:80` → `localhost`).
fn host_name(host: &str) -> &str {
    if host.starts_with('[') {
        return host.find(']').map_or(host, |i| &host[..=i]);
    }
    host.rsplit_once(':').map_or(host, |(h, _)| h)
}

/// Methods whose body a route reads: these need an API content type. A browser can send a
/// cross-origin POST without a preflight only as a "simple" request (text/plain, form
/// encodings), which this refuses; every other method (PUT, DELETE, PATCH, …) triggers a
/// preflight, and the Origin check above covers it. No route takes a body-less state change
/// other than through POST, so a body-less DELETE or TRACE falls through to the method
/// fallback (405) rather than to a content-type error.
fn is_state_changing(m: &Method) -> bool {
    matches!(*m, Method::POST | Method::PUT | Method::PATCH)
}

/// `application/json`, `application/*+json` or `text/csv` (parameters ignored).
pub fn is_api_content_type(ct: &str) -> bool {
    let mime = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    mime == "application/json"
        || mime == "text/csv"
        || (mime.starts_with("application/") && mime.ends_with("+json"))
}

/// Outer layer: `Host`, `Origin` and `Content-Type` checks (see the module doc).
pub async fn browser_guard(
    State(policy): State<std::sync::Arc<BrowserPolicy>>,
    req: Request,
    next: Next,
) -> Response {
    match check_browser(&policy, &req) {
        Ok(()) => next.run(req).await,
        Err(e) => HttpError(e).into_response(),
    }
}

fn check_browser(policy: &BrowserPolicy, req: &Request) -> Result<(), AppError> {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned)
        .or_else(|| req.uri().authority().map(|a| a.as_str().to_owned()));
    if !policy.allowed_hosts.is_empty() {
        match &host {
            Some(h) if policy.host_allowed(h) => {}
            Some(h) => {
                return Err(AppError::permission_denied(format!(
                    "Host {:?} is not served here (allowed: {}); see --allowed-host",
                    truncate(h),
                    policy.allowed_hosts.join(", ")
                )));
            }
            None => return Err(AppError::permission_denied("the request has no Host")),
        }
    }
    if let Some(origin) = req.headers().get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or("");
        let same_origin = host.as_deref().is_some_and(|h| {
            origin.split_once("://").is_some_and(|(scheme, rest)| {
                matches!(scheme, "http" | "https") && rest.eq_ignore_ascii_case(h)
            })
        });
        if !same_origin && !policy.cors_origins.iter().any(|o| o == origin) {
            return Err(AppError::permission_denied(format!(
                "cross-origin requests from {:?} are not allowed; see --cors-origin",
                truncate(origin)
            )));
        }
    }
    // Only where a route takes this method: elsewhere the router answers 405 or 404 (with
    // nothing run), which tells a client more than a content-type complaint.
    if is_state_changing(req.method()) && has_route(req.method(), req.uri().path()) {
        let ct = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok());
        if !ct.is_some_and(is_api_content_type) {
            return Err(AppError::invalid(
                "content-type",
                "a state-changing request needs Content-Type application/json or text/csv",
            ));
        }
    }
    Ok(())
}

/// Whether some route of [`super::ROUTES`] takes `method` on `path` (`{name}` matches one
/// non-empty segment).
fn has_route(method: &Method, path: &str) -> bool {
    let method = method.as_str();
    super::ROUTES.iter().any(|(m, template)| {
        m.eq_ignore_ascii_case(method) && {
            let mut want = template.split('/');
            let mut got = path.split('/');
            loop {
                match (want.next(), got.next()) {
                    (None, None) => break true,
                    (Some(w), Some(g)) if w.starts_with('{') && !g.is_empty() => {}
                    (Some(w), Some(g)) if w == g => {}
                    _ => break false,
                }
            }
        }
    })
}

fn truncate(s: &str) -> String {
    s.chars().take(100).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_route_has_one_operation() {
        for (m, p) in super::super::ROUTES {
            let n = OPERATIONS
                .iter()
                .filter(|(om, op, _)| om == m && op == p)
                .count();
            assert_eq!(n, 1, "{m} {p}");
        }
        assert_eq!(OPERATIONS.len(), super::super::ROUTES.len());
    }

    #[test]
    fn host_names() {
        assert_eq!(host_name("localhost:8080"), "localhost");
        assert_eq!(host_name("[::1]:8080"), "[::1]");
        assert_eq!(host_name("[::1]"), "[::1]");
        assert_eq!(host_name("127.0.0.1"), "127.0.0.1");
        let p = BrowserPolicy {
            cors_origins: vec![],
            allowed_hosts: vec!["localhost".into(), "127.0.0.1".into()],
        };
        assert!(p.host_allowed("LOCALHOST:1"));
        assert!(!p.host_allowed("evil.example:8080"));
        assert!(!p.host_allowed("127.0.0.1.evil.example"));
    }

    #[test]
    fn routes_by_method_and_path() {
        assert!(has_route(&Method::POST, "/v1/motors/7/cycles"));
        assert!(has_route(&Method::PUT, "/v1/fleets/quad-7"));
        assert!(!has_route(&Method::PUT, "/v1/motors/7/retire"));
        assert!(!has_route(&Method::POST, "/v1/motors/7/cycles/extra"));
        assert!(!has_route(&Method::POST, "/v1/motors//cycles"));
        assert!(!has_route(&Method::PATCH, "/v1/motors"));
    }

    #[test]
    fn content_types() {
        assert!(is_api_content_type("application/json; charset=utf-8"));
        assert!(is_api_content_type("text/csv"));
        assert!(is_api_content_type("application/merge-patch+json"));
        assert!(!is_api_content_type("text/plain"));
        assert!(!is_api_content_type("application/x-www-form-urlencoded"));
        assert!(!is_api_content_type("multipart/form-data"));
    }
}
