//! JSON shapes of the REST API (also the OpenAPI schemas).

use crate::app::MotorEntry;
use crate::app::numerics::{CycleEstimate, MeanStd};
use crate::app::uploads::CycleResult;
use crate::store::{Fleet, Job, Labels, Motor};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use utoipa::ToSchema;

/// A fleet.
#[derive(Debug, Serialize, ToSchema)]
pub struct FleetView {
    /// Id.
    pub fleet_id: String,
    /// Labels.
    pub labels: Labels,
    /// Motors in the fleet (retired included).
    pub motors: i64,
    /// Creation time (RFC 3339).
    pub created_at: String,
}

impl From<Fleet> for FleetView {
    fn from(f: Fleet) -> Self {
        Self {
            fleet_id: f.fleet_id,
            labels: f.labels,
            motors: f.motors,
            created_at: f.created_at,
        }
    }
}

/// `PUT /v1/fleets/{fleet_id}` body.
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FleetBody {
    /// Labels (replaces the existing ones).
    #[serde(default)]
    pub labels: Labels,
}

/// A motor.
#[derive(Debug, Serialize, ToSchema)]
pub struct MotorView {
    /// Id.
    pub motor_id: i64,
    /// Name (from the spec).
    pub name: String,
    /// Fleet.
    pub fleet: Option<String>,
    /// Labels.
    pub labels: Labels,
    /// Live-RUL options, if enabled.
    #[schema(value_type = Option<Object>)]
    pub auto_prognosis: Option<Value>,
    /// Creation time (RFC 3339).
    pub created_at: String,
    /// Retirement time, if retired.
    pub retired_at: Option<String>,
    /// The MOTOR.json document.
    #[schema(value_type = Object)]
    pub spec: Value,
}

impl From<&Motor> for MotorView {
    fn from(m: &Motor) -> Self {
        Self {
            motor_id: m.motor_id,
            name: m.name.clone(),
            fleet: m.fleet_id.clone(),
            labels: m.labels.clone(),
            auto_prognosis: m.auto_prognosis.clone(),
            created_at: m.created_at.clone(),
            retired_at: m.retired_at.clone(),
            spec: m.spec.clone(),
        }
    }
}

impl From<&MotorEntry> for MotorView {
    fn from(e: &MotorEntry) -> Self {
        Self::from(&e.row)
    }
}

/// A page of motors.
#[derive(Debug, Serialize, ToSchema)]
pub struct MotorPage {
    /// Motors, by id.
    pub items: Vec<MotorView>,
    /// Pass as `after` for the next page; absent on the last page.
    pub next_after: Option<i64>,
}

/// Mean and standard deviation.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct MeanStdView {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

/// One cycle's health estimate: the CLI's per-cycle object.
#[derive(Debug, Serialize, ToSchema)]
pub struct EstimateView {
    /// Cycle index.
    pub cycle: u32,
    /// Health parameters (`torque_constant`, `load_torque`, `friction`) with std.
    pub health: BTreeMap<String, MeanStdView>,
    /// Performance S of the cycle.
    pub performance: f64,
    /// Health index per parameter from the motor's latest prognosis:
    /// (h₀ − h)/(h₀ − h_threshold), 0 healthy, 1 failed. Absent before any prognosis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub health_index: Option<BTreeMap<String, f64>>,
}

fn health_of(
    h: &BTreeMap<crate::core::physics::HealthParameter, MeanStd>,
) -> BTreeMap<String, MeanStdView> {
    h.iter()
        .map(|(k, v)| {
            (
                k.as_str().to_owned(),
                MeanStdView {
                    mean: v.mean,
                    std: v.std,
                },
            )
        })
        .collect()
}

impl EstimateView {
    /// From a stored estimate, with health indices from `components` (initial, threshold).
    pub fn new(
        cycle: u32,
        e: &CycleEstimate,
        components: Option<&BTreeMap<String, (f64, f64)>>,
    ) -> Self {
        let health_index = components.map(|c| {
            e.health
                .iter()
                .filter_map(|(p, v)| {
                    let (h0, thr) = c.get(p.as_str())?;
                    let d = h0 - thr;
                    (d.abs() > 0.0).then(|| (p.as_str().to_owned(), (h0 - v.mean) / d))
                })
                .collect()
        });
        Self {
            cycle,
            health: health_of(&e.health),
            performance: e.performance,
            health_index,
        }
    }
}

/// `POST /v1/motors/{id}/cycles` JSON body: one cycle.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CycleBody {
    /// Cycle index (≥ 0). Cycles may arrive in any order.
    pub cycle: u32,
    /// Sample period (s), > 0.
    pub dt: f64,
    /// Voltage samples (V).
    pub voltage: Vec<f64>,
    /// Current samples (A).
    pub current: Vec<f64>,
    /// Speed samples (rad/s).
    pub speed: Vec<f64>,
}

/// Result of one uploaded cycle.
#[derive(Debug, Serialize, ToSchema)]
pub struct UploadedCycle {
    /// The estimate.
    #[serde(flatten)]
    pub estimate: EstimateView,
    /// False for an identical re-upload (no-op; the stored estimate is returned).
    pub created: bool,
}

impl From<&CycleResult> for UploadedCycle {
    fn from(r: &CycleResult) -> Self {
        Self {
            estimate: EstimateView::new(r.cycle, &r.estimate, None),
            created: r.created,
        }
    }
}

/// A live-RUL refresh carried by an upload answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct LiveRul {
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// System RUL.
    #[schema(value_type = Object)]
    pub system_rul: Value,
    /// System EOL.
    #[schema(value_type = Object)]
    pub system_eol: Value,
}

/// Answer of a single-cycle JSON upload.
#[derive(Debug, Serialize, ToSchema)]
pub struct SingleUpload {
    /// The cycle.
    #[serde(flatten)]
    pub cycle: UploadedCycle,
    /// Fresh live RUL (motors with `auto_prognosis`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rul: Option<LiveRul>,
}

/// Answer of a batch upload (CSV or JSON array).
#[derive(Debug, Serialize, ToSchema)]
pub struct BatchUpload {
    /// Per cycle, in upload order.
    pub cycles: Vec<UploadedCycle>,
    /// Cycles stored by this upload.
    pub created: usize,
    /// Identical re-uploads (no-ops).
    pub unchanged: usize,
    /// Fresh live RUL (motors with `auto_prognosis`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rul: Option<LiveRul>,
}

/// A page of estimates.
#[derive(Debug, Serialize, ToSchema)]
pub struct EstimatePage {
    /// Estimates, by cycle.
    pub items: Vec<EstimateView>,
    /// Pass as `after` for the next page; absent on the last page.
    pub next_after: Option<u32>,
}

/// `POST /v1/motors/{id}/prognoses` body; every field is optional.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
pub struct PrognosisBody {
    /// `mcmc` (default), `pf`, `rpf`, `skpf`.
    pub method: Option<String>,
    /// Posterior samples (default 10000).
    pub samples: Option<u32>,
    /// Seed (default: drawn and stored with the job).
    pub seed: Option<u64>,
    /// Interval level (default 0.95).
    pub interval: Option<f64>,
    /// Predict from this cycle (default: the last uploaded).
    pub current_cycle: Option<u32>,
}

/// Answer of `POST /v1/motors/{id}/prognoses`.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobCreated {
    /// The job.
    pub job_id: i64,
    /// `queued`.
    pub status: &'static str,
}

/// A job.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobView {
    /// Id.
    pub job_id: i64,
    /// Motor.
    pub motor_id: i64,
    /// `queued`, `running`, `succeeded`, `failed`, `cancelled`.
    pub status: &'static str,
    /// 0..1.
    pub progress: f64,
    /// Options with the seed fixed.
    #[schema(value_type = Object)]
    pub params: Value,
    /// The CLI's prognosis document (succeeded jobs).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub result: Option<Value>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Times a worker started it (> 1 after a restart).
    pub attempts: i64,
    /// Cancellation requested.
    pub cancel_requested: bool,
    /// Creation time.
    pub created_at: String,
    /// Last start.
    pub started_at: Option<String>,
    /// Finish time.
    pub finished_at: Option<String>,
}

impl From<Job> for JobView {
    fn from(j: Job) -> Self {
        Self {
            job_id: j.job_id,
            motor_id: j.motor_id,
            status: j.status.as_str(),
            progress: j.progress,
            params: j.params,
            result: j.result,
            error: j.error,
            attempts: j.attempts,
            cancel_requested: j.cancel_requested,
            created_at: j.created_at,
            started_at: j.started_at,
            finished_at: j.finished_at,
        }
    }
}

/// A list of jobs.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobList {
    /// Newest first.
    pub items: Vec<JobView>,
}

/// A motor's latest prognosis.
#[derive(Debug, Serialize, ToSchema)]
#[allow(dead_code)]
pub struct RulDoc {
    /// Motor.
    pub motor_id: i64,
    /// Name.
    pub name: String,
    /// Fleet.
    pub fleet: Option<String>,
    /// `job` or `live`.
    pub source: String,
    /// Job that computed it.
    pub job_id: Option<i64>,
    /// Cycle it was computed at.
    pub computed_at_cycle: u32,
    /// Last uploaded cycle.
    pub last_cycle: Option<u32>,
    /// Cycles since.
    pub age_cycles: u32,
    /// System RUL {median, lower, upper}.
    #[schema(value_type = Object)]
    pub system_rul: Value,
    /// System EOL {median, lower, upper}.
    #[schema(value_type = Object)]
    pub system_eol: Value,
    /// When it was written.
    pub updated_at: String,
    /// The full prognosis document.
    #[schema(value_type = Object)]
    pub result: Value,
}

/// A RUL list, most urgent first.
#[derive(Debug, Serialize, ToSchema)]
#[allow(dead_code)]
pub struct RulList {
    /// Ordered by the lower bound of the system RUL.
    pub items: Vec<RulDoc>,
}

/// `POST /v1/motors/{id}/what-if` body.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
pub struct WhatIfBody {
    /// Health parameters whose components are replaced.
    pub replace: Vec<String>,
    /// `frozen` (default) or `restart`.
    pub mode: Option<String>,
    /// Replacement cycle (default: the fit's current cycle).
    pub at_cycle: Option<u32>,
}

/// `POST /v1/fleets/{id}/maintenance-plan` body.
#[derive(Debug, Deserialize, ToSchema)]
#[allow(dead_code)]
pub struct PlanBody {
    /// Horizon (cycles).
    pub horizon: u32,
    /// Window length (cycles; default horizon/4).
    pub window: Option<u32>,
    /// Replacements per window.
    pub capacity: u32,
    /// Max probability of failure before service, in (0, 1).
    pub risk_tolerance: f64,
}
