//! Read models for dashboards and metrics: every motor with its last cycle and latest
//! prognosis in one query ([`super::Store::overview`]); job counts by status and the active
//! jobs are in the jobs section of each backend.

use super::Labels;
use serde_json::Value;

/// A motor's latest prognosis as the overview reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct OverviewRul {
    /// `job` or `live`.
    pub source: String,
    /// Job that computed it (job results).
    pub job_id: Option<i64>,
    /// Cycle the prognosis was computed at.
    pub current_cycle: u32,
    /// The prognosis summary (`rul_summary.summary`; the full document for a prognosis written
    /// before that table existed: it decodes into the same summary).
    pub summary: Value,
    /// The full prognosis document ([`super::Store::overview_motor`] only).
    pub result: Option<Value>,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// Seconds since it was written (by the database clock).
    pub age_seconds: f64,
}

/// One motor of the overview.
#[derive(Clone, Debug, PartialEq)]
pub struct OverviewRow {
    /// Id.
    pub motor_id: i64,
    /// Fleet.
    pub fleet_id: Option<String>,
    /// Name.
    pub name: String,
    /// The motor's own labels.
    pub labels: Labels,
    /// Retired?
    pub retired: bool,
    /// Last cycle uploaded.
    pub last_cycle: Option<u32>,
    /// Cycles stored.
    pub cycles: i64,
    /// Latest prognosis.
    pub rul: Option<OverviewRul>,
}
