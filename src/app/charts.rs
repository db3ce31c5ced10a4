//! The charts of one motor (`GET /v1/motors/{id}/plots/{name}.svg`): gathers the stored data
//! (estimates, the last cycle's samples, the latest prognosis and its posterior, the RUL
//! history) and draws it with [`crate::plots`] on a blocking thread.

use super::overview::MotorOverview;
use super::rul::RulSource;
use super::time::TimeRange;
use super::{App, AppError, Principal, records};
use crate::core::characteristic::torque_speed_characteristic;
use crate::core::degradation::HealthPosterior;
use crate::core::estimate::estimate_cycle_trace;
use crate::core::physics::performance::PerformanceModel;
use crate::core::prognosis::{health_bands, system_eol_samples};
use crate::plots::{self, PlotError, PlotKind, RulHistoryPoint, TorqueSpeedCurve};

/// Posterior samples used for the health bands and the EOL histogram of a chart: enough for
/// smooth 95 % quantiles, cheap enough to draw on request.
const CHART_SAMPLES: usize = 1000;

/// One entry of a motor's RUL history.
#[derive(Clone, Debug, PartialEq)]
pub struct RulHistoryEntry {
    /// A finished job or the live filter.
    pub source: RulSource,
    /// The job, for job results.
    pub job_id: Option<i64>,
    /// Cycle the prediction was made at.
    pub cycle: u32,
    /// Predicted system RUL.
    pub rul: crate::core::prognosis::CycleInterval,
    /// When it was computed (RFC 3339).
    pub at: String,
}

impl From<PlotError> for AppError {
    fn from(e: PlotError) -> Self {
        match e {
            PlotError::NoData(why) => AppError::infeasible(format!("nothing to plot: {why}")),
            PlotError::Drawing(why) => AppError::internal(why),
        }
    }
}

impl App {
    /// The motor's RUL history: every succeeded prognosis job, then the live result if it is
    /// newer, ascending by cycle; only the entries computed within `computed` (wall clock).
    ///
    /// # Errors
    /// [`AppError::NotFound`]; database errors.
    pub async fn rul_history(
        &self,
        caller: &Principal,
        motor_id: i64,
        computed: TimeRange,
    ) -> Result<Vec<RulHistoryEntry>, AppError> {
        let overview = self.motor_overview(caller, motor_id).await?;
        let mut out = Vec::new();
        for job in self.store().succeeded_jobs(motor_id, 10_000).await? {
            let Some(result) = job.result else { continue };
            match records::report(&format!("result of job {}", job.job_id), result) {
                Ok(r) => out.push(RulHistoryEntry {
                    source: RulSource::Job,
                    job_id: Some(job.job_id),
                    cycle: r.current_cycle,
                    rul: r.system.rul,
                    at: job.finished_at.unwrap_or(job.created_at),
                }),
                Err(e) => tracing::error!(job_id = job.job_id, error = %e, "unreadable job result"),
            }
        }
        if let Some(p) = overview.prognosis.as_ref().filter(|p| p.source == "live") {
            out.push(RulHistoryEntry {
                source: RulSource::Live,
                job_id: None,
                cycle: p.computed_at_cycle,
                rul: p.summary.system.rul,
                at: p.updated_at.clone(),
            });
        }
        out.retain(|e| computed.contains_text(&e.at));
        out.sort_by_key(|e| (e.cycle, e.at.clone()));
        Ok(out)
    }

    /// The posterior behind the motor's latest prognosis (the job's stored samples, or the
    /// live filter's cloud), at most [`CHART_SAMPLES`] samples.
    async fn latest_posterior(
        &self,
        overview: &MotorOverview,
    ) -> Result<Option<HealthPosterior>, AppError> {
        let Some(p) = &overview.prognosis else {
            return Ok(None);
        };
        if let Some(job_id) = p.job_id.filter(|_| p.source == "job") {
            let Some(v) = self.store().get_posterior(job_id).await? else {
                return Ok(None);
            };
            let mut post: HealthPosterior = records::posterior(job_id, v)?;
            if post.samples.len() > CHART_SAMPLES {
                let n = post.samples.len();
                post.samples = (0..CHART_SAMPLES)
                    .map(|i| post.samples[i * n / CHART_SAMPLES].clone())
                    .collect();
            }
            return Ok(Some(post));
        }
        self.live_posterior(overview.motor_id, CHART_SAMPLES).await
    }

    /// One chart of a motor as an SVG document.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown motor; [`AppError::Infeasible`] when there is
    /// nothing to draw yet (no cycles, no prognosis, not an SKPF fit, no characteristic for
    /// this motor).
    pub async fn motor_plot(
        &self,
        caller: &Principal,
        motor_id: i64,
        kind: PlotKind,
    ) -> Result<String, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        let overview = self.motor_overview(caller, motor_id).await?;
        let name = format!("{} (motor {motor_id})", entry.name);
        let report = overview.prognosis.as_ref().and_then(|p| p.report.clone());
        let spec = entry.spec.clone();
        match kind {
            PlotKind::EkfTrace => {
                let (cycle, data) = self
                    .store()
                    .cycle_data(motor_id, None)
                    .await?
                    .ok_or_else(|| AppError::infeasible("nothing to plot: no cycles yet"))?;
                tokio::task::spawn_blocking(move || {
                    let trace = estimate_cycle_trace(&spec, &data)
                        .map_err(|e| AppError::internal(format!("trace of cycle {cycle}: {e}")))?;
                    Ok(plots::ekf_trace(
                        &format!("EKF within cycle {cycle} — {name}"),
                        &trace,
                        None,
                    )?)
                })
                .await?
            }
            PlotKind::Health | PlotKind::Performance => {
                let estimates = self.all_estimates(motor_id, None).await?;
                let posterior = self.latest_posterior(&overview).await?;
                tokio::task::spawn_blocking(move || {
                    let r = report.as_deref();
                    if kind == PlotKind::Health {
                        let bands = match (&posterior, r) {
                            (Some(post), Some(r)) => {
                                let end = r
                                    .performance_band
                                    .points
                                    .last()
                                    .map_or(r.current_cycle + 1, |p| p.cycle);
                                let start = post.fit_start.min(end);
                                let step = ((end - start) / 120).max(1) as usize;
                                let cycles: Vec<u32> = (start..=end).step_by(step).collect();
                                health_bands(post, &cycles, CHART_SAMPLES, r.interval)
                            }
                            _ => Vec::new(),
                        };
                        Ok(plots::health(
                            &format!("Health parameters — {name}"),
                            &estimates,
                            &bands,
                            r,
                        )?)
                    } else {
                        let eols = match (&posterior, r) {
                            (Some(post), Some(r)) => {
                                system_eol_samples(&spec, post, r.current_cycle, 5000).ok()
                            }
                            _ => None,
                        };
                        Ok(plots::performance(
                            &format!("System performance — {name}"),
                            &estimates,
                            r,
                            eols.as_deref(),
                            None,
                        )?)
                    }
                })
                .await?
            }
            PlotKind::Rul => {
                let r = report
                    .ok_or_else(|| AppError::infeasible("nothing to plot: no prognosis yet"))?;
                Ok(plots::rul(
                    &format!("RUL at cycle {} — {name}", r.current_cycle),
                    &r,
                    &[],
                )?)
            }
            PlotKind::RulHistory => {
                let history: Vec<RulHistoryPoint> = self
                    .rul_history(caller, motor_id, TimeRange::default())
                    .await?
                    .into_iter()
                    .map(|e| RulHistoryPoint {
                        cycle: e.cycle,
                        rul: e.rul,
                    })
                    .collect();
                Ok(plots::rul_history(
                    &format!("Predicted system RUL — {name}"),
                    &history,
                    None,
                    0.2,
                )?)
            }
            PlotKind::Decision => {
                let points = report
                    .as_ref()
                    .and_then(|r| r.fit.decision.clone())
                    .unwrap_or_default();
                Ok(plots::decision(
                    &format!("SKPF decision function — {name}"),
                    &points,
                )?)
            }
            PlotKind::Characteristic => {
                let PerformanceModel::TorqueAtSpeed { speed } = spec.performance else {
                    return Err(AppError::infeasible(
                        "nothing to plot: the torque-speed characteristic applies to torque_at_speed motors (reaction wheels)",
                    ));
                };
                // Up to six cycles spread over the history, the last one included (Fig. 9a).
                let estimates = self.all_estimates(motor_id, None).await?;
                if estimates.is_empty() {
                    return Err(AppError::infeasible("nothing to plot: no cycles yet"));
                }
                let n = estimates.len();
                let mut picks: Vec<usize> = (0..6).map(|i| i * (n - 1) / 5).collect();
                picks.dedup();
                let mut chosen = Vec::new();
                for i in picks {
                    let (cycle, est) = &estimates[i];
                    if let Some((_, data)) = self.store().cycle_data(motor_id, Some(*cycle)).await?
                    {
                        chosen.push((*cycle, est.clone(), data));
                    }
                }
                let (_, threshold) = spec.initial_performance_and_threshold();
                tokio::task::spawn_blocking(move || {
                    let curves: Vec<TorqueSpeedCurve> = chosen
                        .iter()
                        .map(|(cycle, est, data)| TorqueSpeedCurve {
                            label: format!("cycle {cycle} (model at its estimated health)"),
                            points: torque_speed_characteristic(&spec, data, est)
                                .model_continuous
                                .iter()
                                .map(|p| (p.speed, p.torque))
                                .collect(),
                        })
                        .collect();
                    Ok(plots::characteristic(
                        &format!("Torque-speed characteristic — {name}"),
                        &curves,
                        Some(speed),
                        Some(threshold),
                    )?)
                })
                .await?
            }
        }
    }
}
