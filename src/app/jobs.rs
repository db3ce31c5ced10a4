//! Durable prognosis jobs and the bounded worker pool that runs them.
//!
//! A job is a row in the database. The dispatcher claims the oldest queued job atomically
//! (see `Store::claim_next_job`) whenever a worker permit is free, runs the fit on a blocking thread,
//! streams progress back to the row, and finishes the row with the result. Cancellation is a
//! flag the fit sees at its next progress report. On shutdown the dispatcher stops claiming
//! and running fits are stopped and put back in the queue; after a crash, [`App::start`]
//! re-queues rows left `running`. The seed is fixed when the job is created, so a rerun
//! computes the same result, and a job only ever finishes once (the finishing `UPDATE`
//! requires `status = 'running'`).

use super::numerics::{self, PrognosisOutcome, PrognosisParams};
use super::{App, AppError, Principal, records};
use crate::core::prognosis::{Method, PrognosisReport};
pub use crate::store::JobStatus;
use serde::Deserialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, Semaphore, broadcast};
use tokio_util::sync::CancellationToken;

/// The request of `POST /v1/motors/{id}/prognoses` and gRPC `StartPrognosis`; every field
/// is optional.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"method": "pf", "samples": 2000, "seed": 7, "interval": 0.95}))]
pub struct PrognosisRequest {
    /// The fitter: `mcmc` (default), `pf`, `rpf` or `skpf`.
    pub method: Option<Method>,
    /// Posterior samples or particles (default 10000, 100..=100000).
    #[schema(minimum = 100, maximum = 100000)]
    pub samples: Option<u32>,
    /// Seed of every random number of the fit (default: drawn at creation and stored with
    /// the job, so a rerun is identical).
    pub seed: Option<u64>,
    /// Level of the predictive intervals (default 0.95), in (0, 1).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub interval: Option<f64>,
    /// Predict from this cycle (default: the last uploaded one).
    pub current_cycle: Option<u32>,
}

/// A prognosis job, typed.
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    /// Id.
    pub job_id: i64,
    /// Motor.
    pub motor_id: i64,
    /// Status.
    pub status: JobStatus,
    /// 0..1.
    pub progress: f64,
    /// Options with the seed fixed.
    pub params: PrognosisParams,
    /// The prognosis report (succeeded jobs).
    pub result: Option<Arc<PrognosisReport>>,
    /// Why it failed.
    pub error: Option<String>,
    /// Times a worker started it.
    pub attempts: i64,
    /// Cancellation requested.
    pub cancel_requested: bool,
    /// Creation time (RFC 3339).
    pub created_at: String,
    /// Last start.
    pub started_at: Option<String>,
    /// Finish time.
    pub finished_at: Option<String>,
}

impl PrognosisRequest {
    /// Validates and fills the defaults.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field.
    pub fn into_params(self) -> Result<PrognosisParams, AppError> {
        let method = self.method.unwrap_or(Method::Mcmc);
        let samples = self.samples.unwrap_or(10_000);
        if !(100..=100_000).contains(&samples) {
            return Err(AppError::invalid(
                "samples",
                format!("must be within 100..=100000, got {samples}"),
            ));
        }
        let interval = self.interval.unwrap_or(0.95);
        if !(interval > 0.0 && interval < 1.0) {
            return Err(AppError::invalid(
                "interval",
                format!("must be in (0, 1), got {interval}"),
            ));
        }
        let seed = self.seed.unwrap_or_else(fresh_seed);
        Ok(PrognosisParams {
            method,
            samples,
            seed,
            interval,
            current_cycle: self.current_cycle,
        })
    }
}

fn fresh_seed() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    // SplitMix64 finaliser: nearby clocks give unrelated seeds.
    let mut z = (nanos as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) >> 11 // keep it within 2^53 so JSON clients read it exactly
}

/// The worker pool and dispatcher.
pub struct JobRunner {
    workers: usize,
    capacity: u32,
    permits: Arc<Semaphore>,
    wake: Arc<Notify>,
    shutdown: CancellationToken,
    cancel_flags: Mutex<HashMap<i64, Arc<AtomicBool>>>,
    events: broadcast::Sender<i64>,
}

impl JobRunner {
    /// A runner with `workers` concurrent fits and a queue of `capacity` jobs.
    pub fn new(workers: usize, capacity: u32) -> Self {
        let workers = workers.max(1);
        Self {
            workers,
            capacity,
            permits: Arc::new(Semaphore::new(workers)),
            wake: Arc::new(Notify::new()),
            shutdown: CancellationToken::new(),
            cancel_flags: Mutex::new(HashMap::new()),
            events: broadcast::channel(1024).0,
        }
    }

    /// Starts the dispatcher task.
    pub fn start(&self, app: App) {
        let wake = self.wake.clone();
        let shutdown = self.shutdown.clone();
        let permits = self.permits.clone();
        tokio::spawn(async move {
            loop {
                loop {
                    if shutdown.is_cancelled() {
                        return;
                    }
                    let Ok(permit) = permits.clone().try_acquire_owned() else {
                        break;
                    };
                    match app.store().claim_next_job().await {
                        Ok(Some(job)) => {
                            let app = app.clone();
                            tokio::spawn(async move {
                                app.run_job(job).await;
                                drop(permit);
                                app.jobs().wake.notify_one();
                            });
                        }
                        Ok(None) => break,
                        Err(e) => {
                            tracing::error!(error = %e, "claiming a job failed");
                            break;
                        }
                    }
                }
                // Poll now and then as well: another process may have queued jobs.
                tokio::select! {
                    () = shutdown.cancelled() => return,
                    () = wake.notified() => {}
                    () = tokio::time::sleep(Duration::from_secs(2)) => {}
                }
            }
        });
    }

    /// Stops claiming, stops running fits (they are re-queued) and waits up to `grace`.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutdown.cancel();
        let all = u32::try_from(self.workers).unwrap_or(u32::MAX);
        if tokio::time::timeout(grace, self.permits.acquire_many(all))
            .await
            .is_err()
        {
            tracing::warn!(
                "jobs still running at shutdown; they will be re-queued at the next start"
            );
        }
    }

    /// Subscribes to job change events (the job id of every progress or status change).
    pub fn subscribe(&self) -> broadcast::Receiver<i64> {
        self.events.subscribe()
    }

    fn notify_change(&self, job_id: i64) {
        let _ = self.events.send(job_id);
    }
}

impl App {
    /// Queues a prognosis of a motor.
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`], [`AppError::Conflict`] (retired
    /// motor), [`AppError::Infeasible`] (no cycles yet), [`AppError::Busy`] (queue full).
    pub async fn start_prognosis(
        &self,
        caller: &Principal,
        motor_id: i64,
        request: PrognosisRequest,
    ) -> Result<Job, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        if entry.retired_at.is_some() {
            return Err(AppError::conflict(
                None,
                format!("motor {motor_id} is retired"),
            ));
        }
        let params = request.into_params()?;
        super::motors::check_job_work(
            self.config(),
            "samples",
            params.samples,
            entry.spec.cycle.samples(),
        )?;
        if self.store().last_cycle(motor_id).await?.is_none() {
            return Err(AppError::infeasible(format!(
                "motor {motor_id} has no cycles yet: upload cycles before a prognosis"
            )));
        }
        let value = records::encode(&params)?;
        let job = self
            .store()
            .create_job(motor_id, &value, self.jobs().capacity)
            .await?;
        self.jobs().wake.notify_one();
        self.jobs().notify_change(job.job_id);
        records::job(job)
    }

    /// One job.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn get_job(&self, caller: &Principal, job_id: i64) -> Result<Job, AppError> {
        let job = self
            .store()
            .get_job(job_id)
            .await?
            .ok_or_else(|| AppError::not_found("job", job_id))?;
        // A job belongs to its motor's tenant; another tenant's job is not found.
        self.motor_of(caller, job.motor_id)
            .await
            .map_err(|_| AppError::not_found("job", job_id))?;
        records::job(job)
    }

    /// Jobs of a motor, newest first.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn list_jobs(
        &self,
        caller: &Principal,
        motor_id: i64,
        limit: u32,
    ) -> Result<Vec<Job>, AppError> {
        super::motors::check_limit(limit)?;
        self.motor_of(caller, motor_id).await?;
        self.store()
            .list_jobs(motor_id, limit)
            .await?
            .into_iter()
            .map(records::job)
            .collect()
    }

    /// Cancels a queued or running job.
    ///
    /// # Errors
    /// [`AppError::NotFound`]; [`AppError::Conflict`] if the job already finished.
    pub async fn cancel_job(&self, caller: &Principal, job_id: i64) -> Result<Job, AppError> {
        let job = self.get_job(caller, job_id).await?;
        if job.status.is_terminal() {
            return Err(AppError::conflict(
                None,
                format!("job {job_id} already {}", job.status.as_str()),
            ));
        }
        let job = self
            .store()
            .cancel_job(job_id)
            .await?
            .ok_or_else(|| AppError::not_found("job", job_id))
            .and_then(records::job)?;
        // The job may have finished between the read above and the cancel: a cancel that
        // came too late is refused, never answered 200 on a job that then reads `succeeded`.
        if matches!(job.status, JobStatus::Succeeded | JobStatus::Failed) {
            return Err(AppError::conflict(
                None,
                format!("job {job_id} already {}", job.status.as_str()),
            ));
        }
        if let Some(flag) = self
            .jobs()
            .cancel_flags
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&job_id)
        {
            flag.store(true, Ordering::Relaxed);
        }
        self.jobs().notify_change(job_id);
        Ok(job)
    }

    /// Subscribes to job change events.
    pub fn job_events(&self) -> broadcast::Receiver<i64> {
        self.jobs().subscribe()
    }

    /// Cancelled when the server starts shutting down (long-lived streams end then).
    pub fn shutdown_signal(&self) -> CancellationToken {
        self.jobs().shutdown.clone()
    }

    async fn run_job(&self, job: crate::store::Job) {
        let job_id = job.job_id;
        tracing::info!(job_id, attempt = job.attempts, "job started");
        let cancel = Arc::new(AtomicBool::new(job.cancel_requested));
        self.jobs()
            .cancel_flags
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(job_id, cancel.clone());
        self.jobs().notify_change(job_id);
        let heartbeat = self.lease_heartbeat(job_id, cancel.clone());
        let timed_out = Arc::new(AtomicBool::new(false));
        let started = std::time::Instant::now();
        let outcome = self.execute(&job, cancel.clone(), timed_out.clone()).await;
        if let Some(h) = heartbeat {
            h.abort();
        }
        let status = match &outcome {
            Ok(PrognosisOutcome::Done { .. }) => "succeeded",
            Ok(PrognosisOutcome::Stopped) if cancel.load(Ordering::Relaxed) => "cancelled",
            Ok(PrognosisOutcome::Stopped) if timed_out.load(Ordering::Relaxed) => "failed",
            Ok(PrognosisOutcome::Stopped) => "requeued",
            Err(_) => "failed",
        };
        if let Ok(entry) = self.motor_entry(job.motor_id).await {
            self.metrics()
                .observe_job(&entry.tenant, status, started.elapsed().as_secs_f64());
        }
        self.jobs()
            .cancel_flags
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&job_id);
        let store = self.store();
        let written = match outcome {
            Ok(PrognosisOutcome::Done { report, posterior }) => match records::rul_docs(&report)
                .and_then(|r| Ok((r, records::encode(&posterior)?)))
            {
                // A cancel accepted while the fit ran wins over its result: the job ends
                // `cancelled` (succeed_job refuses a row with cancel_requested).
                Ok((docs, posterior_doc)) => match store
                    .succeed_job(&job, &posterior_doc, report.current_cycle, docs.as_doc())
                    .await
                {
                    Ok(true) => Ok(()),
                    Ok(false) => {
                        store
                            .finish_job(job_id, JobStatus::Cancelled, Some("cancelled by request"))
                            .await
                    }
                    Err(e) => Err(e),
                },
                Err(e) => {
                    tracing::error!(job_id, error = %e, "the prognosis does not serialise");
                    store
                        .finish_job(job_id, JobStatus::Failed, Some("internal error"))
                        .await
                }
            },
            Ok(PrognosisOutcome::Stopped) if cancel.load(Ordering::Relaxed) => {
                store
                    .finish_job(job_id, JobStatus::Cancelled, Some("cancelled by request"))
                    .await
            }
            Ok(PrognosisOutcome::Stopped) if timed_out.load(Ordering::Relaxed) => {
                let limit = self.config().job_timeout.as_secs_f64();
                store
                    .finish_job(
                        job_id,
                        JobStatus::Failed,
                        Some(&format!(
                            "the fit exceeded the job wall-time limit of {limit} s \
                             (serve --job-timeout-secs); use fewer samples"
                        )),
                    )
                    .await
            }
            // Stopped for a shutdown: back to the queue, to be rerun from the start.
            Ok(PrognosisOutcome::Stopped) => store.requeue_job(job_id).await,
            Err(e) => {
                if matches!(e, AppError::Internal(_)) {
                    tracing::error!(job_id, error = %e, "job failed");
                }
                store
                    .finish_job(job_id, JobStatus::Failed, Some(&e.public_message()))
                    .await
            }
        };
        if let Err(e) = written {
            tracing::error!(job_id, error = %e, "recording the job outcome failed; it will be re-queued at the next start");
        }
        tracing::info!(job_id, "job ended");
        self.jobs().notify_change(job_id);
    }

    /// With a store that leases claimed jobs (PostgreSQL, several replicas): renews the
    /// job's lease every third of it while the fit runs, so other replicas leave the job
    /// alone; a cancel accepted by another replica reaches the fit through the renewal. A
    /// lost lease (this replica paused longer than the lease and the job was re-queued)
    /// stops the fit; its writes are fenced off in the store anyway.
    fn lease_heartbeat(
        &self,
        job_id: i64,
        cancel: Arc<AtomicBool>,
    ) -> Option<tokio::task::JoinHandle<()>> {
        let lease = self.store().job_lease()?;
        let app = self.clone();
        Some(tokio::spawn(async move {
            let mut tick = tokio::time::interval(lease / 3);
            tick.tick().await;
            loop {
                tick.tick().await;
                match app.store().renew_job_lease(job_id).await {
                    Ok(Some(cancel_requested)) => {
                        if cancel_requested {
                            cancel.store(true, Ordering::Relaxed);
                        }
                    }
                    Ok(None) => {
                        tracing::warn!(job_id, "the job's lease was lost; stopping its fit");
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                    Err(e) => tracing::warn!(job_id, error = %e, "renewing the job lease failed"),
                }
            }
        }))
    }

    async fn execute(
        &self,
        job: &crate::store::Job,
        cancel: Arc<AtomicBool>,
        timed_out: Arc<AtomicBool>,
    ) -> Result<PrognosisOutcome, AppError> {
        let params = records::params(job.job_id, job.params.clone())?;
        let entry = self.motor_entry(job.motor_id).await?;
        let estimates = self
            .all_estimates(job.motor_id, params.current_cycle)
            .await?;
        let shutdown = self.jobs().shutdown.clone();
        let (tx, mut rx) = tokio::sync::watch::channel(0.0f64);
        // Progress writer: at most ~10 writes per second, whatever the fit reports.
        let app = self.clone();
        let job_id = job.job_id;
        let writer = tokio::spawn(async move {
            while rx.changed().await.is_ok() {
                let p = *rx.borrow_and_update();
                if let Err(e) = app.store().set_job_progress(job_id, p).await {
                    tracing::warn!(job_id, error = %e, "progress update failed");
                }
                app.jobs().notify_change(job_id);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        let deadline = std::time::Instant::now() + self.config().job_timeout;
        let result = tokio::task::spawn_blocking(move || {
            fault_hook_abort_in_job(&entry.spec.name);
            let progress = |p: f64| {
                let _ = tx.send(p);
                if std::time::Instant::now() > deadline {
                    timed_out.store(true, Ordering::Relaxed);
                    return false;
                }
                !(cancel.load(Ordering::Relaxed) || shutdown.is_cancelled())
            };
            numerics::run_prognosis(&entry.spec, &estimates, &params, &progress)
        })
        .await;
        let _ = writer.await;
        result?
    }
}

/// Test-only fault hook, compiled into debug builds only: when the environment variable
/// `MOTOR_PHM_FAULT_ABORT_IN_JOB` equals the motor's name, the process aborts inside the
/// job's worker thread, as a crashing fit would. `tests/crash.rs` uses it to check that a job
/// that keeps killing its worker fails with a reason after `--job-max-attempts`. A release
/// build ignores the variable.
fn fault_hook_abort_in_job(motor_name: &str) {
    if cfg!(debug_assertions)
        && std::env::var("MOTOR_PHM_FAULT_ABORT_IN_JOB").is_ok_and(|v| v == motor_name)
    {
        eprintln!("MOTOR_PHM_FAULT_ABORT_IN_JOB: aborting inside a job of motor {motor_name:?}");
        std::process::abort();
    }
}
