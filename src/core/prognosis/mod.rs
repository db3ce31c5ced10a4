//! System prognosis (Sect. 2, 3.3): fit the degradation of every health parameter, push the
//! posterior samples of the health trajectories through the physics to future system
//! performance S, and summarise system and component EOL/RUL, health indices, the critical
//! component and what-if replacements.
//!
//! Entry points: [`prognose_observations`] (fit + report from per-cycle health estimates; the
//! CLI and the service call it through `prognose` once the EKF estimates are available),
//! [`report_from_posterior`] (a report from any stored posterior, e.g. an incrementally stepped
//! particle filter) and [`what_if`] (one replacement scenario from a stored posterior).
//!
//! Definitions (Sect. 3.3): the EOL of a sample is the first cycle t ≥ current with
//! S(t) < threshold, RUL = EOL − current. A component's threshold is the value at which S
//! reaches the failure threshold with the other parameters at their nominal values
//! ([`Performance::component_threshold`]); its EOL is when its own trajectory crosses it. Health
//! index HI = (h₀ − h_now)/(h₀ − h_threshold), 0 healthy, 1 failed. The critical component is the
//! one with the earliest median component EOL. Intervals are central predictive intervals of
//! the samples (type-1 quantiles, so EOL bounds are cycles).
//!
//! Cost (release, Sect. 3 cycle): ≈ 8 S evaluations (≈ 1 µs each) per sample for the system EOL;
//! the S band is computed on `band_samples` samples at ≤ `band_points` cycles and the what-if
//! scenarios on `what_if_samples` samples (evenly spaced through the posterior), so the
//! whole report stays well under a second for 10⁴ samples.

mod change;
mod engine;

pub use change::{
    ResidualCheck, TrendChange, difference_noise_scale, locate_change, residual_check,
};

use crate::core::degradation::fpt::{NaiveBayesOptions, first_prediction_time};
use crate::core::degradation::mcmc::{McmcDiagnostics, McmcError, McmcOptions, fit_mcmc};
use crate::core::degradation::particle::{
    ComponentPrior, DecisionPoint, ParticleFilter, ParticleOptions, PfError, PfKind,
};
use crate::core::degradation::{ComponentModel, HealthPosterior, ModelKind, Observation};
use crate::core::estimate::CycleEstimate;
use crate::core::physics::{HealthParameter, Integrator};
use crate::core::spec::MotorSpec;
use crate::core::uncertain::{Interval, Samples};
use engine::{Engine, Guess, Scenario, Treatment};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The degradation fitter.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Joint MCMC (default; Sect. 3.3).
    #[default]
    Mcmc,
    /// SIR particle filter.
    Pf,
    /// Regularized particle filter (Sect. 5).
    Rpf,
    /// Shifting-kernel particle filter (Sect. 4.3.3).
    Skpf,
}

impl Method {
    /// The JSON / CLI name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Mcmc => "mcmc",
            Self::Pf => "pf",
            Self::Rpf => "rpf",
            Self::Skpf => "skpf",
        }
    }

    /// Parses the CLI name.
    pub fn parse(name: &str) -> Option<Self> {
        [Self::Mcmc, Self::Pf, Self::Rpf, Self::Skpf]
            .into_iter()
            .find(|m| m.as_str() == name)
    }
}

/// Where the fit starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FirstPredictionTime {
    /// Use every cycle (default; the Sect. 3 parameters degrade from cycle 0).
    #[default]
    Off,
    /// Detect the onset of degradation with the naive Bayes classifier (Sect. 5.3.3), the
    /// earliest over the components; fit from there.
    Auto,
    /// Fit from this cycle.
    At(u32),
}

/// Replacement mode of a what-if scenario.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ReplacementMode {
    /// The replaced parameter returns to its initial value and stays there.
    Frozen,
    /// It returns to its initial value and degrades again with its fitted model from the
    /// replacement cycle.
    Restart,
}

/// Settings of a prognosis. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PrognosisOptions {
    /// The cycle the prognosis is made at (default: the last observed cycle). Observations
    /// after it are ignored.
    pub current_cycle: Option<u32>,
    /// The fitter (default MCMC).
    pub method: Method,
    /// Posterior samples (MCMC kept draws, or particles), default 10⁴.
    pub samples: usize,
    /// Seed of every random number used.
    pub seed: u64,
    /// Level of the predictive intervals, in (0, 1); default 0.95.
    pub interval: f64,
    /// Degradation model per health parameter (default: k_T linear, T_L and b exponential).
    pub models: BTreeMap<HealthParameter, ModelKind>,
    /// Where the fit starts (default: the first observation).
    pub first_prediction_time: FirstPredictionTime,
    /// How many cycles beyond the current one the EOL is searched (default 5000); samples
    /// that do not fail by then have an EOL "beyond the horizon".
    pub horizon: u32,
    /// N for the survival probabilities P(no failure in the next N cycles) (default 10, 50, 100).
    pub survival_horizons: Vec<u32>,
    /// Samples used for the S band (default 200).
    pub band_samples: usize,
    /// Maximum number of cycles in the S band (default 60; the stride is chosen to fit).
    pub band_points: usize,
    /// Samples used for each what-if scenario (default 1000).
    pub what_if_samples: usize,
    /// MCMC chains (default 4) and burn-in per chain (default 2000).
    pub mcmc_chains: usize,
    /// See `mcmc_chains`.
    pub mcmc_burn_in: usize,
    /// Particle-filter settings (`particles` is replaced by `samples`, `seed` by `seed`).
    pub particle: ParticleOptions,
    /// Particle-filter priors per health parameter, in the model's local coordinates
    /// (default: [`ComponentPrior::default_for`]). A double exponential (eq 23) needs one.
    pub priors: BTreeMap<HealthParameter, ComponentPrior>,
    /// What to do when the fit does not explain the recent cycles (a trend change, see
    /// [`change`]): refit from the located change (default), only warn, or skip the check.
    pub trend_change: TrendChangePolicy,
}

/// What a prognosis does when its residual check finds a trend change ([`change`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrendChangePolicy {
    /// Locate the change, refit from it, check again; warn in `fit.warnings` (default).
    #[default]
    Refit,
    /// Keep the fit, warn in `fit.warnings`.
    Warn,
    /// No check.
    Off,
}

impl Default for PrognosisOptions {
    fn default() -> Self {
        Self {
            current_cycle: None,
            method: Method::Mcmc,
            samples: 10_000,
            seed: 1,
            interval: 0.95,
            models: BTreeMap::new(),
            first_prediction_time: FirstPredictionTime::Off,
            horizon: 5000,
            survival_horizons: vec![10, 50, 100],
            band_samples: 200,
            band_points: 60,
            what_if_samples: 1000,
            mcmc_chains: 4,
            mcmc_burn_in: 2000,
            particle: ParticleOptions::default(),
            priors: BTreeMap::new(),
            trend_change: TrendChangePolicy::Refit,
        }
    }
}

/// Median and central interval of a cycle count. `None` means beyond the search horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CycleInterval {
    /// Median.
    pub median: Option<u32>,
    /// Lower bound.
    pub lower: Option<u32>,
    /// Upper bound.
    pub upper: Option<u32>,
}

impl CycleInterval {
    /// Type-1 quantiles of cycle samples (`None` = beyond the horizon, sorts last).
    pub fn from_samples(values: &[Option<u32>], level: f64) -> Self {
        let mut v: Vec<u64> = values
            .iter()
            .map(|x| x.map_or(u64::MAX, u64::from))
            .collect();
        v.sort_unstable();
        let q = |p: f64| -> Option<u32> {
            if v.is_empty() {
                return None;
            }
            let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
            u32::try_from(v[k]).ok()
        };
        let a = (1.0 - level) / 2.0;
        Self {
            median: q(0.5),
            lower: q(a),
            upper: q(1.0 - a),
        }
    }

    /// True if `x` is inside [lower, upper] (an open upper bound counts as +∞).
    pub fn contains(&self, x: u32) -> bool {
        self.lower.is_some_and(|l| l <= x) && self.upper.is_none_or(|u| x <= u)
    }

    fn minus(self, c: u32) -> Self {
        let f = |x: Option<u32>| x.map(|v| v.saturating_sub(c));
        Self {
            median: f(self.median),
            lower: f(self.lower),
            upper: f(self.upper),
        }
    }
}

/// P(no failure in the next `cycles` cycles).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Survival {
    /// N.
    pub cycles: u32,
    /// P(EOL > current + N).
    pub probability: f64,
}

/// The system part of a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SystemPrognosis {
    /// S of the healthy (nominal) motor.
    pub initial: f64,
    /// Posterior median of S at the current cycle.
    pub current: f64,
    /// Failure threshold on S.
    pub threshold: f64,
    /// System EOL (cycle).
    pub eol: CycleInterval,
    /// System RUL (cycles after the current one).
    pub rul: CycleInterval,
    /// Survival probabilities.
    pub survival: Vec<Survival>,
    /// Fraction of samples that do not fail within the horizon.
    pub beyond_horizon: f64,
}

/// One component of a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ComponentPrognosis {
    /// The health parameter.
    pub parameter: HealthParameter,
    /// Its degradation model.
    pub model: ModelKind,
    /// Initial (nominal) value.
    pub initial: f64,
    /// Posterior median at the current cycle.
    pub current: f64,
    /// Component threshold (`None` if this parameter alone cannot fail the system).
    pub threshold: Option<f64>,
    /// HI = (h₀ − h_now)/(h₀ − h_threshold).
    pub health_index: Option<f64>,
    /// Cycle its trajectory crosses its threshold.
    pub eol: Option<CycleInterval>,
    /// Component RUL.
    pub rul: Option<CycleInterval>,
}

/// One what-if replacement scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct WhatIfResult {
    /// Replaced components.
    pub replace: Vec<HealthParameter>,
    /// Mode.
    pub mode: ReplacementMode,
    /// Replacement cycle.
    pub at_cycle: u32,
    /// New system EOL.
    pub system_eol: CycleInterval,
    /// New system RUL (from the replacement cycle).
    pub system_rul: CycleInterval,
    /// Added life (new EOL − EOL without replacement, per sample), over the samples where both
    /// are within the horizon; `None` if there is none.
    pub added_life: Option<Interval>,
    /// Samples used.
    pub samples: usize,
}

/// Single-component replacements ranked by the median life they add.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReplacementRanking {
    /// Mode.
    pub mode: ReplacementMode,
    /// Components with a finite median added life, best first (a replacement whose EOL is not
    /// known within the horizon is left out).
    pub ranked: Vec<HealthParameter>,
    /// Median added life of each, same order.
    pub added_life_median: Vec<f64>,
}

/// S quantiles at one future cycle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BandPoint {
    /// Cycle.
    pub cycle: u32,
    /// Median S.
    pub median: f64,
    /// Lower bound of the interval.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

/// The S band for plotting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PerformanceBand {
    /// Samples used (evenly spaced through the posterior).
    pub samples: usize,
    /// Cycle stride between points.
    pub stride: u32,
    /// The points, from the fit start to past the upper EOL bound.
    pub points: Vec<BandPoint>,
}

/// What the fitter did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FitSummary {
    /// The fitter.
    pub method: Method,
    /// First cycle used.
    pub fit_start: u32,
    /// Observations used.
    pub observations: usize,
    /// Posterior samples.
    pub samples: usize,
    /// Median observation-noise std per component.
    pub noise_std: BTreeMap<HealthParameter, f64>,
    /// MCMC diagnostics (MCMC only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mcmc: Option<McmcDiagnostics>,
    /// Fitted noise correlation (MCMC only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_correlation: Option<Vec<Vec<f64>>>,
    /// Effective sample size of the final cloud (particle filters only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub effective_sample_size: Option<f64>,
    /// Cycles flagged by the SKPF decision function.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub anomalies: Option<Vec<u32>>,
    /// Decision-function history (SKPF only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decision: Option<Vec<DecisionPoint>>,
    /// Distinct particles in the final cloud (particle filters only): a few means the cloud has
    /// collapsed (SIR) and the intervals are too narrow.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distinct_particles: Option<usize>,
    /// The trend-change check of the fit ([`change`]): the residuals of the recent cycles, the
    /// located change and the refit's check. `None` if it was not run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trend_change: Option<TrendChange>,
    /// Human-readable warnings about the fit (non-convergence, a collapsed cloud, a trend
    /// change, a zero-width interval, …).
    #[serde(default)]
    pub warnings: Vec<String>,
}

impl FitSummary {
    /// The summary of a particle filter's fit (for [`report_from_posterior`] on an
    /// incrementally stepped filter), after `observations` steps.
    pub fn from_filter(method: Method, pf: &ParticleFilter, observations: usize) -> Self {
        let skpf = pf.kind == PfKind::ShiftingKernel;
        let mut s = Self {
            method,
            fit_start: pf.first_cycle.unwrap_or(0),
            observations,
            samples: pf.len(),
            noise_std: pf
                .components
                .iter()
                .map(|c| c.parameter)
                .zip(pf.noise_std())
                .collect(),
            mcmc: None,
            noise_correlation: None,
            effective_sample_size: Some(pf.effective_sample_size()),
            anomalies: skpf.then(|| pf.anomalies.clone()),
            decision: skpf.then(|| pf.decision.clone()),
            distinct_particles: Some(pf.distinct_particles()),
            trend_change: None,
            warnings: Vec::new(),
        };
        s.add_warnings();
        s
    }

    /// Warnings from the diagnostics: split R-hat above 1.05, ESS below 400 (MCMC); fewer
    /// distinct particles than 1 % of the cloud (particle filters).
    fn add_warnings(&mut self) {
        if let Some(d) = &self.mcmc {
            if d.max_split_r_hat > 1.05 || d.max_split_r_hat.is_nan() {
                self.warnings.push(format!(
                    "MCMC not converged: max split R-hat {:.3} > 1.05; use more burn-in or samples",
                    d.max_split_r_hat
                ));
            }
            if d.min_effective_sample_size < 400.0 || d.min_effective_sample_size.is_nan() {
                self.warnings.push(format!(
                    "MCMC effective sample size {:.0} < 400: interval bounds are noisy",
                    d.min_effective_sample_size
                ));
            }
        }
        if let Some(k) = self.distinct_particles
            && (k as f64) < 0.01 * self.samples as f64
        {
            self.warnings.push(format!(
                "the particle cloud has collapsed to {k} distinct particles of {}: the intervals are too narrow (use rpf or skpf)",
                self.samples
            ));
        }
    }
}

/// The prognosis document (the CLI's JSON output).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PrognosisReport {
    /// The cycle the prognosis is made at.
    pub current_cycle: u32,
    /// Level of every interval.
    pub interval: f64,
    /// The fitter.
    pub method: Method,
    /// The seed.
    pub seed: u64,
    /// The integrator every S came from.
    pub integrator: Integrator,
    /// System EOL/RUL.
    pub system: SystemPrognosis,
    /// Per component.
    pub components: Vec<ComponentPrognosis>,
    /// The component whose degradation ends the system first.
    pub critical_component: Option<HealthParameter>,
    /// Replacement scenarios at the current cycle: every single component and all together,
    /// in both modes.
    pub what_if: Vec<WhatIfResult>,
    /// Single replacements ranked per mode.
    pub replacement_ranking: Vec<ReplacementRanking>,
    /// S band.
    pub performance_band: PerformanceBand,
    /// Fit summary and diagnostics.
    pub fit: FitSummary,
}

/// A report and the posterior it was computed from (store the posterior to redo what-if).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prognosis {
    /// The report.
    pub report: PrognosisReport,
    /// The samples.
    pub posterior: HealthPosterior,
}

/// A what-if request (the service's `POST …/what-if` body).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WhatIfRequest {
    /// Components to replace (non-empty, each one of the motor's health parameters).
    pub replace: Vec<HealthParameter>,
    /// Mode.
    pub mode: ReplacementMode,
    /// Replacement cycle (default: the posterior's current cycle; must not be earlier).
    #[serde(default)]
    pub at_cycle: Option<u32>,
}

/// Why a prognosis failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PrognosisError {
    /// Bad input.
    #[error("invalid input {field}: {reason}")]
    InvalidInput {
        /// The offending input.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Not enough cycles to fit.
    #[error("{got} observations from the fit start to the current cycle, at least {needed} needed")]
    TooFewObservations {
        /// Minimum.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// The MCMC fit failed.
    #[error("MCMC fit: {0}")]
    Mcmc(McmcError),
    /// A particle filter failed.
    #[error("particle filter: {0}")]
    Filter(#[from] PfError),
    /// The caller cancelled.
    #[error("cancelled")]
    Cancelled,
}

impl From<McmcError> for PrognosisError {
    fn from(e: McmcError) -> Self {
        match e {
            McmcError::Cancelled => Self::Cancelled,
            McmcError::TooFewObservations { needed, got } => {
                Self::TooFewObservations { needed, got }
            }
            other => Self::Mcmc(other),
        }
    }
}

/// The motor's components with the chosen models.
pub fn components_for(
    spec: &MotorSpec,
    models: &BTreeMap<HealthParameter, ModelKind>,
) -> Vec<ComponentModel> {
    spec.health_parameters
        .iter()
        .map(|p| ComponentModel {
            parameter: *p,
            model: models.get(p).copied().unwrap_or(ModelKind::default_for(*p)),
        })
        .collect()
}

/// A particle filter for this motor with the default priors.
///
/// # Errors
/// [`PfError::InvalidInput`] for bad options.
pub fn particle_filter_for(
    spec: &MotorSpec,
    kind: PfKind,
    models: &BTreeMap<HealthParameter, ModelKind>,
    options: ParticleOptions,
) -> Result<ParticleFilter, PfError> {
    particle_filter_with_priors(spec, kind, models, &BTreeMap::new(), options)
}

/// A particle filter for this motor; parameters without an entry in `priors` get the default
/// prior.
///
/// # Errors
/// [`PfError::InvalidInput`] for bad options or a prior of the wrong length.
pub fn particle_filter_with_priors(
    spec: &MotorSpec,
    kind: PfKind,
    models: &BTreeMap<HealthParameter, ModelKind>,
    priors: &BTreeMap<HealthParameter, ComponentPrior>,
    options: ParticleOptions,
) -> Result<ParticleFilter, PfError> {
    let components = components_for(spec, models);
    let priors = components
        .iter()
        .map(|c| {
            priors
                .get(&c.parameter)
                .cloned()
                .unwrap_or_else(|| ComponentPrior::default_for(c, spec.model.get(c.parameter)))
        })
        .collect();
    ParticleFilter::new(kind, components, priors, options)
}

fn validate_options(opts: &PrognosisOptions) -> Result<(), PrognosisError> {
    let bad = |field, reason: String| Err(PrognosisError::InvalidInput { field, reason });
    if !(opts.interval > 0.0 && opts.interval < 1.0) {
        return bad(
            "interval",
            format!("must be in (0, 1), got {}", opts.interval),
        );
    }
    if opts.samples < 10 {
        return bad("samples", format!("must be ≥ 10, got {}", opts.samples));
    }
    if opts.horizon == 0 {
        return bad("horizon", "must be ≥ 1".into());
    }
    if opts.band_samples == 0 || opts.band_points < 2 || opts.what_if_samples == 0 {
        return bad(
            "band_samples",
            "band_samples ≥ 1, band_points ≥ 2 and what_if_samples ≥ 1 are required".into(),
        );
    }
    Ok(())
}

/// Fits the degradation of every health parameter of `spec` to the per-cycle estimates
/// `observations` (values in `spec.health_parameters` order) and computes the report.
///
/// `progress(fraction)` is called as the work advances (0..1); returning `false` cancels.
///
/// # Errors
/// [`PrognosisError`]: invalid options or data, too few cycles, a failed fit, cancellation.
pub fn prognose_observations(
    spec: &MotorSpec,
    observations: &[Observation],
    opts: &PrognosisOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<Prognosis, PrognosisError> {
    validate_options(opts)?;
    let m = spec.health_parameters.len();
    crate::core::degradation::check_observations(observations, m).map_err(|reason| {
        PrognosisError::InvalidInput {
            field: "observations",
            reason,
        }
    })?;
    let last = observations
        .last()
        .ok_or(PrognosisError::TooFewObservations { needed: 4, got: 0 })?
        .cycle;
    let current = opts.current_cycle.unwrap_or(last);
    let mut data: Vec<Observation> = observations
        .iter()
        .filter(|o| o.cycle <= current)
        .cloned()
        .collect();
    let components = components_for(spec, &opts.models);

    let fpt = match opts.first_prediction_time {
        FirstPredictionTime::Off => None,
        FirstPredictionTime::At(c) => Some(c),
        FirstPredictionTime::Auto => (0..m)
            .filter_map(|j| {
                let series: Vec<(u32, f64)> = data.iter().map(|o| (o.cycle, o.values[j])).collect();
                first_prediction_time(
                    &series,
                    components[j].parameter.degradation_sign(),
                    &NaiveBayesOptions::default(),
                )
            })
            .min(),
    };
    if let Some(f) = fpt {
        data.retain(|o| o.cycle >= f);
    }
    let needed = 4;
    if data.len() < needed {
        return Err(PrognosisError::TooFewObservations {
            needed,
            got: data.len(),
        });
    }
    let fit_progress = |f: f64| progress(0.6 * f);
    let (mut posterior, mut fit) = fit_history(spec, &components, &data, opts, &fit_progress)?;
    if opts.trend_change != TrendChangePolicy::Off
        && let Some(check) = residual_check(&posterior, &data)
    {
        let mut tc = TrendChange {
            initial_check: check.clone(),
            change_cycle: None,
            refit_check: None,
            refit_used: false,
        };
        if check.misfit {
            let j = components
                .iter()
                .position(|c| c.parameter == check.parameter)
                .unwrap_or(0);
            let tau = locate_change(&data, j, components[j].model);
            let mut warning = format!(
                "trend change: the fit on cycles {}..{current} does not explain the last {} \
                 cycles of {} (mean residual {:+.1} noise std / √n, |z| > {}); ",
                data[0].cycle,
                check.window,
                check.parameter,
                check.z,
                change::MISFIT_Z
            );
            match tau {
                Some(tau) if opts.trend_change == TrendChangePolicy::Refit => {
                    let recent: Vec<Observation> =
                        data.iter().filter(|o| o.cycle >= tau).cloned().collect();
                    let refit_progress = |f: f64| progress(0.6 * f);
                    let (p2, f2) = fit_history(spec, &components, &recent, opts, &refit_progress)?;
                    let second = residual_check(&p2, &recent);
                    tc.change_cycle = Some(tau);
                    let better = second.as_ref().is_some_and(|c2| c2.z.abs() < check.z.abs());
                    if !better {
                        warning.push_str(&format!(
                            "the trend changed at about cycle {tau}, but a refit from there \
                            explains the recent cycles no better (z = {}): the first fit is kept and \
                            its EOL is likely wrong (try another method or more samples)",
                            second
                                .as_ref()
                                .map_or("n/a".to_owned(), |c2| format!("{:+.1}", c2.z))
                        ));
                        fit.warnings.push(warning);
                        tc.refit_check = second;
                        fit.trend_change = Some(tc);
                        posterior.current_cycle = current;
                        let report = report_from_posterior(spec, &posterior, opts, fit, &|f| {
                            progress(0.6 + 0.4 * f)
                        })?;
                        return Ok(Prognosis { report, posterior });
                    }
                    tc.refit_used = true;
                    warning.push_str(&format!(
                        "the trend changed at about cycle {tau}: refitted from there"
                    ));
                    posterior = p2;
                    let warnings = std::mem::take(&mut fit.warnings);
                    fit = f2;
                    fit.warnings.splice(0..0, warnings);
                    fit.warnings.push(warning);
                    if let Some(c2) = &second
                        && c2.misfit
                    {
                        fit.warnings.push(format!(
                            "the refit from cycle {tau} still does not explain the last {} cycles \
                             of {} (z = {:+.1}): the degradation model may not suit this history; \
                             treat the EOL interval as too narrow",
                            c2.window, c2.parameter, c2.z
                        ));
                    }
                    tc.refit_check = second;
                }
                Some(tau) => {
                    warning.push_str(&format!(
                        "the trend changed at about cycle {tau}; the EOL is likely wrong (fit from \
                         there: trend_change \"refit\" or first_prediction_time)"
                    ));
                    tc.change_cycle = Some(tau);
                    fit.warnings.push(warning);
                }
                None => {
                    warning.push_str("the EOL is likely wrong");
                    fit.warnings.push(warning);
                }
            }
        }
        fit.trend_change = Some(tc);
    }
    posterior.current_cycle = current;
    let report = report_from_posterior(spec, &posterior, opts, fit, &|f| progress(0.6 + 0.4 * f))?;
    Ok(Prognosis { report, posterior })
}

/// One fit of the degradation models to `data` with the chosen method.
fn fit_history(
    spec: &MotorSpec,
    components: &[ComponentModel],
    data: &[Observation],
    opts: &PrognosisOptions,
    fit_progress: &dyn Fn(f64) -> bool,
) -> Result<(HealthPosterior, FitSummary), PrognosisError> {
    let (posterior, mut fit) = match opts.method {
        Method::Mcmc => {
            let mo = McmcOptions {
                samples: opts.samples,
                chains: opts.mcmc_chains,
                burn_in: opts.mcmc_burn_in,
                thin: 1,
                seed: opts.seed,
            };
            let fit = fit_mcmc(components, data, &mo, fit_progress)?;
            let summary = FitSummary {
                method: opts.method,
                fit_start: data[0].cycle,
                observations: data.len(),
                samples: fit.posterior.len(),
                noise_std: components
                    .iter()
                    .map(|c| c.parameter)
                    .zip(fit.noise_std.iter().copied())
                    .collect(),
                mcmc: Some(fit.diagnostics),
                noise_correlation: Some(fit.noise_correlation),
                effective_sample_size: None,
                anomalies: None,
                decision: None,
                distinct_particles: None,
                trend_change: None,
                warnings: Vec::new(),
            };
            (fit.posterior, summary)
        }
        Method::Pf | Method::Rpf | Method::Skpf => {
            let kind = match opts.method {
                Method::Pf => PfKind::Sir,
                Method::Rpf => PfKind::Regularized,
                _ => PfKind::ShiftingKernel,
            };
            let po = ParticleOptions {
                particles: opts.samples,
                seed: opts.seed,
                ..opts.particle.clone()
            };
            let mut pf = particle_filter_with_priors(spec, kind, &opts.models, &opts.priors, po)?;
            for (k, o) in data.iter().enumerate() {
                pf.step(o)?;
                if k % 8 == 0 && !fit_progress(k as f64 / data.len() as f64) {
                    return Err(PrognosisError::Cancelled);
                }
            }
            let summary = FitSummary::from_filter(opts.method, &pf, data.len());
            (pf.posterior(opts.samples)?, summary)
        }
    };
    if fit.mcmc.is_some() {
        fit.add_warnings();
    }
    Ok((posterior, fit))
}

/// The observation of one cycle from its EKF estimate: the means in `spec.health_parameters`
/// order, with the estimate's covariance.
///
/// # Errors
/// [`PrognosisError::InvalidInput`] if the estimate lacks one of the motor's parameters.
pub fn observation_from_estimate(
    spec: &MotorSpec,
    cycle: u32,
    estimate: &CycleEstimate,
) -> Result<Observation, PrognosisError> {
    let values = spec
        .health_parameters
        .iter()
        .map(|p| {
            estimate
                .mean(*p)
                .ok_or_else(|| PrognosisError::InvalidInput {
                    field: "estimates",
                    reason: format!("the estimate of cycle {cycle} has no {p}"),
                })
        })
        .collect::<Result<Vec<f64>, _>>()?;
    let m = values.len();
    let covariance = (estimate.covariance.len() == m
        && estimate.covariance.iter().all(|r| r.len() == m))
    .then(|| estimate.covariance.clone());
    Ok(Observation {
        cycle,
        values,
        covariance,
    })
}

/// Fits and reports from the per-cycle EKF estimates of a motor (what the CLI `prognose` and
/// the service call). `estimates` must be in increasing cycle order; see
/// [`prognose_observations`] for the rest.
///
/// # Errors
/// As [`prognose_observations`], plus [`PrognosisError::InvalidInput`] for an estimate that
/// lacks a health parameter of the motor.
pub fn prognose(
    spec: &MotorSpec,
    estimates: &[(u32, CycleEstimate)],
    opts: &PrognosisOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<Prognosis, PrognosisError> {
    let observations = estimates
        .iter()
        .map(|(c, e)| observation_from_estimate(spec, *c, e))
        .collect::<Result<Vec<_>, _>>()?;
    prognose_observations(spec, &observations, opts, progress)
}

fn pick(n: usize, k: usize) -> Vec<usize> {
    let k = k.min(n).max(1);
    (0..k).map(|i| i * n / k).collect()
}

/// The full report from a posterior (any fitter), at `posterior.current_cycle` unless
/// `opts.current_cycle` is set.
///
/// # Errors
/// [`PrognosisError::InvalidInput`] for an empty posterior or components that are not the
/// motor's; [`PrognosisError::Cancelled`].
pub fn report_from_posterior(
    spec: &MotorSpec,
    posterior: &HealthPosterior,
    opts: &PrognosisOptions,
    fit: FitSummary,
    progress: &dyn Fn(f64) -> bool,
) -> Result<PrognosisReport, PrognosisError> {
    Ok(report_body(spec, posterior, opts, progress)?.with_fit(fit))
}

/// [`report_from_posterior`] with the fit summary computed by `fit` on one rayon worker while
/// the report's first parts start on the other (a live refresh: the summary of a particle
/// cloud sorts it, and nothing of the report needs it until the end). Not cancellable.
///
/// # Errors
/// As [`report_from_posterior`] (but not [`PrognosisError::Cancelled`]).
pub fn report_from_posterior_beside(
    spec: &MotorSpec,
    posterior: &HealthPosterior,
    opts: &PrognosisOptions,
    fit: impl FnOnce() -> FitSummary + Send,
) -> Result<PrognosisReport, PrognosisError> {
    let (fit, body) = rayon::join(fit, || report_body(spec, posterior, opts, &|_| true));
    Ok(body?.with_fit(fit))
}

/// A report but for its fit summary, and the warning the summary gets from it.
struct ReportBody {
    current_cycle: u32,
    interval: f64,
    seed: u64,
    integrator: Integrator,
    system: SystemPrognosis,
    components: Vec<ComponentPrognosis>,
    critical_component: Option<HealthParameter>,
    what_if: Vec<WhatIfResult>,
    replacement_ranking: Vec<ReplacementRanking>,
    performance_band: PerformanceBand,
    zero_width: Option<String>,
}

impl ReportBody {
    fn with_fit(self, mut fit: FitSummary) -> PrognosisReport {
        if let Some(w) = self.zero_width
            && !fit.warnings.iter().any(|w| w.starts_with("zero-width"))
        {
            fit.warnings.push(w);
        }
        PrognosisReport {
            current_cycle: self.current_cycle,
            interval: self.interval,
            method: fit.method,
            seed: self.seed,
            integrator: self.integrator,
            system: self.system,
            components: self.components,
            critical_component: self.critical_component,
            what_if: self.what_if,
            replacement_ranking: self.replacement_ranking,
            performance_band: self.performance_band,
            fit,
        }
    }
}

fn report_body(
    spec: &MotorSpec,
    posterior: &HealthPosterior,
    opts: &PrognosisOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<ReportBody, PrognosisError> {
    validate_options(opts)?;
    check_posterior(spec, posterior)?;
    let current = opts.current_cycle.unwrap_or(posterior.current_cycle);
    let perf = spec.performance_model();
    let (s0, threshold) = spec.initial_performance_and_threshold();
    let engine = Engine::new(perf, spec.model, threshold, posterior);
    let at = At {
        engine: &engine,
        current,
        end: current.saturating_add(opts.horizon),
        level: opts.interval,
        none: Scenario::none(posterior.components.len()),
    };
    let (system, eol) = system_prognosis(&at, s0, opts, progress)?;
    let zero_width = zero_width_warning(&system.eol, at.level);
    let components = component_prognoses(&at, spec, posterior);
    let critical_component = components
        .iter()
        .filter_map(|c| c.eol.and_then(|e| e.median).map(|e| (e, c.parameter)))
        .min()
        .map(|(_, p)| p);
    if !progress(0.55) {
        return Err(PrognosisError::Cancelled);
    }
    let what_if = all_what_ifs(&at, posterior, &eol, opts, progress)?;
    let replacement_ranking = rank_replacements(&what_if);
    let performance_band = performance_band(&at, posterior, &eol, system.eol, opts);
    if !progress(1.0) {
        return Err(PrognosisError::Cancelled);
    }
    Ok(ReportBody {
        current_cycle: current,
        interval: at.level,
        seed: opts.seed,
        integrator: spec.integrator,
        system,
        components,
        critical_component,
        what_if,
        replacement_ranking,
        performance_band,
        zero_width,
    })
}

/// What every part of a report is computed at: the posterior's physics, the current cycle,
/// the end of the EOL search and the interval level.
struct At<'e> {
    engine: &'e Engine<'e>,
    current: u32,
    end: u32,
    level: f64,
    none: Scenario,
}

/// System EOL per sample (and S now), in parallel chunks, and the system prognosis; the
/// per-sample EOLs are returned too (`None`: beyond the horizon).
fn system_prognosis(
    at: &At<'_>,
    s0: f64,
    opts: &PrognosisOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<(SystemPrognosis, Vec<Option<u32>>), PrognosisError> {
    let (engine, current, end, none) = (at.engine, at.current, at.end, &at.none);
    let threshold = engine.threshold;
    let n = engine.posterior.len();
    let per_sample = engine::par_chunks(
        n,
        |done| progress(0.5 * done as f64 / n as f64),
        |range| {
            let mut guess = Guess::Near(current.saturating_add(1));
            range
                .map(|s| {
                    let now = engine.performance(s, none, current);
                    let (e, next) = engine.system_eol(s, none, current, end, guess, Some(now));
                    guess = next;
                    (now, e)
                })
                .collect()
        },
    )
    .ok_or(PrognosisError::Cancelled)?;
    let (s_now, eol): (Vec<f64>, Vec<Option<u32>>) = per_sample.into_iter().unzip();
    let eol_interval = CycleInterval::from_samples(&eol, at.level);
    let eol_f: Vec<f64> = eol
        .iter()
        .map(|e| e.map_or(f64::INFINITY, f64::from))
        .collect();
    let eol_samples = Samples::new(eol_f);
    let system = SystemPrognosis {
        initial: s0,
        current: Samples::new(s_now).median().unwrap_or(f64::NAN),
        threshold,
        eol: eol_interval,
        rul: eol_interval.minus(current),
        survival: opts
            .survival_horizons
            .iter()
            .map(|&c| Survival {
                cycles: c,
                probability: eol_samples.fraction_above(f64::from(current) + f64::from(c)),
            })
            .collect(),
        beyond_horizon: eol.iter().filter(|e| e.is_none()).count() as f64 / n as f64,
    };
    Ok((system, eol))
}

/// The warning of an EOL interval without width.
fn zero_width_warning(eol: &CycleInterval, level: f64) -> Option<String> {
    let (lo, hi) = (eol.lower?, eol.upper?);
    (lo == hi).then(|| {
        format!(
            "zero-width interval: every posterior sample fails at cycle {lo}, so the {:.0} % EOL \
             interval [{lo}, {hi}] has no width; the fit's uncertainty has collapsed (a particle \
             cloud that lost its diversity, or too little noise in the estimates) and the true EOL \
             can lie outside it",
            100.0 * level
        )
    })
}

/// Each component's health now, its threshold, health index and EOL/RUL.
fn component_prognoses(
    at: &At<'_>,
    spec: &MotorSpec,
    posterior: &HealthPosterior,
) -> Vec<ComponentPrognosis> {
    let (engine, current, end, none, level) = (at.engine, at.current, at.end, &at.none, at.level);
    let n = engine.posterior.len();
    let perf = spec.performance_model();
    let mut components = Vec::with_capacity(posterior.components.len());
    for (j, c) in posterior.components.iter().enumerate() {
        let p = c.parameter;
        let h0 = spec.model.get(p);
        let now: Vec<f64> = (0..n)
            .map(|s| engine.component(s, j, none, f64::from(current)))
            .collect();
        let h_now = Samples::new(now).median().unwrap_or(f64::NAN);
        let thr = perf
            .component_threshold(&spec.model, p, engine.threshold)
            .ok();
        let (eol_c, rul_c, hi) = match thr {
            Some(thr) => {
                let sign = p.degradation_sign();
                let e: Vec<Option<u32>> = engine::par_chunks(
                    n,
                    |_| true,
                    |range| {
                        let mut g = Guess::Near(current.saturating_add(1));
                        range
                            .map(|s| {
                                // sign·(thr − h) < 0 exactly when sign·(h − thr) > 0.
                                let (r, next) =
                                    engine::first_crossing(current, end, g, None, |t| {
                                        sign * (thr - engine.component(s, j, none, f64::from(t)))
                                    });
                                g = next;
                                r
                            })
                            .collect()
                    },
                )
                .expect("never cancelled");
                let ci = CycleInterval::from_samples(&e, level);
                let hi = if h0 != thr {
                    Some((h0 - h_now) / (h0 - thr))
                } else {
                    None
                };
                (Some(ci), Some(ci.minus(current)), hi)
            }
            None => (None, None, None),
        };
        components.push(ComponentPrognosis {
            parameter: p,
            model: c.model,
            initial: h0,
            current: h_now,
            threshold: thr,
            health_index: hi,
            eol: eol_c,
            rul: rul_c,
        });
    }
    components
}

/// What-if: every single component and all together, both modes.
fn all_what_ifs(
    at: &At<'_>,
    posterior: &HealthPosterior,
    eol: &[Option<u32>],
    opts: &PrognosisOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<Vec<WhatIfResult>, PrognosisError> {
    let m = posterior.components.len();
    let mut sets: Vec<Vec<HealthParameter>> = posterior
        .components
        .iter()
        .map(|c| vec![c.parameter])
        .collect();
    if m > 1 {
        sets.push(posterior.components.iter().map(|c| c.parameter).collect());
    }
    let subset = pick(at.engine.posterior.len(), opts.what_if_samples);
    let runs: Vec<(ReplacementMode, &[HealthParameter])> =
        [ReplacementMode::Frozen, ReplacementMode::Restart]
            .into_iter()
            .flat_map(|mode| sets.iter().map(move |set| (mode, set.as_slice())))
            .collect();
    // The what-ifs are independent: run them side by side (each one's samples are fewer than
    // a parallel chunk), in batches between progress checks; the results keep their order.
    let mut what_if = Vec::with_capacity(runs.len());
    for batch in runs.chunks(WHAT_IFS_PER_PROGRESS) {
        if !progress(0.55 + 0.35 * what_if.len() as f64 / runs.len() as f64) {
            return Err(PrognosisError::Cancelled);
        }
        what_if.par_extend(batch.par_iter().map(|&(mode, set)| {
            run_what_if(
                at.engine, eol, &subset, set, mode, at.current, at.end, at.level,
            )
        }));
    }
    Ok(what_if)
}

/// What-ifs run in parallel between two progress (cancellation) checks.
const WHAT_IFS_PER_PROGRESS: usize = 4;

/// Single replacements ranked by median added life, per mode.
fn rank_replacements(what_if: &[WhatIfResult]) -> Vec<ReplacementRanking> {
    [ReplacementMode::Frozen, ReplacementMode::Restart]
        .into_iter()
        .map(|mode| {
            let mut singles: Vec<(f64, HealthParameter)> = what_if
                .iter()
                .filter(|w| w.mode == mode && w.replace.len() == 1)
                // A replacement without a finite added life (its EOL is not known within the
                // horizon) is not ranked: the ranking serves only finite numbers.
                .filter_map(|w| {
                    w.added_life
                        .map(|a| a.median)
                        .filter(|m| m.is_finite())
                        .map(|m| (m, w.replace[0]))
                })
                .collect();
            singles.sort_by(|a, b| b.0.total_cmp(&a.0));
            ReplacementRanking {
                mode,
                ranked: singles.iter().map(|x| x.1).collect(),
                added_life_median: singles.iter().map(|x| x.0).collect(),
            }
        })
        .collect()
}

/// S band from the fit start to past the upper EOL bound.
fn performance_band(
    at: &At<'_>,
    posterior: &HealthPosterior,
    eol: &[Option<u32>],
    eol_interval: CycleInterval,
    opts: &PrognosisOptions,
) -> PerformanceBand {
    let (engine, current, end, none) = (at.engine, at.current, at.end, &at.none);
    let band_idx = pick(engine.posterior.len(), opts.band_samples);
    let last_finite = eol.iter().flatten().copied().max().unwrap_or(current);
    let band_end = eol_interval.upper.unwrap_or(last_finite).max(current + 1);
    let band_end = band_end
        .saturating_add((band_end - posterior.fit_start.min(band_end)) / 10 + 1)
        .min(end);
    let start = posterior.fit_start.min(current);
    let span = band_end - start;
    let stride = (span.div_ceil(opts.band_points as u32 - 1)).max(1);
    let mut cycles = Vec::new();
    let mut t = start;
    loop {
        cycles.push(t);
        if t >= band_end {
            break;
        }
        t = (t + stride).min(band_end);
    }
    let points: Vec<BandPoint> = cycles
        .par_iter()
        .filter_map(|&t| {
            let vals: Vec<f64> = band_idx
                .iter()
                .map(|&s| engine.performance(s, none, t))
                .collect();
            Samples::new(vals).interval(at.level).map(|iv| BandPoint {
                cycle: t,
                median: iv.median,
                lower: iv.lower,
                upper: iv.upper,
            })
        })
        .collect();
    PerformanceBand {
        samples: band_idx.len(),
        stride,
        points,
    }
}

#[allow(clippy::too_many_arguments)]
fn run_what_if(
    engine: &Engine<'_>,
    base_eol: &[Option<u32>],
    subset: &[usize],
    replace: &[HealthParameter],
    mode: ReplacementMode,
    at: u32,
    end: u32,
    level: f64,
) -> WhatIfResult {
    let treatment = engine
        .posterior
        .components
        .iter()
        .map(|c| {
            if replace.contains(&c.parameter) {
                match mode {
                    ReplacementMode::Frozen => Treatment::Frozen,
                    ReplacementMode::Restart => Treatment::Restart,
                }
            } else {
                Treatment::Fitted
            }
        })
        .collect();
    let scenario = Scenario { at, treatment };
    let new_eol: Vec<Option<u32>> = engine::par_chunks(
        subset.len(),
        |_| true,
        |range| {
            let mut guess = Guess::Near(at.saturating_add(1));
            // The previous sample's EOL gained by the replacement: this sample's base EOL
            // plus that is where its search starts.
            let mut gained: Option<i64> = None;
            range
                .map(|i| {
                    let s = subset[i];
                    // Failing before the replacement: the replacement comes too late.
                    match base_eol[s] {
                        Some(b) if b < at => Some(b),
                        base => {
                            let shifted = |d: i64| {
                                (i64::from(base.unwrap_or(0)) + d).clamp(0, i64::from(u32::MAX))
                                    as u32
                            };
                            let g = match (guess, base.and(gained)) {
                                (Guess::Sloped(_, slope), Some(d)) => {
                                    Guess::Sloped(shifted(d), slope)
                                }
                                (Guess::Near(_), Some(d)) => Guess::Near(shifted(d)),
                                _ => guess,
                            };
                            let (e, next) = engine.system_eol(s, &scenario, at, end, g, None);
                            guess = next;
                            if let (Some(e), Some(b)) = (e, base) {
                                gained = Some(i64::from(e) - i64::from(b));
                            }
                            e
                        }
                    }
                })
                .collect()
        },
    )
    .expect("never cancelled");
    let added: Vec<f64> = subset
        .iter()
        .zip(&new_eol)
        .filter_map(|(&s, e)| match (e, base_eol[s]) {
            (Some(e), Some(b)) => Some(f64::from(*e) - f64::from(b)),
            _ => None,
        })
        .collect();
    let eol = CycleInterval::from_samples(&new_eol, level);
    WhatIfResult {
        replace: replace.to_vec(),
        mode,
        at_cycle: at,
        system_eol: eol,
        system_rul: eol.minus(at),
        added_life: Samples::new(added).interval(level),
        samples: subset.len(),
    }
}

fn check_posterior(spec: &MotorSpec, posterior: &HealthPosterior) -> Result<(), PrognosisError> {
    if posterior.is_empty() {
        return Err(PrognosisError::InvalidInput {
            field: "posterior",
            reason: "has no samples".into(),
        });
    }
    let d = posterior.dim();
    if let Some((i, s)) = posterior
        .samples
        .iter()
        .enumerate()
        .find(|(_, s)| s.len() != d || s.iter().any(|v| !v.is_finite()))
    {
        return Err(PrognosisError::InvalidInput {
            field: "posterior",
            reason: format!(
                "sample {i} has {} values (expected {d}) or a non-finite one",
                s.len()
            ),
        });
    }
    for c in &posterior.components {
        if !spec.health_parameters.contains(&c.parameter) {
            return Err(PrognosisError::InvalidInput {
                field: "posterior",
                reason: format!("{} is not a health parameter of the motor", c.parameter),
            });
        }
    }
    Ok(())
}

/// The first cycle in [from, from + horizon] at which component `j` of each posterior sample is
/// past `threshold` in its degrading direction `sign` (+1: fails above, −1: fails below); `None`
/// for samples that do not cross within the horizon. For a health indicator that is itself the
/// performance (e.g. the quadcopter's maximum thrust, Sect. 5.4.2), this is the EOL.
///
/// # Panics
/// If `j` is not a component index of the posterior.
pub fn component_crossings(
    posterior: &HealthPosterior,
    j: usize,
    threshold: f64,
    sign: f64,
    from: u32,
    horizon: u32,
) -> Vec<Option<u32>> {
    let model = posterior.components[j].model.model();
    let end = from.saturating_add(horizon);
    let mut guess = Guess::Near(from.saturating_add(1));
    (0..posterior.len())
        .map(|s| {
            let theta = posterior.theta(s, j);
            let (r, next) = engine::first_crossing(from, end, guess, None, |t| {
                sign * (threshold - model.value(theta, f64::from(t)))
            });
            guess = next;
            r
        })
        .collect()
}

/// A quick RUL summary of an incrementally stepped particle filter (the service's per-upload
/// answer), from an evenly spaced subsample of its particles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RulSummary {
    /// The filter's current cycle.
    pub current_cycle: u32,
    /// Interval level.
    pub interval: f64,
    /// Posterior median of S now.
    pub performance: f64,
    /// System EOL.
    pub system_eol: CycleInterval,
    /// System RUL.
    pub system_rul: CycleInterval,
    /// Per component: (parameter, posterior median now, component EOL if it has a threshold).
    pub components: Vec<ComponentNow>,
    /// Effective sample size of the cloud.
    pub effective_sample_size: f64,
    /// True if the last step was flagged as an anomaly (SKPF).
    pub anomaly: bool,
    /// Particles used for the summary.
    pub samples: usize,
}

/// One component of a [`RulSummary`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComponentNow {
    /// The parameter.
    pub parameter: HealthParameter,
    /// Posterior median now.
    pub current: f64,
    /// Component EOL (`None` if the parameter alone cannot fail the system).
    pub eol: Option<CycleInterval>,
}

/// System and component EOL from the current particles of `filter` (`samples` of them, e.g.
/// 500: ≈ 5-10 ms in a release build for the Sect. 3 motor).
///
/// # Errors
/// [`PrognosisError::Filter`] before the first step; [`PrognosisError::InvalidInput`] for a
/// filter whose components are not the motor's or a bad `interval`.
pub fn rul_summary(
    spec: &MotorSpec,
    filter: &ParticleFilter,
    samples: usize,
    interval: f64,
) -> Result<RulSummary, PrognosisError> {
    if !(interval > 0.0 && interval < 1.0) {
        return Err(PrognosisError::InvalidInput {
            field: "interval",
            reason: format!("must be in (0, 1), got {interval}"),
        });
    }
    let posterior = filter.posterior(samples.max(1))?;
    check_posterior(spec, &posterior)?;
    let current = posterior.current_cycle;
    let (_, threshold) = spec.initial_performance_and_threshold();
    let perf = spec.performance_model();
    let engine = Engine::new(perf.clone(), spec.model, threshold, &posterior);
    let none = Scenario::none(posterior.components.len());
    let end = current.saturating_add(5000);
    let mut guess = Guess::Near(current.saturating_add(1));
    let mut s_now = Vec::with_capacity(posterior.len());
    let eol: Vec<Option<u32>> = (0..posterior.len())
        .map(|s| {
            let now = engine.performance(s, &none, current);
            s_now.push(now);
            let (e, next) = engine.system_eol(s, &none, current, end, guess, Some(now));
            guess = next;
            e
        })
        .collect();
    let system_eol = CycleInterval::from_samples(&eol, interval);
    let components = posterior
        .components
        .iter()
        .enumerate()
        .map(|(j, c)| {
            let now: Vec<f64> = (0..posterior.len())
                .map(|s| engine.component(s, j, &none, f64::from(current)))
                .collect();
            let eol = perf
                .component_threshold(&spec.model, c.parameter, threshold)
                .ok()
                .map(|thr| {
                    let e = component_crossings(
                        &posterior,
                        j,
                        thr,
                        c.parameter.degradation_sign(),
                        current,
                        5000,
                    );
                    CycleInterval::from_samples(&e, interval)
                });
            ComponentNow {
                parameter: c.parameter,
                current: Samples::new(now).median().unwrap_or(f64::NAN),
                eol,
            }
        })
        .collect();
    Ok(RulSummary {
        current_cycle: current,
        interval,
        performance: Samples::new(s_now).median().unwrap_or(f64::NAN),
        system_eol,
        system_rul: system_eol.minus(current),
        components,
        effective_sample_size: filter.effective_sample_size(),
        anomaly: filter.decision.last().is_some_and(|d| d.anomaly),
        samples: posterior.len(),
    })
}

/// The system EOL of every posterior sample, searched over [current, current + horizon]
/// (`None`: beyond the horizon), e.g. for a histogram or for [`crate::core::metrics::crps`].
///
/// # Errors
/// [`PrognosisError::InvalidInput`] for a posterior that does not fit the motor.
pub fn system_eol_samples(
    spec: &MotorSpec,
    posterior: &HealthPosterior,
    current: u32,
    horizon: u32,
) -> Result<Vec<Option<u32>>, PrognosisError> {
    check_posterior(spec, posterior)?;
    let (_, threshold) = spec.initial_performance_and_threshold();
    let engine = Engine::new(spec.performance_model(), spec.model, threshold, posterior);
    let none = Scenario::none(posterior.components.len());
    let end = current.saturating_add(horizon);
    Ok(engine::par_chunks(
        posterior.len(),
        |_| true,
        |range| {
            let mut guess = Guess::Near(current.saturating_add(1));
            range
                .map(|s| {
                    let (e, next) = engine.system_eol(s, &none, current, end, guess, None);
                    guess = next;
                    e
                })
                .collect()
        },
    )
    .expect("never cancelled"))
}

/// Options of a standalone what-if.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WhatIfOptions {
    /// Interval level (default 0.95).
    pub interval: f64,
    /// Search horizon beyond the replacement cycle (default 5000).
    pub horizon: u32,
    /// Samples used (default: all).
    pub samples: Option<usize>,
}

impl Default for WhatIfOptions {
    fn default() -> Self {
        Self {
            interval: 0.95,
            horizon: 5000,
            samples: None,
        }
    }
}

/// One what-if scenario from a stored posterior (e.g. the latest fit of a motor).
///
/// # Errors
/// [`PrognosisError::InvalidInput`] if `replace` is empty or names a parameter that is not in
/// the posterior, if `at_cycle` is before the posterior's current cycle, or the posterior is
/// unusable.
pub fn what_if(
    spec: &MotorSpec,
    posterior: &HealthPosterior,
    request: &WhatIfRequest,
    opts: &WhatIfOptions,
) -> Result<WhatIfResult, PrognosisError> {
    check_posterior(spec, posterior)?;
    let bad = |field, reason: String| Err(PrognosisError::InvalidInput { field, reason });
    if request.replace.is_empty() {
        return bad("replace", "name at least one component".into());
    }
    if let Some(p) = request
        .replace
        .iter()
        .find(|p| !posterior.components.iter().any(|c| c.parameter == **p))
    {
        return bad(
            "replace",
            format!("{p} is not a fitted component of this motor"),
        );
    }
    if !(opts.interval > 0.0 && opts.interval < 1.0) {
        return bad(
            "interval",
            format!("must be in (0, 1), got {}", opts.interval),
        );
    }
    let current = posterior.current_cycle;
    let at = request.at_cycle.unwrap_or(current);
    if at < current {
        return bad(
            "at_cycle",
            format!("{at} is before the fit's current cycle {current}"),
        );
    }
    let (_, threshold) = spec.initial_performance_and_threshold();
    let engine = Engine::new(spec.performance_model(), spec.model, threshold, posterior);
    let n = posterior.len();
    let subset = pick(n, opts.samples.unwrap_or(n));
    let end = current.saturating_add(opts.horizon);
    let none = Scenario::none(posterior.components.len());
    let mut base = vec![None; n];
    let subset_eol = engine::par_chunks(
        subset.len(),
        |_| true,
        |range| {
            let mut g = Guess::Near(current.saturating_add(1));
            range
                .map(|i| {
                    let (e, next) = engine.system_eol(subset[i], &none, current, end, g, None);
                    g = next;
                    e
                })
                .collect()
        },
    )
    .expect("never cancelled");
    for (&s, e) in subset.iter().zip(subset_eol) {
        base[s] = e;
    }
    Ok(run_what_if(
        &engine,
        &base,
        &subset,
        &request.replace,
        request.mode,
        at,
        at.saturating_add(opts.horizon),
        opts.interval,
    ))
}

/// The fitted trajectory of one health parameter into the future, as quantiles over the
/// posterior: for plotting the fit against the estimates (Fig. 7a/c/e, 10a/c).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HealthBand {
    /// The parameter.
    pub parameter: HealthParameter,
    /// Median and central interval of the parameter's value at each cycle.
    pub points: Vec<BandPoint>,
}

/// [`HealthBand`]s of every component of `posterior` at the given cycles, from at most
/// `samples` posterior samples (evenly spaced through it), with central intervals of `level`.
/// Pure model evaluation: no physics, so cheap (m × cycles × samples model values).
pub fn health_bands(
    posterior: &HealthPosterior,
    cycles: &[u32],
    samples: usize,
    level: f64,
) -> Vec<HealthBand> {
    let idx = pick(posterior.len(), samples);
    posterior
        .components
        .iter()
        .enumerate()
        .map(|(j, c)| {
            let model = c.model.model();
            let points = cycles
                .iter()
                .filter_map(|&t| {
                    let vals: Vec<f64> = idx
                        .iter()
                        .filter(|&&s| s < posterior.len())
                        .map(|&s| model.value(posterior.theta(s, j), f64::from(t)))
                        .filter(|v| v.is_finite())
                        .collect();
                    Samples::new(vals).interval(level).map(|iv| BandPoint {
                        cycle: t,
                        median: iv.median,
                        lower: iv.lower,
                        upper: iv.upper,
                    })
                })
                .collect();
            HealthBand {
                parameter: c.parameter,
                points,
            }
        })
        .collect()
}
