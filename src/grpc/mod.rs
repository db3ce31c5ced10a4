//! The gRPC adapter (tonic): `motor_phm.v1.MotorPhm`, mirroring the REST API through the
//! same `App` use cases, plus the standard health service and server reflection.

pub mod auth;
pub mod error;
pub mod systems;

use crate::app::jobs::PrognosisRequest;
use crate::app::motors::{parse_selector, validate_fleet_id};
use crate::app::numerics::{CycleData, Quantiles, ReportSummary};
use crate::app::planning::PlanRequest;
use crate::app::rul::{RulView, WhatIfRequest};
use crate::app::uploads::{CycleInput, FieldPrefix};
use crate::app::{App, AppError, AutoPrognosis, Principal};
use crate::store::{Fleet, Job, JobStatus, Labels, MotorFilter};
use error::status_of;
use serde_json::Value;
use std::pin::Pin;
use std::time::Duration;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

/// Generated protobuf types and service traits.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod pb {
    tonic::include_proto!("motor_phm.v1");

    /// Encoded file descriptor set of the proto, for reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("motor_phm_descriptor");
}

pub use pb::motor_phm_server::MotorPhmServer;

type RpcResult<T> = Result<Response<T>, Status>;

/// The service implementation.
#[derive(Clone)]
pub struct MotorPhmService {
    app: App,
}

impl MotorPhmService {
    /// A service over `app`.
    pub fn new(app: App) -> Self {
        Self { app }
    }
}

/// The caller the auth layer put into the request (every `MotorPhm` method runs behind it).
fn principal<T>(req: &Request<T>) -> Result<Principal, Status> {
    req.extensions().get::<Principal>().cloned().ok_or_else(|| {
        status_of(AppError::internal(
            "no principal: the auth layer is missing",
        ))
    })
}

fn id(field: &str, v: i64) -> Result<i64, Status> {
    if v > 0 {
        Ok(v)
    } else {
        Err(status_of(AppError::invalid(field, "must be a positive id")))
    }
}

fn labels_of(m: std::collections::HashMap<String, String>) -> Result<Labels, AppError> {
    let mut out = Labels::new();
    for (k, v) in m {
        if k.is_empty() || k.len() > 64 {
            return Err(AppError::invalid(
                format!("labels.{k}"),
                "label keys must be 1-64 characters",
            ));
        }
        out.insert(k, v);
    }
    Ok(out)
}

fn fleet_pb(f: Fleet) -> pb::Fleet {
    pb::Fleet {
        fleet_id: f.fleet_id,
        labels: f.labels.into_iter().collect(),
        motors: f.motors,
        created_at: f.created_at,
    }
}

fn motor_pb(m: &crate::store::Motor) -> pb::Motor {
    let auto = m
        .auto_prognosis
        .as_ref()
        .and_then(|v| serde_json::from_value::<AutoPrognosis>(v.clone()).ok())
        .map(|a| pb::AutoPrognosis {
            method: a.method,
            samples: Some(a.samples),
            seed: Some(a.seed),
            interval: Some(a.interval),
            report_samples: Some(a.report_samples),
        });
    pb::Motor {
        motor_id: m.motor_id,
        name: m.name.clone(),
        fleet: m.fleet_id.clone(),
        labels: m.labels.clone().into_iter().collect(),
        auto_prognosis: auto,
        created_at: m.created_at.clone(),
        retired_at: m.retired_at.clone(),
        spec_json: m.spec.to_string(),
    }
}

fn interval_pb(q: Quantiles) -> pb::Interval {
    pb::Interval {
        median: q.median,
        lower: q.lower,
        upper: q.upper,
    }
}

fn status_pb(s: JobStatus) -> pb::JobStatus {
    match s {
        JobStatus::Queued => pb::JobStatus::Queued,
        JobStatus::Running => pb::JobStatus::Running,
        JobStatus::Succeeded => pb::JobStatus::Succeeded,
        JobStatus::Failed => pb::JobStatus::Failed,
        JobStatus::Cancelled => pb::JobStatus::Cancelled,
    }
}

fn job_pb(j: Job) -> pb::Job {
    let summary = j.result.as_ref().and_then(|r| ReportSummary::of(r).ok());
    pb::Job {
        job_id: j.job_id,
        motor_id: j.motor_id,
        status: status_pb(j.status) as i32,
        progress: j.progress,
        params_json: j.params.to_string(),
        result_json: j.result.as_ref().map(Value::to_string),
        error: j.error,
        attempts: j.attempts,
        created_at: j.created_at,
        started_at: j.started_at,
        finished_at: j.finished_at,
        system_eol: summary.as_ref().map(|s| interval_pb(s.system.eol)),
        system_rul: summary.as_ref().map(|s| interval_pb(s.system.rul)),
    }
}

fn rul_pb(r: RulView) -> pb::Rul {
    pb::Rul {
        motor_id: r.motor_id,
        name: r.name,
        fleet: r.fleet,
        source: r.source,
        job_id: r.job_id,
        computed_at_cycle: r.computed_at_cycle,
        last_cycle: r.last_cycle,
        age_cycles: r.age_cycles,
        system_rul: Some(interval_pb(r.summary.system.rul)),
        system_eol: Some(interval_pb(r.summary.system.eol)),
        updated_at: r.updated_at,
        result_json: r.result.to_string(),
    }
}

fn estimate_pb(
    cycle: u32,
    e: &crate::app::numerics::CycleEstimate,
    created: bool,
) -> pb::CycleEstimate {
    pb::CycleEstimate {
        cycle,
        health: e
            .health
            .iter()
            .map(|(k, v)| {
                (
                    k.as_str().to_owned(),
                    pb::MeanStd {
                        mean: v.mean,
                        std: v.std,
                    },
                )
            })
            .collect(),
        performance: e.performance,
        created,
        health_index: Default::default(),
    }
}

fn live_pb(motor_id: i64, rul: &Value) -> Option<pb::LiveRul> {
    let s = ReportSummary::of(rul).ok()?;
    Some(pb::LiveRul {
        motor_id,
        computed_at_cycle: s.current_cycle,
        system_rul: Some(interval_pb(s.system.rul)),
        system_eol: Some(interval_pb(s.system.eol)),
    })
}

fn limit_of(v: u32, default: u32) -> u32 {
    if v == 0 { default } else { v }
}

#[tonic::async_trait]
impl pb::motor_phm_server::MotorPhm for MotorPhmService {
    async fn put_fleet(&self, req: Request<pb::PutFleetRequest>) -> RpcResult<pb::Fleet> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let labels = labels_of(r.labels).map_err(status_of)?;
        let f = self
            .app
            .put_fleet(&caller, &r.fleet_id, &labels)
            .await
            .map_err(status_of)?;
        Ok(Response::new(fleet_pb(f)))
    }

    async fn get_fleet(&self, req: Request<pb::GetFleetRequest>) -> RpcResult<pb::Fleet> {
        let caller = principal(&req)?;
        let f = self
            .app
            .get_fleet(&caller, &req.into_inner().fleet_id)
            .await
            .map_err(status_of)?;
        Ok(Response::new(fleet_pb(f)))
    }

    async fn list_fleets(
        &self,
        req: Request<pb::ListFleetsRequest>,
    ) -> RpcResult<pb::ListFleetsResponse> {
        let caller = principal(&req)?;
        let fleets = self.app.list_fleets(&caller).await.map_err(status_of)?;
        Ok(Response::new(pb::ListFleetsResponse {
            fleets: fleets.into_iter().map(fleet_pb).collect(),
        }))
    }

    async fn create_motor(&self, req: Request<pb::CreateMotorRequest>) -> RpcResult<pb::Motor> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let mut doc: Value = crate::codec::json::parse(r.spec_json.as_bytes()).map_err(|e| {
            status_of(AppError::invalid(
                if e.field == "." {
                    "spec_json".to_owned()
                } else {
                    format!("spec_json.{}", e.field)
                },
                e.reason,
            ))
        })?;
        let obj = doc
            .as_object_mut()
            .ok_or_else(|| status_of(AppError::invalid("spec_json", "must be a JSON object")))?;
        for k in ["fleet", "labels", "auto_prognosis"] {
            if obj.contains_key(k) {
                return Err(status_of(AppError::invalid(
                    format!("spec_json.{k}"),
                    format!("set {k} in its own request field"),
                )));
            }
        }
        if let Some(f) = r.fleet {
            obj.insert("fleet".into(), Value::String(f));
        }
        if !r.labels.is_empty() {
            obj.insert(
                "labels".into(),
                serde_json::to_value(r.labels).map_err(|e| status_of(AppError::internal(e)))?,
            );
        }
        if let Some(a) = r.auto_prognosis {
            let mut m = serde_json::Map::new();
            m.insert("method".into(), Value::String(a.method));
            if let Some(s) = a.samples {
                m.insert("samples".into(), s.into());
            }
            if let Some(s) = a.seed {
                m.insert("seed".into(), s.into());
            }
            if let Some(i) = a.interval {
                m.insert("interval".into(), i.into());
            }
            if let Some(r) = a.report_samples {
                m.insert("report_samples".into(), r.into());
            }
            obj.insert("auto_prognosis".into(), Value::Object(m));
        }
        let m = self
            .app
            .create_motor(&caller, doc)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m.row)))
    }

    async fn get_motor(&self, req: Request<pb::GetMotorRequest>) -> RpcResult<pb::Motor> {
        let caller = principal(&req)?;
        let m = self
            .app
            .get_motor(&caller, id("motor_id", req.into_inner().motor_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m.row)))
    }

    async fn list_motors(
        &self,
        req: Request<pb::ListMotorsRequest>,
    ) -> RpcResult<pb::ListMotorsResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let filter = filter_of(r.fleet, &r.label, r.include_retired).map_err(status_of)?;
        let limit = limit_of(r.limit, 100);
        let motors = self
            .app
            .list_motors(&caller, &filter, r.after, limit)
            .await
            .map_err(status_of)?;
        let next_after = (motors.len() == limit as usize)
            .then(|| motors.last().map(|m| m.motor_id))
            .flatten();
        Ok(Response::new(pb::ListMotorsResponse {
            motors: motors.iter().map(motor_pb).collect(),
            next_after,
        }))
    }

    async fn retire_motor(&self, req: Request<pb::RetireMotorRequest>) -> RpcResult<pb::Motor> {
        let caller = principal(&req)?;
        let m = self
            .app
            .retire_motor(&caller, id("motor_id", req.into_inner().motor_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m.row)))
    }

    async fn upload_cycles(
        &self,
        req: Request<Streaming<pb::UploadCyclesRequest>>,
    ) -> RpcResult<pb::UploadCyclesResponse> {
        let caller = principal(&req)?;
        let mut stream = req.into_inner();
        let max = self.app.config().max_cycles_per_upload;
        let mut motor_id = None;
        let mut inputs = Vec::new();
        while let Some(msg) = stream.next().await {
            let m = msg?;
            let i = inputs.len();
            match motor_id {
                None => motor_id = Some(id(&format!("cycles[{i}].motor_id"), m.motor_id)?),
                Some(first) if first != m.motor_id => {
                    return Err(status_of(AppError::invalid(
                        format!("cycles[{i}].motor_id"),
                        format!(
                            "a stream uploads cycles of one motor ({first}), got {}",
                            m.motor_id
                        ),
                    )));
                }
                Some(_) => {}
            }
            if inputs.len() >= max {
                return Err(status_of(AppError::TooLarge {
                    what: "the upload stream".into(),
                    limit: format!("{max} cycles"),
                }));
            }
            inputs.push(CycleInput {
                cycle: m.cycle,
                data: CycleData {
                    dt: m.dt,
                    voltage: m.voltage,
                    current: m.current,
                    speed: m.speed,
                },
            });
        }
        let Some(motor_id) = motor_id else {
            return Err(status_of(AppError::invalid(
                "cycles",
                "the stream holds no cycle",
            )));
        };
        let out = self
            .app
            .upload_cycles(&caller, motor_id, inputs, FieldPrefix::Batch)
            .await
            .map_err(status_of)?;
        let created = out.cycles.iter().filter(|c| c.created).count() as u32;
        Ok(Response::new(pb::UploadCyclesResponse {
            estimates: out
                .cycles
                .iter()
                .map(|c| estimate_pb(c.cycle, &c.estimate, c.created))
                .collect(),
            created,
            unchanged: out.cycles.len() as u32 - created,
            rul: out
                .rul
                .as_ref()
                .and_then(|r| live_pb(motor_id, r))
                .into_iter()
                .collect(),
        }))
    }

    async fn list_estimates(
        &self,
        req: Request<pb::ListEstimatesRequest>,
    ) -> RpcResult<pb::ListEstimatesResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let limit = limit_of(r.limit, 100);
        let page = self
            .app
            .list_estimates(&caller, id("motor_id", r.motor_id)?, r.after, limit)
            .await
            .map_err(status_of)?;
        let estimates = page
            .items
            .iter()
            .map(|(cycle, est)| estimate_pb(*cycle, est, false))
            .collect();
        Ok(Response::new(pb::ListEstimatesResponse {
            estimates,
            next_after: page.next_after,
        }))
    }

    async fn start_prognosis(&self, req: Request<pb::StartPrognosisRequest>) -> RpcResult<pb::Job> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let request = PrognosisRequest {
            method: r.method,
            samples: r.samples,
            seed: r.seed,
            interval: r.interval,
            current_cycle: r.current_cycle,
        };
        let job = self
            .app
            .start_prognosis(&caller, id("motor_id", r.motor_id)?, request)
            .await
            .map_err(status_of)?;
        Ok(Response::new(job_pb(job)))
    }

    async fn get_job(&self, req: Request<pb::GetJobRequest>) -> RpcResult<pb::Job> {
        let caller = principal(&req)?;
        let job = self
            .app
            .get_job(&caller, id("job_id", req.into_inner().job_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(job_pb(job)))
    }

    async fn cancel_job(&self, req: Request<pb::CancelJobRequest>) -> RpcResult<pb::Job> {
        let caller = principal(&req)?;
        let job = self
            .app
            .cancel_job(&caller, id("job_id", req.into_inner().job_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(job_pb(job)))
    }

    type WatchJobStream = Pin<Box<dyn Stream<Item = Result<pb::Job, Status>> + Send + 'static>>;

    async fn watch_job(
        &self,
        req: Request<pb::WatchJobRequest>,
    ) -> RpcResult<Self::WatchJobStream> {
        let caller = principal(&req)?;
        let job_id = id("job_id", req.into_inner().job_id)?;
        // Fail fast on an unknown job, before the stream starts.
        let first = self.app.get_job(&caller, job_id).await.map_err(status_of)?;
        let app = self.app.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            let mut events = app.job_events();
            let shutdown = app.shutdown_signal();
            let mut last: Option<(JobStatus, u64)> = None;
            let mut job = first;
            loop {
                let key = (job.status, job.progress.to_bits());
                let terminal = job.status.is_terminal();
                if last != Some(key) {
                    last = Some(key);
                    if tx.send(Ok(job_pb(job))).await.is_err() {
                        return; // client went away
                    }
                }
                if terminal {
                    return;
                }
                // Wake on a change of this job, or re-read every 500 ms regardless (events
                // can be missed when the channel lags, and another process may run the job).
                let deadline = tokio::time::sleep(Duration::from_millis(500));
                tokio::pin!(deadline);
                loop {
                    tokio::select! {
                        () = &mut deadline => break,
                        ev = events.recv() => match ev {
                            Ok(changed) if changed == job_id => break,
                            Ok(_) => {}
                            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => break,
                            Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                        },
                        () = tx.closed() => return,
                        () = shutdown.cancelled() => {
                            let _ = tx.send(Err(Status::unavailable("the server is shutting down; watch again after it restarts"))).await;
                            return;
                        }
                    }
                }
                job = match app.get_job(&caller, job_id).await {
                    Ok(j) => j,
                    Err(e) => {
                        let _ = tx.send(Err(status_of(e))).await;
                        return;
                    }
                };
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn get_motor_rul(&self, req: Request<pb::GetMotorRulRequest>) -> RpcResult<pb::Rul> {
        let caller = principal(&req)?;
        let r = self
            .app
            .get_rul(&caller, id("motor_id", req.into_inner().motor_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(rul_pb(r)))
    }

    async fn list_rul(&self, req: Request<pb::ListRulRequest>) -> RpcResult<pb::ListRulResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let filter = filter_of(r.fleet, &r.label, r.include_retired).map_err(status_of)?;
        let items = self
            .app
            .list_rul(&caller, &filter, limit_of(r.limit, 100))
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::ListRulResponse {
            items: items.into_iter().map(rul_pb).collect(),
        }))
    }

    async fn what_if(&self, req: Request<pb::WhatIfRequest>) -> RpcResult<pb::WhatIfResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let request = WhatIfRequest {
            replace: r.replace,
            mode: r.mode,
            at_cycle: r.at_cycle,
        };
        let out = self
            .app
            .what_if(&caller, id("motor_id", r.motor_id)?, request)
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::WhatIfResponse {
            result_json: out.to_string(),
        }))
    }

    async fn plan_maintenance(
        &self,
        req: Request<pb::PlanMaintenanceRequest>,
    ) -> RpcResult<pb::MaintenancePlan> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        validate_fleet_id("fleet", &r.fleet).map_err(status_of)?;
        let plan = self
            .app
            .plan_maintenance(
                &caller,
                &r.fleet,
                PlanRequest {
                    horizon: r.horizon,
                    window: r.window,
                    capacity: r.capacity,
                    risk_tolerance: r.risk_tolerance,
                },
            )
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::MaintenancePlan {
            fleet: plan.fleet,
            horizon: plan.horizon,
            window: plan.window,
            windows: plan.windows,
            capacity: plan.capacity,
            risk_tolerance: plan.risk_tolerance,
            services: plan
                .services
                .into_iter()
                .map(|s| pb::PlannedService {
                    motor_id: s.motor_id,
                    name: s.name,
                    replace: s.replace,
                    window: s.window,
                    window_start: s.window_start,
                    window_end: s.window_end,
                    risk_without_service: s.risk_without_service,
                    risk_before_service: s.risk_before_service,
                    risk_after_service: s.risk_after_service,
                    exceeds_tolerance: s.exceeds_tolerance,
                })
                .collect(),
            unscheduled: plan
                .unscheduled
                .into_iter()
                .map(|u| pb::Unscheduled {
                    motor_id: u.motor_id,
                    name: u.name,
                    risk_without_service: u.risk_without_service,
                    deadline_window: u.deadline_window,
                })
                .collect(),
            no_action: plan
                .no_action
                .into_iter()
                .map(|(motor_id, risk)| pb::MotorRisk { motor_id, risk })
                .collect(),
            without_prognosis: plan.without_prognosis,
        }))
    }
}

fn filter_of(
    fleet: Option<String>,
    labels: &[String],
    include_retired: bool,
) -> Result<MotorFilter, AppError> {
    if let Some(f) = &fleet {
        validate_fleet_id("fleet", f)?;
    }
    Ok(MotorFilter {
        // The app scopes every list to the caller's tenant.
        tenant: String::new(),
        fleet_id: fleet,
        labels: parse_selector(labels)?,
        include_retired,
    })
}
