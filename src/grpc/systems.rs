//! gRPC adapter of `motor_phm.systems.v1.SystemsService` (`proto/motor_phm/v1/systems.proto`):
//! systems, vehicles, flights, vehicle jobs, characteristics and decision traces through the
//! same `App` use cases as `http::systems`. Messages map to and from the domain types here
//! and nowhere else; every method runs behind [`SystemsAuth`], which applies the one rule table
//! (`app::auth`) with the operation of each method in [`METHODS`].

use super::convert::{cycle_interval_pb, mean_std_pb, motor_params_of, motor_params_pb};
use super::error::status_of;
use crate::app::auth::{Authenticator, Operation, Principal, TENANT_HEADER};
use crate::app::systems::{
    CreateSystem, CycleCharacteristic, DecisionTrace, MemberSource, PosteriorSource,
    SystemPlanRequest, SystemRul, SystemRulOptions, SystemView,
};
use crate::app::vehicles::{
    VehicleJobParams, VehicleJobView, VehiclePrognosisRequest, VehicleRul, VehicleView,
};
use crate::app::{App, AppError};
use crate::core::physics::quadcopter::Airframe;
use crate::core::system::{SystemCriterion, SystemPrognosis};
use crate::core::vehicle::{
    FlightEstimate, HoverEstimator, HoverFlight, TakeOffConditions, VehiclePrognosis, VehicleSpec,
};
use axum::http::header;
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use tokio_stream::StreamExt;
use tonic::body::Body;
use tonic::server::NamedService;
use tonic::{Request, Response, Status, Streaming};

/// Generated types of `motor_phm.systems.v1` (it reuses `CycleInterval`, `MeanStd` and
/// `MotorParams` of `motor_phm.v1`, see [`super::pb`]).
pub mod pb {
    pub use super::super::proto::motor_phm::systems::v1::*;
}

pub use pb::systems_service_server::SystemsServiceServer;

type RpcResult<T> = Result<Response<T>, Status>;

/// Every method of `SystemsService` and the operation (hence the role) it runs: the same
/// operations as the REST routes of `http::systems`.
pub const METHODS: &[(&str, Operation)] = &[
    ("CreateSystem", Operation::CreateMotor),
    ("GetSystem", Operation::GetMotor),
    ("ListSystems", Operation::ListMotors),
    ("GetSystemRul", Operation::GetRul),
    ("PlanSystemsMaintenance", Operation::PlanMaintenance),
    ("CreateVehicle", Operation::CreateMotor),
    ("GetVehicle", Operation::GetMotor),
    ("ListVehicles", Operation::ListMotors),
    ("UploadFlights", Operation::UploadCycles),
    ("ListFlightEstimates", Operation::ListEstimates),
    ("StartVehiclePrognosis", Operation::StartPrognosis),
    ("GetVehicleJob", Operation::GetJob),
    ("GetVehicleRul", Operation::GetRul),
    ("GetCycleCharacteristic", Operation::ListEstimates),
    ("GetDecisionTrace", Operation::GetJob),
];

/// The operation of a `SystemsService` method path.
pub fn operation_of(path: &str) -> Option<Operation> {
    let method = path.rsplit('/').next()?;
    METHODS
        .iter()
        .find(|(m, _)| *m == method)
        .map(|(_, op)| *op)
}

/// `SystemsService` behind authentication (the same checks and errors as `MotorPhm`'s layer).
#[derive(Clone)]
pub struct SystemsAuth<S> {
    inner: S,
    auth: Authenticator,
}

impl<S> SystemsAuth<S> {
    /// Wraps the service.
    pub fn new(inner: S, auth: Authenticator) -> Self {
        Self { inner, auth }
    }
}

impl<S: NamedService> NamedService for SystemsAuth<S> {
    const NAME: &'static str = S::NAME;
}

impl<S> tower::Service<axum::http::Request<Body>> for SystemsAuth<S>
where
    S: tower::Service<
            axum::http::Request<Body>,
            Response = axum::http::Response<Body>,
            Error = Infallible,
        > + Clone
        + Send
        + 'static,
    S::Future: Send + 'static,
{
    type Response = axum::http::Response<Body>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Infallible>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: axum::http::Request<Body>) -> Self::Future {
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let auth = self.auth.clone();
        Box::pin(async move {
            if let Some(op) = operation_of(req.uri().path()) {
                let value = req
                    .headers()
                    .get(header::AUTHORIZATION)
                    .map(|v| v.to_str().unwrap_or("\u{0}"));
                let tenant = req
                    .headers()
                    .get(TENANT_HEADER)
                    .map(|v| v.to_str().unwrap_or("\u{0}"));
                match auth.check(op, value, tenant).await {
                    Ok(p) => {
                        req.extensions_mut().insert::<Principal>(p);
                    }
                    Err(e) => return Ok(status_of(e).into_http()),
                }
            }
            inner.call(req).await
        })
    }
}

/// The service implementation.
#[derive(Clone)]
pub struct SystemsGrpc {
    app: App,
}

impl SystemsGrpc {
    /// A service over `app`.
    pub fn new(app: App) -> Self {
        Self { app }
    }
}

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

fn limit(v: u32) -> u32 {
    if v == 0 { 100 } else { v }
}

/// `YYYY-MM-DDTHH:MM:SS[.fff]Z` (the store's timestamps) as a protobuf Timestamp.
pub fn timestamp(s: &str) -> Option<prost_types::Timestamp> {
    let b = s.as_bytes();
    if b.len() < 20 || b[4] != b'-' || b[7] != b'-' || b[10] != b'T' || !s.ends_with('Z') {
        return None;
    }
    let num = |r: std::ops::Range<usize>| s.get(r)?.parse::<i64>().ok();
    let (y, m, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    let (hh, mm, ss) = (num(11..13)?, num(14..16)?, num(17..19)?);
    let frac = s.get(19..s.len() - 1).unwrap_or("");
    let nanos = match frac.strip_prefix('.') {
        Some(f) if !f.is_empty() && f.len() <= 9 && f.bytes().all(|c| c.is_ascii_digit()) => {
            f.parse::<i64>().ok()? * 10i64.pow(9 - f.len() as u32)
        }
        None if frac.is_empty() => 0,
        _ => return None,
    };
    // Days from the civil date (Howard Hinnant's algorithm).
    let y2 = if m <= 2 { y - 1 } else { y };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(prost_types::Timestamp {
        seconds: days * 86_400 + hh * 3600 + mm * 60 + ss,
        nanos: i32::try_from(nanos).ok()?,
    })
}

fn criterion_pb(c: &SystemCriterion) -> pb::Criterion {
    use pb::criterion::Kind;
    pb::Criterion {
        kind: Some(match *c {
            SystemCriterion::Series => Kind::Series(pb::Series {}),
            SystemCriterion::SumBelow { requirement } => {
                Kind::SumBelow(pb::SumBelow { requirement })
            }
            SystemCriterion::KOfN { k } => Kind::KOfN(pb::KOfN {
                k: u32::try_from(k).unwrap_or(u32::MAX),
            }),
        }),
    }
}

fn criterion_of(c: Option<pb::Criterion>) -> Result<SystemCriterion, AppError> {
    use pb::criterion::Kind;
    match c.and_then(|c| c.kind) {
        Some(Kind::Series(_)) => Ok(SystemCriterion::Series),
        Some(Kind::SumBelow(s)) => Ok(SystemCriterion::SumBelow {
            requirement: s.requirement,
        }),
        Some(Kind::KOfN(k)) => Ok(SystemCriterion::KOfN { k: k.k as usize }),
        None => Err(AppError::invalid(
            "criterion",
            "set one of series, sum_below, k_of_n",
        )),
    }
}

fn system_pb(s: SystemView) -> pb::System {
    pb::System {
        system_id: s.system_id,
        name: s.name,
        members: s.members,
        criterion: Some(criterion_pb(&s.criterion)),
        created_at: timestamp(&s.created_at),
    }
}

fn system_prognosis_pb(p: SystemPrognosis) -> pb::SystemPrognosis {
    pb::SystemPrognosis {
        criterion: Some(criterion_pb(&p.criterion)),
        current_cycle: p.current_cycle,
        interval: p.interval,
        eol: Some(cycle_interval_pb(p.eol)),
        rul: Some(cycle_interval_pb(p.rul)),
        beyond_horizon: p.beyond_horizon,
        members: p
            .members
            .into_iter()
            .map(|m| pb::MemberPrognosis {
                name: m.name,
                threshold: m.threshold,
                current: m.current,
                eol: Some(cycle_interval_pb(m.eol)),
                rul: Some(cycle_interval_pb(m.rul)),
            })
            .collect(),
        critical_member: p.critical_member,
        what_if: p
            .what_if
            .into_iter()
            .map(|w| pb::SystemWhatIf {
                replace: w.replace,
                system_eol: Some(cycle_interval_pb(w.system_eol)),
                added_life_median: w.added_life_median,
            })
            .collect(),
    }
}

fn source_pb(s: MemberSource) -> pb::MemberSource {
    pb::MemberSource {
        motor_id: s.motor_id,
        member: s.member,
        source: match s.source {
            PosteriorSource::Job => pb::PosteriorSource::Job,
            PosteriorSource::Live => pb::PosteriorSource::Live,
        } as i32,
        job_id: s.job_id,
        fit_cycle: s.fit_cycle,
        samples: u32::try_from(s.samples).unwrap_or(u32::MAX),
    }
}

fn system_rul_pb(r: SystemRul) -> pb::SystemRul {
    pb::SystemRul {
        system_id: r.system_id,
        name: r.name,
        critical_motor: r.critical_motor,
        sources: r.sources.into_iter().map(source_pb).collect(),
        prognosis: Some(system_prognosis_pb(r.prognosis)),
    }
}

fn spec_pb(s: &VehicleSpec) -> pb::VehicleSpec {
    let a = &s.airframe;
    let m = &s.motor;
    let t = &s.take_off;
    let e = &s.estimator;
    pb::VehicleSpec {
        name: s.name.clone(),
        airframe: Some(pb::Airframe {
            mass: a.mass,
            inertia_x: a.inertia_x,
            inertia_y: a.inertia_y,
            inertia_z: a.inertia_z,
            arm_length: a.arm_length,
            thrust_coefficient: a.thrust_coefficient,
            drag_coefficient: a.drag_coefficient,
        }),
        motor: Some(motor_params_pb(m)),
        max_voltage: s.max_voltage,
        take_off: Some(pb::TakeOff {
            acceleration: t.acceleration,
            drag_coefficient: t.drag_coefficient,
            air_density: t.air_density,
            speed: t.speed,
            area: t.area,
        }),
        per_motor_threshold: s.per_motor_threshold,
        estimator: Some(pb::HoverEstimator {
            force_process_std: Some(e.force_process_std),
            force_measurement_std: Some(e.force_measurement_std),
            motor_process_std: Some(e.motor_process_std),
            motor_measurement_std: Some(e.motor_measurement_std),
        }),
    }
}

fn spec_of(s: Option<pb::VehicleSpec>) -> Result<VehicleSpec, AppError> {
    let s = s.ok_or_else(|| AppError::invalid("spec", "the vehicle document is required"))?;
    let a = s
        .airframe
        .ok_or_else(|| AppError::invalid("spec.airframe", "required"))?;
    let m = s
        .motor
        .ok_or_else(|| AppError::invalid("spec.motor", "required"))?;
    let t = s
        .take_off
        .ok_or_else(|| AppError::invalid("spec.take_off", "required"))?;
    let d = HoverEstimator::default();
    let e = s.estimator.unwrap_or_default();
    Ok(VehicleSpec {
        name: s.name,
        airframe: Airframe {
            mass: a.mass,
            inertia_x: a.inertia_x,
            inertia_y: a.inertia_y,
            inertia_z: a.inertia_z,
            arm_length: a.arm_length,
            thrust_coefficient: a.thrust_coefficient,
            drag_coefficient: a.drag_coefficient,
        },
        motor: motor_params_of(&m),
        max_voltage: s.max_voltage,
        take_off: TakeOffConditions {
            acceleration: t.acceleration,
            drag_coefficient: t.drag_coefficient,
            air_density: t.air_density,
            speed: t.speed,
            area: t.area,
        },
        per_motor_threshold: s.per_motor_threshold,
        estimator: HoverEstimator {
            force_process_std: e.force_process_std.unwrap_or(d.force_process_std),
            force_measurement_std: e.force_measurement_std.unwrap_or(d.force_measurement_std),
            motor_process_std: e.motor_process_std.unwrap_or(d.motor_process_std),
            motor_measurement_std: e.motor_measurement_std.unwrap_or(d.motor_measurement_std),
        },
    })
}

fn vehicle_pb(v: VehicleView) -> pb::Vehicle {
    pb::Vehicle {
        vehicle_id: v.vehicle_id,
        spec: Some(spec_pb(&v.spec)),
        name: v.name,
        hover_requirement: v.hover_requirement,
        per_motor_threshold: v.per_motor_threshold,
        healthy_max_thrust: v.healthy_max_thrust,
        created_at: timestamp(&v.created_at),
    }
}

fn flight_estimate_pb(e: &FlightEstimate) -> pb::FlightEstimate {
    pb::FlightEstimate {
        flight: e.flight,
        mean_forces: e.mean_forces.to_vec(),
        rotor_speed: e.rotor_speed.to_vec(),
        friction: e.friction.iter().copied().map(mean_std_pb).collect(),
        max_thrust: e.max_thrust.to_vec(),
        total_max_thrust: e.total_max_thrust,
        hover_requirement: e.hover_requirement,
        per_motor_threshold: e.per_motor_threshold,
    }
}

fn flight_of(i: usize, m: pb::HoverFlight) -> Result<HoverFlight, AppError> {
    let n = m.altitude.len();
    for (name, v) in [("v1", &m.v1), ("v2", &m.v2), ("v3", &m.v3), ("v4", &m.v4)] {
        if v.len() != n {
            return Err(AppError::invalid(
                format!("flights[{i}].{name}"),
                format!("has {} samples but altitude has {n}", v.len()),
            ));
        }
    }
    let voltage = (0..n)
        .map(|k| [m.v1[k], m.v2[k], m.v3[k], m.v4[k]])
        .collect();
    Ok(HoverFlight {
        flight: m.flight,
        dt: m.dt,
        altitude: m.altitude,
        roll: m.roll,
        pitch: m.pitch,
        yaw: m.yaw,
        altitude_rate: m.altitude_rate,
        roll_rate: m.roll_rate,
        pitch_rate: m.pitch_rate,
        yaw_rate: m.yaw_rate,
        voltage,
    })
}

fn vehicle_prognosis_pb(p: VehiclePrognosis) -> pb::VehiclePrognosis {
    pb::VehiclePrognosis {
        current_flight: p.current_flight,
        interval: p.interval,
        hover_requirement: p.hover_requirement,
        rotors: p
            .rotors
            .into_iter()
            .map(|r| pb::RotorPrognosis {
                rotor: u32::try_from(r.rotor).unwrap_or(0),
                first_prediction_time: r.first_prediction_time,
                healthy: r.healthy,
                current: r.current,
                threshold: r.threshold,
                health_index: r.health_index,
                eol: Some(cycle_interval_pb(r.eol)),
                rul: Some(cycle_interval_pb(r.rul)),
                effective_sample_size: r.effective_sample_size,
            })
            .collect(),
        vehicle: Some(system_prognosis_pb(p.vehicle)),
    }
}

fn params_pb(p: &VehicleJobParams) -> pb::VehicleJobParams {
    pb::VehicleJobParams {
        current_flight: p.current_flight,
        particles: u32::try_from(p.particles).unwrap_or(u32::MAX),
        interval: p.interval,
        seed: p.seed,
        horizon: p.horizon,
    }
}

fn vehicle_job_pb(j: VehicleJobView) -> pb::VehicleJob {
    let status = match j.status {
        "queued" => pb::VehicleJobStatus::Queued,
        "running" => pb::VehicleJobStatus::Running,
        "succeeded" => pb::VehicleJobStatus::Succeeded,
        "failed" => pb::VehicleJobStatus::Failed,
        _ => pb::VehicleJobStatus::Unspecified,
    };
    pb::VehicleJob {
        job_id: j.job_id,
        vehicle_id: j.vehicle_id,
        status: status as i32,
        params: Some(params_pb(&j.params)),
        result: j.result.map(vehicle_prognosis_pb),
        error: j.error,
        attempts: j.attempts,
        created_at: timestamp(&j.created_at),
        finished_at: j.finished_at.as_deref().and_then(timestamp),
    }
}

fn vehicle_rul_pb(r: VehicleRul) -> pb::VehicleRul {
    pb::VehicleRul {
        vehicle_id: r.vehicle_id,
        name: r.name,
        job_id: r.job_id,
        computed_at_flight: r.computed_at_flight,
        last_flight: r.last_flight,
        age_flights: r.age_flights,
        prognosis: Some(vehicle_prognosis_pb(r.prognosis)),
    }
}

fn characteristic_pb(c: CycleCharacteristic) -> pb::CycleCharacteristic {
    let pts = |v: Vec<crate::core::characteristic::TorqueSpeedPoint>| {
        v.into_iter()
            .map(|p| pb::TorqueSpeedPoint {
                speed: p.speed,
                torque: p.torque,
            })
            .collect()
    };
    pb::CycleCharacteristic {
        motor_id: c.motor_id,
        cycle: c.cycle,
        health: c
            .estimate
            .health
            .iter()
            .map(|(p, m)| (p.as_str().to_owned(), mean_std_pb(*m)))
            .collect(),
        performance: c.estimate.performance,
        measured: pts(c.characteristic.measured),
        model: pts(c.characteristic.model),
        model_continuous: pts(c.characteristic.model_continuous),
    }
}

fn decision_pb(d: DecisionTrace) -> pb::DecisionTrace {
    pb::DecisionTrace {
        job_id: d.job_id,
        motor_id: d.motor_id,
        method: d.method,
        points: d
            .points
            .into_iter()
            .map(|p| pb::DecisionPoint {
                cycle: p.cycle,
                value: p.value,
                threshold: p.threshold,
                anomaly: p.anomaly,
            })
            .collect(),
        flagged: d.flagged,
        first_flagged: d.first_flagged,
        trend_change_cycle: d.trend_change.as_ref().and_then(|t| t.change_cycle),
        trend_refit_used: d.trend_change.as_ref().is_some_and(|t| t.refit_used),
        warnings: d.warnings,
    }
}

#[tonic::async_trait]
impl pb::systems_service_server::SystemsService for SystemsGrpc {
    async fn create_system(&self, req: Request<pb::CreateSystemRequest>) -> RpcResult<pb::System> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let body = CreateSystem {
            name: r.name,
            members: r.members,
            criterion: criterion_of(r.criterion).map_err(status_of)?,
        };
        let s = self
            .app
            .create_system(&caller, body)
            .await
            .map_err(status_of)?;
        Ok(Response::new(system_pb(s)))
    }

    async fn get_system(&self, req: Request<pb::GetSystemRequest>) -> RpcResult<pb::System> {
        let caller = principal(&req)?;
        let sid = id("system_id", req.get_ref().system_id)?;
        let s = self.app.get_system(&caller, sid).await.map_err(status_of)?;
        Ok(Response::new(system_pb(s)))
    }

    async fn list_systems(
        &self,
        req: Request<pb::ListSystemsRequest>,
    ) -> RpcResult<pb::ListSystemsResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let n = limit(r.limit);
        let items = self
            .app
            .list_systems(&caller, r.after, n)
            .await
            .map_err(status_of)?;
        let next_after = (items.len() == n as usize)
            .then(|| items.last().map(|s| s.system_id))
            .flatten();
        Ok(Response::new(pb::ListSystemsResponse {
            items: items.into_iter().map(system_pb).collect(),
            next_after,
        }))
    }

    async fn get_system_rul(
        &self,
        req: Request<pb::GetSystemRulRequest>,
    ) -> RpcResult<pb::SystemRul> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let sid = id("system_id", r.system_id)?;
        let opts = SystemRulOptions {
            interval: r.interval,
            horizon: r.horizon,
            samples: r.samples.map(|s| s as usize),
        };
        let out = self
            .app
            .system_rul(&caller, sid, opts)
            .await
            .map_err(status_of)?;
        Ok(Response::new(system_rul_pb(out)))
    }

    async fn plan_systems_maintenance(
        &self,
        req: Request<pb::PlanSystemsMaintenanceRequest>,
    ) -> RpcResult<pb::SystemMaintenancePlan> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let body = SystemPlanRequest {
            systems: (!r.systems.is_empty()).then_some(r.systems),
            horizon: r.horizon,
            window: r.window,
            capacity: r.capacity,
            risk_tolerance: r.risk_tolerance,
        };
        let p = self
            .app
            .plan_systems(&caller, body)
            .await
            .map_err(status_of)?;
        Ok(Response::new(pb::SystemMaintenancePlan {
            horizon: p.horizon,
            window: p.window,
            windows: p.windows,
            capacity: p.capacity,
            risk_tolerance: p.risk_tolerance,
            services: p
                .services
                .into_iter()
                .map(|s| pb::PlannedSystemService {
                    system_id: s.system_id,
                    name: s.name,
                    replace_motor: s.replace_motor,
                    window: s.window,
                    window_start: s.window_start,
                    window_end: s.window_end,
                    risk_without_service: s.risk_without_service,
                    risk_before_service: s.risk_before_service,
                    risk_after_service: s.risk_after_service,
                    exceeds_tolerance: s.exceeds_tolerance,
                })
                .collect(),
            unscheduled: p
                .unscheduled
                .into_iter()
                .map(|(system_id, risk, deadline)| pb::UnscheduledSystem {
                    system_id,
                    risk_without_service: risk,
                    deadline_window: deadline,
                })
                .collect(),
            no_action: p
                .no_action
                .into_iter()
                .map(|(system_id, risk)| pb::SystemRisk { system_id, risk })
                .collect(),
            without_prognosis: p.without_prognosis,
        }))
    }

    async fn create_vehicle(
        &self,
        req: Request<pb::CreateVehicleRequest>,
    ) -> RpcResult<pb::Vehicle> {
        let caller = principal(&req)?;
        let spec = spec_of(req.into_inner().spec).map_err(status_of)?;
        let v = self
            .app
            .create_vehicle(&caller, spec)
            .await
            .map_err(status_of)?;
        Ok(Response::new(vehicle_pb(v)))
    }

    async fn get_vehicle(&self, req: Request<pb::GetVehicleRequest>) -> RpcResult<pb::Vehicle> {
        let caller = principal(&req)?;
        let vid = id("vehicle_id", req.get_ref().vehicle_id)?;
        let v = self
            .app
            .get_vehicle(&caller, vid)
            .await
            .map_err(status_of)?;
        Ok(Response::new(vehicle_pb(v)))
    }

    async fn list_vehicles(
        &self,
        req: Request<pb::ListVehiclesRequest>,
    ) -> RpcResult<pb::ListVehiclesResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let n = limit(r.limit);
        let items = self
            .app
            .list_vehicles(&caller, r.after, n)
            .await
            .map_err(status_of)?;
        let next_after = (items.len() == n as usize)
            .then(|| items.last().map(|v| v.vehicle_id))
            .flatten();
        Ok(Response::new(pb::ListVehiclesResponse {
            items: items.into_iter().map(vehicle_pb).collect(),
            next_after,
        }))
    }

    async fn upload_flights(
        &self,
        req: Request<Streaming<pb::HoverFlight>>,
    ) -> RpcResult<pb::UploadFlightsResponse> {
        let caller = principal(&req)?;
        let mut stream = req.into_inner();
        let max = self.app.config().max_cycles_per_upload;
        let mut vehicle_id = None;
        let mut flights = Vec::new();
        while let Some(msg) = stream.next().await {
            let m = msg?;
            let i = flights.len();
            match vehicle_id {
                None => vehicle_id = Some(id(&format!("flights[{i}].vehicle_id"), m.vehicle_id)?),
                Some(first) if first != m.vehicle_id => {
                    return Err(status_of(AppError::invalid(
                        format!("flights[{i}].vehicle_id"),
                        format!(
                            "a stream uploads flights of one vehicle ({first}), got {}",
                            m.vehicle_id
                        ),
                    )));
                }
                Some(_) => {}
            }
            if flights.len() >= max {
                return Err(status_of(AppError::TooLarge {
                    what: "the upload stream".into(),
                    limit: format!("{max} flights"),
                }));
            }
            flights.push(flight_of(i, m).map_err(status_of)?);
        }
        let Some(vehicle_id) = vehicle_id else {
            return Err(status_of(AppError::invalid(
                "flights",
                "the stream holds no flight",
            )));
        };
        let out = self
            .app
            .upload_flights(&caller, vehicle_id, flights, true)
            .await
            .map_err(status_of)?;
        let created = out.iter().filter(|f| f.created).count() as u32;
        Ok(Response::new(pb::UploadFlightsResponse {
            vehicle_id,
            created,
            unchanged: out.len() as u32 - created,
            flights: out
                .iter()
                .map(|f| pb::UploadedFlight {
                    flight: f.flight,
                    created: f.created,
                    estimate: Some(flight_estimate_pb(&f.estimate)),
                })
                .collect(),
        }))
    }

    async fn list_flight_estimates(
        &self,
        req: Request<pb::ListFlightEstimatesRequest>,
    ) -> RpcResult<pb::ListFlightEstimatesResponse> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let vid = id("vehicle_id", r.vehicle_id)?;
        let n = limit(r.limit);
        let items = self
            .app
            .list_flight_estimates(&caller, vid, r.after, n)
            .await
            .map_err(status_of)?;
        let next_after = (items.len() == n as usize)
            .then(|| items.last().map(|e| e.flight))
            .flatten();
        Ok(Response::new(pb::ListFlightEstimatesResponse {
            items: items.iter().map(flight_estimate_pb).collect(),
            next_after,
        }))
    }

    async fn start_vehicle_prognosis(
        &self,
        req: Request<pb::StartVehiclePrognosisRequest>,
    ) -> RpcResult<pb::VehicleJob> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let vid = id("vehicle_id", r.vehicle_id)?;
        let body = VehiclePrognosisRequest {
            current_flight: r.current_flight,
            particles: r.particles.map(|p| p as usize),
            interval: r.interval,
            seed: r.seed,
            horizon: r.horizon,
        };
        let job = self
            .app
            .start_vehicle_prognosis(&caller, vid, body)
            .await
            .map_err(status_of)?;
        Ok(Response::new(vehicle_job_pb(job)))
    }

    async fn get_vehicle_job(
        &self,
        req: Request<pb::GetVehicleJobRequest>,
    ) -> RpcResult<pb::VehicleJob> {
        let caller = principal(&req)?;
        let jid = id("job_id", req.get_ref().job_id)?;
        let job = self
            .app
            .get_vehicle_job(&caller, jid)
            .await
            .map_err(status_of)?;
        Ok(Response::new(vehicle_job_pb(job)))
    }

    async fn get_vehicle_rul(
        &self,
        req: Request<pb::GetVehicleRulRequest>,
    ) -> RpcResult<pb::VehicleRul> {
        let caller = principal(&req)?;
        let vid = id("vehicle_id", req.get_ref().vehicle_id)?;
        let r = self
            .app
            .vehicle_rul(&caller, vid)
            .await
            .map_err(status_of)?;
        Ok(Response::new(vehicle_rul_pb(r)))
    }

    async fn get_cycle_characteristic(
        &self,
        req: Request<pb::GetCycleCharacteristicRequest>,
    ) -> RpcResult<pb::CycleCharacteristic> {
        let caller = principal(&req)?;
        let r = req.into_inner();
        let mid = id("motor_id", r.motor_id)?;
        let c = self
            .app
            .cycle_characteristic(&caller, mid, r.cycle)
            .await
            .map_err(status_of)?;
        Ok(Response::new(characteristic_pb(c)))
    }

    async fn get_decision_trace(
        &self,
        req: Request<pb::GetDecisionTraceRequest>,
    ) -> RpcResult<pb::DecisionTrace> {
        let caller = principal(&req)?;
        let jid = id("job_id", req.get_ref().job_id)?;
        let d = self
            .app
            .decision_trace(&caller, jid)
            .await
            .map_err(status_of)?;
        Ok(Response::new(decision_pb(d)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn every_method_has_one_operation_and_timestamps_parse() {
        let set =
            prost_types::FileDescriptorSet::decode(super::super::pb::FILE_DESCRIPTOR_SET).unwrap();
        let methods: Vec<String> = set
            .file
            .iter()
            .flat_map(|f| &f.service)
            .filter(|s| s.name() == "SystemsService")
            .flat_map(|s| &s.method)
            .map(|m| m.name().to_owned())
            .collect();
        assert_eq!(methods.len(), METHODS.len(), "{methods:?}");
        for m in &methods {
            assert!(operation_of(&format!("/motor_phm.systems.v1.SystemsService/{m}")).is_some());
        }
        let t = timestamp("2026-12-17T12:21:44.125Z").unwrap();
        assert_eq!((t.seconds, t.nanos), (1_797_510_104, 125_000_000));
        assert_eq!(timestamp("1970-01-01T00:00:00Z").unwrap().seconds, 0);
        assert!(timestamp("yesterday").is_none());
    }
}
