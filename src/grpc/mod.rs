//! The gRPC adapter (tonic): `motor_phm.v1.MotorPhm`, mirroring the REST API through the
//! same `App` use cases, plus the standard health service and server reflection.

pub mod auth;
pub mod convert;
pub mod error;
pub mod systems;

use crate::app::jobs::{JobStatus, PrognosisRequest};
use crate::app::motors::{MotorQuery, NewMotorInput};
use crate::app::numerics::CycleData;
use crate::app::planning::PlanRequest;
use crate::app::rul::WhatIfRequest;
use crate::app::uploads::{CycleInput, FieldPrefix};
use crate::app::{App, AppError, MotorEntry, Principal};
use crate::store::{Fleet, Labels};
use convert::{job_pb, rul_pb};
use error::status_of;
use std::pin::Pin;
use std::time::Duration;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

/// Generated protobuf types and service traits of every package, nested as the packages are
/// named (`proto::motor_phm::v1`, `proto::motor_phm::systems::v1`).
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod proto {
    include!(concat!(env!("OUT_DIR"), "/motor_phm_protos.rs"));
}

/// Generated types and service traits of `motor_phm.v1`.
pub mod pb {
    pub use super::proto::motor_phm::v1::*;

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

fn labels_of(m: std::collections::HashMap<String, String>) -> Labels {
    m.into_iter().collect()
}

fn fleet_pb(f: Fleet) -> pb::Fleet {
    pb::Fleet {
        created_at: Some(convert::timestamp(&f.created_at)),
        fleet_id: f.fleet_id,
        labels: f.labels.into_iter().collect(),
        motors: f.motors,
    }
}

fn motor_pb(m: &MotorEntry) -> pb::Motor {
    pb::Motor {
        motor_id: m.motor_id,
        name: m.name.clone(),
        fleet: m.fleet.clone(),
        labels: m.labels.clone().into_iter().collect(),
        auto_prognosis: m.auto_prognosis.as_ref().map(convert::auto_pb),
        created_at: Some(convert::timestamp(&m.created_at)),
        retired_at: m.retired_at.as_deref().map(convert::timestamp),
        spec: Some(convert::spec_pb(&m.spec)),
    }
}

fn estimate_pb(
    cycle: u32,
    e: &crate::app::numerics::CycleEstimate,
    created: bool,
    health_index: Option<&std::collections::BTreeMap<crate::core::physics::HealthParameter, f64>>,
    received_at: &str,
) -> pb::CycleEstimate {
    pb::CycleEstimate {
        cycle,
        health: e
            .health
            .iter()
            .map(|(k, v)| (k.as_str().to_owned(), convert::mean_std_pb(*v)))
            .collect(),
        performance: e.performance,
        created,
        health_index: health_index
            .into_iter()
            .flatten()
            .map(|(k, v)| (k.as_str().to_owned(), *v))
            .collect(),
        received_at: Some(convert::timestamp(received_at)),
    }
}

fn limit_of(v: u32, default: u32) -> u32 {
    if v == 0 { default } else { v }
}

#[tonic::async_trait]
impl pb::motor_phm_server::MotorPhm for MotorPhmService {
    async fn put_fleet(&self, req: Request<pb::PutFleetRequest>) -> RpcResult<pb::Fleet> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let labels = labels_of(r.labels);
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
        let spec = convert::spec_of(
            "spec",
            r.spec
                .ok_or_else(|| status_of(AppError::invalid("spec", "missing")))?,
        )
        .map_err(status_of)?;
        // The core's checks, with the proto path of the field (`spec.model.resistance`).
        spec.validate()
            .map_err(|e| status_of(AppError::invalid(format!("spec.{}", e.field), e.reason)))?;
        let input = NewMotorInput {
            spec,
            fleet: r.fleet,
            create_fleet: r.create_fleet,
            labels: labels_of(r.labels),
            auto_prognosis: r
                .auto_prognosis
                .map(convert::auto_of)
                .transpose()
                .map_err(status_of)?,
        };
        let m = self
            .app
            .create_motor(&caller, input)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m)))
    }

    async fn get_motor(&self, req: Request<pb::GetMotorRequest>) -> RpcResult<pb::Motor> {
        let caller = principal(&req)?;
        let m = self
            .app
            .get_motor(&caller, id("motor_id", req.into_inner().motor_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m)))
    }

    async fn list_motors(
        &self,
        req: Request<pb::ListMotorsRequest>,
    ) -> RpcResult<pb::ListMotorsResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let query = query_of(r.fleet, r.label, r.include_retired);
        let page = self
            .app
            .list_motors(&caller, &query, r.after, limit_of(r.limit, 100))
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::ListMotorsResponse {
            motors: page.items.iter().map(|m| motor_pb(m)).collect(),
            next_after: page.next_after,
        }))
    }

    async fn retire_motor(&self, req: Request<pb::RetireMotorRequest>) -> RpcResult<pb::Motor> {
        let caller = principal(&req)?;
        let m = self
            .app
            .retire_motor(&caller, id("motor_id", req.into_inner().motor_id)?)
            .await
            .map_err(status_of)?;
        Ok(Response::new(motor_pb(&m)))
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
                .map(|c| estimate_pb(c.cycle, &c.estimate, c.created, None, &c.received_at))
                .collect(),
            created,
            unchanged: out.cycles.len() as u32 - created,
            rul: out.rul.map(|l| convert::live_pb(motor_id, l)),
        }))
    }

    async fn list_estimates(
        &self,
        req: Request<pb::ListEstimatesRequest>,
    ) -> RpcResult<pb::ListEstimatesResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let limit = limit_of(r.limit, 100);
        let received = convert::range_of(r.since.as_ref(), r.until.as_ref()).map_err(status_of)?;
        let page = self
            .app
            .list_estimates(
                &caller,
                id("motor_id", r.motor_id)?,
                r.after,
                received,
                limit,
            )
            .await
            .map_err(status_of)?;
        let estimates = page
            .items
            .iter()
            .map(|i| {
                estimate_pb(
                    i.cycle,
                    &i.estimate,
                    false,
                    i.health_index.as_ref(),
                    &i.received_at,
                )
            })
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
            method: convert::method_of("method", r.method).map_err(status_of)?,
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

    async fn list_rul_history(
        &self,
        req: Request<pb::ListRulHistoryRequest>,
    ) -> RpcResult<pb::ListRulHistoryResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let computed = convert::range_of(r.since.as_ref(), r.until.as_ref()).map_err(status_of)?;
        let items = self
            .app
            .rul_history(&caller, id("motor_id", r.motor_id)?, computed)
            .await
            .map_err(status_of)?
            .into_iter()
            .map(|e| pb::RulHistoryEntry {
                source: convert::source_pb(e.source) as i32,
                job_id: e.job_id,
                cycle: e.cycle,
                system_rul: Some(convert::cycle_interval_pb(e.rul)),
                computed_at: Some(convert::timestamp(&e.at)),
            })
            .collect();
        Ok(Response::new(pb::ListRulHistoryResponse { items }))
    }

    async fn list_rul(&self, req: Request<pb::ListRulRequest>) -> RpcResult<pb::ListRulResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let query = query_of(r.fleet, r.label, r.include_retired);
        let items = self
            .app
            .list_rul(&caller, &query, limit_of(r.limit, 100))
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::ListRulResponse {
            items: items.into_iter().map(rul_pb).collect(),
        }))
    }

    async fn what_if(&self, req: Request<pb::WhatIfRequest>) -> RpcResult<pb::WhatIfResult> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let replace = r
            .replace
            .iter()
            .enumerate()
            .map(|(i, p)| {
                convert::parameter_of(&format!("replace[{i}]"), *p).map(|p| p.as_str().to_owned())
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(status_of)?;
        let request = WhatIfRequest {
            replace,
            mode: convert::mode_of("mode", r.mode).map_err(status_of)?,
            at_cycle: r.at_cycle,
        };
        let out = self
            .app
            .what_if(&caller, id("motor_id", r.motor_id)?, request)
            .await
            .map_err(status_of)?;
        Ok(Response::new(convert::what_if_pb(&out)))
    }

    async fn plan_maintenance(
        &self,
        req: Request<pb::PlanMaintenanceRequest>,
    ) -> RpcResult<pb::MaintenancePlan> {
        let caller = principal(&req)?;
        let r = req.into_inner();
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
        Ok(Response::new(convert::plan_pb(plan)))
    }
}

fn query_of(fleet: Option<String>, labels: Vec<String>, include_retired: bool) -> MotorQuery {
    MotorQuery {
        fleet,
        labels,
        include_retired,
    }
}
