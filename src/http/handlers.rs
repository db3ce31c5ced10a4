//! REST handlers: parse, call one `App` use case, render. One section per resource.

use super::error::{HttpError, HttpResult};
use super::extract::{JsonBody, MotorDocument, Query, is_json, parse_id, parse_json, read_body};
use super::views::*;
use crate::app::Principal;
use crate::app::jobs::PrognosisRequest;
use crate::app::motors::MotorQuery;
use crate::app::numerics::{self, CycleData};
use crate::app::planning::{MaintenancePlan, PlanRequest};
use crate::app::rul::{RulView, WhatIfRequest};
use crate::app::time::TimeRange;
use crate::app::uploads::{CycleInput, FieldPrefix, UploadOutcome};
use crate::app::{App, AppError};
use crate::core::prognosis::WhatIfResult;
use crate::store::MotorFilter;
use axum::extract::{Path, RawQuery, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};

// ------------------------------------------------------------------ health

/// Liveness and readiness: the database answers.
#[utoipa::path(get, path = "/healthz", tag = "health",
    responses((status = 200, description = "Serving", body = Health), (status = 500, description = "Database unreachable", body = super::error::ErrorBody)))]
pub async fn healthz(State(app): State<App>) -> HttpResult<Json<Health>> {
    app.health().await?;
    Ok(Json(Health { status: "serving" }))
}

// ------------------------------------------------------------------ fleets

/// Lists fleets.
#[utoipa::path(get, path = "/v1/fleets", tag = "fleets", responses((status = 200, description = "Fleets by id", body = FleetList)))]
pub async fn list_fleets(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
) -> HttpResult<Json<FleetList>> {
    let items: Vec<FleetView> = app
        .list_fleets(&caller)
        .await?
        .into_iter()
        .map(FleetView::from)
        .collect();
    Ok(Json(FleetList { items }))
}

/// Creates a fleet or replaces its labels.
#[utoipa::path(put, path = "/v1/fleets/{fleet_id}", tag = "fleets", request_body = FleetBody,
    params(("fleet_id" = String, Path, description = "Fleet id: 1-64 of A-Z a-z 0-9 . _ -")),
    responses((status = 200, description = "The fleet", body = FleetView), (status = 400, description = "Bad id or labels", body = super::error::ErrorBody)))]
pub async fn put_fleet(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(fleet_id): Path<String>,
    req: Request,
) -> HttpResult<Json<FleetView>> {
    let bytes = read_body(req, &()).await?;
    let body: FleetBody = if bytes.iter().all(u8::is_ascii_whitespace) {
        FleetBody::default()
    } else {
        parse_json(&bytes)?
    };
    Ok(Json(
        app.put_fleet(&caller, &fleet_id, &body.labels)
            .await?
            .into(),
    ))
}

/// Reads a fleet.
#[utoipa::path(get, path = "/v1/fleets/{fleet_id}", tag = "fleets", params(("fleet_id" = String, Path, description = "Fleet id")),
    responses((status = 200, description = "The fleet", body = FleetView), (status = 404, description = "Unknown fleet", body = super::error::ErrorBody)))]
pub async fn get_fleet(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(fleet_id): Path<String>,
) -> HttpResult<Json<FleetView>> {
    Ok(Json(app.get_fleet(&caller, &fleet_id).await?.into()))
}

// ------------------------------------------------------------------ motors

/// Creates a motor from the MOTOR.json document plus the optional `fleet`, `create_fleet`,
/// `labels` and `auto_prognosis` fields.
#[utoipa::path(post, path = "/v1/motors", tag = "motors",
    request_body(content = Object, description = "The MOTOR.json document (the CLI's, unchanged) plus the optional service fields `fleet` (fleet id: the fleet must exist unless `create_fleet` is true), `create_fleet` (boolean, default false: create the fleet if missing), `labels` (object of strings) and `auto_prognosis` (AutoPrognosis: live RUL on every upload)",
        example = json!({"name": "sim-case3", "model": {"resistance": 11.2, "inductance": 0.1215, "inertia": 0.022145, "friction": 0.002953, "torque_constant": 1.28, "load_torque": 0.05},
            "health_parameters": ["torque_constant", "load_torque"], "performance": {"kind": "max_output_torque"}, "failure": {"fraction_of_initial": 0.7},
            "cycle": {"dt": 0.005, "duration": 3.0, "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}}, "fleet": "north", "labels": {"line": "2"}})),
    responses((status = 201, description = "Created", body = MotorView), (status = 400, description = "Bad document; `field` names the path", body = super::error::ErrorBody),
              (status = 404, description = "The fleet does not exist and `create_fleet` is not true", body = super::error::ErrorBody),
              (status = 413, description = "Cycle or live filter over the service's limits", body = super::error::ErrorBody),
              (status = 422, description = "Healthy performance or threshold not finite", body = super::error::ErrorBody)))]
pub async fn create_motor(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    MotorDocument(input): MotorDocument,
) -> HttpResult<Response> {
    let m = app.create_motor(&caller, input).await?;
    let location = format!("/v1/motors/{}", m.motor_id);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(MotorView::from(&*m)),
    )
        .into_response())
}

fn motor_query(q: &Query, fleet: Option<String>) -> Result<MotorQuery, AppError> {
    Ok(MotorQuery {
        fleet: fleet.or_else(|| q.get("fleet").map(str::to_owned)),
        labels: q.all("label"),
        include_retired: q.parse("include_retired", false)?,
    })
}

/// Lists motors (keyset paging by id).
#[utoipa::path(get, path = "/v1/motors", tag = "motors",
    params(("fleet" = Option<String>, Query, pattern = "^[A-Za-z0-9._-]{1,64}$", description = "Only this fleet"),
           ("label" = Option<String>, Query, pattern = "^[^=]+=", description = "key=value on the motor's or its fleet's labels; repeat to AND"),
           ("include_retired" = Option<bool>, Query, description = "Default false"),
           ("after" = Option<i64>, Query, description = "Motor id cursor"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100")),
    responses((status = 200, description = "A page", body = MotorPage), (status = 400, description = "Bad parameter", body = super::error::ErrorBody)))]
pub async fn list_motors(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<MotorPage>> {
    let q = Query::new(raw.as_deref());
    q.only(&["fleet", "label", "include_retired", "after", "limit"])?;
    let query = motor_query(&q, None)?;
    let limit = q.parse("limit", 100u32)?;
    let page = app
        .list_motors(&caller, &query, q.parse("after", 0i64)?, limit)
        .await?;
    Ok(Json(MotorPage {
        items: page.items.iter().map(|m| MotorView::from(&**m)).collect(),
        next_after: page.next_after,
    }))
}

/// Reads a motor.
#[utoipa::path(get, path = "/v1/motors/{motor_id}", tag = "motors", params(("motor_id" = i64, Path, description = "Motor id")),
    responses((status = 200, description = "The motor", body = MotorView), (status = 404, description = "Unknown motor", body = super::error::ErrorBody)))]
pub async fn get_motor(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
) -> HttpResult<Json<MotorView>> {
    let m = app.get_motor(&caller, parse_id("motor_id", &id)?).await?;
    Ok(Json(MotorView::from(&*m)))
}

/// Retires a motor (history kept; no new cycles or jobs).
#[utoipa::path(post, path = "/v1/motors/{motor_id}/retire", tag = "motors", params(("motor_id" = i64, Path, description = "Motor id")),
    request_body(content = NoOptions, description = "No options: an empty body or `{}` (with `Content-Type: application/json`)"),
    responses((status = 200, description = "The retired motor", body = MotorView), (status = 404, description = "Unknown motor", body = super::error::ErrorBody),
              (status = 409, description = "Already retired", body = super::error::ErrorBody)))]
pub async fn retire_motor(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    req: Request,
) -> HttpResult<Json<MotorView>> {
    let motor_id = parse_id("motor_id", &id)?;
    no_options(req).await?;
    let m = app.retire_motor(&caller, motor_id).await?;
    Ok(Json(MotorView::from(&*m)))
}

/// Reads the body of a `POST` without options: empty or `{}` ([`NoOptions`]).
async fn no_options(req: Request) -> Result<(), HttpError> {
    let bytes = read_body(req, &()).await?;
    // Not an array either: the shared JSON decoder wants an object for a struct.
    if !bytes.iter().all(u8::is_ascii_whitespace) {
        let NoOptions {} = parse_json(&bytes)?;
    }
    Ok(())
}

// ------------------------------------------------------------------ cycles

fn input_of(b: CycleBody) -> CycleInput {
    CycleInput {
        cycle: b.cycle,
        data: CycleData {
            dt: b.dt,
            voltage: b.voltage,
            current: b.current,
            speed: b.speed,
        },
    }
}

fn status_of_upload(out: &UploadOutcome) -> StatusCode {
    if out.cycles.iter().any(|c| c.created) {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    }
}

fn batch_response(out: UploadOutcome) -> Response {
    let created = out.cycles.iter().filter(|c| c.created).count();
    let status = status_of_upload(&out);
    let body = UploadAnswer::Batch(BatchUpload {
        cycles: out.cycles.iter().map(UploadedCycle::from).collect(),
        created,
        unchanged: out.cycles.len() - created,
        rul: out.rul,
    });
    (status, Json(body)).into_response()
}

/// Uploads cycles: one cycle as JSON (an object), several as a JSON array or as `text/csv`
/// with the CLI's `cycle,time,voltage,current,speed` columns. The EKF runs on every new
/// cycle before the answer; a batch is one transaction.
#[utoipa::path(post, path = "/v1/motors/{motor_id}/cycles", tag = "cycles", params(("motor_id" = i64, Path, description = "Motor id")),
    request_body(description = "One cycle (a JSON object), a batch (a JSON array of cycles) or a batch as `text/csv` with the CLI's columns `cycle,time,voltage,current,speed` (s, V, A, rad/s; one row per sample, the rows of a cycle in time order)",
        content(
        (CycleUpload = "application/json", example = json!([{"cycle": 0, "dt": 0.005, "voltage": [10.0, 10.0, 10.0], "current": [0.0, 0.41, 0.79], "speed": [0.0, 0.01, 0.05]}])),
        (String = "text/csv", example = "cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,0.41,0.01\n"))),
    responses((status = 201, description = "Stored; the estimate (one JSON cycle: SingleUpload) or the estimates (a JSON array or CSV: BatchUpload)", body = UploadAnswer),
              (status = 200, description = "Identical re-upload: no-op, the stored estimate(s) returned (SingleUpload or BatchUpload as for 201)", body = UploadAnswer),
              (status = 400, description = "Bad samples, header or row; `field` names it (`speed[3]`, `line 7`)", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody),
              (status = 409, description = "Cycle stored with different samples, or motor retired", body = super::error::ErrorBody),
              (status = 413, description = "Body over the limit", body = super::error::ErrorBody)))]
pub async fn upload_cycles(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    headers: HeaderMap,
    req: Request,
) -> HttpResult<Response> {
    let motor_id = parse_id("motor_id", &id)?;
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
    if mime == "text/csv" {
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| AppError::invalid("body", "the CSV is not UTF-8"))?;
        let cycles = numerics::parse_cycles_csv(text)?;
        let inputs = cycles
            .into_iter()
            .map(|(cycle, data)| CycleInput { cycle, data })
            .collect();
        let out = app
            .upload_cycles(&caller, motor_id, inputs, FieldPrefix::Batch)
            .await?;
        return Ok(batch_response(out));
    }
    if !is_json(&ct) {
        return Err(HttpError(AppError::invalid(
            "content-type",
            "expected application/json or text/csv",
        )));
    }
    // Parsed by the first character so an error names the path within the shape sent
    // (`[3].speed` in an array, `speed` in one cycle).
    // The usual shapes take the fast reader; anything it declines, the general parser (the
    // same values, or the error naming the field).
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace()).copied();
    let upload = if first == Some(b'[') {
        match crate::codec::cycle_json::batch(&bytes) {
            Some(cycles) => CycleUpload::Batch(cycles.into_iter().map(CycleBody::from).collect()),
            None => CycleUpload::Batch(parse_json(&bytes)?),
        }
    } else {
        match crate::codec::cycle_json::one(&bytes) {
            Some(cycle) => CycleUpload::One(cycle.into()),
            None => CycleUpload::One(parse_json(&bytes)?),
        }
    };
    match upload {
        CycleUpload::Batch(bodies) => {
            let out = app
                .upload_cycles(
                    &caller,
                    motor_id,
                    bodies.into_iter().map(input_of).collect(),
                    FieldPrefix::Batch,
                )
                .await?;
            Ok(batch_response(out))
        }
        CycleUpload::One(body) => {
            let out = app
                .upload_cycles(&caller, motor_id, vec![input_of(body)], FieldPrefix::None)
                .await?;
            let status = status_of_upload(&out);
            let cycle = out
                .cycles
                .first()
                .ok_or_else(|| AppError::internal("empty upload result"))?;
            let body = UploadAnswer::Single(SingleUpload {
                cycle: cycle.into(),
                rul: out.rul,
            });
            Ok((status, Json(body)).into_response())
        }
    }
}

/// Health history: per-cycle estimates (with health indices once a prognosis exists and the
/// time each cycle was received), optionally of the cycles received within `since`..`until`.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/estimates", tag = "cycles",
    params(("motor_id" = i64, Path, description = "Motor id"), ("after" = Option<u32>, Query, description = "Cycle cursor"),
           ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100"),
           ("since" = Option<String>, Query, format = DateTime, description = "Only cycles received at or after this time (RFC 3339; inclusive)"),
           ("until" = Option<String>, Query, format = DateTime, description = "Only cycles received before this time (RFC 3339; exclusive, later than `since`)")),
    responses((status = 200, description = "A page, by cycle", body = EstimatePage), (status = 400, description = "Bad parameter; `field` names it", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody)))]
pub async fn list_estimates(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<EstimatePage>> {
    let motor_id = parse_id("motor_id", &id)?;
    let q = Query::new(raw.as_deref());
    q.only(&["after", "limit", "since", "until"])?;
    let limit = q.parse("limit", 100u32)?;
    let received = TimeRange::parse(q.get("since"), q.get("until"))?;
    let page = app
        .list_estimates(&caller, motor_id, q.parse_opt("after")?, received, limit)
        .await?;
    Ok(Json(EstimatePage {
        items: page.items.iter().map(EstimateView::from).collect(),
        next_after: page.next_after,
    }))
}

// ------------------------------------------------------------------ jobs

/// Starts a prognosis job; poll `GET /v1/jobs/{job_id}`.
#[utoipa::path(post, path = "/v1/motors/{motor_id}/prognoses", tag = "prognosis", params(("motor_id" = i64, Path, description = "Motor id")),
    request_body(content = PrognosisRequest, description = "Every field is optional; an empty body takes every default"),
    responses((status = 202, description = "Queued", body = JobCreated), (status = 400, description = "Bad option", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody),
              (status = 409, description = "The motor is retired", body = super::error::ErrorBody),
              (status = 422, description = "No cycles to fit", body = super::error::ErrorBody),
              (status = 503, description = "Queue full (Retry-After)", body = super::error::ErrorBody)))]
pub async fn start_prognosis(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    req: Request,
) -> HttpResult<Response> {
    let motor_id = parse_id("motor_id", &id)?;
    let bytes = read_body(req, &()).await?;
    let body: PrognosisRequest = if bytes.iter().all(u8::is_ascii_whitespace) {
        PrognosisRequest::default()
    } else {
        parse_json(&bytes)?
    };
    let job = app.start_prognosis(&caller, motor_id, body).await?;
    let location = format!("/v1/jobs/{}", job.job_id);
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(JobCreated {
            job_id: job.job_id,
            status: job.status.as_str(),
        }),
    )
        .into_response())
}

/// Lists a motor's jobs, newest first.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/prognoses", tag = "prognosis",
    params(("motor_id" = i64, Path, description = "Motor id"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 20")),
    responses((status = 200, description = "Jobs", body = JobList), (status = 404, description = "Unknown motor", body = super::error::ErrorBody)))]
pub async fn list_jobs(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Json<JobList>> {
    let q = Query::new(raw.as_deref());
    q.only(&["limit"])?;
    let jobs = app
        .list_jobs(
            &caller,
            parse_id("motor_id", &id)?,
            q.parse("limit", 20u32)?,
        )
        .await?;
    Ok(Json(JobList {
        items: jobs.into_iter().map(JobView::from).collect(),
    }))
}

/// Reads a job: status, progress, and the prognosis document once succeeded.
#[utoipa::path(get, path = "/v1/jobs/{job_id}", tag = "prognosis", params(("job_id" = i64, Path, description = "Job id")),
    responses((status = 200, description = "The job", body = JobView), (status = 404, description = "Unknown job", body = super::error::ErrorBody)))]
pub async fn get_job(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
) -> HttpResult<Json<JobView>> {
    Ok(Json(
        app.get_job(&caller, parse_id("job_id", &id)?).await?.into(),
    ))
}

/// Cancels a queued or running job.
#[utoipa::path(post, path = "/v1/jobs/{job_id}/cancel", tag = "prognosis", params(("job_id" = i64, Path, description = "Job id")),
    request_body(content = NoOptions, description = "No options: an empty body or `{}` (with `Content-Type: application/json`)"),
    responses((status = 200, description = "The job after the request", body = JobView), (status = 404, description = "Unknown job", body = super::error::ErrorBody),
              (status = 409, description = "Already finished", body = super::error::ErrorBody)))]
pub async fn cancel_job(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    req: Request,
) -> HttpResult<Json<JobView>> {
    let job_id = parse_id("job_id", &id)?;
    no_options(req).await?;
    Ok(Json(app.cancel_job(&caller, job_id).await?.into()))
}

// ------------------------------------------------------------------ RUL, what-if, planning

/// A motor's latest prognosis and its age in cycles.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/rul", tag = "rul", params(("motor_id" = i64, Path, description = "Motor id")),
    responses((status = 200, description = "Latest prognosis", body = RulView), (status = 404, description = "Unknown motor", body = super::error::ErrorBody), (status = 422, description = "The motor has no prognosis yet (kind `infeasible`)", body = super::error::ErrorBody)))]
pub async fn get_rul(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
) -> HttpResult<Json<RulView>> {
    Ok(Json(
        app.get_rul(&caller, parse_id("motor_id", &id)?).await?,
    ))
}

async fn rul_list(
    app: &App,
    caller: &Principal,
    raw: Option<&str>,
    fleet: Option<String>,
) -> HttpResult<Response> {
    let q = Query::new(raw);
    q.only(&if fleet.is_some() {
        vec!["label", "include_retired", "limit", "view", "after"]
    } else {
        vec![
            "fleet",
            "label",
            "include_retired",
            "limit",
            "view",
            "after",
        ]
    })?;
    let path = fleet
        .as_deref()
        .map_or_else(|| "/v1/rul".to_owned(), |f| format!("/v1/fleets/{f}/rul"));
    let query = motor_query(&q, fleet)?;
    let limit = q.parse("limit", 100u32)?;
    match q.get("view").unwrap_or("summary") {
        "summary" => {
            // The `next` link repeats the query (as the client encoded it) with a new cursor.
            let rest: Vec<&str> = raw
                .unwrap_or("")
                .split('&')
                .filter(|p| !p.is_empty() && !p.starts_with("after="))
                .collect();
            let filter: MotorFilter = query.filter(caller)?;
            let body = super::dashboard::rul_summary(
                app,
                caller,
                &filter,
                q.get("after"),
                limit,
                &path,
                &rest.join("&"),
            )
            .await?;
            Ok(Json(RulList::Summary(body)).into_response())
        }
        "full" => {
            if q.get("after").is_some() {
                return Err(
                    AppError::invalid("after", "the full view is not paged: use limit").into(),
                );
            }
            let items = app.list_rul(caller, &query, limit).await?;
            Ok(Json(RulList::Full(RulFullList {
                view: FullView::Full,
                items,
            }))
            .into_response())
        }
        other => {
            Err(AppError::invalid("view", format!("{other:?} is not one of summary, full")).into())
        }
    }
}

/// Every motor (with or without a prognosis), riskiest first: the summary view (default; one
/// row per motor with status, RUL interval, remaining life, horizon; keyset-paged with `after`
/// and a `next` link), or `view=full`: the latest prognosis documents, lowest RUL lower bound first.
#[utoipa::path(get, path = "/v1/rul", tag = "rul",
    params(("fleet" = Option<String>, Query, pattern = "^[A-Za-z0-9._-]{1,64}$", description = "Only this fleet"), ("label" = Option<String>, Query, pattern = "^[^=]+=", description = "key=value; repeat to AND"),
           ("include_retired" = Option<bool>, Query, description = "Default false"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100"),
           ("view" = Option<String>, Query, pattern = "^(summary|full)$", description = "summary (default) or full"), ("after" = Option<String>, Query, pattern = "^([01]?[0-9]?[0-9]|2[0-4][0-9]|25[0-5])\\.[0-9]{1,19}\\.-?[0-9]{1,18}$", description = "Cursor (summary view): a row's `cursor`")),
    responses((status = 200, description = "`view=summary` (default): RulSummaryPage; `view=full`: RulFullList", body = RulList), (status = 400, description = "Bad parameter", body = super::error::ErrorBody),
              (status = 404, description = "Unknown fleet (`fleet`)", body = super::error::ErrorBody)))]
pub async fn list_rul(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Response> {
    rul_list(&app, &caller, raw.as_deref(), None).await
}

/// A fleet's motors, riskiest first (as `GET /v1/rul`).
#[utoipa::path(get, path = "/v1/fleets/{fleet_id}/rul", tag = "rul",
    params(("fleet_id" = String, Path, description = "Fleet id"), ("label" = Option<String>, Query, pattern = "^[^=]+=", description = "key=value; repeat to AND"),
           ("include_retired" = Option<bool>, Query, description = "Default false"), ("limit" = Option<u32>, Query, minimum = 1, maximum = 1000, description = "1..=1000, default 100"),
           ("view" = Option<String>, Query, pattern = "^(summary|full)$", description = "summary (default) or full"), ("after" = Option<String>, Query, pattern = "^([01]?[0-9]?[0-9]|2[0-4][0-9]|25[0-5])\\.[0-9]{1,19}\\.-?[0-9]{1,18}$", description = "Cursor (summary view)")),
    responses((status = 200, description = "As `GET /v1/rul`: `view=summary` (default) RulSummaryPage, `view=full` RulFullList", body = RulList), (status = 400, description = "Bad parameter", body = super::error::ErrorBody), (status = 404, description = "Unknown fleet", body = super::error::ErrorBody)))]
pub async fn fleet_rul(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(fleet_id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Response> {
    rul_list(&app, &caller, raw.as_deref(), Some(fleet_id)).await
}

/// What-if replacement on the latest fit.
#[utoipa::path(post, path = "/v1/motors/{motor_id}/what-if", tag = "rul", params(("motor_id" = i64, Path, description = "Motor id")),
    request_body = WhatIfRequest,
    responses((status = 200, description = "New system EOL/RUL distribution", body = WhatIfResult),
              (status = 400, description = "Unknown health parameter or mode", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody),
              (status = 422, description = "No finished prognosis", body = super::error::ErrorBody)))]
pub async fn what_if(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    JsonBody(body): JsonBody<WhatIfRequest>,
) -> HttpResult<Json<WhatIfResult>> {
    Ok(Json(
        app.what_if(&caller, parse_id("motor_id", &id)?, body)
            .await?,
    ))
}

/// Plans component replacements for a fleet (algorithm: see `app::planning`).
#[utoipa::path(post, path = "/v1/fleets/{fleet_id}/maintenance-plan", tag = "rul", params(("fleet_id" = String, Path, description = "Fleet id")),
    request_body = PlanRequest,
    responses((status = 200, description = "The plan, most at-risk first", body = MaintenancePlan),
              (status = 400, description = "Bad horizon, window, capacity or tolerance", body = super::error::ErrorBody),
              (status = 404, description = "Unknown fleet", body = super::error::ErrorBody)))]
pub async fn plan_maintenance(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(fleet_id): Path<String>,
    JsonBody(body): JsonBody<PlanRequest>,
) -> HttpResult<Json<MaintenancePlan>> {
    Ok(Json(app.plan_maintenance(&caller, &fleet_id, body).await?))
}
