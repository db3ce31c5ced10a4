//! The REST adapter (axum): `/v1` resources, `/healthz`, the OpenAPI document at
//! `/v1/openapi.json` and Swagger UI at `/swagger-ui`.
//!
//! Handlers are thin: parse (errors in the service format, see [`extract`]), call one `App`
//! method, render. Errors map to statuses through the `ErrorKind` only ([`error`]).

pub mod auth;
pub mod caching;
pub mod dashboard;
pub mod error;
pub mod extract;
pub mod handlers;
pub mod openapi;
pub mod stream;
pub mod systems;
pub mod views;

use crate::app::auth::Authenticator;
use crate::app::{App, AppError};
use auth::BrowserPolicy;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::StatusCode;
use axum::routing::{get, post};
use openapi::Contract;
use std::time::Duration;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_swagger_ui::SwaggerUi;

/// The OpenAPI document; its paths are exactly the routes of [`router`] (a test checks it).
#[derive(OpenApi)]
#[openapi(
    info(title = "motor-phm", description = "Prognostics and health management of DC motors: EKF health estimation on upload, durable prognosis jobs, live RUL, what-if, maintenance planning."),
    paths(
        handlers::healthz,
        handlers::list_fleets, handlers::put_fleet, handlers::get_fleet, handlers::fleet_rul, handlers::plan_maintenance,
        handlers::create_motor, handlers::list_motors, handlers::get_motor, handlers::retire_motor,
        handlers::upload_cycles, handlers::list_estimates,
        handlers::start_prognosis, handlers::list_jobs, handlers::get_job, handlers::cancel_job,
        handlers::get_rul, handlers::list_rul, handlers::what_if,
        dashboard::motor_plot, dashboard::rul_history, stream::job_events,
        systems::create_system, systems::list_systems, systems::plan_systems, systems::get_system, systems::system_rul, systems::create_vehicle, systems::list_vehicles, systems::get_vehicle, systems::upload_flights, systems::list_flight_estimates, systems::rotor_estimates, systems::start_vehicle_prognosis, systems::get_vehicle_job, systems::vehicle_rul, systems::cycle_characteristic, systems::decision_trace,
    ),
    components(schemas(error::ErrorBody, error::ErrorDetail, views::RulFullList, crate::app::rul::RulView, dashboard::RulSummaryRow, dashboard::RulSummaryPage)),
    modifiers(&Contract),
    tags((name = "motors"), (name = "fleets"), (name = "cycles"), (name = "prognosis"), (name = "rul"), (name = "health"), (name = "systems"), (name = "vehicles"))
)]
pub struct ApiDoc;

/// Transport limits of the REST listener.
#[derive(Clone, Debug)]
pub struct HttpLimits {
    /// Largest request body (bytes).
    pub body_limit: usize,
    /// Longest request (what-if fits included).
    pub request_timeout: Duration,
    /// Longest wait for the whole request body.
    pub body_read_timeout: Duration,
}

impl Default for HttpLimits {
    fn default() -> Self {
        Self {
            body_limit: 16 * 1024 * 1024,
            request_timeout: Duration::from_secs(120),
            body_read_timeout: Duration::from_secs(30),
        }
    }
}

/// The routes as (method, path) pairs, as served; the OpenAPI test compares against this.
pub const ROUTES: &[(&str, &str)] = &[
    ("get", "/healthz"),
    ("get", "/v1/fleets"),
    ("put", "/v1/fleets/{fleet_id}"),
    ("get", "/v1/fleets/{fleet_id}"),
    ("get", "/v1/fleets/{fleet_id}/rul"),
    ("post", "/v1/fleets/{fleet_id}/maintenance-plan"),
    ("post", "/v1/motors"),
    ("get", "/v1/motors"),
    ("get", "/v1/motors/{motor_id}"),
    ("post", "/v1/motors/{motor_id}/retire"),
    ("post", "/v1/motors/{motor_id}/cycles"),
    ("get", "/v1/motors/{motor_id}/estimates"),
    ("post", "/v1/motors/{motor_id}/prognoses"),
    ("get", "/v1/motors/{motor_id}/prognoses"),
    ("get", "/v1/jobs/{job_id}"),
    ("post", "/v1/jobs/{job_id}/cancel"),
    ("get", "/v1/motors/{motor_id}/rul"),
    ("get", "/v1/rul"),
    ("post", "/v1/motors/{motor_id}/what-if"),
    ("get", "/v1/motors/{motor_id}/plots/{file}"),
    ("get", "/v1/motors/{motor_id}/rul/history"),
    ("get", "/v1/jobs/{job_id}/events"),
    // Systems, vehicles and the figure data of issue 9 (`http::systems`).
    ("post", "/v1/systems"),
    ("get", "/v1/systems"),
    ("get", "/v1/systems/{system_id}"),
    ("get", "/v1/systems/{system_id}/rul"),
    ("post", "/v1/systems/maintenance-plan"),
    ("post", "/v1/vehicles"),
    ("get", "/v1/vehicles"),
    ("get", "/v1/vehicles/{vehicle_id}"),
    ("post", "/v1/vehicles/{vehicle_id}/flights"),
    ("get", "/v1/vehicles/{vehicle_id}/estimates"),
    ("get", "/v1/vehicles/{vehicle_id}/rotors/{rotor}/estimates"),
    ("post", "/v1/vehicles/{vehicle_id}/prognoses"),
    ("get", "/v1/vehicle-jobs/{job_id}"),
    ("get", "/v1/vehicles/{vehicle_id}/rul"),
    ("get", "/v1/motors/{motor_id}/cycles/{cycle}/characteristic"),
    ("get", "/v1/jobs/{job_id}/decision"),
    // The dashboard pages and the Prometheus scrape (not part of the JSON API document).
    ("get", "/"),
    ("get", "/motors/{motor_id}"),
    ("get", "/metrics"),
];

async fn not_found() -> error::HttpError {
    error::HttpError(AppError::not_found("route", "for this method and path"))
}

/// Who may call the REST listener: the authenticator and the browser-safety policy.
#[derive(Clone)]
pub struct RestSecurity {
    /// Tokens, roles, rate limits.
    pub auth: Authenticator,
    /// CORS origins and allowed `Host` names.
    pub browser: BrowserPolicy,
}

fn cors_layer(origins: &[String]) -> Option<tower_http::cors::CorsLayer> {
    use axum::http::{HeaderValue, Method, header};
    use tower_http::cors::{AllowOrigin, CorsLayer};
    let list: Vec<HeaderValue> = origins
        .iter()
        .filter_map(|o| HeaderValue::from_str(o).ok())
        .collect();
    (!list.is_empty()).then(|| {
        CorsLayer::new()
            .allow_origin(AllowOrigin::list(list))
            .allow_methods([Method::GET, Method::POST, Method::PUT])
            .allow_headers([
                header::AUTHORIZATION,
                header::CONTENT_TYPE,
                header::HeaderName::from_static(crate::app::auth::TENANT_HEADER),
            ])
            .expose_headers([header::RETRY_AFTER, header::LOCATION])
    })
}

/// The REST router over `app`.
pub fn router(app: App, limits: &HttpLimits, security: RestSecurity) -> Router {
    use handlers as h;
    let api = Router::new()
        .route("/healthz", get(h::healthz))
        .route("/v1/fleets", get(h::list_fleets))
        .route("/v1/fleets/{fleet_id}", get(h::get_fleet).put(h::put_fleet))
        .route("/v1/fleets/{fleet_id}/rul", get(h::fleet_rul))
        .route(
            "/v1/fleets/{fleet_id}/maintenance-plan",
            post(h::plan_maintenance),
        )
        .route("/v1/motors", post(h::create_motor).get(h::list_motors))
        .route("/v1/motors/{motor_id}", get(h::get_motor))
        .route("/v1/motors/{motor_id}/retire", post(h::retire_motor))
        .route("/v1/motors/{motor_id}/cycles", post(h::upload_cycles))
        .route("/v1/motors/{motor_id}/estimates", get(h::list_estimates))
        .route(
            "/v1/motors/{motor_id}/prognoses",
            post(h::start_prognosis).get(h::list_jobs),
        )
        .route("/v1/jobs/{job_id}", get(h::get_job))
        .route("/v1/jobs/{job_id}/cancel", post(h::cancel_job))
        .route("/v1/motors/{motor_id}/rul", get(h::get_rul))
        .route("/v1/rul", get(h::list_rul))
        .route("/v1/motors/{motor_id}/what-if", post(h::what_if))
        .route(
            "/v1/motors/{motor_id}/plots/{file}",
            get(dashboard::motor_plot),
        )
        .route(
            "/v1/motors/{motor_id}/rul/history",
            get(dashboard::rul_history),
        )
        .route("/v1/jobs/{job_id}/events", get(stream::job_events))
        .merge(systems::routes())
        // What people look at (not part of the JSON API): pages and metrics.
        .route("/", get(dashboard::index))
        .route("/motors/{motor_id}", get(dashboard::motor_page))
        .route("/metrics", get(dashboard::metrics))
        .route_layer(axum::middleware::from_fn_with_state(
            security.auth.clone(),
            auth::require_auth,
        ))
        .method_not_allowed_fallback(|method: axum::http::Method| async move {
            error::HttpError(AppError::MethodNotAllowed {
                method: error_method(&method),
            })
        })
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(limits.body_limit))
        .with_state(app);
    let mut r = Router::new()
        .merge(SwaggerUi::new("/swagger-ui").url("/v1/openapi.json", ApiDoc::openapi()))
        .merge(api)
        .layer(axum::middleware::from_fn(caching::etag))
        // gzip when the client accepts it; the default predicate leaves event streams, gRPC,
        // raster images and bodies under 32 bytes alone.
        .layer(tower_http::compression::CompressionLayer::new().gzip(true))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            limits.request_timeout,
        ))
        // A hard deadline on the whole body (a slow body used to hold a request for 120 s);
        // the body extractor turns its error into 408 `timeout`.
        .layer(tower_http::timeout::RequestBodyDeadlineLayer::new(
            limits.body_read_timeout,
        ));
    // Outside the timeout: CORS answers preflights for the allowed origins; the guard refuses
    // foreign Hosts and Origins and non-API content types before any route runs.
    if let Some(cors) = cors_layer(&security.browser.cors_origins) {
        r = r.layer(cors);
    }
    r.layer(axum::middleware::from_fn_with_state(
        std::sync::Arc::new(security.browser),
        auth::browser_guard,
    ))
    .layer(axum::middleware::from_fn(error::json_errors))
    // One access-log line per request at INFO: method, path and version in the span; status
    // and latency on the line.
    .layer(
        TraceLayer::new_for_http()
            .make_span_with(tower_http::trace::DefaultMakeSpan::new().level(tracing::Level::INFO))
            .on_request(())
            .on_response(
                tower_http::trace::DefaultOnResponse::new()
                    .level(tracing::Level::INFO)
                    .latency_unit(tower_http::LatencyUnit::Micros),
            ),
    )
}

/// A method name as an error may quote it (an extension method can be long).
fn error_method(m: &axum::http::Method) -> String {
    crate::app::error::clip(m.as_str()).to_owned()
}
