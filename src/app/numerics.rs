//! The seam between the service and the numerics core.
//!
//! Every call from `app` into `crate::core` goes through this module, so the job runner,
//! the store and both transports depend on a handful of functions whose signatures are
//! owned here: per-cycle estimation, CSV parsing, the prognosis fit, what-if and the live
//! particle filter. The prognosis result crosses the seam as the CLI's JSON document
//! ([`serde_json::Value`]); the service reads only the few fields it indexes
//! ([`ReportSummary`]).

use super::error::AppError;
use crate::core::physics::HealthParameter;
use crate::core::spec::MotorSpec;
use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use crate::core::estimate::{CycleData, CycleEstimate, MeanStd};
use crate::core::estimate::EstimateError;

impl From<EstimateError> for AppError {
    fn from(e: EstimateError) -> Self {
        match e {
            EstimateError::InvalidInput { field, reason } => AppError::invalid(field, reason),
            // Valid data on which the filter diverged: the numerics cannot answer.
            EstimateError::Filter(f) => AppError::infeasible(format!("the health estimator diverged on this cycle: {f}")),
        }
    }
}

/// Validates a cycle's samples (lengths equal, non-empty, finite, dt > 0).
///
/// # Errors
/// [`AppError::InvalidInput`] naming the field (`speed[3]`, `dt`, …).
pub fn validate_cycle(data: &CycleData) -> Result<(), AppError> {
    if !data.dt.is_finite() || data.dt <= 0.0 {
        return Err(AppError::invalid("dt", format!("must be a finite number > 0, got {}", data.dt)));
    }
    let n = data.voltage.len();
    if n == 0 {
        return Err(AppError::invalid("voltage", "must hold at least one sample"));
    }
    for (name, v) in [("current", &data.current), ("speed", &data.speed)] {
        if v.len() != n {
            return Err(AppError::invalid(name, format!("has {} samples but voltage has {n}: all channels must have the same length", v.len())));
        }
    }
    for (name, v) in [("voltage", &data.voltage), ("current", &data.current), ("speed", &data.speed)] {
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(AppError::invalid(format!("{name}[{k}]"), format!("must be a finite number, got {}", v[k])));
        }
    }
    Ok(())
}

/// Runs the motor's online estimator over one cycle.
///
/// # Errors
/// [`AppError::InvalidInput`] for bad samples, [`AppError::Infeasible`] when the filter
/// diverges.
pub fn estimate_cycle(spec: &MotorSpec, data: &CycleData) -> Result<CycleEstimate, AppError> {
    validate_cycle(data)?;
    Ok(crate::core::estimate::estimate_cycle(spec, data)?)
}

/// What the service indexes from a prognosis document.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct ReportSummary {
    /// Cycle the prognosis was computed at.
    pub current_cycle: u32,
    /// Interval level of the bounds.
    #[serde(default)]
    pub interval: Option<f64>,
    /// System EOL/RUL.
    pub system: SystemSummary,
}

/// System part of the summary.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct SystemSummary {
    /// System end of life (cycle).
    pub eol: Quantiles,
    /// System remaining useful life (cycles).
    pub rul: Quantiles,
}

/// Median and interval bounds of a cycle count. The core writes `null` for "beyond the
/// search horizon"; here that is `f64::INFINITY` (and serialises back to `null`), so ordering
/// and risk computations need no special case.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// Median.
    #[serde(deserialize_with = "null_is_infinite")]
    pub median: f64,
    /// Lower bound.
    #[serde(deserialize_with = "null_is_infinite")]
    pub lower: f64,
    /// Upper bound.
    #[serde(deserialize_with = "null_is_infinite")]
    pub upper: f64,
}

fn null_is_infinite<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

impl ReportSummary {
    /// Reads the summary out of a prognosis document.
    ///
    /// # Errors
    /// [`AppError::Internal`] if the document lacks the fields (a core/service mismatch).
    pub fn of(report: &Value) -> Result<Self, AppError> {
        serde_json::from_value(report.clone()).map_err(|e| AppError::internal(format!("prognosis document: {e}")))
    }
}

/// Parses the CLI's cycles CSV (`cycle,time,voltage,current,speed`), the same parser the
/// `motor-phm estimate` command uses.
///
/// # Errors
/// [`AppError::InvalidInput`] with field `line N` (1-based, the header is line 1).
pub fn parse_cycles_csv(text: &str) -> Result<Vec<(u32, CycleData)>, AppError> {
    crate::cli::csv::parse_cycles_csv(text).map_err(|e| AppError::invalid(format!("line {}", e.line), e.reason))
}

/// Options of a prognosis fit, as stored with the job (the seed is always fixed before the
/// job is queued, so a rerun after a restart is bit-identical).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrognosisParams {
    /// `mcmc`, `pf`, `rpf` or `skpf`.
    pub method: String,
    /// Posterior samples / particles.
    pub samples: u32,
    /// Seed of the random streams.
    pub seed: u64,
    /// Predictive interval level in (0, 1).
    pub interval: f64,
    /// Predict from this cycle (default: the last uploaded one).
    #[serde(default)]
    pub current_cycle: Option<u32>,
}

/// The fitting methods the core offers.
pub const METHODS: [&str; 4] = ["mcmc", "pf", "rpf", "skpf"];

/// Runs a prognosis fit. `progress` receives 0..1 and returns false to stop early.
///
/// # Errors
/// [`AppError::Infeasible`] when the fit cannot answer; [`AppError::Conflict`] is never
/// returned. A stop requested through `progress` gives [`Stopped`] through
/// [`PrognosisOutcome`].
pub fn run_prognosis(
    _spec: &MotorSpec,
    estimates: &[(u32, CycleEstimate)],
    _params: &PrognosisParams,
    progress: &mut dyn FnMut(f64) -> bool,
) -> Result<PrognosisOutcome, AppError> {
    if estimates.is_empty() {
        return Err(AppError::infeasible("the motor has no cycle estimates to fit"));
    }
    if !progress(0.0) {
        return Ok(PrognosisOutcome::Stopped);
    }
    // Wired to `crate::core::prognosis` once it is merged (issue 3).
    Err(AppError::infeasible("the prognosis engine is not part of this build"))
}

/// A stop requested through the progress callback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stopped;

/// Result of [`run_prognosis`].
#[derive(Clone, Debug, PartialEq)]
pub enum PrognosisOutcome {
    /// The prognosis document.
    Done(Value),
    /// The callback asked to stop.
    Stopped,
}

/// Advances a motor's incremental particle filter over `new` cycle estimates (ascending,
/// all newer than the state's last cycle) from its persisted `state` (`None`: start a filter
/// from `history`, the estimates stored so far). Returns the new state and, when the filter
/// has enough data to predict, the prognosis document.
///
/// # Errors
/// [`AppError::Infeasible`] when the filter degenerates.
pub fn live_step(
    _spec: &MotorSpec,
    _options: &super::AutoPrognosis,
    _state: Option<Value>,
    _history: &[(u32, CycleEstimate)],
    _new: &[(u32, CycleEstimate)],
) -> Result<Option<(Value, Option<Value>)>, AppError> {
    // Wired to the core's incremental particle filter once it is merged (issue 3); until
    // then there is no live filter and uploads only store estimates.
    Ok(None)
}

/// A what-if replacement request, validated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WhatIf {
    /// Components (health parameters) replaced.
    pub replace: Vec<HealthParameter>,
    /// `frozen` or `restart`.
    pub mode: String,
    /// Replacement cycle (default: the fit's current cycle).
    pub at_cycle: Option<u32>,
}

/// Runs a what-if on the fit described by `params` (the latest succeeded job's options, so
/// the same seed reproduces the same posterior).
///
/// # Errors
/// [`AppError::Infeasible`] when the fit cannot answer.
pub fn what_if(
    _spec: &MotorSpec,
    estimates: &[(u32, CycleEstimate)],
    _params: &PrognosisParams,
    _request: &WhatIf,
) -> Result<Value, AppError> {
    if estimates.is_empty() {
        return Err(AppError::infeasible("the motor has no cycle estimates to fit"));
    }
    // Wired to the core's what-if entry point once it is merged (issue 3).
    Err(AppError::infeasible("the prognosis engine is not part of this build"))
}
