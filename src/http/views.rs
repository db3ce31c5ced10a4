//! JSON shapes of the REST answers. The OpenAPI schemas are derived from these types and
//! from the app's request types the handlers parse: nothing here exists only for the document.

use crate::app::jobs::Job;
use crate::app::numerics::{CycleEstimate, PrognosisParams};
use crate::app::rul::{LiveRul, RulView};
use crate::app::uploads::{CycleResult, EstimateItem};
use crate::app::{AutoPrognosis, MotorEntry};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::PrognosisReport;
use crate::core::spec::MotorSpec;
use crate::store::{Fleet, Labels};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;
use utoipa::ToSchema;

/// `GET /healthz` answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// Always `serving` (an unreachable database answers 500 instead).
    #[schema(example = "serving")]
    pub status: &'static str,
}

/// A fleet.
#[derive(Debug, Serialize, ToSchema)]
pub struct FleetView {
    /// Id.
    pub fleet_id: String,
    /// Labels.
    #[schema(value_type = BTreeMap<String, String>)]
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

/// `GET /v1/fleets` answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct FleetList {
    /// Fleets by id.
    pub items: Vec<FleetView>,
}

/// `PUT /v1/fleets/{fleet_id}` body (an empty body means no labels).
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"labels": {"site": "north", "line": "2"}}))]
pub struct FleetBody {
    /// Labels (replace the existing ones); keys 1-64 characters, string values.
    #[serde(default)]
    #[schema(value_type = BTreeMap<String, String>)]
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
    #[schema(value_type = BTreeMap<String, String>)]
    pub labels: Labels,
    /// Live-RUL options, if enabled.
    pub auto_prognosis: Option<AutoPrognosis>,
    /// Creation time (RFC 3339).
    pub created_at: String,
    /// Retirement time, if retired.
    pub retired_at: Option<String>,
    /// The MOTOR.json document, with its defaults filled in.
    pub spec: MotorSpec,
}

impl From<&MotorEntry> for MotorView {
    fn from(m: &MotorEntry) -> Self {
        Self {
            motor_id: m.motor_id,
            name: m.name.clone(),
            fleet: m.fleet.clone(),
            labels: m.labels.clone(),
            auto_prognosis: m.auto_prognosis.clone(),
            created_at: m.created_at.clone(),
            retired_at: m.retired_at.clone(),
            spec: m.spec.clone(),
        }
    }
}

/// A page of motors.
#[derive(Debug, Serialize, ToSchema)]
pub struct MotorPage {
    /// Motors, by id.
    pub items: Vec<MotorView>,
    /// Pass as `after` for the next page; `null` on the last page.
    pub next_after: Option<i64>,
}

/// Mean and standard deviation.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct MeanStdView {
    /// Mean (the parameter's unit: N·m/A, N·m or N·m·s/rad).
    pub mean: f64,
    /// Standard deviation (same unit).
    pub std: f64,
}

/// One cycle's health estimate: the CLI's per-cycle object.
#[derive(Debug, Serialize, ToSchema)]
pub struct EstimateView {
    /// Cycle index.
    pub cycle: u32,
    /// Health parameters (`torque_constant` N·m/A, `load_torque` N·m, `friction`
    /// N·m·s/rad) with std.
    pub health: BTreeMap<String, MeanStdView>,
    /// Performance S of the cycle (the motor's performance unit, e.g. N·m).
    pub performance: f64,
    /// Health index per parameter from the motor's latest prognosis:
    /// (h₀ − h)/(h₀ − h_threshold), 0 healthy, 1 failed. Absent before any prognosis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub health_index: Option<BTreeMap<String, f64>>,
    /// When the cycle was stored (RFC 3339, UTC, ms): its first upload's time for an
    /// identical re-upload.
    #[schema(format = DateTime, example = "2026-01-02T03:04:05.678Z")]
    pub received_at: String,
}

fn names<V: Clone>(m: &BTreeMap<HealthParameter, V>) -> BTreeMap<String, V> {
    m.iter()
        .map(|(k, v)| (k.as_str().to_owned(), v.clone()))
        .collect()
}

impl EstimateView {
    /// A stored or fresh estimate with its health indices, if any, and its receive time.
    pub fn new(
        cycle: u32,
        e: &CycleEstimate,
        health_index: Option<&BTreeMap<HealthParameter, f64>>,
        received_at: &str,
    ) -> Self {
        Self {
            cycle,
            health: e
                .health
                .iter()
                .map(|(k, v)| {
                    (
                        k.as_str().to_owned(),
                        MeanStdView {
                            mean: v.mean,
                            std: v.std,
                        },
                    )
                })
                .collect(),
            performance: e.performance,
            health_index: health_index.map(names),
            received_at: received_at.to_owned(),
        }
    }
}

impl From<&EstimateItem> for EstimateView {
    fn from(i: &EstimateItem) -> Self {
        Self::new(
            i.cycle,
            &i.estimate,
            i.health_index.as_ref(),
            &i.received_at,
        )
    }
}

/// `POST /v1/motors/{id}/cycles` JSON body: one cycle (an array of these uploads a batch).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"cycle": 0, "dt": 0.005, "voltage": [10.0, 10.0, 10.0], "current": [0.0, 0.41, 0.79], "speed": [0.0, 0.01, 0.05]}))]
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

impl From<crate::codec::cycle_json::CycleJson> for CycleBody {
    fn from(c: crate::codec::cycle_json::CycleJson) -> Self {
        Self {
            cycle: c.cycle,
            dt: c.dt,
            voltage: c.voltage,
            current: c.current,
            speed: c.speed,
        }
    }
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
            estimate: EstimateView::new(r.cycle, &r.estimate, None, &r.received_at),
            created: r.created,
        }
    }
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
    /// Pass as `after` for the next page; `null` on the last page.
    pub next_after: Option<u32>,
}

/// Answer of `POST /v1/motors/{id}/prognoses`.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobCreated {
    /// The job.
    pub job_id: i64,
    /// `queued`.
    #[schema(example = "queued")]
    pub status: &'static str,
}

/// A job.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobView {
    /// Id.
    pub job_id: i64,
    /// Motor.
    pub motor_id: i64,
    /// `queued`, `running`, `succeeded`, `failed` or `cancelled`.
    pub status: &'static str,
    /// 0..1.
    pub progress: f64,
    /// Options with the seed fixed.
    pub params: PrognosisParams,
    /// The CLI's prognosis document (succeeded jobs).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<PrognosisReport>)]
    pub result: Option<Arc<PrognosisReport>>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Times a worker started it (> 1 after a restart).
    pub attempts: i64,
    /// Cancellation requested.
    pub cancel_requested: bool,
    /// Creation time (RFC 3339).
    pub created_at: String,
    /// Last start (RFC 3339).
    pub started_at: Option<String>,
    /// Finish time (RFC 3339).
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

/// `full`: the tag of [`RulFullList`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FullView {
    /// The full view.
    Full,
}

/// `GET /v1/rul?view=full` answer: the latest prognosis documents, most urgent first.
#[derive(Debug, Serialize, ToSchema)]
pub struct RulFullList {
    /// `full`.
    pub view: FullView,
    /// Ordered by the lower bound of the system RUL (beyond the horizon last).
    pub items: Vec<RulView>,
}

/// The JSON body of `POST /v1/motors/{id}/cycles`: one cycle, or a batch as an array.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum CycleUpload {
    /// One cycle (answered with [`SingleUpload`]).
    One(CycleBody),
    /// A batch, stored in one transaction (answered with [`BatchUpload`]).
    Batch(Vec<CycleBody>),
}

/// The answer of `GET /v1/rul` and `GET /v1/fleets/{id}/rul`, by `view`.
#[derive(Debug, Serialize, ToSchema)]
#[serde(untagged)]
pub enum RulList {
    /// `view=summary` (the default).
    Summary(super::dashboard::RulSummaryPage),
    /// `view=full`.
    Full(RulFullList),
}

/// The body of a `POST` that takes no options (`…/retire`, `…/cancel`): empty, or `{}`. The
/// content type is still required (`application/json`), as on every state-changing request.
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({}))]
pub struct NoOptions {}

/// The answer of `POST /v1/motors/{id}/cycles`: [`SingleUpload`] for one JSON cycle,
/// [`BatchUpload`] for a JSON array or a CSV.
#[derive(Debug, Serialize, ToSchema)]
#[serde(untagged)]
pub enum UploadAnswer {
    /// One JSON cycle.
    Single(SingleUpload),
    /// A JSON array or a CSV.
    Batch(BatchUpload),
}
