//! Quadcopter vehicles (issue 9, the paper's Sect. 5) through the service.
//!
//! A vehicle is its own kind, not four motor rows: its uploads are hover flights (the flight log
//! and the four motor voltages), which no single rotor could be given on its own, because stage 1
//! (the force KF, eq 19) and the mixer inverse (eq 20) need the whole vehicle's log before any
//! rotor's friction EKF can run; and its offline method (naive Bayes FPT, eq-23 RPF on the max
//! thrust, the sum criterion) is not a motor prognosis. So the vehicle reuses `core::vehicle`
//! end to end and stores per rotor what a motor stores per cycle (`rotor_estimate`: friction mean
//! and std, max thrust), and its EOL is the system EOL of its four rotors under the
//! `sum_below {F_hov}` criterion (`core::system`, the same code as `POST /v1/systems`).
//!
//! Per flight (on upload, before the answer): stage 1 KF → mixer inverse → per-rotor friction
//! EKF → max thrust at V_max (eq 21). A prognosis is a durable job (`vehicle_job`): queued, run on
//! a blocking thread, re-queued at the next start if the process stopped while it ran.

use super::motors::check_limit;
use super::{App, AppError, Principal};
use crate::core::estimate::MeanStd;
use crate::core::vehicle::{
    FlightError, FlightEstimate, HoverFlight, VehiclePrognosis, VehiclePrognosisOptions,
    VehicleSpec, estimate_flight, vehicle_prognosis,
};
use crate::store::{StoreError, VehicleJobRow, VehicleRow};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};
use tokio::sync::Semaphore;

/// Vehicle prognoses running at once in this process (each is four 3000-particle RPFs plus
/// the system search: about a second of one core in a release build).
const VEHICLE_WORKERS: usize = 2;

fn permits() -> Arc<Semaphore> {
    static P: OnceLock<Arc<Semaphore>> = OnceLock::new();
    P.get_or_init(|| Arc::new(Semaphore::new(VEHICLE_WORKERS)))
        .clone()
}

/// A vehicle as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct VehicleView {
    /// Id.
    pub vehicle_id: i64,
    /// Name (the document's).
    pub name: String,
    /// The vehicle document.
    pub spec: VehicleSpec,
    /// F_hov = m(g + a) + f_d (N): the requirement on the sum of the four max thrusts.
    pub hover_requirement: f64,
    /// The per-motor threshold (N, eq 22 or the document's override).
    pub per_motor_threshold: f64,
    /// A healthy rotor's max thrust at the max voltage (N).
    pub healthy_max_thrust: f64,
    /// Creation time.
    pub created_at: String,
}

impl From<VehicleRow> for VehicleView {
    fn from(r: VehicleRow) -> Self {
        Self {
            vehicle_id: r.vehicle_id,
            name: r.spec.name.clone(),
            hover_requirement: r.spec.hover_requirement(),
            per_motor_threshold: r.spec.per_motor_threshold(),
            healthy_max_thrust: r.spec.max_thrust(r.spec.motor.friction),
            spec: r.spec,
            created_at: r.created_at,
        }
    }
}

/// One flight of an upload answer.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct FlightUploaded {
    /// Flight index.
    pub flight: u32,
    /// False for an identical re-upload (the stored estimate is returned).
    pub created: bool,
    /// The flight's estimate.
    pub estimate: FlightEstimate,
}

/// One rotor's estimate of one flight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RotorEstimate {
    /// Flight.
    pub flight: u32,
    /// Friction b of the rotor (N·m·s/rad).
    pub friction: MeanStd,
    /// Max thrust at the max voltage (N).
    pub max_thrust: f64,
}

/// The request of `POST /v1/vehicles/{id}/prognoses` (all optional).
#[derive(Clone, Debug, Default, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VehiclePrognosisRequest {
    /// Predict at this flight (default: the last uploaded).
    pub current_flight: Option<u32>,
    /// Particles per rotor (default 3000, 100..=20000).
    #[schema(minimum = 100, maximum = 20000)]
    pub particles: Option<usize>,
    /// Interval level (default 0.9).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub interval: Option<f64>,
    /// Seed (default 1).
    pub seed: Option<u64>,
    /// Flights searched beyond the current one (default 500, 1..=10000).
    #[schema(minimum = 1, maximum = 10000)]
    pub horizon: Option<u32>,
}

/// A vehicle job's options as stored (seed fixed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VehicleJobParams {
    /// Flight (`None`: the last uploaded when the job runs).
    pub current_flight: Option<u32>,
    /// Particles per rotor.
    pub particles: usize,
    /// Interval level.
    pub interval: f64,
    /// Seed.
    pub seed: u64,
    /// Horizon in flights.
    pub horizon: u32,
}

impl VehiclePrognosisRequest {
    /// Validates and fills the defaults.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field.
    pub fn into_params(self) -> Result<VehicleJobParams, AppError> {
        let particles = self.particles.unwrap_or(3000);
        if !(100..=20_000).contains(&particles) {
            return Err(AppError::invalid(
                "particles",
                format!("must be within 100..=20000, got {particles}"),
            ));
        }
        let interval = self.interval.unwrap_or(0.9);
        if !(interval > 0.0 && interval < 1.0) {
            return Err(AppError::invalid(
                "interval",
                format!("must be in (0, 1), got {interval}"),
            ));
        }
        let horizon = self.horizon.unwrap_or(500);
        if !(1..=10_000).contains(&horizon) {
            return Err(AppError::invalid(
                "horizon",
                format!("must be within 1..=10000, got {horizon}"),
            ));
        }
        Ok(VehicleJobParams {
            current_flight: self.current_flight,
            particles,
            interval,
            seed: self.seed.unwrap_or(1),
            horizon,
        })
    }
}

/// A vehicle prognosis job as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct VehicleJobView {
    /// Id.
    pub job_id: i64,
    /// Vehicle.
    pub vehicle_id: i64,
    /// `queued`, `running`, `succeeded` or `failed`.
    pub status: &'static str,
    /// Options.
    pub params: VehicleJobParams,
    /// The prognosis (succeeded jobs).
    pub result: Option<VehiclePrognosis>,
    /// Why it failed.
    pub error: Option<String>,
    /// Claims.
    pub attempts: i64,
    /// Creation time.
    pub created_at: String,
    /// Finish time.
    pub finished_at: Option<String>,
}

impl VehicleJobView {
    fn of(r: VehicleJobRow) -> Result<Self, AppError> {
        let params = serde_json::from_str(&r.params)
            .map_err(|e| AppError::internal(format!("vehicle job params: {e}")))?;
        let result = r
            .result
            .as_deref()
            .map(serde_json::from_str)
            .transpose()
            .map_err(|e| AppError::internal(format!("vehicle job result: {e}")))?;
        Ok(Self {
            job_id: r.vehicle_job_id,
            vehicle_id: r.vehicle_id,
            status: r.status.as_str(),
            params,
            result,
            error: r.error,
            attempts: r.attempts,
            created_at: r.created_at,
            finished_at: r.finished_at,
        })
    }
}

/// The answer of `GET /v1/vehicles/{id}/rul`.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct VehicleRul {
    /// Vehicle.
    pub vehicle_id: i64,
    /// Its name.
    pub name: String,
    /// The job that computed it.
    pub job_id: i64,
    /// The flight it was computed at.
    pub computed_at_flight: u32,
    /// The last flight uploaded.
    pub last_flight: Option<u32>,
    /// Flights uploaded since.
    pub age_flights: u32,
    /// Per rotor (FPT, healthy, EOL/RUL) and the vehicle (sum criterion).
    pub prognosis: VehiclePrognosis,
}

fn flight_error(index: Option<usize>, e: FlightError) -> AppError {
    match e {
        FlightError::Invalid(s) => match index {
            Some(i) => AppError::invalid(format!("flights[{i}].{}", s.field), s.reason),
            None => AppError::invalid(s.field, s.reason),
        },
        FlightError::Filter(f) => {
            AppError::infeasible(format!("the hover pipeline diverged on this flight: {f}"))
        }
    }
}

fn non_finite(e: &FlightEstimate) -> bool {
    !(e.max_thrust.iter().all(|x| x.is_finite())
        && e.friction
            .iter()
            .all(|f| f.mean.is_finite() && f.std.is_finite())
        && e.rotor_speed.iter().all(|x| x.is_finite())
        && e.mean_forces.iter().all(|x| x.is_finite()))
}

impl App {
    /// Creates a vehicle from its document.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field.
    pub async fn create_vehicle(
        &self,
        caller: &Principal,
        spec: VehicleSpec,
    ) -> Result<VehicleView, AppError> {
        spec.validate()?;
        if spec.name.len() > 200 {
            return Err(AppError::invalid("name", "must be at most 200 characters"));
        }
        Ok(self
            .store()
            .insert_vehicle(&caller.tenant, &spec)
            .await?
            .into())
    }

    async fn vehicle_of(&self, caller: &Principal, id: i64) -> Result<VehicleRow, AppError> {
        match self.store().get_vehicle(id).await? {
            Some(v) if v.tenant == caller.tenant => Ok(v),
            _ => Err(AppError::not_found("vehicle", id)),
        }
    }

    /// One vehicle.
    ///
    /// # Errors
    /// [`AppError::NotFound`] (also another tenant's).
    pub async fn get_vehicle(&self, caller: &Principal, id: i64) -> Result<VehicleView, AppError> {
        Ok(self.vehicle_of(caller, id).await?.into())
    }

    /// The caller's vehicles.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_vehicles(
        &self,
        caller: &Principal,
        after: i64,
        limit: u32,
    ) -> Result<Vec<VehicleView>, AppError> {
        check_limit(limit)?;
        Ok(self
            .store()
            .list_vehicles(&caller.tenant, after, limit)
            .await?
            .into_iter()
            .map(VehicleView::from)
            .collect())
    }

    /// Uploads hover flights: validates each, runs the per-flight pipeline on every one and
    /// stores them all in one transaction (all or nothing). An identical re-upload returns
    /// the stored estimate; a different log for a stored flight is a conflict. `batch` makes
    /// field names carry the flight's position (`flights[3].roll[7]`).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`], [`AppError::TooLarge`], [`AppError::Infeasible`] (the
    /// pipeline diverged or gave a non-finite estimate: nothing stored),
    /// [`AppError::Conflict`].
    pub async fn upload_flights(
        &self,
        caller: &Principal,
        vehicle_id: i64,
        flights: Vec<HoverFlight>,
        batch: bool,
    ) -> Result<Vec<FlightUploaded>, AppError> {
        let v = self.vehicle_of(caller, vehicle_id).await?;
        if flights.is_empty() {
            return Err(AppError::invalid("flights", "the upload holds no flight"));
        }
        let cfg = self.config();
        if flights.len() > cfg.max_cycles_per_upload {
            return Err(AppError::TooLarge {
                what: format!("an upload of {} flights", flights.len()),
                limit: format!(
                    "{} flights (--max-cycles-per-upload)",
                    cfg.max_cycles_per_upload
                ),
            });
        }
        for (i, f) in flights.iter().enumerate() {
            if f.altitude.len() > cfg.max_samples_per_cycle {
                return Err(AppError::TooLarge {
                    what: format!("flight {} with {} samples", f.flight, f.altitude.len()),
                    limit: format!(
                        "{} samples per cycle (--max-samples-per-cycle)",
                        cfg.max_samples_per_cycle
                    ),
                });
            }
            if flights[..i].iter().any(|g| g.flight == f.flight) {
                return Err(AppError::invalid(
                    if batch {
                        format!("flights[{i}].flight")
                    } else {
                        "flight".into()
                    },
                    format!("flight {} is listed twice", f.flight),
                ));
            }
        }
        let spec = v.spec.clone();
        let estimated = tokio::task::spawn_blocking(move || {
            flights
                .into_iter()
                .enumerate()
                .map(|(i, f)| {
                    let e = estimate_flight(&spec, &f)
                        .map_err(|e| flight_error(batch.then_some(i), e))?;
                    if non_finite(&e) {
                        return Err(AppError::infeasible(format!(
                            "flight {}: the estimate is not finite; nothing was stored",
                            f.flight
                        )));
                    }
                    Ok((f, e))
                })
                .collect::<Result<Vec<_>, AppError>>()
        })
        .await??;
        let stored = self
            .store()
            .store_flights(vehicle_id, &estimated)
            .await
            .map_err(|e| match e {
                StoreError::CycleConflict { index, cycle } => AppError::conflict(
                    Some(&if batch {
                        format!("flights[{index}].flight")
                    } else {
                        "flight".into()
                    }),
                    format!("flight {cycle} is already stored with a different log"),
                ),
                other => other.into(),
            })?;
        Ok(estimated
            .into_iter()
            .zip(stored)
            .map(|((f, e), old)| FlightUploaded {
                flight: f.flight,
                created: old.is_none(),
                estimate: old.unwrap_or(e),
            })
            .collect())
    }

    /// A vehicle's flight estimates in flight order (`after`: exclusive cursor).
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_flight_estimates(
        &self,
        caller: &Principal,
        vehicle_id: i64,
        after: Option<u32>,
        limit: u32,
    ) -> Result<Vec<FlightEstimate>, AppError> {
        check_limit(limit)?;
        self.vehicle_of(caller, vehicle_id).await?;
        Ok(self
            .store()
            .list_flight_estimates(vehicle_id, after, limit)
            .await?)
    }

    /// One rotor's per-flight estimates (rotor 1-4).
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`] for a rotor outside 1-4.
    pub async fn rotor_estimates(
        &self,
        caller: &Principal,
        vehicle_id: i64,
        rotor: u8,
    ) -> Result<Vec<RotorEstimate>, AppError> {
        if !(1..=4).contains(&rotor) {
            return Err(AppError::invalid(
                "rotor",
                format!("must be 1-4, got {rotor}"),
            ));
        }
        self.vehicle_of(caller, vehicle_id).await?;
        Ok(self
            .store()
            .rotor_estimates(vehicle_id, rotor)
            .await?
            .into_iter()
            .map(|(flight, mean, std, max_thrust)| RotorEstimate {
                flight,
                friction: MeanStd { mean, std },
                max_thrust,
            })
            .collect())
    }

    /// Queues a vehicle prognosis job and starts it.
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`], [`AppError::Infeasible`] (fewer
    /// than 12 flights).
    pub async fn start_vehicle_prognosis(
        &self,
        caller: &Principal,
        vehicle_id: i64,
        req: VehiclePrognosisRequest,
    ) -> Result<VehicleJobView, AppError> {
        self.vehicle_of(caller, vehicle_id).await?;
        let params = req.into_params()?;
        let n = self
            .store()
            .list_flight_estimates(vehicle_id, None, 12)
            .await?
            .len();
        if n < 12 {
            return Err(AppError::infeasible(format!(
                "vehicle {vehicle_id} has {n} flights: a prognosis needs at least 12"
            )));
        }
        let text = serde_json::to_string(&params).map_err(AppError::internal)?;
        let row = self.store().create_vehicle_job(vehicle_id, &text).await?;
        self.spawn_vehicle_job(row.vehicle_job_id);
        VehicleJobView::of(row)
    }

    /// One vehicle job.
    ///
    /// # Errors
    /// [`AppError::NotFound`] (also another tenant's).
    pub async fn get_vehicle_job(
        &self,
        caller: &Principal,
        job_id: i64,
    ) -> Result<VehicleJobView, AppError> {
        let row = self
            .store()
            .get_vehicle_job(job_id)
            .await?
            .ok_or_else(|| AppError::not_found("vehicle job", job_id))?;
        self.vehicle_of(caller, row.vehicle_id)
            .await
            .map_err(|_| AppError::not_found("vehicle job", job_id))?;
        VehicleJobView::of(row)
    }

    /// The vehicle's latest prognosis with its age in flights.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown vehicle; [`AppError::Infeasible`] for one without
    /// a finished prognosis (as a motor's RUL).
    pub async fn vehicle_rul(
        &self,
        caller: &Principal,
        vehicle_id: i64,
    ) -> Result<VehicleRul, AppError> {
        let v = self.vehicle_of(caller, vehicle_id).await?;
        let row = self
            .store()
            .latest_vehicle_result(vehicle_id)
            .await?
            .ok_or_else(|| {
                AppError::infeasible(format!(
                    "vehicle {vehicle_id} has no prognosis yet: run one (POST /v1/vehicles/{vehicle_id}/prognoses) first"
                ))
            })?;
        let job = VehicleJobView::of(row)?;
        let prognosis = job
            .result
            .ok_or_else(|| AppError::internal("succeeded vehicle job without a result"))?;
        let last_flight = self.store().last_flight(vehicle_id).await?;
        Ok(VehicleRul {
            vehicle_id,
            name: v.spec.name,
            job_id: job.job_id,
            computed_at_flight: prognosis.current_flight,
            age_flights: last_flight.map_or(0, |l| l.saturating_sub(prognosis.current_flight)),
            last_flight,
            prognosis,
        })
    }

    /// Re-queues vehicle jobs a stopped process left running and starts every queued one
    /// (called once by [`App::start`]).
    ///
    /// # Errors
    /// Database errors.
    pub async fn resume_vehicle_jobs(&self) -> Result<(), AppError> {
        let ids = self.store().recover_vehicle_jobs().await?;
        if !ids.is_empty() {
            tracing::info!(jobs = ids.len(), "resuming queued vehicle prognosis jobs");
        }
        for id in ids {
            self.spawn_vehicle_job(id);
        }
        Ok(())
    }

    fn spawn_vehicle_job(&self, id: i64) {
        let app = self.clone();
        tokio::spawn(async move {
            let Ok(_permit) = permits().acquire_owned().await else {
                return;
            };
            if let Err(e) = app.run_vehicle_job(id).await {
                tracing::error!(vehicle_job = id, error = %e, "vehicle prognosis job failed to run");
            }
        });
    }

    async fn run_vehicle_job(&self, id: i64) -> Result<(), AppError> {
        let Some(job) = self.store().claim_vehicle_job(id).await? else {
            return Ok(());
        };
        let outcome = async {
            let params: VehicleJobParams = serde_json::from_str(&job.params)
                .map_err(|e| AppError::internal(format!("vehicle job params: {e}")))?;
            let v = self
                .store()
                .get_vehicle(job.vehicle_id)
                .await?
                .ok_or_else(|| AppError::internal("the job's vehicle is gone"))?;
            let estimates = self
                .store()
                .list_flight_estimates(job.vehicle_id, None, u32::MAX)
                .await?;
            let opts = VehiclePrognosisOptions {
                current_flight: params.current_flight,
                particles: params.particles,
                interval: params.interval,
                seed: params.seed,
                horizon: params.horizon,
                ..VehiclePrognosisOptions::default()
            };
            let p =
                tokio::task::spawn_blocking(move || vehicle_prognosis(&v.spec, &estimates, &opts))
                    .await?
                    .map_err(|e| AppError::infeasible(e.to_string()))?;
            serde_json::to_string(&p).map_err(AppError::internal)
        }
        .await;
        match outcome {
            Ok(text) => self.store().finish_vehicle_job(id, Ok(&text)).await?,
            Err(e) => {
                self.store()
                    .finish_vehicle_job(id, Err(&e.public_message()))
                    .await?
            }
        }
        Ok(())
    }
}
