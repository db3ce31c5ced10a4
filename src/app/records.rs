//! The one place where the store's documents become typed domain values, and back.
//!
//! The store keeps JSON documents in its columns (the motor spec, live-RUL options, per-cycle
//! estimates, job parameters, prognosis reports and posteriors) and hands them over as
//! [`serde_json::Value`]. Every use case works on the typed values instead: this module is
//! the only code in `app` that sees a `Value`, so no use-case signature carries one. A stored
//! document that does not decode is a corrupt row ([`AppError::Internal`]), never bad input.

use super::error::AppError;
use super::jobs::Job;
use super::numerics::PrognosisParams;
use super::overview::PrognosisSummary;
use super::rul::{RulSource, RulView};
use super::{AutoPrognosis, MotorEntry};
use crate::core::degradation::HealthPosterior;
use crate::core::estimate::CycleEstimate;
use crate::core::prognosis::PrognosisReport;
use crate::core::spec::MotorSpec;
use crate::store::{Motor, RulDoc, RulRecord};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::sync::Arc;

fn decode<T: DeserializeOwned>(what: &str, v: Value) -> Result<T, AppError> {
    // Fast path without path tracking (every read of a fleet goes through here); only a
    // document that fails pays for the tracked second pass.
    if let Ok(t) = T::deserialize(&v) {
        return Ok(t);
    }
    // The path of the offending field goes into the (logged, not served) internal error.
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = crate::core::spec::field_path(e.path());
        AppError::internal(format!("stored {what} at {path}: {}", e.into_inner()))
    })
}

/// A typed value as the document the store keeps.
pub(crate) fn encode<T: Serialize>(v: &T) -> Result<Value, AppError> {
    serde_json::to_value(v).map_err(AppError::internal)
}

/// A stored motor row with its spec and live-RUL options decoded.
pub(crate) fn motor_entry(row: Motor) -> Result<MotorEntry, AppError> {
    // Stored specs were validated at creation; a failure here is a corrupt row, not bad input.
    let spec = MotorSpec::from_value(row.spec.clone())
        .map_err(|e| AppError::internal(format!("stored spec of motor {}: {e}", row.motor_id)))?;
    let auto_prognosis: Option<AutoPrognosis> = row
        .auto_prognosis
        .clone()
        .map(|v| decode(&format!("auto_prognosis of motor {}", row.motor_id), v))
        .transpose()?;
    Ok(MotorEntry {
        motor_id: row.motor_id,
        tenant: row.tenant,
        fleet: row.fleet_id,
        name: row.name,
        labels: row.labels,
        created_at: row.created_at,
        retired_at: row.retired_at,
        spec,
        auto_prognosis,
    })
}

/// Reads a stored estimate document. A row that does not parse or holds a non-finite value
/// (an older version stored NaN as `null`; a damaged file) is `None` and logged: one bad row
/// must never fail a page, a prognosis or a re-upload.
pub(crate) fn estimate(motor_id: i64, cycle: u32, v: Value) -> Option<CycleEstimate> {
    let problem = match serde_json::from_value::<CycleEstimate>(v) {
        Ok(e) => match e.non_finite() {
            None => return Some(e),
            Some(what) => what,
        },
        Err(e) => e.to_string(),
    };
    tracing::warn!(
        motor_id,
        cycle,
        problem = %problem,
        "skipping an unreadable stored estimate"
    );
    None
}

/// The parameters stored with a job.
pub(crate) fn params(job_id: i64, v: Value) -> Result<PrognosisParams, AppError> {
    decode(&format!("params of job {job_id}"), v)
}

/// A stored prognosis report.
pub(crate) fn report(what: &str, v: Value) -> Result<PrognosisReport, AppError> {
    decode(what, v)
}

/// A job's stored posterior.
pub(crate) fn posterior(job_id: i64, v: Value) -> Result<HealthPosterior, AppError> {
    decode(&format!("posterior of job {job_id}"), v)
}

/// A stored job with its parameters and result decoded.
pub(crate) fn job(j: crate::store::Job) -> Result<Job, AppError> {
    let params = params(j.job_id, j.params)?;
    let result = j
        .result
        .map(|v| report(&format!("result of job {}", j.job_id), v).map(Arc::new))
        .transpose()?;
    Ok(Job {
        job_id: j.job_id,
        motor_id: j.motor_id,
        status: j.status,
        progress: j.progress,
        params,
        result,
        error: j.error,
        attempts: j.attempts,
        cancel_requested: j.cancel_requested,
        created_at: j.created_at,
        started_at: j.started_at,
        finished_at: j.finished_at,
    })
}

/// A motor's latest prognosis row, typed.
pub(crate) fn rul_view(r: RulRecord) -> Result<RulView, AppError> {
    let source = RulSource::parse(&r.source).ok_or_else(|| {
        AppError::internal(format!(
            "stored RUL source {:?} of motor {}",
            r.source, r.motor_id
        ))
    })?;
    let report = report(&format!("prognosis of motor {}", r.motor_id), r.result)?;
    Ok(RulView {
        motor_id: r.motor_id,
        name: r.name,
        fleet: r.fleet_id,
        source,
        job_id: r.job_id,
        computed_at_cycle: r.current_cycle,
        last_cycle: r.last_cycle,
        age_cycles: r
            .last_cycle
            .map_or(0, |l| l.saturating_sub(r.current_cycle)),
        system_rul: report.system.rul,
        system_eol: report.system.eol,
        updated_at: r.updated_at,
        result: Arc::new(report),
    })
}

/// A stored prognosis summary (or a full report, which decodes into its summary).
pub(crate) fn summary(what: &str, v: Value) -> Result<PrognosisSummary, AppError> {
    let s: PrognosisSummary = decode(&format!("summary of {what}"), v)?;
    let finite = s.interval.is_finite()
        && s.system.current.is_finite()
        && s.system.threshold.is_finite()
        && s.components
            .iter()
            .all(|c| c.health_index.is_none_or(f64::is_finite));
    if !finite {
        return Err(AppError::internal(format!(
            "stored summary of {what} holds a non-finite value"
        )));
    }
    Ok(s)
}

/// A prognosis as the store writes it as a motor's latest: the document, its summary and the
/// numbers the fleet list ranks by.
pub(crate) struct RulDocs {
    result: Value,
    summary: Value,
    lower: f64,
    current: f64,
    threshold: f64,
    eol_median: Option<u32>,
}

impl RulDocs {
    /// What the store writes.
    pub fn as_doc(&self) -> RulDoc<'_> {
        RulDoc {
            result: &self.result,
            summary: &self.summary,
            lower: self.lower,
            current: self.current,
            threshold: self.threshold,
            eol_median: self.eol_median,
        }
    }
}

pub(crate) fn rul_docs(report: &PrognosisReport) -> Result<RulDocs, AppError> {
    Ok(RulDocs {
        result: encode(report)?,
        summary: encode(&PrognosisSummary::from(report))?,
        // Beyond the horizon = +∞, so such motors sort last (the column is never served).
        lower: report.system.rul.lower.map_or(f64::INFINITY, f64::from),
        current: report.system.current,
        threshold: report.system.threshold,
        eol_median: report.system.eol.median,
    })
}
