//! REST adapters of issue 9: systems of motors, quadcopter vehicles and their hover flights,
//! vehicle prognosis jobs, a cycle's torque-speed characteristic and a prognosis's decision
//! trace. Parse, call one `App` use case, render; the rules live in `app::systems` and
//! `app::vehicles`.

use super::error::ErrorBody;
use super::error::{HttpError, HttpResult};
use super::extract::{JsonBody, Query, is_json, parse_id, parse_json, read_body};
use crate::app::systems::{
    CreateSystem, CycleCharacteristic, DecisionTrace, SystemMaintenancePlan, SystemPlanRequest,
    SystemRul, SystemRulOptions, SystemView,
};
use crate::app::vehicles::{
    FlightUploaded, RotorEstimate, VehicleJobView, VehiclePrognosisRequest, VehicleRul, VehicleView,
};
use crate::app::{App, AppError, Principal};
use crate::core::vehicle::{FlightEstimate, HoverFlight, VehicleSpec};
use axum::extract::{Path, RawQuery, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use serde::Serialize;
use utoipa::ToSchema;

type Caller = Extension<Principal>;

fn paging(q: &Query) -> Result<(i64, u32), AppError> {
    Ok((q.parse("after", 0i64)?, q.parse("limit", 100u32)?))
}

/// The cursor of the next page: the last item's key when the page is full.
fn next_after<T>(items: &[T], limit: u32, id: impl Fn(&T) -> i64) -> Option<i64> {
    (items.len() == limit as usize)
        .then(|| items.last().map(&id))
        .flatten()
}

/// A page of systems (`GET /v1/systems`).
#[derive(Debug, Serialize, ToSchema)]
pub struct SystemPage {
    /// Systems, by id.
    pub items: Vec<SystemView>,
    /// Pass as `after` for the next page; `null` on the last page.
    pub next_after: Option<i64>,
}

/// A page of vehicles (`GET /v1/vehicles`).
#[derive(Debug, Serialize, ToSchema)]
pub struct VehiclePage {
    /// Vehicles, by id.
    pub items: Vec<VehicleView>,
    /// Pass as `after` for the next page; `null` on the last page.
    pub next_after: Option<i64>,
}

/// A page of flight estimates (`GET /v1/vehicles/{id}/estimates`).
#[derive(Debug, Serialize, ToSchema)]
pub struct FlightEstimatePage {
    /// Estimates, by flight.
    pub items: Vec<FlightEstimate>,
    /// Pass as `after` for the next page; `null` on the last page.
    pub next_after: Option<i64>,
}

/// The answer of `POST /v1/vehicles/{id}/flights`.
#[derive(Debug, Serialize, ToSchema)]
pub struct FlightUpload {
    /// The vehicle.
    pub vehicle_id: i64,
    /// Flights stored by this upload.
    pub created: usize,
    /// Identical re-uploads (no-ops; the stored estimate is returned).
    pub unchanged: usize,
    /// Per flight, in upload order.
    pub flights: Vec<FlightUploaded>,
}

/// The answer of `GET /v1/vehicles/{id}/rotors/{rotor}/estimates`.
#[derive(Debug, Serialize, ToSchema)]
pub struct RotorEstimates {
    /// The vehicle.
    pub vehicle_id: i64,
    /// The rotor, 1-4.
    #[schema(minimum = 1, maximum = 4)]
    pub rotor: u8,
    /// By flight.
    pub items: Vec<RotorEstimate>,
}

/// The JSON body of `POST /v1/vehicles/{id}/flights`: one flight, or a batch as an array.
#[derive(Debug, serde::Deserialize, ToSchema)]
#[serde(untagged)]
pub enum FlightUploadBody {
    /// One flight.
    One(Box<HoverFlight>),
    /// Several, stored in one transaction.
    Batch(Vec<HoverFlight>),
}

fn created<T: serde::Serialize>(location: String, body: &T) -> Response {
    (
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(body),
    )
        .into_response()
}

// ------------------------------------------------------------------ systems

/// Creates a system of motors: `{"name", "members": [motor ids], "criterion": {"kind":
/// "series"} | {"kind": "sum_below", "requirement": R} | {"kind": "k_of_n", "k": K}}`.
#[utoipa::path(post, path = "/v1/systems", tag = "systems", request_body(content = CreateSystem, description = "name, members (motor ids), criterion", example = json!({"name": "wheel-triad", "members": [1, 2, 3], "criterion": {"kind": "k_of_n", "k": 2}})),
    responses((status = 201, description = "Created (Location: the system)", body = SystemView), (status = 400, description = "Bad name, members or criterion", body = ErrorBody),
              (status = 404, description = "A member is not one of the tenant's motors", body = ErrorBody)))]
pub async fn create_system(
    State(app): State<App>,
    Extension(caller): Caller,
    JsonBody(req): JsonBody<CreateSystem>,
) -> HttpResult<Response> {
    let s = app.create_system(&caller, req).await?;
    Ok(created(format!("/v1/systems/{}", s.system_id), &s))
}

/// Lists the tenant's systems (keyset paging by id).
#[utoipa::path(get, path = "/v1/systems", tag = "systems",
    params(("after" = Option<i64>, Query, description = "System id cursor"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100")),
    responses((status = 200, description = "A page", body = SystemPage)))]
pub async fn list_systems(
    State(app): State<App>,
    Extension(caller): Caller,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<SystemPage>> {
    let q = Query::new(raw.as_deref());
    q.only(&["after", "limit"])?;
    let (after, limit) = paging(&q)?;
    let items = app.list_systems(&caller, after, limit).await?;
    Ok(Json(SystemPage {
        next_after: next_after(&items, limit, |s| s.system_id),
        items,
    }))
}

/// Reads a system.
#[utoipa::path(get, path = "/v1/systems/{system_id}", tag = "systems", params(("system_id" = i64, Path, description = "System id")),
    responses((status = 200, description = "The system", body = SystemView), (status = 404, description = "Unknown system", body = ErrorBody)))]
pub async fn get_system(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
) -> HttpResult<Json<SystemView>> {
    Ok(Json(
        app.get_system(&caller, parse_id("system_id", &id)?).await?,
    ))
}

/// The system EOL/RUL with interval from the members' latest posteriors, per member, the
/// critical member and replace-one-member what-ifs.
#[utoipa::path(get, path = "/v1/systems/{system_id}/rul", tag = "systems",
    params(("system_id" = i64, Path, description = "System id"), ("interval" = Option<f64>, Query, exclusive_minimum = 0.0, exclusive_maximum = 1.0, description = "Interval level in (0, 1), default 0.95"),
           ("horizon" = Option<u32>, Query, minimum = 1, maximum = 100000, description = "Cycles searched, 1..=100000, default 5000"), ("samples" = Option<usize>, Query, minimum = 10, maximum = 5000, description = "Joint samples, 10..=5000, default 1000")),
    responses((status = 200, description = "System prognosis", body = SystemRul), (status = 404, description = "Unknown system", body = ErrorBody),
              (status = 422, description = "A member has no prognosis", body = ErrorBody)))]
pub async fn system_rul(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<SystemRul>> {
    let system_id = parse_id("system_id", &id)?;
    let q = Query::new(raw.as_deref());
    q.only(&["interval", "horizon", "samples"])?;
    let opts = SystemRulOptions {
        interval: q.parse_opt("interval")?,
        horizon: q.parse_opt("horizon")?,
        samples: q.parse_opt("samples")?,
    };
    Ok(Json(app.system_rul(&caller, system_id, opts).await?))
}

/// Plans member replacements over the tenant's systems (or the listed ones): `{"systems",
/// "horizon", "window", "capacity", "risk_tolerance"}`, the fleet plan's rules on each system's
/// RUL, the critical member replaced.
#[utoipa::path(post, path = "/v1/systems/maintenance-plan", tag = "systems", request_body(content = SystemPlanRequest, description = "systems, horizon, window, capacity, risk_tolerance", example = json!({"systems": [1], "horizon": 200, "window": 50, "capacity": 1, "risk_tolerance": 0.05})),
    responses((status = 200, description = "The plan", body = SystemMaintenancePlan), (status = 400, description = "Bad parameter", body = ErrorBody),
              (status = 404, description = "A listed system is not one of the tenant's", body = ErrorBody)))]
pub async fn plan_systems(
    State(app): State<App>,
    Extension(caller): Caller,
    JsonBody(req): JsonBody<SystemPlanRequest>,
) -> HttpResult<Json<SystemMaintenancePlan>> {
    Ok(Json(app.plan_systems(&caller, req).await?))
}

// ------------------------------------------------------------------ vehicles

/// Creates a vehicle from the VEHICLE.json document (`examples/quadcopter_vehicle.json`).
#[utoipa::path(post, path = "/v1/vehicles", tag = "vehicles", request_body(content = VehicleSpec, description = "VEHICLE.json (examples/quadcopter_vehicle.json)", example = json!({"name": "parrot-mambo", "airframe": {"mass": 0.063, "inertia_x": 5.82857e-5, "inertia_y": 7.16914e-5, "inertia_z": 1.0e-4, "arm_length": 0.0624, "thrust_coefficient": 4.720172e-8, "drag_coefficient": 1.0e-10}, "motor": {"resistance": 0.10837, "inductance": 2e-5, "inertia": 2e-8, "friction": 3.31e-6, "torque_constant": 5e-4, "load_torque": 0.0}, "max_voltage": 2.7,
        "take_off": {"acceleration": 2.5, "drag_coefficient": 0.0624, "air_density": 1.225, "speed": 2.5, "area": 0.325}})),
    responses((status = 201, description = "Created (Location: the vehicle)", body = VehicleView), (status = 400, description = "Bad document; `field` names the path", body = ErrorBody)))]
pub async fn create_vehicle(
    State(app): State<App>,
    Extension(caller): Caller,
    JsonBody(spec): JsonBody<VehicleSpec>,
) -> HttpResult<Response> {
    let v = app.create_vehicle(&caller, spec).await?;
    Ok(created(format!("/v1/vehicles/{}", v.vehicle_id), &v))
}

/// Lists the tenant's vehicles.
#[utoipa::path(get, path = "/v1/vehicles", tag = "vehicles",
    params(("after" = Option<i64>, Query, description = "Vehicle id cursor"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100")),
    responses((status = 200, description = "A page", body = VehiclePage)))]
pub async fn list_vehicles(
    State(app): State<App>,
    Extension(caller): Caller,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<VehiclePage>> {
    let q = Query::new(raw.as_deref());
    q.only(&["after", "limit"])?;
    let (after, limit) = paging(&q)?;
    let items = app.list_vehicles(&caller, after, limit).await?;
    Ok(Json(VehiclePage {
        next_after: next_after(&items, limit, |v| v.vehicle_id),
        items,
    }))
}

/// Reads a vehicle (its document, F_hov, the per-motor threshold, a healthy max thrust).
#[utoipa::path(get, path = "/v1/vehicles/{vehicle_id}", tag = "vehicles", params(("vehicle_id" = i64, Path, description = "Vehicle id")),
    responses((status = 200, description = "The vehicle", body = VehicleView), (status = 404, description = "Unknown vehicle", body = ErrorBody)))]
pub async fn get_vehicle(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
) -> HttpResult<Json<VehicleView>> {
    Ok(Json(
        app.get_vehicle(&caller, parse_id("vehicle_id", &id)?)
            .await?,
    ))
}

/// Uploads hover flights: one flight as a JSON object `{flight, dt, altitude, roll, pitch, yaw,
/// altitude_rate, roll_rate, pitch_rate, yaw_rate, voltage: [[v1..v4], …]}`, several as a JSON
/// array, or `text/csv` (`flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,
/// pitch_rate,yaw_rate,v1,v2,v3,v4`). Stage-1 KF, mixer, per-rotor friction EKF and max thrust
/// run on every new flight before the answer; a batch is one transaction.
#[utoipa::path(post, path = "/v1/vehicles/{vehicle_id}/flights", tag = "vehicles", params(("vehicle_id" = i64, Path, description = "Vehicle id")),
    request_body(description = "A flight (a JSON object), several (a JSON array) or `text/csv` with the columns `flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,pitch_rate,yaw_rate,v1,v2,v3,v4` (s, m, rad, m/s, rad/s, V)",
        content(
        (FlightUploadBody = "application/json", example = json!({"flight": 0, "dt": 0.005, "altitude": [1.0, 1.0], "roll": [0.0, 0.0], "pitch": [0.0, 0.0], "yaw": [0.0, 0.0], "altitude_rate": [0.0, 0.0], "roll_rate": [0.0, 0.0], "pitch_rate": [0.0, 0.0], "yaw_rate": [0.0, 0.0], "voltage": [[1.2, 1.2, 1.2, 1.2], [1.2, 1.2, 1.2, 1.2]]})),
        (String = "text/csv", example = "flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,pitch_rate,yaw_rate,v1,v2,v3,v4\n0,0,1,0,0,0,0,0,0,0,1.2,1.2,1.2,1.2\n"))),
    responses((status = 201, description = "Stored; per-flight estimates", body = FlightUpload), (status = 200, description = "Identical re-upload: no-op, the stored estimates returned", body = FlightUpload),
              (status = 400, description = "Bad flight; `field` names it", body = ErrorBody), (status = 404, description = "Unknown vehicle", body = ErrorBody),
              (status = 409, description = "Flight stored with a different log", body = ErrorBody),
              (status = 422, description = "The hover pipeline diverged on a flight", body = ErrorBody)))]
pub async fn upload_flights(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
    req: Request,
) -> HttpResult<Response> {
    let vehicle_id = parse_id("vehicle_id", &id)?;
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json")
        .to_owned();
    let mime = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let bytes = read_body(req, &()).await?;
    let (flights, batch): (Vec<HoverFlight>, bool) = if mime == "text/csv" {
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| AppError::invalid("body", "the CSV is not UTF-8"))?;
        let f = crate::codec::flights::parse_flights_csv(text)
            .map_err(|e| AppError::invalid(format!("line {}", e.line), e.reason))?;
        (f, true)
    } else if is_json(&ct) {
        // Parsed by the first character so an error names the path within the shape sent.
        let body = if bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'[') {
            FlightUploadBody::Batch(parse_json(&bytes)?)
        } else {
            FlightUploadBody::One(parse_json(&bytes)?)
        };
        match body {
            FlightUploadBody::Batch(f) => (f, true),
            FlightUploadBody::One(f) => (vec![*f], false),
        }
    } else {
        return Err(HttpError(AppError::invalid(
            "content-type",
            "expected application/json or text/csv",
        )));
    };
    let out = app
        .upload_flights(&caller, vehicle_id, flights, batch)
        .await?;
    let new = out.iter().filter(|f| f.created).count();
    let status = if new > 0 {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let body = FlightUpload {
        vehicle_id,
        created: new,
        unchanged: out.len() - new,
        flights: out,
    };
    Ok((status, Json(body)).into_response())
}

/// Per-flight estimates (forces, rotor speeds, per-rotor friction and max thrust), by flight.
#[utoipa::path(get, path = "/v1/vehicles/{vehicle_id}/estimates", tag = "vehicles",
    params(("vehicle_id" = i64, Path, description = "Vehicle id"), ("after" = Option<u32>, Query, description = "Flight cursor"),
           ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100")),
    responses((status = 200, description = "A page", body = FlightEstimatePage), (status = 404, description = "Unknown vehicle", body = ErrorBody)))]
pub async fn list_flight_estimates(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<FlightEstimatePage>> {
    let vehicle_id = parse_id("vehicle_id", &id)?;
    let q = Query::new(raw.as_deref());
    q.only(&["after", "limit"])?;
    let limit = q.parse("limit", 100u32)?;
    let items = app
        .list_flight_estimates(&caller, vehicle_id, q.parse_opt("after")?, limit)
        .await?;
    Ok(Json(FlightEstimatePage {
        next_after: next_after(&items, limit, |e| i64::from(e.flight)),
        items,
    }))
}

/// One rotor's estimates per flight: friction (mean, std) and max thrust.
#[utoipa::path(get, path = "/v1/vehicles/{vehicle_id}/rotors/{rotor}/estimates", tag = "vehicles",
    params(("vehicle_id" = i64, Path, description = "Vehicle id"), ("rotor" = u8, Path, minimum = 1, maximum = 4, description = "Rotor 1-4")),
    responses((status = 200, description = "By flight", body = RotorEstimates), (status = 404, description = "Unknown vehicle", body = ErrorBody)))]
pub async fn rotor_estimates(
    State(app): State<App>,
    Extension(caller): Caller,
    Path((id, rotor)): Path<(String, String)>,
) -> HttpResult<Json<RotorEstimates>> {
    let vehicle_id = parse_id("vehicle_id", &id)?;
    let rotor: u8 = rotor
        .parse()
        .map_err(|_| AppError::invalid("rotor", format!("{rotor:?} is not a rotor 1-4")))?;
    let items = app.rotor_estimates(&caller, vehicle_id, rotor).await?;
    Ok(Json(RotorEstimates {
        vehicle_id,
        rotor,
        items,
    }))
}

/// Starts a vehicle prognosis job (`{current_flight, particles, interval, seed, horizon}`, all
/// optional) → 202 with the job.
#[utoipa::path(post, path = "/v1/vehicles/{vehicle_id}/prognoses", tag = "vehicles", params(("vehicle_id" = i64, Path, description = "Vehicle id")),
    request_body(content = VehiclePrognosisRequest, description = "current_flight, particles, interval, seed, horizon (all optional; an empty body takes every default)", example = json!({"particles": 3000, "interval": 0.9, "seed": 1})),
    responses((status = 202, description = "Queued (Location: the job)", body = VehicleJobView), (status = 404, description = "Unknown vehicle", body = ErrorBody),
              (status = 422, description = "Fewer than 12 flights", body = ErrorBody),
              (status = 503, description = "Queue full (Retry-After)", body = ErrorBody)))]
pub async fn start_vehicle_prognosis(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
    req: Request,
) -> HttpResult<Response> {
    let vehicle_id = parse_id("vehicle_id", &id)?;
    let bytes = read_body(req, &()).await?;
    let body: VehiclePrognosisRequest = if bytes.iter().all(u8::is_ascii_whitespace) {
        VehiclePrognosisRequest::default()
    } else {
        parse_json(&bytes)?
    };
    let job = app
        .start_vehicle_prognosis(&caller, vehicle_id, body)
        .await?;
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, format!("/v1/vehicle-jobs/{}", job.job_id))],
        Json(job),
    )
        .into_response())
}

/// A vehicle prognosis job: status and, once succeeded, the prognosis.
#[utoipa::path(get, path = "/v1/vehicle-jobs/{job_id}", tag = "vehicles", params(("job_id" = i64, Path, description = "Vehicle job id")),
    responses((status = 200, description = "The job", body = VehicleJobView), (status = 404, description = "Unknown job", body = ErrorBody)))]
pub async fn get_vehicle_job(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
) -> HttpResult<Json<VehicleJobView>> {
    Ok(Json(
        app.get_vehicle_job(&caller, parse_id("job_id", &id)?)
            .await?,
    ))
}

/// The vehicle's latest prognosis: per rotor FPT, healthy flag, EOL/RUL; the vehicle's EOL/RUL
/// under the sum criterion, its critical rotor and replace-one-rotor what-ifs.
#[utoipa::path(get, path = "/v1/vehicles/{vehicle_id}/rul", tag = "vehicles", params(("vehicle_id" = i64, Path, description = "Vehicle id")),
    responses((status = 200, description = "Latest prognosis", body = VehicleRul), (status = 404, description = "Unknown vehicle", body = ErrorBody),
              (status = 422, description = "The vehicle has no prognosis yet (kind `infeasible`)", body = ErrorBody)))]
pub async fn vehicle_rul(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
) -> HttpResult<Json<VehicleRul>> {
    Ok(Json(
        app.vehicle_rul(&caller, parse_id("vehicle_id", &id)?)
            .await?,
    ))
}

// ------------------------------------------------------------------ figures as data

/// The torque-speed characteristic of a stored cycle (Fig. 9a): measured J·Δω/Δt points, the
/// model curve at the cycle's estimated health and the continuous model torque.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/cycles/{cycle}/characteristic", tag = "cycles",
    params(("motor_id" = i64, Path, description = "Motor id"), ("cycle" = u32, Path, description = "Cycle")),
    responses((status = 200, description = "The characteristic", body = CycleCharacteristic), (status = 404, description = "Unknown motor or cycle", body = ErrorBody)))]
pub async fn cycle_characteristic(
    State(app): State<App>,
    Extension(caller): Caller,
    Path((id, cycle)): Path<(String, String)>,
) -> HttpResult<Json<CycleCharacteristic>> {
    let motor_id = parse_id("motor_id", &id)?;
    let cycle: u32 = cycle
        .parse()
        .map_err(|_| AppError::invalid("cycle", format!("{cycle:?} is not a cycle index")))?;
    Ok(Json(
        app.cycle_characteristic(&caller, motor_id, cycle).await?,
    ))
}

/// A finished prognosis's decision-function trace (eq 18; SKPF fits), its threshold, the
/// flagged cycles and the trend-change check.
#[utoipa::path(get, path = "/v1/jobs/{job_id}/decision", tag = "prognosis", params(("job_id" = i64, Path, description = "Job id")),
    responses((status = 200, description = "The trace", body = DecisionTrace), (status = 404, description = "Unknown job", body = ErrorBody),
              (status = 422, description = "The job has no result yet", body = ErrorBody)))]
pub async fn decision_trace(
    State(app): State<App>,
    Extension(caller): Caller,
    Path(id): Path<String>,
) -> HttpResult<Json<DecisionTrace>> {
    Ok(Json(
        app.decision_trace(&caller, parse_id("job_id", &id)?)
            .await?,
    ))
}

/// The routes of this module (registered by [`super::router`] inside its auth layer).
pub fn routes() -> axum::Router<App> {
    use axum::routing::{get, post};
    axum::Router::new()
        .route("/v1/systems", post(create_system).get(list_systems))
        .route("/v1/systems/maintenance-plan", post(plan_systems))
        .route("/v1/systems/{system_id}", get(get_system))
        .route("/v1/systems/{system_id}/rul", get(system_rul))
        .route("/v1/vehicles", post(create_vehicle).get(list_vehicles))
        .route("/v1/vehicles/{vehicle_id}", get(get_vehicle))
        .route("/v1/vehicles/{vehicle_id}/flights", post(upload_flights))
        .route(
            "/v1/vehicles/{vehicle_id}/estimates",
            get(list_flight_estimates),
        )
        .route(
            "/v1/vehicles/{vehicle_id}/rotors/{rotor}/estimates",
            get(rotor_estimates),
        )
        .route(
            "/v1/vehicles/{vehicle_id}/prognoses",
            post(start_vehicle_prognosis),
        )
        .route("/v1/vehicle-jobs/{job_id}", get(get_vehicle_job))
        .route("/v1/vehicles/{vehicle_id}/rul", get(vehicle_rul))
        .route(
            "/v1/motors/{motor_id}/cycles/{cycle}/characteristic",
            get(cycle_characteristic),
        )
        .route("/v1/jobs/{job_id}/decision", get(decision_trace))
}
