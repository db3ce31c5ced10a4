//! The seam between the service and the numerics core.
//!
//! Every call from `app` into `crate::core` goes through this module, so the job runner,
//! the store and both transports depend on a handful of functions whose signatures are
//! owned here: per-cycle estimation, CSV parsing, the prognosis fit, what-if and the live
//! particle filter. Everything crosses the seam typed: the prognosis result is the core's
//! [`PrognosisReport`] (the CLI's JSON document when serialised), the posterior a
//! [`HealthPosterior`], what-if answers [`WhatIfResult`]s.

use super::error::AppError;
use crate::core::degradation::particle::{ParticleFilter, ParticleOptions, PfKind};
use crate::core::degradation::{HealthPosterior, Observation};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{
    self, FitSummary, Method, PrognosisError, PrognosisOptions, PrognosisReport, ReplacementMode,
    WhatIfOptions, WhatIfResult,
};
use crate::core::spec::MotorSpec;
use serde::{Deserialize, Serialize};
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
    // The core validates the samples first, with the error `validate_cycle` gives.
    Ok(crate::core::estimate::estimate_cycle(spec, data)?)
}

/// [`estimate_cycle`] of each cycle of one motor, answer j exactly `estimate_cycle` of cycle j;
/// the cycles run side by side in the filter where they can
/// ([`crate::core::estimate::estimate_cycles`]).
pub fn estimate_cycles(
    spec: &MotorSpec,
    cycles: &[&CycleData],
) -> Vec<Result<CycleEstimate, AppError>> {
    crate::core::estimate::estimate_cycles(spec, cycles)
        .into_iter()
        .map(|e| e.map_err(AppError::from))
        .collect()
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PrognosisParams {
    /// The fitter: `mcmc`, `pf`, `rpf` or `skpf`.
    pub method: Method,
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

fn options_of(params: &PrognosisParams) -> PrognosisOptions {
    PrognosisOptions {
        current_cycle: params.current_cycle,
        method: params.method,
        samples: params.samples as usize,
        seed: params.seed,
        interval: params.interval,
        ..PrognosisOptions::default()
    }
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
    let opts = options_of(params);
    match prognosis::prognose(spec, estimates, &opts, progress) {
        Ok(p) => Ok(PrognosisOutcome::Done {
            report: Box::new(p.report),
            posterior: Box::new(p.posterior),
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
        /// The prognosis report (the CLI's document).
        report: Box<PrognosisReport>,
        /// The posterior samples.
        posterior: Box<HealthPosterior>,
    },
    /// The callback asked to stop.
    Stopped,
}

/// The persisted state of a live particle filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct LiveState {
    filter: ParticleFilter,
    /// Cycles folded in so far.
    observations: usize,
}

/// Magic and format version of the binary live state (a legacy JSON state starts with `{`).
const LIVE_MAGIC: &[u8; 4] = b"MPF\x01";

/// Version 1 of the binary live state, encoded with postcard after [`LIVE_MAGIC`]: the
/// particle cloud and its log-weights as raw little-endian f64 (8 bytes each, no text), the
/// small rest of the filter (components, priors, options, decision history) as JSON.
#[derive(Deserialize)]
struct LiveBinaryV1 {
    filter_without_cloud: String,
    observations: u64,
    particles: Vec<f64>,
    log_weights: Vec<f64>,
}

/// [`LiveBinaryV1`] as written: the cloud borrowed (postcard encodes a slice and a `Vec`
/// alike).
#[derive(Serialize)]
struct LiveBinaryV1Ref<'a> {
    filter_without_cloud: String,
    observations: u64,
    particles: &'a [f64],
    log_weights: &'a [f64],
}

impl LiveState {
    /// The binary state (version 1). The cloud is moved out for the JSON of the rest and
    /// put back.
    fn encode(&mut self) -> Result<Vec<u8>, AppError> {
        let particles = std::mem::take(&mut self.filter.particles);
        let log_weights = std::mem::take(&mut self.filter.log_weights);
        let rest = serde_json::to_string(&self.filter);
        self.filter.particles = particles;
        self.filter.log_weights = log_weights;
        let v1 = LiveBinaryV1Ref {
            filter_without_cloud: rest.map_err(AppError::internal)?,
            observations: self.observations as u64,
            particles: &self.filter.particles,
            log_weights: &self.filter.log_weights,
        };
        let mut out = Vec::with_capacity(
            LIVE_MAGIC.len()
                + 16
                + v1.filter_without_cloud.len()
                + 8 * (v1.particles.len() + v1.log_weights.len()),
        );
        out.extend_from_slice(LIVE_MAGIC);
        postcard::to_io(&v1, &mut out)
            .map_err(|e| AppError::internal(format!("live state: {e}")))?;
        Ok(out)
    }

    /// Reads a binary state, or a JSON state written by an older version.
    fn decode(bytes: &[u8]) -> Result<Self, AppError> {
        let corrupt = |e: String| AppError::internal(format!("live filter state: {e}"));
        if let Some(rest) = bytes.strip_prefix(LIVE_MAGIC) {
            let v1: LiveBinaryV1 =
                postcard::from_bytes(rest).map_err(|e| corrupt(e.to_string()))?;
            let mut filter: ParticleFilter = serde_json::from_str(&v1.filter_without_cloud)
                .map_err(|e| corrupt(e.to_string()))?;
            filter.particles = v1.particles;
            filter.log_weights = v1.log_weights;
            let observations =
                usize::try_from(v1.observations).map_err(|e| corrupt(e.to_string()))?;
            Ok(Self {
                filter,
                observations,
            })
        } else if bytes.first() == Some(&b'{') {
            // Straight from text to the typed state (no `serde_json::Value` tree).
            serde_json::from_slice(bytes).map_err(|e| corrupt(e.to_string()))
        } else {
            Err(corrupt(format!(
                "unknown format (first bytes {:02x?})",
                &bytes[..bytes.len().min(4)]
            )))
        }
    }
}

/// What [`live_step`] returns: the new binary state and, once the filter predicts, the report.
pub type LiveOutcome = (Vec<u8>, Option<PrognosisReport>);

/// Observations a particle filter needs before it predicts (the core's minimum for a fit).
const LIVE_MIN_OBSERVATIONS: usize = 4;

/// Magic and format version of a live-filter journal entry (one folded cycle).
const FOLD_MAGIC: &[u8; 4] = b"MPJ\x01";

/// Version 1 of a journal entry, encoded with postcard after [`FOLD_MAGIC`]: the observation
/// the filter stepped on (its values and covariance as raw f64), so a replay steps on exactly
/// the same numbers.
#[derive(Serialize, Deserialize)]
struct FoldV1 {
    values: Vec<f64>,
    covariance: Option<Vec<Vec<f64>>>,
}

/// One cycle folded into a live filter: the cycle and the journal entry that replays it.
pub type LiveFold = (u32, Vec<u8>);

/// A motor's live particle filter, decoded: what the app keeps between uploads.
///
/// Its durable form is a checkpoint (the binary state at some cycle) plus a journal of the
/// cycles folded in since, each with the observation it stepped on. The filter's steps are
/// deterministic (each cycle's random numbers come from the seed and the cycle alone), so
/// [`restore`](Self::restore) of a checkpoint and its journal gives, bit for bit, the filter
/// that folded them one by one.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveFilter {
    live: LiveState,
}

impl LiveFilter {
    /// A filter that has seen nothing yet.
    ///
    /// # Errors
    /// [`AppError::Internal`] for `method: mcmc` (refused when the motor is created);
    /// [`AppError::InvalidInput`] for options the core refuses.
    pub fn start(spec: &MotorSpec, options: &super::AutoPrognosis) -> Result<Self, AppError> {
        let kind = match options.method {
            Method::Pf => PfKind::Sir,
            Method::Rpf => PfKind::Regularized,
            Method::Skpf => PfKind::ShiftingKernel,
            // Refused when the motor is created; a stored row saying otherwise is corrupt.
            Method::Mcmc => {
                return Err(AppError::internal(
                    "live RUL with method mcmc: only particle filters run incrementally",
                ));
            }
        };
        let po = ParticleOptions {
            particles: options.samples as usize,
            seed: options.seed,
            ..ParticleOptions::default()
        };
        Ok(Self {
            live: LiveState {
                filter: prognosis::particle_filter_for(spec, kind, &BTreeMap::new(), po)
                    .map_err(PrognosisError::from)?,
                observations: 0,
            },
        })
    }

    /// The filter of a checkpoint (binary, or a JSON state written by an older version) with
    /// the journal entries after it folded in, in order.
    ///
    /// # Errors
    /// [`AppError::Internal`] for a corrupt checkpoint or entry; [`AppError::Infeasible`]
    /// when a replayed step degenerates.
    pub fn restore(checkpoint: &[u8], journal: &[LiveFold]) -> Result<Self, AppError> {
        let mut f = Self {
            live: LiveState::decode(checkpoint)?,
        };
        for (cycle, entry) in journal {
            let corrupt =
                |e: String| AppError::internal(format!("live filter journal, cycle {cycle}: {e}"));
            let rest = entry
                .strip_prefix(FOLD_MAGIC)
                .ok_or_else(|| corrupt("unknown format".into()))?;
            let v1: FoldV1 = postcard::from_bytes(rest).map_err(|e| corrupt(e.to_string()))?;
            f.step(&Observation {
                cycle: *cycle,
                values: v1.values,
                covariance: v1.covariance,
            })?;
        }
        Ok(f)
    }

    fn step(&mut self, o: &Observation) -> Result<(), AppError> {
        self.live.filter.step(o).map_err(PrognosisError::from)?;
        self.live.observations += 1;
        Ok(())
    }

    /// Folds in one cycle's estimate; returns its journal entry.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for an estimate that does not fit the motor or a cycle not
    /// after the last one; [`AppError::Infeasible`] when the filter degenerates.
    pub fn fold(
        &mut self,
        spec: &MotorSpec,
        cycle: u32,
        estimate: &CycleEstimate,
    ) -> Result<LiveFold, AppError> {
        let o = prognosis::observation_from_estimate(spec, cycle, estimate)?;
        self.step(&o)?;
        let v1 = FoldV1 {
            values: o.values,
            covariance: o.covariance,
        };
        let mut entry = FOLD_MAGIC.to_vec();
        postcard::to_io(&v1, &mut entry)
            .map_err(|e| AppError::internal(format!("live filter journal: {e}")))?;
        Ok((cycle, entry))
    }

    /// The last cycle folded in (`None` before the first).
    pub fn last_cycle(&self) -> Option<u32> {
        self.live.filter.current_cycle
    }

    /// The prognosis document of the current cloud (`report_from_posterior`: no refit), once
    /// the filter has seen enough cycles.
    ///
    /// # Errors
    /// [`AppError::Infeasible`] when the report cannot be computed.
    pub fn report(
        &self,
        spec: &MotorSpec,
        options: &super::AutoPrognosis,
    ) -> Result<Option<PrognosisReport>, AppError> {
        let live = &self.live;
        if live.observations < LIVE_MIN_OBSERVATIONS {
            return Ok(None);
        }
        let method = options.method;
        let samples = (options.report_samples as usize).min(options.samples as usize);
        let posterior = live
            .filter
            .posterior(samples)
            .map_err(PrognosisError::from)?;
        let fit = || FitSummary::from_filter(method, &live.filter, live.observations);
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
        Ok(Some(prognosis::report_from_posterior_beside(
            spec, &posterior, &opts, fit,
        )?))
    }

    /// The binary state (version 1): the checkpoint the journal starts from.
    ///
    /// # Errors
    /// [`AppError::Internal`] if it cannot be encoded.
    pub fn checkpoint(&mut self) -> Result<Vec<u8>, AppError> {
        self.live.encode()
    }

    /// Posterior samples (at most `samples`) of the cloud.
    ///
    /// # Errors
    /// [`AppError::Infeasible`] for a filter that has not stepped yet.
    pub fn posterior(&self, samples: usize) -> Result<HealthPosterior, AppError> {
        Ok(self
            .live
            .filter
            .posterior(samples.max(1))
            .map_err(PrognosisError::from)?)
    }
}

/// Advances a motor's incremental particle filter over `new` cycle estimates (ascending,
/// all newer than the state's last cycle) from its persisted `state` (`None`: start a filter
/// and fold in `history`, the estimates stored so far). Returns the new state and, once the
/// filter has seen enough cycles, the prognosis document computed from its current cloud
/// (`report_from_posterior`: no refit). The one-call form of [`LiveFilter`].
///
/// # Errors
/// [`AppError::Infeasible`] when the filter degenerates; [`AppError::Internal`] for a
/// corrupt state.
pub fn live_step(
    spec: &MotorSpec,
    options: &super::AutoPrognosis,
    state: Option<Vec<u8>>,
    history: &[(u32, CycleEstimate)],
    new: &[(u32, CycleEstimate)],
) -> Result<Option<LiveOutcome>, AppError> {
    let mut live = match state {
        Some(bytes) => LiveFilter::restore(&bytes, &[])?,
        None => LiveFilter::start(spec, options)?,
    };
    for (cycle, e) in history.iter().chain(new) {
        live.fold(spec, *cycle, e)?;
    }
    let report = live.report(spec, options)?;
    Ok(Some((live.checkpoint()?, report)))
}

/// A what-if replacement request, validated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WhatIf {
    /// Components (health parameters) replaced.
    pub replace: Vec<HealthParameter>,
    /// Replacement mode.
    pub mode: ReplacementMode,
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
    posterior: &HealthPosterior,
    params: &PrognosisParams,
    request: &WhatIf,
) -> Result<WhatIfResult, AppError> {
    let req = prognosis::WhatIfRequest {
        replace: request.replace.clone(),
        mode: request.mode,
        at_cycle: request.at_cycle,
    };
    let opts = WhatIfOptions {
        interval: params.interval,
        ..WhatIfOptions::default()
    };
    Ok(prognosis::what_if(spec, posterior, &req, &opts)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::degradation::Observation;

    fn filter_after(cycles: u32) -> LiveState {
        let spec = MotorSpec::from_json(include_str!("../../tests/data/case3_motor.json")).unwrap();
        let po = ParticleOptions {
            particles: 500,
            seed: 3,
            ..ParticleOptions::default()
        };
        let mut filter =
            prognosis::particle_filter_for(&spec, PfKind::Regularized, &BTreeMap::new(), po)
                .unwrap();
        for k in 0..cycles {
            let o = Observation {
                cycle: k,
                values: vec![1.28 - 1e-3 * f64::from(k), 0.05 + 2e-4 * f64::from(k)],
                covariance: None,
            };
            filter.step(&o).unwrap();
        }
        LiveState {
            filter,
            observations: cycles as usize,
        }
    }

    #[test]
    fn binary_live_state_round_trips_bit_for_bit_and_legacy_json_still_reads() {
        let live = filter_after(12);
        let json = serde_json::to_string(&live).unwrap();
        let binary = live.clone().encode().unwrap();
        assert!(binary.starts_with(LIVE_MAGIC));
        // The cloud is 8 bytes a number instead of ~20 characters of text.
        assert!(
            binary.len() * 2 < json.len(),
            "binary {} vs JSON {} bytes",
            binary.len(),
            json.len()
        );
        let back = LiveState::decode(&binary).unwrap();
        assert_eq!(back, live);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.filter.particles), bits(&live.filter.particles));
        assert_eq!(
            bits(&back.filter.log_weights),
            bits(&live.filter.log_weights)
        );
        // A state written by an older version (JSON text) is read as before.
        assert_eq!(LiveState::decode(json.as_bytes()).unwrap(), live);
        // Garbage and a truncated binary state are errors, not panics.
        assert!(LiveState::decode(b"\x00\x01").is_err());
        assert!(LiveState::decode(&binary[..binary.len() / 2]).is_err());
    }

    #[test]
    fn a_checkpoint_and_its_journal_restore_the_filter_that_folded_them_bit_for_bit() {
        use crate::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
        use crate::core::physics::{CycleConfig, Integrator, MotorParams};
        let spec = MotorSpec::from_json(include_str!("../../tests/data/case3_motor.json")).unwrap();
        let estimates: Vec<CycleEstimate> = simulate_cycles(
            &MotorParams::PAPER_SIMULATION,
            &paper_case(3),
            &CycleConfig::paper_simulation(),
            Integrator::Euler,
            NoiseStd::default(),
            2,
            24,
        )
        .iter()
        .map(|c| estimate_cycle(&spec, &CycleData::from_trajectory(&c.data)).unwrap())
        .collect();
        let bits = |f: &LiveFilter| {
            let pf = &f.live.filter;
            (
                pf.particles.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                pf.log_weights
                    .iter()
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>(),
            )
        };
        for method in ["pf", "rpf", "skpf"] {
            let auto: crate::app::AutoPrognosis = serde_json::from_value(serde_json::json!(
                {"method": method, "samples": 300, "report_samples": 100}
            ))
            .unwrap();
            let mut one_by_one = LiveFilter::start(&spec, &auto).unwrap();
            let mut journal = Vec::new();
            let mut checkpoint = None;
            for (k, e) in estimates.iter().enumerate() {
                // Skipped cycles (backfill is never folded) leave gaps in the journal.
                let cycle = 2 * k as u32;
                journal.push(one_by_one.fold(&spec, cycle, e).unwrap());
                if k == 9 {
                    checkpoint = Some((one_by_one.checkpoint().unwrap(), journal.len()));
                }
            }
            let (state, from) = checkpoint.unwrap();
            let restored = LiveFilter::restore(&state, &journal[from..]).unwrap();
            assert_eq!(restored, one_by_one, "{method}");
            assert_eq!(bits(&restored), bits(&one_by_one), "{method}");
            assert_eq!(restored.last_cycle(), Some(46));
            let report = one_by_one.report(&spec, &auto).unwrap().unwrap();
            assert_eq!(restored.report(&spec, &auto).unwrap().unwrap(), report);
            // The one-call form gives the same filter from the same checkpoint.
            let (stepped, again) = live_step(&spec, &auto, Some(state.clone()), &[], &[])
                .unwrap()
                .unwrap();
            let mid = LiveFilter::restore(&state, &[]).unwrap();
            assert_eq!(LiveFilter::restore(&stepped, &[]).unwrap(), mid);
            assert!(again.is_some());
            // A corrupt or foreign entry is an error, not a panic or a silent skip.
            let mut bad = journal[from].1.clone();
            bad.truncate(bad.len() - 3);
            assert!(LiveFilter::restore(&state, &[(journal[from].0, bad)]).is_err());
            assert!(LiveFilter::restore(&state, &[(99, b"{}".to_vec())]).is_err());
            // A journal entry for a cycle not after the filter's is refused.
            assert!(LiveFilter::restore(&state, &[journal[0].clone()]).is_err());
        }
    }
}
