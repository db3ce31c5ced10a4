//! Domain types ↔ protobuf messages. Pure mapping: every rule lives in `app` or `core`; a
//! request that cannot even be mapped (an unknown enum number, a missing required message)
//! is an [`AppError::InvalidInput`] naming the proto field.

use super::pb;
use crate::app::AppError;
use crate::app::AutoPrognosis;
use crate::app::jobs::{Job, JobStatus};
use crate::app::planning::MaintenancePlan;
use crate::app::rul::{LiveRul, RulSource, RulView};
use crate::app::time::{TimeRange, UtcTime};
use crate::core::degradation::ModelKind;
use crate::core::degradation::mcmc::McmcDiagnostics;
use crate::core::degradation::particle::DecisionPoint;
use crate::core::physics::performance::{FailureCriterion, PeakMode, PerformanceModel};
use crate::core::physics::simulate::NoiseStd;
use crate::core::physics::{CycleConfig, HealthParameter, Integrator, MotorParams, VoltageProfile};
use crate::core::prognosis::{
    ComponentPrognosis, CycleInterval, FitSummary, Method, PrognosisReport, ReplacementMode,
    ResidualCheck, TrendChange, WhatIfResult,
};
use crate::core::spec::{EstimatorKind, EstimatorSettings, MotorSpec};
use crate::core::uncertain::Interval;
use std::collections::{BTreeMap, HashMap};

type Mapped<T> = Result<T, AppError>;

fn missing(field: &str) -> AppError {
    AppError::invalid(field, "missing")
}

fn unknown_enum(field: &str, v: i32) -> AppError {
    AppError::invalid(field, format!("{v} is not a value of this enum"))
}

// ------------------------------------------------------------------ timestamps

/// An RFC 3339 UTC time as the store writes it (`2026-01-02T03:04:05.678Z`) as a Timestamp.
/// A time that does not parse (never written by this service) is the epoch, logged.
pub fn timestamp(s: &str) -> prost_types::Timestamp {
    parse_rfc3339(s).unwrap_or_else(|| {
        tracing::warn!(time = s, "unparsable stored time");
        prost_types::Timestamp::default()
    })
}

fn parse_rfc3339(s: &str) -> Option<prost_types::Timestamp> {
    UtcTime::parse_rfc3339(s).map(timestamp_of)
}

/// A time as a Timestamp.
pub fn timestamp_of(t: UtcTime) -> prost_types::Timestamp {
    prost_types::Timestamp {
        seconds: t.unix_seconds(),
        nanos: i32::try_from(t.subsec_nanos()).unwrap_or(0),
    }
}

/// A request's Timestamp `field` as a time.
///
/// # Errors
/// [`AppError::InvalidInput`] on `field` for nanos outside 0..10⁹ or a time outside the
/// years 0001-9999.
pub fn time_of(field: &str, t: &prost_types::Timestamp) -> Mapped<UtcTime> {
    UtcTime::from_unix(t.seconds, t.nanos).ok_or_else(|| {
        AppError::invalid(
            field,
            format!(
                "seconds {} and nanos {} are not a time of the years 0001-9999 (nanos 0..10^9)",
                t.seconds, t.nanos
            ),
        )
    })
}

/// The range of two optional request Timestamps (`since` inclusive, `until` exclusive).
///
/// # Errors
/// [`AppError::InvalidInput`] naming the field.
pub fn range_of(
    since: Option<&prost_types::Timestamp>,
    until: Option<&prost_types::Timestamp>,
) -> Mapped<TimeRange> {
    TimeRange::new(
        since.map(|t| time_of("since", t)).transpose()?,
        until.map(|t| time_of("until", t)).transpose()?,
    )
}

// ------------------------------------------------------------------ enums

/// A health parameter as its proto enum.
pub fn parameter_pb(p: HealthParameter) -> pb::HealthParameter {
    match p {
        HealthParameter::TorqueConstant => pb::HealthParameter::TorqueConstant,
        HealthParameter::LoadTorque => pb::HealthParameter::LoadTorque,
        HealthParameter::Friction => pb::HealthParameter::Friction,
    }
}

/// A proto health parameter (unspecified or unknown: an error on `field`).
pub fn parameter_of(field: &str, v: i32) -> Mapped<HealthParameter> {
    match pb::HealthParameter::try_from(v) {
        Ok(pb::HealthParameter::TorqueConstant) => Ok(HealthParameter::TorqueConstant),
        Ok(pb::HealthParameter::LoadTorque) => Ok(HealthParameter::LoadTorque),
        Ok(pb::HealthParameter::Friction) => Ok(HealthParameter::Friction),
        Ok(pb::HealthParameter::Unspecified) => Err(AppError::invalid(
            field,
            "unspecified: use torque_constant, load_torque or friction",
        )),
        Err(_) => Err(unknown_enum(field, v)),
    }
}

fn parameter_key(field: &str, k: &str) -> Mapped<HealthParameter> {
    HealthParameter::parse(k).ok_or_else(|| {
        AppError::invalid(
            format!("{field}.{k}"),
            "unknown health parameter: use torque_constant, load_torque or friction",
        )
    })
}

fn by_name<V: Clone>(m: &BTreeMap<HealthParameter, V>) -> HashMap<String, V> {
    m.iter()
        .map(|(k, v)| (k.as_str().to_owned(), v.clone()))
        .collect()
}

fn by_parameter<V: Clone>(
    field: &str,
    m: &HashMap<String, V>,
) -> Mapped<BTreeMap<HealthParameter, V>> {
    m.iter()
        .map(|(k, v)| Ok((parameter_key(field, k)?, v.clone())))
        .collect()
}

/// A method as its proto enum.
pub fn method_pb(m: Method) -> pb::Method {
    match m {
        Method::Mcmc => pb::Method::Mcmc,
        Method::Pf => pb::Method::Pf,
        Method::Rpf => pb::Method::Rpf,
        Method::Skpf => pb::Method::Skpf,
    }
}

/// A proto method; unspecified is `None` (the request's default).
pub fn method_of(field: &str, v: i32) -> Mapped<Option<Method>> {
    match pb::Method::try_from(v) {
        Ok(pb::Method::Unspecified) => Ok(None),
        Ok(pb::Method::Mcmc) => Ok(Some(Method::Mcmc)),
        Ok(pb::Method::Pf) => Ok(Some(Method::Pf)),
        Ok(pb::Method::Rpf) => Ok(Some(Method::Rpf)),
        Ok(pb::Method::Skpf) => Ok(Some(Method::Skpf)),
        Err(_) => Err(unknown_enum(field, v)),
    }
}

/// A replacement mode as its proto enum.
pub fn mode_pb(m: ReplacementMode) -> pb::ReplacementMode {
    match m {
        ReplacementMode::Frozen => pb::ReplacementMode::Frozen,
        ReplacementMode::Restart => pb::ReplacementMode::Restart,
    }
}

/// A proto replacement mode; unspecified is `None` (frozen by default).
pub fn mode_of(field: &str, v: i32) -> Mapped<Option<ReplacementMode>> {
    match pb::ReplacementMode::try_from(v) {
        Ok(pb::ReplacementMode::Unspecified) => Ok(None),
        Ok(pb::ReplacementMode::Frozen) => Ok(Some(ReplacementMode::Frozen)),
        Ok(pb::ReplacementMode::Restart) => Ok(Some(ReplacementMode::Restart)),
        Err(_) => Err(unknown_enum(field, v)),
    }
}

fn integrator_pb(i: Integrator) -> pb::Integrator {
    match i {
        Integrator::Euler => pb::Integrator::Euler,
        Integrator::Exact => pb::Integrator::Exact,
    }
}

fn integrator_of(field: &str, v: i32) -> Mapped<Integrator> {
    match pb::Integrator::try_from(v) {
        Ok(pb::Integrator::Unspecified | pb::Integrator::Euler) => Ok(Integrator::Euler),
        Ok(pb::Integrator::Exact) => Ok(Integrator::Exact),
        Err(_) => Err(unknown_enum(field, v)),
    }
}

fn model_pb(m: ModelKind) -> pb::ModelKind {
    match m {
        ModelKind::Linear => pb::ModelKind::Linear,
        ModelKind::Exponential => pb::ModelKind::Exponential,
        ModelKind::DoubleExponential => pb::ModelKind::DoubleExponential,
    }
}

/// A job status as its proto enum.
pub fn status_pb(s: JobStatus) -> pb::JobStatus {
    match s {
        JobStatus::Queued => pb::JobStatus::Queued,
        JobStatus::Running => pb::JobStatus::Running,
        JobStatus::Succeeded => pb::JobStatus::Succeeded,
        JobStatus::Failed => pb::JobStatus::Failed,
        JobStatus::Cancelled => pb::JobStatus::Cancelled,
    }
}

pub(crate) fn source_pb(s: RulSource) -> pb::RulSource {
    match s {
        RulSource::Job => pb::RulSource::Job,
        RulSource::Live => pb::RulSource::Live,
    }
}

// ------------------------------------------------------------------ the motor spec

/// Motor parameters as their message (shared with `motor_phm.systems.v1`).
pub fn motor_params_pb(m: &MotorParams) -> pb::MotorParams {
    pb::MotorParams {
        resistance: m.resistance,
        inductance: m.inductance,
        inertia: m.inertia,
        friction: m.friction,
        torque_constant: m.torque_constant,
        load_torque: m.load_torque,
    }
}

/// Motor parameters from their message (range checks are the app's).
pub fn motor_params_of(m: &pb::MotorParams) -> MotorParams {
    MotorParams {
        resistance: m.resistance,
        inductance: m.inductance,
        inertia: m.inertia,
        friction: m.friction,
        torque_constant: m.torque_constant,
        load_torque: m.load_torque,
    }
}

/// A mean and standard deviation as their message.
pub fn mean_std_pb(m: crate::core::estimate::MeanStd) -> pb::MeanStd {
    pb::MeanStd {
        mean: m.mean,
        std: m.std,
    }
}

/// The spec as its message.
pub fn spec_pb(s: &MotorSpec) -> pb::MotorSpec {
    let m = &s.model;
    pb::MotorSpec {
        name: s.name.clone(),
        model: Some(motor_params_pb(m)),
        health_parameters: s
            .health_parameters
            .iter()
            .map(|p| parameter_pb(*p) as i32)
            .collect(),
        performance: Some(pb::PerformanceModel {
            kind: Some(match &s.performance {
                PerformanceModel::MaxOutputTorque { peak } => {
                    pb::performance_model::Kind::MaxOutputTorque(pb::MaxOutputTorque {
                        peak: match peak {
                            PeakMode::Sampled => pb::PeakMode::Sampled,
                            PeakMode::Continuous => pb::PeakMode::Continuous,
                        } as i32,
                    })
                }
                PerformanceModel::TorqueAtSpeed { speed } => {
                    pb::performance_model::Kind::TorqueAtSpeed(pb::TorqueAtSpeed { speed: *speed })
                }
                PerformanceModel::MaxThrust {
                    thrust_coefficient,
                    max_voltage,
                } => pb::performance_model::Kind::MaxThrust(pb::MaxThrust {
                    thrust_coefficient: *thrust_coefficient,
                    max_voltage: *max_voltage,
                }),
            }),
        }),
        failure: Some(pb::FailureCriterion {
            kind: Some(match s.failure {
                FailureCriterion::FractionOfInitial(f) => {
                    pb::failure_criterion::Kind::FractionOfInitial(f)
                }
                FailureCriterion::Below(v) => pb::failure_criterion::Kind::Below(v),
            }),
        }),
        integrator: integrator_pb(s.integrator) as i32,
        cycle: Some(pb::CycleConfig {
            dt: s.cycle.dt,
            duration: s.cycle.duration,
            voltage: Some(pb::VoltageProfile {
                kind: Some(match &s.cycle.voltage {
                    VoltageProfile::Step { level, on_until } => {
                        pb::voltage_profile::Kind::Step(pb::StepVoltage {
                            level: *level,
                            on_until: *on_until,
                        })
                    }
                    VoltageProfile::Constant { level } => {
                        pb::voltage_profile::Kind::Constant(pb::ConstantVoltage { level: *level })
                    }
                    VoltageProfile::Sampled { values } => {
                        pb::voltage_profile::Kind::Sampled(pb::SampledVoltage {
                            values: values.clone(),
                        })
                    }
                }),
            }),
            accept_other_rates: s.cycle.accept_other_rates,
        }),
        measurement_noise_std: Some(noise_pb(s.measurement_noise_std)),
        estimator: Some(estimator_pb(&s.estimator)),
    }
}

fn noise_pb(n: NoiseStd) -> pb::NoiseStd {
    pb::NoiseStd {
        speed: n.speed,
        current: n.current,
    }
}

fn noise_of(n: pb::NoiseStd) -> NoiseStd {
    NoiseStd {
        speed: n.speed,
        current: n.current,
    }
}

fn estimator_pb(e: &EstimatorSettings) -> pb::EstimatorSettings {
    pb::EstimatorSettings {
        kind: match e.kind {
            EstimatorKind::Ekf => pb::EstimatorKind::Ekf,
            EstimatorKind::AdaptiveEkf => pb::EstimatorKind::AdaptiveEkf,
        } as i32,
        estimate_at: e.estimate_at,
        prior_std: by_name(&e.prior_std),
        process_noise_std: e.process_noise_std,
        health_process_noise: e.health_process_noise,
        forgetting_factor: Some(e.forgetting_factor),
        measurement_noise_std: e.measurement_noise_std.map(noise_pb),
        initial_health: by_name(&e.initial_health),
    }
}

fn estimator_of(field: &str, e: pb::EstimatorSettings) -> Mapped<EstimatorSettings> {
    let d = EstimatorSettings::default();
    Ok(EstimatorSettings {
        kind: match pb::EstimatorKind::try_from(e.kind) {
            Ok(pb::EstimatorKind::Unspecified | pb::EstimatorKind::Ekf) => EstimatorKind::Ekf,
            Ok(pb::EstimatorKind::AdaptiveEkf) => EstimatorKind::AdaptiveEkf,
            Err(_) => return Err(unknown_enum(&format!("{field}.kind"), e.kind)),
        },
        estimate_at: e.estimate_at,
        prior_std: by_parameter(&format!("{field}.prior_std"), &e.prior_std)?,
        process_noise_std: e.process_noise_std,
        health_process_noise: e.health_process_noise,
        forgetting_factor: e.forgetting_factor.unwrap_or(d.forgetting_factor),
        measurement_noise_std: e.measurement_noise_std.map(noise_of),
        initial_health: by_parameter(&format!("{field}.initial_health"), &e.initial_health)?,
    })
}

/// The spec of a request (not validated here: the app has the core validate it). Errors
/// name the proto path under `field` (`spec.model`).
pub fn spec_of(field: &str, s: pb::MotorSpec) -> Mapped<MotorSpec> {
    let f = |sub: &str| format!("{field}.{sub}");
    let m = s.model.ok_or_else(|| missing(&f("model")))?;
    let performance = match s
        .performance
        .and_then(|p| p.kind)
        .ok_or_else(|| missing(&f("performance")))?
    {
        pb::performance_model::Kind::MaxOutputTorque(m) => PerformanceModel::MaxOutputTorque {
            peak: match pb::PeakMode::try_from(m.peak) {
                Ok(pb::PeakMode::Unspecified | pb::PeakMode::Sampled) => PeakMode::Sampled,
                Ok(pb::PeakMode::Continuous) => PeakMode::Continuous,
                Err(_) => {
                    return Err(unknown_enum(
                        &f("performance.max_output_torque.peak"),
                        m.peak,
                    ));
                }
            },
        },
        pb::performance_model::Kind::TorqueAtSpeed(t) => {
            PerformanceModel::TorqueAtSpeed { speed: t.speed }
        }
        pb::performance_model::Kind::MaxThrust(t) => PerformanceModel::MaxThrust {
            thrust_coefficient: t.thrust_coefficient,
            max_voltage: t.max_voltage,
        },
    };
    let failure = match s
        .failure
        .and_then(|x| x.kind)
        .ok_or_else(|| missing(&f("failure")))?
    {
        pb::failure_criterion::Kind::FractionOfInitial(v) => FailureCriterion::FractionOfInitial(v),
        pb::failure_criterion::Kind::Below(v) => FailureCriterion::Below(v),
    };
    let c = s.cycle.ok_or_else(|| missing(&f("cycle")))?;
    let voltage = match c
        .voltage
        .and_then(|v| v.kind)
        .ok_or_else(|| missing(&f("cycle.voltage")))?
    {
        pb::voltage_profile::Kind::Step(v) => VoltageProfile::Step {
            level: v.level,
            on_until: v.on_until,
        },
        pb::voltage_profile::Kind::Constant(v) => VoltageProfile::Constant { level: v.level },
        pb::voltage_profile::Kind::Sampled(v) => VoltageProfile::Sampled { values: v.values },
    };
    Ok(MotorSpec {
        name: s.name,
        model: motor_params_of(&m),
        health_parameters: s
            .health_parameters
            .iter()
            .enumerate()
            .map(|(i, p)| parameter_of(&f(&format!("health_parameters[{i}]")), *p))
            .collect::<Mapped<_>>()?,
        performance,
        failure,
        integrator: integrator_of(&f("integrator"), s.integrator)?,
        cycle: CycleConfig {
            dt: c.dt,
            duration: c.duration,
            voltage,
            accept_other_rates: c.accept_other_rates,
        },
        measurement_noise_std: s.measurement_noise_std.map(noise_of).unwrap_or_default(),
        estimator: s
            .estimator
            .map(|e| estimator_of(&f("estimator"), e))
            .transpose()?
            .unwrap_or_default(),
    })
}

/// Live-RUL options as their message.
pub fn auto_pb(a: &AutoPrognosis) -> pb::AutoPrognosis {
    pb::AutoPrognosis {
        method: method_pb(a.method) as i32,
        samples: Some(a.samples),
        seed: Some(a.seed),
        interval: Some(a.interval),
        report_samples: Some(a.report_samples),
    }
}

/// Live-RUL options of a request, defaults filled in (the app validates them).
pub fn auto_of(a: pb::AutoPrognosis) -> Mapped<AutoPrognosis> {
    // The defaults are the REST document's: decode an empty object.
    let d: AutoPrognosis = serde_json::from_str(r#"{"method": "pf"}"#)
        .map_err(|e| AppError::internal(format!("auto_prognosis defaults: {e}")))?;
    Ok(AutoPrognosis {
        method: method_of("auto_prognosis.method", a.method)?.ok_or_else(|| {
            AppError::invalid("auto_prognosis.method", "missing: use pf, rpf or skpf")
        })?,
        samples: a.samples.unwrap_or(d.samples),
        report_samples: a.report_samples.unwrap_or(d.report_samples),
        seed: a.seed.unwrap_or(d.seed),
        interval: a.interval.unwrap_or(d.interval),
    })
}

// ------------------------------------------------------------------ the prognosis report

/// A cycle interval; an unset bound is beyond the search horizon.
pub fn cycle_interval_pb(c: CycleInterval) -> pb::CycleInterval {
    pb::CycleInterval {
        median: c.median,
        lower: c.lower,
        upper: c.upper,
    }
}

fn interval_pb(i: Interval) -> pb::Interval {
    pb::Interval {
        median: i.median,
        lower: i.lower,
        upper: i.upper,
    }
}

fn component_pb(c: &ComponentPrognosis) -> pb::ComponentPrognosis {
    pb::ComponentPrognosis {
        parameter: parameter_pb(c.parameter) as i32,
        model: model_pb(c.model) as i32,
        initial: c.initial,
        current: c.current,
        threshold: c.threshold,
        health_index: c.health_index,
        eol: c.eol.map(cycle_interval_pb),
        rul: c.rul.map(cycle_interval_pb),
    }
}

/// A what-if scenario as its message.
pub fn what_if_pb(w: &WhatIfResult) -> pb::WhatIfResult {
    pb::WhatIfResult {
        replace: w.replace.iter().map(|p| parameter_pb(*p) as i32).collect(),
        mode: mode_pb(w.mode) as i32,
        at_cycle: w.at_cycle,
        system_eol: Some(cycle_interval_pb(w.system_eol)),
        system_rul: Some(cycle_interval_pb(w.system_rul)),
        added_life: w.added_life.map(interval_pb),
        samples: w.samples as u64,
    }
}

fn mcmc_pb(d: &McmcDiagnostics) -> pb::McmcDiagnostics {
    pb::McmcDiagnostics {
        chains: d.chains as u64,
        draws_per_chain: d.draws_per_chain as u64,
        burn_in: d.burn_in as u64,
        acceptance_rate: d.acceptance_rate,
        parameter_names: d.parameter_names.clone(),
        split_r_hat: d.split_r_hat.clone(),
        effective_sample_size: d.effective_sample_size.clone(),
        max_split_r_hat: d.max_split_r_hat,
        min_effective_sample_size: d.min_effective_sample_size,
    }
}

fn decision_pb(d: &DecisionPoint) -> pb::DecisionPoint {
    pb::DecisionPoint {
        cycle: d.cycle,
        value: d.value,
        threshold: d.threshold,
        anomaly: d.anomaly,
    }
}

fn residual_pb(r: &ResidualCheck) -> pb::ResidualCheck {
    pb::ResidualCheck {
        parameter: parameter_pb(r.parameter) as i32,
        z: r.z,
        window: r.window as u64,
        misfit: r.misfit,
    }
}

fn trend_pb(t: &TrendChange) -> pb::TrendChange {
    pb::TrendChange {
        initial_check: Some(residual_pb(&t.initial_check)),
        change_cycle: t.change_cycle,
        refit_check: t.refit_check.as_ref().map(residual_pb),
        refit_used: t.refit_used,
    }
}

fn fit_pb(f: &FitSummary) -> pb::FitSummary {
    pb::FitSummary {
        method: method_pb(f.method) as i32,
        fit_start: f.fit_start,
        observations: f.observations as u64,
        samples: f.samples as u64,
        noise_std: by_name(&f.noise_std),
        mcmc: f.mcmc.as_ref().map(mcmc_pb),
        noise_correlation: f
            .noise_correlation
            .iter()
            .flatten()
            .map(|r| pb::MatrixRow { values: r.clone() })
            .collect(),
        effective_sample_size: f.effective_sample_size,
        anomalies: f.anomalies.clone().unwrap_or_default(),
        decision: f.decision.iter().flatten().map(decision_pb).collect(),
        distinct_particles: f.distinct_particles.map(|k| k as u64),
        trend_change: f.trend_change.as_ref().map(trend_pb),
        warnings: f.warnings.clone(),
    }
}

/// The prognosis report as its message.
pub fn report_pb(r: &PrognosisReport) -> pb::PrognosisReport {
    let s = &r.system;
    pb::PrognosisReport {
        current_cycle: r.current_cycle,
        interval: r.interval,
        method: method_pb(r.method) as i32,
        seed: r.seed,
        integrator: integrator_pb(r.integrator) as i32,
        system: Some(pb::SystemPrognosis {
            initial: s.initial,
            current: s.current,
            threshold: s.threshold,
            eol: Some(cycle_interval_pb(s.eol)),
            rul: Some(cycle_interval_pb(s.rul)),
            survival: s
                .survival
                .iter()
                .map(|v| pb::Survival {
                    cycles: v.cycles,
                    probability: v.probability,
                })
                .collect(),
            beyond_horizon: s.beyond_horizon,
        }),
        components: r.components.iter().map(component_pb).collect(),
        critical_component: r.critical_component.map(|p| parameter_pb(p) as i32),
        what_if: r.what_if.iter().map(what_if_pb).collect(),
        replacement_ranking: r
            .replacement_ranking
            .iter()
            .map(|k| pb::ReplacementRanking {
                mode: mode_pb(k.mode) as i32,
                ranked: k.ranked.iter().map(|p| parameter_pb(*p) as i32).collect(),
                added_life_median: k.added_life_median.clone(),
            })
            .collect(),
        performance_band: Some(pb::PerformanceBand {
            samples: r.performance_band.samples as u64,
            stride: r.performance_band.stride,
            points: r
                .performance_band
                .points
                .iter()
                .map(|p| pb::BandPoint {
                    cycle: p.cycle,
                    median: p.median,
                    lower: p.lower,
                    upper: p.upper,
                })
                .collect(),
        }),
        fit: Some(fit_pb(&r.fit)),
    }
}

// ------------------------------------------------------------------ jobs, RUL, plans

/// A job as its message.
pub fn job_pb(j: Job) -> pb::Job {
    pb::Job {
        job_id: j.job_id,
        motor_id: j.motor_id,
        status: status_pb(j.status) as i32,
        progress: j.progress,
        params: Some(pb::PrognosisParams {
            method: method_pb(j.params.method) as i32,
            samples: j.params.samples,
            seed: j.params.seed,
            interval: j.params.interval,
            current_cycle: j.params.current_cycle,
        }),
        result: j.result.as_deref().map(report_pb),
        error: j.error,
        attempts: j.attempts,
        created_at: Some(timestamp(&j.created_at)),
        started_at: j.started_at.as_deref().map(timestamp),
        finished_at: j.finished_at.as_deref().map(timestamp),
        cancel_requested: j.cancel_requested,
    }
}

/// A latest prognosis as its message.
pub fn rul_pb(r: RulView) -> pb::Rul {
    pb::Rul {
        motor_id: r.motor_id,
        name: r.name,
        fleet: r.fleet,
        source: source_pb(r.source) as i32,
        job_id: r.job_id,
        computed_at_cycle: r.computed_at_cycle,
        last_cycle: r.last_cycle,
        age_cycles: r.age_cycles,
        system_rul: Some(cycle_interval_pb(r.system_rul)),
        system_eol: Some(cycle_interval_pb(r.system_eol)),
        updated_at: Some(timestamp(&r.updated_at)),
        result: Some(report_pb(&r.result)),
    }
}

/// A live-RUL refresh as its message.
pub fn live_pb(motor_id: i64, l: LiveRul) -> pb::LiveRul {
    pb::LiveRul {
        motor_id,
        computed_at_cycle: l.computed_at_cycle,
        system_rul: Some(cycle_interval_pb(l.system_rul)),
        system_eol: Some(cycle_interval_pb(l.system_eol)),
    }
}

/// A maintenance plan as its message.
pub fn plan_pb(plan: MaintenancePlan) -> pb::MaintenancePlan {
    pb::MaintenancePlan {
        fleet: plan.fleet,
        horizon: plan.horizon,
        window: plan.window,
        windows: plan.windows,
        capacity: plan.capacity,
        risk_tolerance: plan.risk_tolerance,
        services: plan
            .services
            .into_iter()
            .map(|s| pb::PlannedService {
                motor_id: s.motor_id,
                name: s.name,
                replace: s.replace.iter().map(|p| parameter_pb(*p) as i32).collect(),
                window: s.window,
                window_start: s.window_start,
                window_end: s.window_end,
                risk_without_service: s.risk_without_service,
                risk_before_service: s.risk_before_service,
                risk_after_service: s.risk_after_service,
                exceeds_tolerance: s.exceeds_tolerance,
            })
            .collect(),
        unscheduled: plan
            .unscheduled
            .into_iter()
            .map(|u| pb::Unscheduled {
                motor_id: u.motor_id,
                name: u.name,
                risk_without_service: u.risk_without_service,
                deadline_window: u.deadline_window,
            })
            .collect(),
        no_action: plan
            .no_action
            .into_iter()
            .map(|(motor_id, risk)| pb::MotorRisk { motor_id, risk })
            .collect(),
        without_prognosis: plan.without_prognosis,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_times_become_timestamps() {
        let t = parse_rfc3339("1970-01-01T00:00:00Z").unwrap();
        assert_eq!((t.seconds, t.nanos), (0, 0));
        let t = parse_rfc3339("2026-12-17T12:21:44.250Z").unwrap();
        assert_eq!((t.seconds, t.nanos), (1_797_510_104, 250_000_000));
        let t = parse_rfc3339("2000-02-29T23:59:59+01:00").unwrap();
        assert_eq!(t.seconds, 951_868_799 - 3600);
        assert!(parse_rfc3339("yesterday").is_none());
    }

    #[test]
    fn the_spec_round_trips_through_its_message() {
        for doc in [
            include_str!("../../tests/data/case3_motor.json"),
            include_str!("../../examples/reaction_wheel_motor.json"),
        ] {
            let spec = MotorSpec::from_json(doc).unwrap();
            let back = spec_of("spec", spec_pb(&spec)).unwrap();
            assert_eq!(back, spec);
        }
    }
}
