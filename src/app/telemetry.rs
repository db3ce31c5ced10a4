//! Prometheus metrics of the service (`GET /metrics`).
//!
//! Service metrics are observed as work happens (uploads, EKF runs, jobs); per-motor gauges
//! and job counts are read from the database at scrape time, so they are right after a
//! restart and for work done by another process on the same database. Names follow the
//! Prometheus conventions: a `motor_phm_` prefix, base units in the name (`_seconds`,
//! `_cycles`), `_total` on counters; the only labels are the motor id and small closed sets
//! (component, job status, motor status).

use super::{App, AppError};
use crate::store::MotorFilter;
use prometheus::{
    Encoder, GaugeVec, Histogram, HistogramOpts, HistogramVec, IntCounter, IntGauge, IntGaugeVec,
    Opts, Registry, TextEncoder,
};

/// The service's metric families.
pub struct Metrics {
    registry: Registry,
    /// Cycles stored (new cycles only; identical re-uploads are not counted).
    pub cycles_ingested: IntCounter,
    /// Wall time of one upload request (validation, EKF, storage, live-filter step).
    pub upload_seconds: Histogram,
    /// Wall time of the EKF on one cycle.
    pub estimate_seconds: Histogram,
    /// Wall time of a prognosis job run, by outcome.
    pub job_seconds: HistogramVec,
    motor_rul_median: GaugeVec,
    motor_rul_lower: GaugeVec,
    motor_rul_upper: GaugeVec,
    motor_health_index: GaugeVec,
    motor_last_cycle: GaugeVec,
    motor_age_cycles: GaugeVec,
    motor_age_seconds: GaugeVec,
    motor_status: IntGaugeVec,
    motors: IntGauge,
    jobs: IntGaugeVec,
    queue_depth: IntGauge,
}

fn gauge_vec(r: &Registry, name: &str, help: &str, labels: &[&str]) -> GaugeVec {
    let g = GaugeVec::new(Opts::new(name, help), labels).expect("valid metric");
    r.register(Box::new(g.clone())).expect("unique metric");
    g
}

impl Metrics {
    /// Registers every family in a fresh registry.
    ///
    /// # Panics
    /// Never: the names are fixed and distinct (a test scrapes them).
    pub fn new() -> Self {
        let r = Registry::new();
        let cycles_ingested = IntCounter::new(
            "motor_phm_cycles_ingested_total",
            "Cycles stored since the process started (identical re-uploads not counted).",
        )
        .expect("valid metric");
        r.register(Box::new(cycles_ingested.clone()))
            .expect("unique metric");
        let upload_seconds = Histogram::with_opts(
            HistogramOpts::new(
                "motor_phm_upload_duration_seconds",
                "Wall time of one cycle upload (validation, EKF, storage, live-filter step).",
            )
            .buckets(prometheus::exponential_buckets(0.0005, 2.0, 14).expect("buckets")),
        )
        .expect("valid metric");
        r.register(Box::new(upload_seconds.clone()))
            .expect("unique metric");
        let estimate_seconds = Histogram::with_opts(
            HistogramOpts::new(
                "motor_phm_estimate_duration_seconds",
                "Wall time of the health estimator (EKF) on one cycle.",
            )
            .buckets(prometheus::exponential_buckets(0.00001, 2.0, 14).expect("buckets")),
        )
        .expect("valid metric");
        r.register(Box::new(estimate_seconds.clone()))
            .expect("unique metric");
        let job_seconds = HistogramVec::new(
            HistogramOpts::new(
                "motor_phm_job_duration_seconds",
                "Wall time of one prognosis job run, by outcome.",
            )
            .buckets(prometheus::exponential_buckets(0.05, 2.0, 12).expect("buckets")),
            &["status"],
        )
        .expect("valid metric");
        r.register(Box::new(job_seconds.clone()))
            .expect("unique metric");
        let motor_status = IntGaugeVec::new(
            Opts::new(
                "motor_phm_motor_status",
                "1 for the motor's current status (failed, due, healthy, no_prognosis).",
            ),
            &["motor", "status"],
        )
        .expect("valid metric");
        r.register(Box::new(motor_status.clone()))
            .expect("unique metric");
        let motors = IntGauge::new("motor_phm_motors", "Active (not retired) motors.")
            .expect("valid metric");
        r.register(Box::new(motors.clone())).expect("unique metric");
        let jobs = IntGaugeVec::new(
            Opts::new(
                "motor_phm_jobs",
                "Prognosis jobs in the database, by status.",
            ),
            &["status"],
        )
        .expect("valid metric");
        r.register(Box::new(jobs.clone())).expect("unique metric");
        let queue_depth = IntGauge::new(
            "motor_phm_job_queue_depth",
            "Queued prognosis jobs waiting for a worker.",
        )
        .expect("valid metric");
        r.register(Box::new(queue_depth.clone()))
            .expect("unique metric");
        Self {
            motor_rul_median: gauge_vec(
                &r,
                "motor_phm_motor_rul_median_cycles",
                "Median system RUL of the latest prognosis, from the cycle it was made at (+Inf: beyond the search horizon).",
                &["motor"],
            ),
            motor_rul_lower: gauge_vec(
                &r,
                "motor_phm_motor_rul_lower_cycles",
                "Lower bound of the system RUL interval of the latest prognosis.",
                &["motor"],
            ),
            motor_rul_upper: gauge_vec(
                &r,
                "motor_phm_motor_rul_upper_cycles",
                "Upper bound of the system RUL interval of the latest prognosis.",
                &["motor"],
            ),
            motor_health_index: gauge_vec(
                &r,
                "motor_phm_motor_health_index_ratio",
                "Health index HI = (h0 - h_now)/(h0 - h_threshold) per component: 0 healthy, 1 failed.",
                &["motor", "component"],
            ),
            motor_last_cycle: gauge_vec(
                &r,
                "motor_phm_motor_last_cycle",
                "Index of the motor's last uploaded cycle.",
                &["motor"],
            ),
            motor_age_cycles: gauge_vec(
                &r,
                "motor_phm_motor_prognosis_age_cycles",
                "Cycles uploaded since the latest prognosis was made.",
                &["motor"],
            ),
            motor_age_seconds: gauge_vec(
                &r,
                "motor_phm_motor_prognosis_age_seconds",
                "Seconds since the latest prognosis was written.",
                &["motor"],
            ),
            registry: r,
            cycles_ingested,
            upload_seconds,
            estimate_seconds,
            job_seconds,
            motor_status,
            motors,
            jobs,
            queue_depth,
        }
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl App {
    /// The metrics in the Prometheus text exposition format (version 0.0.4).
    ///
    /// # Errors
    /// Database errors.
    pub async fn render_metrics(&self) -> Result<String, AppError> {
        let m = self.metrics();
        let overview = self.fleet_overview(&MotorFilter::default()).await?;
        let counts = self.store().job_counts().await?;
        for g in [
            &m.motor_rul_median,
            &m.motor_rul_lower,
            &m.motor_rul_upper,
            &m.motor_health_index,
            &m.motor_last_cycle,
            &m.motor_age_cycles,
            &m.motor_age_seconds,
        ] {
            // Retired or deleted motors disappear from the scrape.
            g.reset();
        }
        m.motor_status.reset();
        m.motors
            .set(i64::try_from(overview.len()).unwrap_or(i64::MAX));
        let bound = |v: Option<u32>| v.map_or(f64::INFINITY, f64::from);
        for o in &overview {
            let id = o.motor_id.to_string();
            let id = id.as_str();
            m.motor_status
                .with_label_values(&[id, o.status.as_str()])
                .set(1);
            if let Some(c) = o.last_cycle {
                m.motor_last_cycle
                    .with_label_values(&[id])
                    .set(f64::from(c));
            }
            let Some(p) = &o.prognosis else {
                continue;
            };
            let rul = p.system_rul();
            m.motor_rul_median
                .with_label_values(&[id])
                .set(bound(rul.median));
            m.motor_rul_lower
                .with_label_values(&[id])
                .set(bound(rul.lower));
            m.motor_rul_upper
                .with_label_values(&[id])
                .set(bound(rul.upper));
            m.motor_age_cycles
                .with_label_values(&[id])
                .set(f64::from(p.age_cycles));
            m.motor_age_seconds
                .with_label_values(&[id])
                .set(p.age_seconds);
            for (param, hi) in p.health_index() {
                if let Some(hi) = hi.filter(|v| v.is_finite()) {
                    m.motor_health_index
                        .with_label_values(&[id, param.as_str()])
                        .set(hi);
                }
            }
        }
        for (status, n) in counts {
            m.jobs.with_label_values(&[status.as_str()]).set(n);
            if status == crate::store::JobStatus::Queued {
                m.queue_depth.set(n);
            }
        }
        let mut out = Vec::new();
        TextEncoder::new()
            .encode(&m.registry.gather(), &mut out)
            .map_err(AppError::internal)?;
        String::from_utf8(out).map_err(AppError::internal)
    }
}
