//! Prometheus metrics of the service (`GET /metrics`), per tenant.
//!
//! Service metrics are observed as work happens (uploads, EKF runs, jobs) in one process-wide
//! registry, each series labelled with the tenant it worked for; per-motor gauges and job
//! counts are read from the database at scrape time (so they are right after a restart and
//! for work done by another process on the same database) into a registry of that scrape
//! alone, so two tenants scraping at once never see each other's values.
//!
//! A scrape shows the caller's tenant only (an admin token chooses one with `x-tenant`): the
//! tenant-labelled series of other tenants are left out. The one family without a tenant is
//! `motor_phm_job_queue_depth`, the queue of the worker pool every tenant shares.
//!
//! Names follow the Prometheus conventions: a `motor_phm_` prefix, base units in the name
//! (`_seconds`, `_cycles`), `_total` on counters; the only labels are the tenant, the motor id
//! and small closed sets (component, job status, motor status).

use super::{App, AppError, Principal};
use crate::store::MotorFilter;
use prometheus::proto::MetricFamily;
use prometheus::{
    Encoder, GaugeVec, Histogram, HistogramOpts, HistogramVec, IntCounterVec, IntGauge,
    IntGaugeVec, Opts, Registry, TextEncoder,
};

/// The label that scopes a series to a tenant.
const TENANT: &str = "tenant";

/// The service's process-wide metric families (counters and histograms), by tenant.
pub struct Metrics {
    registry: Registry,
    /// Cycles stored (new cycles only; identical re-uploads are not counted).
    cycles_ingested: IntCounterVec,
    /// Wall time of one upload request (validation, EKF, storage, live-filter step).
    upload_seconds: HistogramVec,
    /// Wall time of the EKF on one cycle.
    estimate_seconds: HistogramVec,
    /// Wall time of a prognosis job run, by outcome.
    job_seconds: HistogramVec,
}

fn register<T: prometheus::core::Collector + Clone + 'static>(r: &Registry, c: T) -> T {
    r.register(Box::new(c.clone())).expect("unique metric");
    c
}

fn gauge_vec(r: &Registry, name: &str, help: &str, labels: &[&str]) -> GaugeVec {
    register(
        r,
        GaugeVec::new(Opts::new(name, help), labels).expect("valid metric"),
    )
}

fn histogram_vec(
    r: &Registry,
    name: &str,
    help: &str,
    buckets: Vec<f64>,
    labels: &[&str],
) -> HistogramVec {
    register(
        r,
        HistogramVec::new(HistogramOpts::new(name, help).buckets(buckets), labels)
            .expect("valid metric"),
    )
}

impl Metrics {
    /// Registers every family in a fresh registry.
    ///
    /// # Panics
    /// Never: the names are fixed and distinct (a test scrapes them).
    pub fn new() -> Self {
        let r = Registry::new();
        let buckets = |start, n| prometheus::exponential_buckets(start, 2.0, n).expect("buckets");
        Self {
            cycles_ingested: register(
                &r,
                IntCounterVec::new(
                    Opts::new(
                        "motor_phm_cycles_ingested_total",
                        "Cycles stored since the process started (identical re-uploads not counted).",
                    ),
                    &[TENANT],
                )
                .expect("valid metric"),
            ),
            upload_seconds: histogram_vec(
                &r,
                "motor_phm_upload_duration_seconds",
                "Wall time of one cycle upload (validation, EKF, storage, live-filter step).",
                buckets(0.0005, 14),
                &[TENANT],
            ),
            estimate_seconds: histogram_vec(
                &r,
                "motor_phm_estimate_duration_seconds",
                "Wall time of the health estimator (EKF) on one cycle.",
                buckets(0.00001, 14),
                &[TENANT],
            ),
            job_seconds: histogram_vec(
                &r,
                "motor_phm_job_duration_seconds",
                "Wall time of one prognosis job run, by outcome (requeued: stopped by a shutdown).",
                buckets(0.05, 12),
                &[TENANT, "status"],
            ),
            registry: r,
        }
    }

    /// Records one upload request of `tenant`: its wall time and the cycles it stored.
    pub fn observe_upload(&self, tenant: &str, seconds: f64, created: u64) {
        self.upload_seconds
            .with_label_values(&[tenant])
            .observe(seconds);
        self.cycles_ingested
            .with_label_values(&[tenant])
            .inc_by(created);
    }

    /// The EKF-duration histogram of `tenant` (cheap to clone into a blocking task).
    pub fn estimate_timer(&self, tenant: &str) -> Histogram {
        self.estimate_seconds.with_label_values(&[tenant])
    }

    /// Records one run of a prognosis job of `tenant` that ended with `status`.
    pub fn observe_job(&self, tenant: &str, status: &str, seconds: f64) {
        self.job_seconds
            .with_label_values(&[tenant, status])
            .observe(seconds);
    }

    /// The process-wide families as the tenant sees them: its own series, so that a counter
    /// reads 0 before its first event instead of being absent; every other tenant's left out.
    fn gather_for(&self, tenant: &str) -> Vec<MetricFamily> {
        // Create the tenant's series of the unconditional families.
        self.cycles_ingested.with_label_values(&[tenant]);
        self.upload_seconds.with_label_values(&[tenant]);
        self.estimate_seconds.with_label_values(&[tenant]);
        only_tenant(self.registry.gather(), tenant)
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

/// Keeps, in each family, the series of `tenant` and those without a tenant label; drops
/// families left empty (the text encoder refuses them).
fn only_tenant(families: Vec<MetricFamily>, tenant: &str) -> Vec<MetricFamily> {
    families
        .into_iter()
        .filter_map(|mut f| {
            f.mut_metric().retain(|m| {
                m.get_label()
                    .iter()
                    .all(|l| l.name() != TENANT || l.value() == tenant)
            });
            (!f.get_metric().is_empty()).then_some(f)
        })
        .collect()
}

/// The gauges of one scrape, read from the database for one tenant.
struct Scrape {
    registry: Registry,
    motor_rul_median: GaugeVec,
    motor_rul_lower: GaugeVec,
    motor_rul_upper: GaugeVec,
    motor_health_index: GaugeVec,
    motor_last_cycle: GaugeVec,
    motor_age_cycles: GaugeVec,
    motor_age_seconds: GaugeVec,
    motor_status: IntGaugeVec,
    motors: IntGaugeVec,
    jobs: IntGaugeVec,
    queue_depth: IntGauge,
}

impl Scrape {
    fn new() -> Self {
        let r = Registry::new();
        let motor = &[TENANT, "motor"];
        Self {
            motor_rul_median: gauge_vec(
                &r,
                "motor_phm_motor_rul_median_cycles",
                "Median system RUL of the latest prognosis, from the cycle it was made at (+Inf: beyond the search horizon).",
                motor,
            ),
            motor_rul_lower: gauge_vec(
                &r,
                "motor_phm_motor_rul_lower_cycles",
                "Lower bound of the system RUL interval of the latest prognosis.",
                motor,
            ),
            motor_rul_upper: gauge_vec(
                &r,
                "motor_phm_motor_rul_upper_cycles",
                "Upper bound of the system RUL interval of the latest prognosis.",
                motor,
            ),
            motor_health_index: gauge_vec(
                &r,
                "motor_phm_motor_health_index_ratio",
                "Health index HI = (h0 - h_now)/(h0 - h_threshold) per component: 0 healthy, 1 failed.",
                &[TENANT, "motor", "component"],
            ),
            motor_last_cycle: gauge_vec(
                &r,
                "motor_phm_motor_last_cycle",
                "Index of the motor's last uploaded cycle.",
                motor,
            ),
            motor_age_cycles: gauge_vec(
                &r,
                "motor_phm_motor_prognosis_age_cycles",
                "Cycles uploaded since the latest prognosis was made.",
                motor,
            ),
            motor_age_seconds: gauge_vec(
                &r,
                "motor_phm_motor_prognosis_age_seconds",
                "Seconds since the latest prognosis was written.",
                motor,
            ),
            motor_status: register(
                &r,
                IntGaugeVec::new(
                    Opts::new(
                        "motor_phm_motor_status",
                        "1 for the motor's current status (failed, due, healthy, no_prognosis).",
                    ),
                    &[TENANT, "motor", "status"],
                )
                .expect("valid metric"),
            ),
            motors: register(
                &r,
                IntGaugeVec::new(
                    Opts::new("motor_phm_motors", "Active (not retired) motors."),
                    &[TENANT],
                )
                .expect("valid metric"),
            ),
            jobs: register(
                &r,
                IntGaugeVec::new(
                    Opts::new(
                        "motor_phm_jobs",
                        "Prognosis jobs of the tenant's motors in the database, by status.",
                    ),
                    &[TENANT, "status"],
                )
                .expect("valid metric"),
            ),
            queue_depth: register(
                &r,
                IntGauge::new(
                    "motor_phm_job_queue_depth",
                    "Queued prognosis jobs of all tenants waiting for the shared worker pool.",
                )
                .expect("valid metric"),
            ),
            registry: r,
        }
    }
}

impl App {
    /// The metrics of the caller's tenant in the Prometheus text exposition format (version
    /// 0.0.4).
    ///
    /// # Errors
    /// Database errors.
    pub async fn render_metrics(&self, caller: &Principal) -> Result<String, AppError> {
        let tenant = caller.tenant.as_str();
        let overview = self.fleet_overview(caller, &MotorFilter::default()).await?;
        let counts = self.store().job_counts(Some(tenant)).await?;
        let queued_all = self
            .store()
            .job_counts(None)
            .await?
            .into_iter()
            .find(|(s, _)| *s == crate::store::JobStatus::Queued)
            .map_or(0, |(_, n)| n);
        let s = Scrape::new();
        s.motors
            .with_label_values(&[tenant])
            .set(i64::try_from(overview.len()).unwrap_or(i64::MAX));
        let bound = |v: Option<u32>| v.map_or(f64::INFINITY, f64::from);
        for o in &overview {
            let id = o.motor_id.to_string();
            let m = [tenant, id.as_str()];
            s.motor_status
                .with_label_values(&[tenant, id.as_str(), o.status.as_str()])
                .set(1);
            if let Some(c) = o.last_cycle {
                s.motor_last_cycle.with_label_values(&m).set(f64::from(c));
            }
            let Some(p) = &o.prognosis else {
                continue;
            };
            let rul = p.system_rul();
            s.motor_rul_median
                .with_label_values(&m)
                .set(bound(rul.median));
            s.motor_rul_lower
                .with_label_values(&m)
                .set(bound(rul.lower));
            s.motor_rul_upper
                .with_label_values(&m)
                .set(bound(rul.upper));
            s.motor_age_cycles
                .with_label_values(&m)
                .set(f64::from(p.age_cycles));
            s.motor_age_seconds.with_label_values(&m).set(p.age_seconds);
            for (param, hi) in p.health_index() {
                if let Some(hi) = hi.filter(|v| v.is_finite()) {
                    s.motor_health_index
                        .with_label_values(&[tenant, id.as_str(), param.as_str()])
                        .set(hi);
                }
            }
        }
        for (status, n) in counts {
            s.jobs.with_label_values(&[tenant, status.as_str()]).set(n);
        }
        s.queue_depth.set(queued_all);

        let mut families = self.metrics().gather_for(tenant);
        families.extend(only_tenant(s.registry.gather(), tenant));
        families.sort_by(|a, b| a.name().cmp(b.name()));
        let mut out = Vec::new();
        TextEncoder::new()
            .encode(&families, &mut out)
            .map_err(AppError::internal)?;
        String::from_utf8(out).map_err(AppError::internal)
    }
}
