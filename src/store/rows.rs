//! Row types shared by both backends (`#[derive(sqlx::FromRow)]`, generic over the driver)
//! and their conversion into the domain records. Both schemas give each column the same Rust
//! type: ids, counts and cycle indices are 64-bit integers, numbers are f64 (SQLite REAL,
//! PostgreSQL DOUBLE PRECISION: the same IEEE-754 bits round-trip), JSON and timestamps are
//! text, samples are byte strings, flags are booleans (SQLite stores 0/1).

use super::overview::{OverviewRow, OverviewRul};
use super::{
    CycleSamples, Fleet, Job, JobStatus, LiveRecord, LiveVersion, Motor, MotorFilter, RiskKey,
    RulRecord, StoreError, StoredEstimate, cycle_u32, labels_match, parse_json, parse_labels,
};
use crate::core::estimate::CycleData;
use serde_json::Value;

#[derive(sqlx::FromRow)]
pub(crate) struct FleetRow {
    fleet_id: String,
    labels: String,
    created_at: String,
    motors: i64,
}

impl TryFrom<FleetRow> for Fleet {
    type Error = StoreError;
    fn try_from(r: FleetRow) -> Result<Self, StoreError> {
        Ok(Self {
            fleet_id: r.fleet_id,
            labels: parse_labels(&r.labels)?,
            created_at: r.created_at,
            motors: r.motors,
        })
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct MotorRow {
    motor_id: i64,
    tenant: String,
    fleet_id: Option<String>,
    name: String,
    spec: String,
    labels: String,
    auto_prognosis: Option<String>,
    created_at: String,
    retired_at: Option<String>,
}

impl TryFrom<MotorRow> for Motor {
    type Error = StoreError;
    fn try_from(r: MotorRow) -> Result<Self, StoreError> {
        Ok(Self {
            motor_id: r.motor_id,
            tenant: r.tenant,
            fleet_id: r.fleet_id,
            name: r.name,
            spec: parse_json("motor.spec", &r.spec)?,
            labels: parse_labels(&r.labels)?,
            auto_prognosis: r
                .auto_prognosis
                .map(|s| parse_json("motor.auto_prognosis", &s))
                .transpose()?,
            created_at: r.created_at,
            retired_at: r.retired_at,
        })
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct JobRow {
    job_id: i64,
    motor_id: i64,
    status: String,
    progress: f64,
    params: String,
    result: Option<String>,
    error: Option<String>,
    attempts: i64,
    cancel_requested: bool,
    created_at: String,
    started_at: Option<String>,
    finished_at: Option<String>,
}

impl TryFrom<JobRow> for Job {
    type Error = StoreError;
    fn try_from(r: JobRow) -> Result<Self, StoreError> {
        Ok(Self {
            job_id: r.job_id,
            motor_id: r.motor_id,
            status: JobStatus::parse(&r.status).ok_or(StoreError::Corrupt {
                what: "job.status",
                reason: r.status,
            })?,
            progress: r.progress,
            params: parse_json("job.params", &r.params)?,
            result: r.result.map(|s| parse_json("job.result", &s)).transpose()?,
            error: r.error,
            attempts: r.attempts,
            cancel_requested: r.cancel_requested,
            created_at: r.created_at,
            started_at: r.started_at,
            finished_at: r.finished_at,
        })
    }
}

/// Converts rows, stopping at the first that does not decode.
pub(crate) fn convert<R, T: TryFrom<R, Error = StoreError>>(
    rows: Vec<R>,
) -> Result<Vec<T>, StoreError> {
    rows.into_iter().map(T::try_from).collect()
}

#[derive(sqlx::FromRow)]
pub(crate) struct RulRow {
    motor_id: i64,
    fleet_id: Option<String>,
    name: String,
    source: String,
    job_id: Option<i64>,
    current_cycle: i64,
    system_rul_lower: f64,
    result: String,
    last_cycle: Option<i64>,
    updated_at: String,
}

impl TryFrom<RulRow> for RulRecord {
    type Error = StoreError;
    fn try_from(r: RulRow) -> Result<Self, StoreError> {
        Ok(Self {
            motor_id: r.motor_id,
            fleet_id: r.fleet_id,
            name: r.name,
            source: r.source,
            job_id: r.job_id,
            current_cycle: cycle_u32(r.current_cycle)?,
            system_rul_lower: r.system_rul_lower,
            result: parse_json("rul.result", &r.result)?,
            last_cycle: r.last_cycle.map(cycle_u32).transpose()?,
            updated_at: r.updated_at,
        })
    }
}

/// A RUL row of the fleet list, with the labels its filter checks.
#[derive(sqlx::FromRow)]
pub(crate) struct RulListRow {
    #[sqlx(flatten)]
    pub rul: RulRow,
    pub labels: String,
    pub fleet_labels: String,
}

/// A stored cycle's samples and estimate, as a re-upload compares them.
#[derive(sqlx::FromRow)]
pub(crate) struct StoredCycleRow {
    pub dt: f64,
    pub voltage: Vec<u8>,
    pub current: Vec<u8>,
    pub speed: Vec<u8>,
    pub estimate: String,
    pub created_at: String,
}

impl StoredCycleRow {
    /// Same samples and the same dt, bit for bit.
    pub fn same_samples(&self, s: &CycleSamples) -> bool {
        self.dt.to_bits() == s.dt.to_bits()
            && self.voltage == s.voltage
            && self.current == s.current
            && self.speed == s.speed
    }

    /// The stored estimate.
    pub fn estimate(&self) -> Result<Value, StoreError> {
        parse_json("cycle.estimate", &self.estimate)
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct EstimateRow {
    cycle: i64,
    estimate: String,
    created_at: String,
}

impl TryFrom<EstimateRow> for StoredEstimate {
    type Error = StoreError;
    fn try_from(r: EstimateRow) -> Result<Self, StoreError> {
        Ok(Self {
            cycle: cycle_u32(r.cycle)?,
            estimate: parse_json("cycle.estimate", &r.estimate)?,
            received_at: r.created_at,
        })
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct CycleDataRow {
    cycle: i64,
    dt: f64,
    voltage: Vec<u8>,
    current: Vec<u8>,
    speed: Vec<u8>,
}

impl TryFrom<CycleDataRow> for (u32, CycleData) {
    type Error = StoreError;
    fn try_from(r: CycleDataRow) -> Result<Self, StoreError> {
        let decode = |what: &'static str, bytes: &[u8]| -> Result<Vec<f64>, StoreError> {
            super::blob::decode_f64s(bytes).ok_or(StoreError::Corrupt {
                what,
                reason: format!("{} bytes is not a whole number of f64", bytes.len()),
            })
        };
        Ok((
            cycle_u32(r.cycle)?,
            CycleData {
                dt: r.dt,
                voltage: decode("voltage", &r.voltage)?,
                current: decode("current", &r.current)?,
                speed: decode("speed", &r.speed)?,
            },
        ))
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct LiveRow {
    last_cycle: i64,
    state: Vec<u8>,
}

#[derive(sqlx::FromRow)]
pub(crate) struct LiveFoldRow {
    cycle: i64,
    entry: Vec<u8>,
}

impl LiveRow {
    /// The record, with its journal rows.
    pub(crate) fn record(self, journal: Vec<LiveFoldRow>) -> Result<LiveRecord, StoreError> {
        Ok(LiveRecord {
            checkpoint_cycle: cycle_u32(self.last_cycle)?,
            state: self.state,
            journal: journal
                .into_iter()
                .map(|j| Ok((cycle_u32(j.cycle)?, j.entry)))
                .collect::<Result<_, StoreError>>()?,
        })
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct LiveVersionRow {
    checkpoint_cycle: i64,
    last_cycle: i64,
    journal: i64,
}

impl TryFrom<LiveVersionRow> for LiveVersion {
    type Error = StoreError;
    fn try_from(r: LiveVersionRow) -> Result<Self, StoreError> {
        Ok(LiveVersion {
            checkpoint_cycle: cycle_u32(r.checkpoint_cycle)?,
            last_cycle: cycle_u32(r.last_cycle)?,
            journal: u64::try_from(r.journal).map_err(|_| StoreError::Corrupt {
                what: "live_fold count",
                reason: r.journal.to_string(),
            })?,
        })
    }
}

#[derive(sqlx::FromRow)]
pub(crate) struct JobCountRow {
    pub status: String,
    pub n: i64,
}

/// Every status with its count (zeros included).
pub(crate) fn job_counts(rows: Vec<JobCountRow>) -> Vec<(JobStatus, i64)> {
    let mut counts: Vec<(JobStatus, i64)> = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ]
    .into_iter()
    .map(|s| (s, 0))
    .collect();
    for r in rows {
        if let Some(c) = counts.iter_mut().find(|(s, _)| s.as_str() == r.status) {
            c.1 = r.n;
        }
    }
    counts
}

#[derive(sqlx::FromRow)]
pub(crate) struct OverviewDbRow {
    motor_id: i64,
    fleet_id: Option<String>,
    name: String,
    pub labels: String,
    retired_at: Option<String>,
    pub fleet_labels: String,
    last_cycle: Option<i64>,
    cycles: i64,
    source: Option<String>,
    job_id: Option<i64>,
    current_cycle: Option<i64>,
    summary: Option<String>,
    result: Option<String>,
    updated_at: Option<String>,
    age_seconds: Option<f64>,
}

impl OverviewDbRow {
    /// The overview row, parsing the motor labels itself (a single-motor read).
    pub fn into_row_parsed(self) -> Result<OverviewRow, StoreError> {
        let labels = parse_labels(&self.labels)?;
        self.into_row(labels)
    }

    /// The overview row, with the motor labels already parsed by the caller's filter.
    pub fn into_row(self, labels: super::Labels) -> Result<OverviewRow, StoreError> {
        let rul = match (
            self.source,
            self.current_cycle,
            self.summary,
            self.updated_at,
        ) {
            (Some(source), Some(current_cycle), Some(summary), Some(updated_at)) => {
                Some(OverviewRul {
                    source,
                    job_id: self.job_id,
                    current_cycle: cycle_u32(current_cycle)?,
                    summary: parse_json("rul_summary.summary", &summary)?,
                    result: self
                        .result
                        .map(|r| parse_json("rul.result", &r))
                        .transpose()?,
                    updated_at,
                    age_seconds: self.age_seconds.unwrap_or(0.0).max(0.0),
                })
            }
            _ => None,
        };
        Ok(OverviewRow {
            motor_id: self.motor_id,
            fleet_id: self.fleet_id,
            name: self.name,
            labels,
            retired: self.retired_at.is_some(),
            last_cycle: self.last_cycle.map(cycle_u32).transpose()?,
            cycles: self.cycles,
            rul,
        })
    }
}

/// The rows whose labels match the filter, at most `limit` (in the rows' order).
pub(crate) fn filter_rul(
    rows: Vec<RulListRow>,
    filter: &MotorFilter,
    limit: u32,
) -> Result<Vec<RulRecord>, StoreError> {
    let mut out = Vec::new();
    for r in rows {
        if out.len() >= limit as usize {
            break;
        }
        let ml = parse_labels(&r.labels)?;
        let fl = parse_labels(&r.fleet_labels)?;
        if labels_match(&ml, &fl, &filter.labels) {
            out.push(RulRecord::try_from(r.rul)?);
        }
    }
    Ok(out)
}

/// The rows whose labels match the filter.
pub(crate) fn overview_rows(
    rows: Vec<OverviewDbRow>,
    filter: &MotorFilter,
) -> Result<Vec<OverviewRow>, StoreError> {
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        let labels = parse_labels(&r.labels)?;
        let fleet_labels = parse_labels(&r.fleet_labels)?;
        if labels_match(&labels, &fleet_labels, &filter.labels) {
            out.push(r.into_row(labels)?);
        }
    }
    Ok(out)
}

/// One ranked motor of the fleet list's first query (`rul_page`): its key and labels only.
#[derive(sqlx::FromRow)]
pub(crate) struct RiskDbRow {
    motor_id: i64,
    labels: String,
    fleet_labels: String,
    status: i64,
    remaining: i64,
}

impl RiskDbRow {
    /// Its key, if its labels match the filter.
    pub fn matching(&self, filter: &MotorFilter) -> Result<Option<RiskKey>, StoreError> {
        if !filter.labels.is_empty() {
            let ml = parse_labels(&self.labels)?;
            let fl = parse_labels(&self.fleet_labels)?;
            if !labels_match(&ml, &fl, &filter.labels) {
                return Ok(None);
            }
        }
        Ok(Some(RiskKey {
            status: self.status,
            remaining: self.remaining,
            motor_id: self.motor_id,
        }))
    }
}

/// The cursor the first page starts after: before every key.
pub(crate) const BEFORE_ALL: RiskKey = RiskKey {
    status: -1,
    remaining: -1,
    motor_id: -1,
};

/// The class a key's status is stored and indexed under (migration 0093): due (1) and healthy
/// (2) are one class, in which the order by remaining life alone is the order by status and
/// remaining life, since a motor is due exactly when its remaining life is within the page's
/// `due_within`. A cursor's status is compared as its class.
pub(crate) fn risk_class(status: i64) -> i64 {
    if status == 2 { 1 } else { status }
}

/// The label columns of a label filter's ranking query (both backends' `RISK_KEYS`): the
/// motor's labels and its fleet's.
macro_rules! risk_label_columns {
    () => {
        "m.labels, coalesce((select f.labels from fleet f where f.tenant = m.tenant and f.fleet_id = m.fleet_id), '{}') as fleet_labels"
    };
}
pub(crate) use risk_label_columns;

/// Which of a backend's four ranking query texts serves `filter`: without and with a fleet,
/// then the same with the label columns.
pub(crate) fn risk_variant(filter: &MotorFilter) -> usize {
    usize::from(!filter.labels.is_empty()) * 2 + usize::from(filter.fleet_id.is_some())
}

/// The keys of the ranked rows whose labels match, until `want` of them (both backends'
/// `rul_page` stream their ranking query through this).
pub(crate) async fn matching_keys(
    mut rows: impl futures::Stream<Item = Result<RiskDbRow, sqlx::Error>> + Unpin,
    filter: &MotorFilter,
    want: usize,
) -> Result<Vec<RiskKey>, StoreError> {
    use futures::TryStreamExt;
    let mut keys = Vec::with_capacity(want.min(1024));
    while keys.len() < want {
        let Some(row) = rows.try_next().await? else {
            break;
        };
        if let Some(k) = row.matching(filter)? {
            keys.push(k);
        }
    }
    Ok(keys)
}

/// The page's overview rows (read in any order) in the order of its keys; a key whose row is
/// gone (the motor deleted between the two queries) is dropped.
pub(crate) fn risk_page(
    keys: Vec<RiskKey>,
    rows: Vec<OverviewDbRow>,
) -> Result<Vec<(RiskKey, OverviewRow)>, StoreError> {
    let mut by_id: std::collections::HashMap<i64, OverviewDbRow> =
        rows.into_iter().map(|r| (r.motor_id, r)).collect();
    let mut out = Vec::with_capacity(keys.len());
    for k in keys {
        if let Some(r) = by_id.remove(&k.motor_id) {
            out.push((k, r.into_row_parsed()?));
        }
    }
    Ok(out)
}
