//! The seam between the service and the numerics core.
//!
//! Every call from `app` into `crate::core` goes through this module, so the job runner,
//! the store and both transports depend on a handful of functions whose signatures are
//! owned here: per-cycle estimation, CSV parsing, the prognosis fit, what-if and the live
//! particle filter. The prognosis result crosses the seam as the CLI's JSON document
//! ([`serde_json::Value`]); the service reads only the few fields it indexes
//! ([`ReportSummary`]).

use super::error::AppError;
use crate::core::degradation::HealthPosterior;
use crate::core::degradation::particle::{ParticleFilter, ParticleOptions, PfKind};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{
    self, FitSummary, Method, PrognosisError, PrognosisOptions, ReplacementMode, WhatIfOptions,
};
use crate::core::spec::MotorSpec;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

use crate::core::estimate::EstimateError;
pub use crate::core::estimate::{CycleData, CycleEstimate, MeanStd};

impl From<EstimateError> for AppError {
    fn from(e: EstimateError) -> Self {
        match e {
            EstimateError::InvalidInput { field, reason } => AppError::invalid(field, reason),
            // Valid data on which the filter diverged: the numerics cannot answer.
            EstimateError::Filter(f) => {
                AppError::infeasible(format!("the health estimator diverged on this cycle: {f}"))
            }
            // Valid numbers the model cannot explain: rejected before anything is stored.
            e @ EstimateError::NonFinite(_) => {
                AppError::infeasible(format!("{e}; nothing was stored"))
            }
        }
    }
}

/// Validates a cycle's samples (lengths equal, non-empty, finite, dt > 0).
///
/// # Errors
/// [`AppError::InvalidInput`] naming the field (`speed[3]`, `dt`, …).
pub fn validate_cycle(data: &CycleData) -> Result<(), AppError> {
    data.validate().map_err(AppError::from)
}

/// Runs the motor's online estimator over one cycle.
///
/// # Errors
/// [`AppError::InvalidInput`] for bad samples or a cycle that does not fit the motor (its
/// dt, its length against the estimate time), [`AppError::Infeasible`] when the filter
/// diverges or its estimate is not finite.
pub fn estimate_cycle(spec: &MotorSpec, data: &CycleData) -> Result<CycleEstimate, AppError> {
    validate_cycle(data)?;
    Ok(crate::core::estimate::estimate_cycle(spec, data)?)
}

/// Reads a stored estimate document. A row that does not parse or holds a non-finite value
/// (an older version stored NaN as `null`; a damaged file) is `None` and logged: one bad row
/// must never fail a page, a prognosis or a re-upload.
pub fn read_stored_estimate(motor_id: i64, cycle: u32, v: Value) -> Option<CycleEstimate> {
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
        serde_json::from_value(report.clone())
            .map_err(|e| AppError::internal(format!("prognosis document: {e}")))
    }
}

/// Parses the CLI's cycles CSV (`cycle,time,voltage,current,speed`), the same parser the
/// `motor-phm estimate` command uses.
///
/// # Errors
/// [`AppError::InvalidInput`] with field `line N` (1-based, the header is line 1).
pub fn parse_cycles_csv(text: &str) -> Result<Vec<(u32, CycleData)>, AppError> {
    crate::codec::csv::parse_cycles_csv(text)
        .map_err(|e| AppError::invalid(format!("line {}", e.line), e.reason))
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

fn options_of(params: &PrognosisParams) -> Result<PrognosisOptions, AppError> {
    let method = Method::parse(&params.method).ok_or_else(|| {
        AppError::invalid(
            "method",
            format!("{:?} is not one of mcmc, pf, rpf, skpf", params.method),
        )
    })?;
    Ok(PrognosisOptions {
        current_cycle: params.current_cycle,
        method,
        samples: params.samples as usize,
        seed: params.seed,
        interval: params.interval,
        ..PrognosisOptions::default()
    })
}

impl From<PrognosisError> for AppError {
    fn from(e: PrognosisError) -> Self {
        match e {
            PrognosisError::InvalidInput { field, reason } => AppError::invalid(field, reason),
            // Valid requests the fit cannot answer: too little data, a failed fit.
            other => AppError::infeasible(other.to_string()),
        }
    }
}

/// Runs a prognosis fit (`crate::core::prognosis::prognose`). `progress` receives 0..1 and
/// returns false to stop early.
///
/// # Errors
/// [`AppError::Infeasible`] when the fit cannot answer (too few cycles, failed fit);
/// [`AppError::InvalidInput`] for bad options. A stop requested through `progress` is
/// [`PrognosisOutcome::Stopped`], not an error.
pub fn run_prognosis(
    spec: &MotorSpec,
    estimates: &[(u32, CycleEstimate)],
    params: &PrognosisParams,
    progress: &dyn Fn(f64) -> bool,
) -> Result<PrognosisOutcome, AppError> {
    if estimates.is_empty() {
        return Err(AppError::infeasible(
            "the motor has no cycle estimates to fit",
        ));
    }
    let opts = options_of(params)?;
    match prognosis::prognose(spec, estimates, &opts, progress) {
        Ok(p) => Ok(PrognosisOutcome::Done {
            report: serde_json::to_value(&p.report).map_err(AppError::internal)?,
            posterior: serde_json::to_value(&p.posterior).map_err(AppError::internal)?,
        }),
        Err(PrognosisError::Cancelled) => Ok(PrognosisOutcome::Stopped),
        Err(e) => Err(e.into()),
    }
}

/// Result of [`run_prognosis`].
#[derive(Clone, Debug, PartialEq)]
pub enum PrognosisOutcome {
    /// The prognosis document and the posterior it came from (kept for what-if).
    Done {
        /// The CLI's prognosis document.
        report: Value,
        /// The posterior samples.
        posterior: Value,
    },
    /// The callback asked to stop.
    Stopped,
}

/// The persisted state of a live particle filter.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct LiveState {
    filter: ParticleFilter,
    /// Cycles folded in so far.
    observations: usize,
}

/// Observations a particle filter needs before it predicts (the core's minimum for a fit).
const LIVE_MIN_OBSERVATIONS: usize = 4;

/// Advances a motor's incremental particle filter over `new` cycle estimates (ascending,
/// all newer than the state's last cycle) from its persisted `state` (`None`: start a filter
/// and fold in `history`, the estimates stored so far). Returns the new state and, once the
/// filter has seen enough cycles, the prognosis document computed from its current cloud
/// (`report_from_posterior`: no refit).
///
/// # Errors
/// [`AppError::Infeasible`] when the filter degenerates; [`AppError::Internal`] for a
/// corrupt state.
pub fn live_step(
    spec: &MotorSpec,
    options: &super::AutoPrognosis,
    state: Option<String>,
    history: &[(u32, CycleEstimate)],
    new: &[(u32, CycleEstimate)],
) -> Result<Option<(String, Option<Value>)>, AppError> {
    let method = Method::parse(&options.method).unwrap_or(Method::Pf);
    let kind = match method {
        Method::Rpf => PfKind::Regularized,
        Method::Skpf => PfKind::ShiftingKernel,
        _ => PfKind::Sir,
    };
    let mut live = match state {
        // Straight from text to the typed state: the particle cloud is ~10⁴ numbers, and a
        // `serde_json::Value` tree in between cost more than the filter step itself.
        Some(text) => serde_json::from_str::<LiveState>(&text)
            .map_err(|e| AppError::internal(format!("live filter state: {e}")))?,
        None => {
            let po = ParticleOptions {
                particles: options.samples as usize,
                seed: options.seed,
                ..ParticleOptions::default()
            };
            LiveState {
                filter: prognosis::particle_filter_for(spec, kind, &BTreeMap::new(), po)
                    .map_err(PrognosisError::from)?,
                observations: 0,
            }
        }
    };
    for (cycle, e) in history.iter().chain(new) {
        let o = prognosis::observation_from_estimate(spec, *cycle, e)?;
        live.filter.step(&o).map_err(PrognosisError::from)?;
        live.observations += 1;
    }
    let report = if live.observations >= LIVE_MIN_OBSERVATIONS {
        let samples = (options.report_samples as usize).min(options.samples as usize);
        let posterior = live
            .filter
            .posterior(samples)
            .map_err(PrognosisError::from)?;
        let fit = FitSummary::from_filter(method, &live.filter, live.observations);
        let opts = PrognosisOptions {
            method,
            samples,
            seed: options.seed,
            interval: options.interval,
            // A live refresh must stay cheap (goal: upload → fresh RUL < 50 ms): a coarse S
            // band and what-if on a subset; full jobs give the detailed report.
            band_samples: 50,
            band_points: 20,
            what_if_samples: samples.min(100),
            ..PrognosisOptions::default()
        };
        let report = prognosis::report_from_posterior(spec, &posterior, &opts, fit, &|_| true)?;
        Some(serde_json::to_value(&report).map_err(AppError::internal)?)
    } else {
        None
    };
    let state = serde_json::to_string(&live).map_err(AppError::internal)?;
    Ok(Some((state, report)))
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

/// Runs a what-if on a stored posterior (the latest succeeded job's, so the answer comes from
/// exactly the fit its report came from), at the job's interval level.
///
/// # Errors
/// [`AppError::InvalidInput`] for a request the posterior cannot answer;
/// [`AppError::Internal`] for a corrupt stored posterior.
pub fn what_if(
    spec: &MotorSpec,
    posterior: &Value,
    params: &PrognosisParams,
    request: &WhatIf,
) -> Result<Value, AppError> {
    let posterior: HealthPosterior = serde_json::from_value(posterior.clone())
        .map_err(|e| AppError::internal(format!("stored posterior: {e}")))?;
    let mode = match request.mode.as_str() {
        "frozen" => ReplacementMode::Frozen,
        "restart" => ReplacementMode::Restart,
        other => {
            return Err(AppError::invalid(
                "mode",
                format!("{other:?} is not one of frozen, restart"),
            ));
        }
    };
    let req = prognosis::WhatIfRequest {
        replace: request.replace.clone(),
        mode,
        at_cycle: request.at_cycle,
    };
    let opts = WhatIfOptions {
        interval: params.interval,
        ..WhatIfOptions::default()
    };
    let result = prognosis::what_if(spec, &posterior, &req, &opts)?;
    serde_json::to_value(&result).map_err(AppError::internal)
}

/// Posterior samples (at most `samples`) of a motor's persisted live particle filter, e.g.
/// for the fitted health bands of its charts.
///
/// # Errors
/// [`AppError::Internal`] for a corrupt state; [`AppError::Infeasible`] for a filter that has
/// not stepped yet.
pub fn live_posterior(state: &str, samples: usize) -> Result<HealthPosterior, AppError> {
    let live = serde_json::from_str::<LiveState>(state)
        .map_err(|e| AppError::internal(format!("live filter state: {e}")))?;
    Ok(live
        .filter
        .posterior(samples.max(1))
        .map_err(PrognosisError::from)?)
}
