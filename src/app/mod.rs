//! The application layer: one use-case function per operation, shared by REST and gRPC.
//!
//! Transports parse their wire format into the plain inputs below, call one method of
//! [`App`], and render its output or its [`AppError`]. Nothing here knows HTTP or protobuf.
//! CPU work (the EKF on upload, prognosis fits) runs off the async runtime on blocking
//! threads; long fits are durable jobs (see [`jobs`]).

pub mod auth;
pub mod charts;
pub mod error;
pub mod jobs;
pub mod motors;
pub mod numerics;
pub mod overview;
pub mod planning;
pub(crate) mod records;
pub mod rul;
pub mod systems;
pub mod telemetry;
pub mod time;
pub mod uploads;
pub mod vehicles;

pub use auth::Principal;
pub use error::{AppError, ErrorKind};

use crate::core::prognosis::Method;
use crate::core::spec::MotorSpec;
use crate::store::{Labels, Store};
use jobs::JobRunner;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};

/// Limits and pool sizes of the application layer.
#[derive(Clone, Debug)]
pub struct AppConfig {
    /// Prognosis jobs running at once (each on its own blocking thread).
    pub workers: usize,
    /// Jobs that may wait in the queue before `POST …/prognoses` answers Busy.
    pub queue_capacity: u32,
    /// Cycles in one batch upload (CSV or gRPC stream).
    pub max_cycles_per_upload: usize,
    /// Samples per cycle: of an uploaded cycle, and of the cycle a motor document declares
    /// (`cycle.duration / cycle.dt`).
    pub max_samples_per_cycle: usize,
    /// Work of one job or live-filter step, in sample-steps: posterior samples (or particles)
    /// × samples per cycle of the motor. Every posterior sample's EOL search runs the motor
    /// cycle ≈ 5-10 times, so this bounds a fit's CPU time (≈ 3.4 ns per sample-step and
    /// evaluation in a release build).
    pub max_job_work: u64,
    /// Wall-time limit of one job attempt; a fit that runs longer fails with the reason.
    pub job_timeout: std::time::Duration,
    /// Attempts of a job: a job whose worker process died (crash, kill, power cut) this many
    /// times while running it fails with the reason instead of being re-queued again (the
    /// `job.interruptions` column; graceful shutdowns do not count).
    pub job_max_attempts: u32,
}

impl Default for AppConfig {
    fn default() -> Self {
        Self {
            workers: 2,
            queue_capacity: 64,
            max_cycles_per_upload: 10_000,
            max_samples_per_cycle: 1_000_000,
            max_job_work: 200_000_000,
            job_timeout: std::time::Duration::from_secs(600),
            job_max_attempts: 5,
        }
    }
}

/// Live-RUL options of a motor (`"auto_prognosis"` in the create request).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"method": "rpf", "samples": 2000, "report_samples": 500, "seed": 1, "interval": 0.95}))]
pub struct AutoPrognosis {
    /// Particle-filter variant: `pf`, `rpf` or `skpf` (`mcmc` is not incremental and is
    /// refused).
    #[schema(example = "rpf")]
    pub method: Method,
    /// Particles (default 2000, 100..=100000).
    #[serde(default = "default_particles")]
    #[schema(minimum = 100, maximum = 100000)]
    pub samples: u32,
    /// Posterior samples drawn from the particle cloud for each live report (default 500,
    /// at most `samples`). The report pushes every sample through the physics, so this sets
    /// the cost of a refresh: about 10 ms per 500 samples in a release build.
    #[serde(default = "default_report_samples")]
    pub report_samples: u32,
    /// Seed (default 1).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Interval level (default 0.95), in (0, 1).
    #[serde(default = "default_interval")]
    pub interval: f64,
}

fn default_particles() -> u32 {
    2000
}
fn default_report_samples() -> u32 {
    500
}
fn default_seed() -> u64 {
    1
}
fn default_interval() -> f64 {
    0.95
}

/// A motor as the use cases see it: the stored row with its spec and options typed.
#[derive(Clone, Debug, PartialEq)]
pub struct MotorEntry {
    /// Id.
    pub motor_id: i64,
    /// Owning tenant.
    pub tenant: String,
    /// Fleet.
    pub fleet: Option<String>,
    /// Name (from the spec).
    pub name: String,
    /// The motor's own labels.
    pub labels: Labels,
    /// Creation time (RFC 3339).
    pub created_at: String,
    /// Retirement time, if retired.
    pub retired_at: Option<String>,
    /// The motor document.
    pub spec: MotorSpec,
    /// Live-RUL options.
    pub auto_prognosis: Option<AutoPrognosis>,
}

/// Shared state of the use cases. Cheap to clone.
#[derive(Clone)]
pub struct App {
    inner: Arc<Inner>,
}

struct Inner {
    store: Store,
    config: AppConfig,
    /// Parsed motors, so an upload does not re-read and re-parse the spec. Entries are
    /// replaced on retire; motors are never edited otherwise.
    motors: RwLock<HashMap<i64, Arc<MotorEntry>>>,
    /// One async lock per motor: uploads of one motor are serialised (the duplicate check,
    /// the insert and the live-filter step must see each other), motors run in parallel.
    upload_locks: Mutex<HashMap<i64, Arc<tokio::sync::Mutex<()>>>>,
    /// Decoded live particle filters between uploads.
    live: rul::LiveCache,
    jobs: JobRunner,
    /// Prometheus metrics of this app (`GET /metrics`).
    metrics: telemetry::Metrics,
}

impl App {
    /// Builds the application over an open store. Call [`App::start`] to run jobs.
    pub fn new(store: Store, config: AppConfig) -> Self {
        let jobs = JobRunner::new(config.workers, config.queue_capacity);
        Self {
            inner: Arc::new(Inner {
                store,
                config,
                motors: RwLock::new(HashMap::new()),
                upload_locks: Mutex::new(HashMap::new()),
                live: rul::LiveCache::default(),
                jobs,
                metrics: telemetry::Metrics::new(),
            }),
        }
    }

    /// Re-queues jobs interrupted by a previous process and starts the job dispatcher.
    ///
    /// # Errors
    /// Database errors.
    pub async fn start(&self) -> Result<(), AppError> {
        let requeued = self
            .inner
            .store
            .recover_jobs(self.inner.config.job_max_attempts)
            .await?;
        if requeued > 0 {
            tracing::info!(requeued, "re-queued jobs interrupted by the previous run");
        }
        self.inner.jobs.start(self.clone());
        self.resume_vehicle_jobs().await?;
        Ok(())
    }

    /// Stops claiming jobs, asks running fits to stop (they go back to the queue) and waits
    /// up to `grace` for them.
    pub async fn shutdown(&self, grace: std::time::Duration) {
        self.inner.jobs.shutdown(grace).await;
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.inner.store
    }

    /// The configuration.
    pub fn config(&self) -> &AppConfig {
        &self.inner.config
    }

    /// The metrics.
    pub fn metrics(&self) -> &telemetry::Metrics {
        &self.inner.metrics
    }

    pub(crate) fn live_cache(&self) -> &rul::LiveCache {
        &self.inner.live
    }

    pub(crate) fn jobs(&self) -> &JobRunner {
        &self.inner.jobs
    }

    /// Readiness: the database answers.
    ///
    /// # Errors
    /// [`AppError::Internal`] if it does not.
    pub async fn health(&self) -> Result<(), AppError> {
        self.inner.store.ping().await.map_err(AppError::from)
    }

    /// The motor, from the cache or the store.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn motor_entry(&self, motor_id: i64) -> Result<Arc<MotorEntry>, AppError> {
        if let Some(e) = self
            .inner
            .motors
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(&motor_id)
        {
            return Ok(e.clone());
        }
        let row = self
            .inner
            .store
            .get_motor(motor_id)
            .await?
            .ok_or_else(|| AppError::not_found("motor", motor_id))?;
        let entry = Arc::new(records::motor_entry(row)?);
        self.inner
            .motors
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .insert(motor_id, entry.clone());
        Ok(entry)
    }

    /// The motor, if it belongs to the caller's tenant: another tenant's motor answers
    /// [`AppError::NotFound`], exactly like an id that does not exist.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn motor_of(
        &self,
        caller: &Principal,
        motor_id: i64,
    ) -> Result<Arc<MotorEntry>, AppError> {
        let e = self.motor_entry(motor_id).await?;
        if e.tenant != caller.tenant {
            return Err(AppError::not_found("motor", motor_id));
        }
        Ok(e)
    }

    fn forget_motor(&self, motor_id: i64) {
        self.inner
            .motors
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&motor_id);
    }

    fn upload_lock(&self, motor_id: i64) -> Arc<tokio::sync::Mutex<()>> {
        self.inner
            .upload_locks
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(motor_id)
            .or_default()
            .clone()
    }
}
