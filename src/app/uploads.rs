//! Cycle upload (EKF on every new cycle before the answer) and the health history.

use super::motors::{Page, check_limit};
use super::numerics::{self, CycleData, CycleEstimate};
use super::rul::LiveRul;
use super::time::TimeRange;
use super::{App, AppError, MotorEntry, Principal, records};
use crate::core::physics::HealthParameter;
use crate::store::{CycleSamples, NewCycle, ReceivedRange, StoreError, encode_f64s};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// One uploaded cycle.
#[derive(Clone, Debug)]
pub struct CycleInput {
    /// Cycle index.
    pub cycle: u32,
    /// Samples.
    pub data: CycleData,
}

/// What happened to one uploaded cycle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CycleResult {
    /// Cycle index.
    pub cycle: u32,
    /// Health estimate (new, or the stored one for an identical re-upload).
    #[serde(flatten)]
    pub estimate: CycleEstimate,
    /// False when the cycle was already stored with the same samples (no-op).
    pub created: bool,
    /// When the cycle was stored (RFC 3339, UTC): by this upload, or by the first upload of
    /// an identical re-upload.
    pub received_at: String,
}

/// The answer of an upload.
#[derive(Clone, Debug, PartialEq)]
pub struct UploadOutcome {
    /// Per cycle, in upload order.
    pub cycles: Vec<CycleResult>,
    /// Fresh live RUL, when the motor has `auto_prognosis` and the filter predicted.
    pub rul: Option<LiveRul>,
}

/// One cycle of a motor's health history.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateItem {
    /// Cycle index.
    pub cycle: u32,
    /// The stored estimate.
    pub estimate: CycleEstimate,
    /// Health index per parameter against the latest prognosis; `None` before any.
    pub health_index: Option<BTreeMap<HealthParameter, f64>>,
    /// When the cycle was stored (RFC 3339, UTC).
    pub received_at: String,
}

/// Where a batch error points: a single JSON cycle uses plain field names (`speed[3]`), a
/// batch prefixes the cycle (`cycles[4].speed[3]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldPrefix {
    /// Single cycle.
    None,
    /// Batch: prefix with the position in the batch.
    Batch,
}

fn prefixed(prefix: FieldPrefix, index: usize, e: AppError) -> AppError {
    match (prefix, e) {
        (FieldPrefix::Batch, AppError::InvalidInput { field, reason }) => {
            AppError::invalid(format!("cycles[{index}].{field}"), reason)
        }
        (_, e) => e,
    }
}

/// Samples (all cycles of an upload together) up to which the EKF runs on the async task
/// instead of a blocking thread: about 0.1 ms of filtering.
const INLINE_EKF_SAMPLES: usize = 2048;

fn samples_of(cycle: u32, d: &CycleData) -> CycleSamples {
    CycleSamples {
        cycle,
        dt: d.dt,
        voltage: encode_f64s(&d.voltage),
        current: encode_f64s(&d.current),
        speed: encode_f64s(&d.speed),
    }
}

impl App {
    /// Uploads cycles of one motor: validates every cycle, runs the EKF on the new ones and
    /// stores them all in one transaction (all or nothing). A cycle already stored with the
    /// same samples is a no-op that returns its stored estimate; with different samples it is
    /// a [`AppError::Conflict`]. Cycles may arrive in any order. When the motor has live RUL,
    /// its particle filter then advances over the new cycles newer than its last one.
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`] (field named), [`AppError::Conflict`].
    pub async fn upload_cycles(
        &self,
        caller: &Principal,
        motor_id: i64,
        inputs: Vec<CycleInput>,
        prefix: FieldPrefix,
    ) -> Result<UploadOutcome, AppError> {
        self.motor_of(caller, motor_id).await?;
        // Run to completion even if the client goes away mid-request: a stored cycle always
        // gets its live-filter step.
        let app = self.clone();
        let started = std::time::Instant::now();
        let out =
            tokio::spawn(async move { app.upload_cycles_inner(motor_id, inputs, prefix).await })
                .await?;
        let created = out
            .as_ref()
            .map_or(0, |o| o.cycles.iter().filter(|c| c.created).count() as u64);
        self.metrics()
            .observe_upload(&caller.tenant, started.elapsed().as_secs_f64(), created);
        out
    }

    async fn upload_cycles_inner(
        &self,
        motor_id: i64,
        inputs: Vec<CycleInput>,
        prefix: FieldPrefix,
    ) -> Result<UploadOutcome, AppError> {
        let entry = self.motor_entry(motor_id).await?;
        self.check_upload(&entry, &inputs, prefix)?;
        let (inputs, estimates) = self.estimate_cycles(&entry, inputs, prefix).await?;
        let lock = self.upload_lock(motor_id);
        let _guard = lock.lock().await;
        // A motor with live RUL steps its filter while the cycles are stored, on the guess
        // that they are all new (the common case): the step, in memory until it is written,
        // is kept only if they were.
        let (stored, guessed) = match &entry.auto_prognosis {
            Some(auto) => {
                let all = inputs
                    .iter()
                    .zip(&estimates)
                    .map(|(c, e)| (c.cycle, e.clone()))
                    .collect();
                let (stored, step) = tokio::join!(
                    self.store_estimated(motor_id, &inputs, &estimates, prefix),
                    self.step_live_filter(&entry, auto, all)
                );
                (stored?, Some(step))
            }
            None => (
                self.store_estimated(motor_id, &inputs, &estimates, prefix)
                    .await?,
                None,
            ),
        };

        // What each cycle answers: the fresh estimate for a new cycle, the stored one for an
        // identical re-upload. New cycles feed the live filter.
        let mut cycles = Vec::with_capacity(inputs.len());
        let mut new_for_filter: Vec<(u32, CycleEstimate)> = Vec::new();
        for ((c, est), old) in inputs.iter().zip(estimates).zip(stored) {
            match old {
                Stored::New { received_at } => {
                    new_for_filter.push((c.cycle, est.clone()));
                    cycles.push(CycleResult {
                        cycle: c.cycle,
                        estimate: est,
                        created: true,
                        received_at,
                    });
                }
                Stored::Existing {
                    estimate: stored,
                    received_at,
                } => {
                    // Same samples, so the fresh estimate is what the stored one should be;
                    // it answers when the stored row is unreadable (logged by the reader).
                    let estimate = stored.unwrap_or(est);
                    cycles.push(CycleResult {
                        cycle: c.cycle,
                        estimate,
                        created: false,
                        received_at,
                    });
                }
            }
        }
        let mut rul = None;
        if let Some(auto) = &entry.auto_prognosis
            && !new_for_filter.is_empty()
        {
            // Cycles are unique in an upload, so all are new when as many are.
            let all_new = new_for_filter.len() == inputs.len();
            rul = match guessed {
                Some(step) if all_new => match step? {
                    Some(step) => self.store_live_step(step).await?,
                    None => None,
                },
                // Some were stored already: the guessed step folded them too, so it is
                // dropped, and the filter steps over the new ones alone.
                _ => {
                    self.advance_live_filter(&entry, auto, new_for_filter)
                        .await?
                }
            };
        }
        Ok(UploadOutcome { cycles, rul })
    }

    /// The checks before any work: the motor is active, the batch is non-empty and within
    /// the limits, cycle indices are unique and every cycle's samples are valid.
    fn check_upload(
        &self,
        entry: &MotorEntry,
        inputs: &[CycleInput],
        prefix: FieldPrefix,
    ) -> Result<(), AppError> {
        if entry.retired_at.is_some() {
            return Err(AppError::conflict(
                None,
                format!("motor {} is retired and accepts no cycles", entry.motor_id),
            ));
        }
        if inputs.is_empty() {
            return Err(AppError::invalid("cycles", "the upload holds no cycle"));
        }
        let cfg = self.config();
        if inputs.len() > cfg.max_cycles_per_upload {
            return Err(AppError::TooLarge {
                what: format!("an upload of {} cycles", inputs.len()),
                limit: format!("{} cycles", cfg.max_cycles_per_upload),
            });
        }
        let mut seen = BTreeSet::new();
        for (i, c) in inputs.iter().enumerate() {
            if !seen.insert(c.cycle) {
                return Err(prefixed(
                    prefix,
                    i,
                    AppError::invalid(
                        "cycle",
                        format!("cycle {} appears twice in the upload", c.cycle),
                    ),
                ));
            }
            if c.data.voltage.len() > cfg.max_samples_per_cycle {
                return Err(prefixed(
                    prefix,
                    i,
                    AppError::invalid(
                        "voltage",
                        format!("at most {} samples per cycle", cfg.max_samples_per_cycle),
                    ),
                ));
            }
            numerics::validate_cycle(&c.data).map_err(|e| prefixed(prefix, i, e))?;
        }
        Ok(())
    }

    /// Runs the EKF on every cycle, on a blocking thread unless the upload has at most
    /// [`INLINE_EKF_SAMPLES`] samples in all. Estimate first, then store: for a
    /// new cycle (the common case) the insert needs no prior read; an identical re-upload
    /// wastes one EKF run (≈ 0.1 ms) and returns the stored estimate.
    async fn estimate_cycles(
        &self,
        entry: &Arc<MotorEntry>,
        inputs: Vec<CycleInput>,
        prefix: FieldPrefix,
    ) -> Result<(Vec<CycleInput>, Vec<CycleEstimate>), AppError> {
        let spec = entry.clone();
        let timer = self.metrics().estimate_timer(&entry.tenant);
        let samples: usize = inputs.iter().map(|c| c.data.voltage.len()).sum();
        let run = move || {
            // One call for the lot: cycles of one length run side by side in the filter. The
            // timer gets each cycle's share of the batch.
            let t = std::time::Instant::now();
            let data: Vec<&CycleData> = inputs.iter().map(|c| &c.data).collect();
            let results = numerics::estimate_cycles(&spec.spec, &data);
            let each = t.elapsed().as_secs_f64() / results.len().max(1) as f64;
            for _ in &results {
                timer.observe(each);
            }
            let estimates: Result<Vec<CycleEstimate>, AppError> = results
                .into_iter()
                .enumerate()
                .map(|(i, e)| e.map_err(|e| prefixed(prefix, i, e)))
                .collect();
            (inputs, estimates)
        };
        // A small upload's EKF (≈ 53 ns per sample, so ≤ 0.1 ms) runs in place, without the
        // hand-off to a blocking thread and back (not timed on its own).
        let (inputs, estimates) = if samples <= INLINE_EKF_SAMPLES {
            run()
        } else {
            tokio::task::spawn_blocking(run).await?
        };
        Ok((inputs, estimates?))
    }

    /// Stores the cycles with their estimates in one transaction (under the motor's upload
    /// lock). Per cycle: `None` if it was new, the stored estimate document if the same
    /// samples were already stored; different samples are a conflict naming the cycle.
    async fn store_estimated(
        &self,
        motor_id: i64,
        inputs: &[CycleInput],
        estimates: &[CycleEstimate],
        prefix: FieldPrefix,
    ) -> Result<Vec<Stored>, AppError> {
        let rows: Vec<NewCycle> = inputs
            .iter()
            .zip(estimates)
            .map(|(c, est)| {
                Ok(NewCycle {
                    samples: samples_of(c.cycle, &c.data),
                    performance: est.performance,
                    estimate: records::encode(est)?,
                })
            })
            .collect::<Result<_, AppError>>()?;
        self.store()
            .store_cycles(motor_id, &rows)
            .await
            .map_err(|e| match e {
                StoreError::CycleConflict { index, cycle } => {
                    let field = match prefix {
                        FieldPrefix::None => "cycle".to_owned(),
                        FieldPrefix::Batch => format!("cycles[{index}].cycle"),
                    };
                    AppError::conflict(
                        Some(&field),
                        format!("cycle {cycle} is already stored with different samples"),
                    )
                }
                other => other.into(),
            })
            .map(|stored| {
                stored
                    .into_iter()
                    .zip(inputs)
                    .map(|(w, c)| match w.existing {
                        None => Stored::New {
                            received_at: w.received_at,
                        },
                        Some(v) => Stored::Existing {
                            estimate: records::estimate(motor_id, c.cycle, v),
                            received_at: w.received_at,
                        },
                    })
                    .collect()
            })
    }

    /// Health history of a motor: estimates with cycle > `after` of the cycles received
    /// within `received`, ascending by cycle, at most `limit`, each with its receive time and
    /// its health index against the motor's latest prognosis (once there is one).
    ///
    /// # Errors
    /// [`AppError::NotFound`], [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_estimates(
        &self,
        caller: &Principal,
        motor_id: i64,
        after: Option<u32>,
        received: TimeRange,
        limit: u32,
    ) -> Result<Page<EstimateItem, u32>, AppError> {
        check_limit(limit)?;
        self.motor_of(caller, motor_id).await?;
        let rows = self
            .store()
            .list_estimates(motor_id, after, &received.store_filter(), limit)
            .await?;
        // The cursor moves past left-out (unreadable) rows too.
        let next_after = (rows.len() == limit as usize)
            .then(|| rows.last().map(|e| e.cycle))
            .flatten();
        let scale = self.health_index_scale(motor_id).await?;
        let items = rows
            .into_iter()
            .filter_map(|e| {
                let cycle = e.cycle;
                records::estimate(motor_id, cycle, e.estimate).map(|estimate| EstimateItem {
                    cycle,
                    health_index: scale.as_ref().map(|s| s.index_of(&estimate)),
                    estimate,
                    received_at: e.received_at,
                })
            })
            .collect();
        Ok(Page::with_cursor(items, next_after))
    }

    /// The (initial, threshold) of every component of the motor's latest prognosis that has
    /// a threshold; `None` before any prognosis, or when the stored prognosis is unreadable.
    async fn health_index_scale(&self, motor_id: i64) -> Result<Option<HealthScale>, AppError> {
        let Some(r) = self.store().get_rul(motor_id).await? else {
            return Ok(None);
        };
        // A prognosis document this version cannot read (written by an older one) must not
        // take the estimates down with it: they are served without a health index.
        let view = match records::rul_view(r) {
            Ok(v) => v,
            Err(e) => {
                tracing::error!(motor_id, error = %e, "estimates without a health index");
                return Ok(None);
            }
        };
        Ok(Some(HealthScale(
            view.result
                .components
                .iter()
                .filter_map(|c| Some((c.parameter, (c.initial, c.threshold?))))
                .collect(),
        )))
    }

    /// Every estimate of a motor up to `until` (inclusive), ascending; unreadable stored rows
    /// are left out (and logged).
    ///
    /// # Errors
    /// Database errors.
    pub async fn all_estimates(
        &self,
        motor_id: i64,
        until: Option<u32>,
    ) -> Result<Vec<(u32, CycleEstimate)>, AppError> {
        let mut out = Vec::new();
        let mut after = None;
        loop {
            let page = self
                .store()
                .list_estimates(motor_id, after, &ReceivedRange::default(), 1000)
                .await?;
            let Some(last) = page.last() else { break };
            after = Some(last.cycle);
            for e in page {
                if until.is_some_and(|u| e.cycle > u) {
                    return Ok(out);
                }
                if let Some(est) = records::estimate(motor_id, e.cycle, e.estimate) {
                    out.push((e.cycle, est));
                }
            }
        }
        Ok(out)
    }
}

/// What the store found for one uploaded cycle.
enum Stored {
    /// Newly stored.
    New {
        /// Its receive time.
        received_at: String,
    },
    /// Already stored with the same samples.
    Existing {
        /// The stored estimate (`None`: unreadable row).
        estimate: Option<CycleEstimate>,
        /// When it was first received.
        received_at: String,
    },
}

/// Per health parameter: its initial (nominal) value and its failure threshold, from a
/// prognosis.
struct HealthScale(BTreeMap<HealthParameter, (f64, f64)>);

impl HealthScale {
    /// HI = (h₀ − h)/(h₀ − h_threshold) of each estimated parameter with a threshold: 0
    /// healthy, 1 failed (the report's `health_index`, at this cycle's estimate).
    fn index_of(&self, e: &CycleEstimate) -> BTreeMap<HealthParameter, f64> {
        e.health
            .iter()
            .filter_map(|(p, v)| {
                let (h0, thr) = self.0.get(p)?;
                let d = h0 - thr;
                (d.abs() > 0.0).then(|| (*p, (h0 - v.mean) / d))
            })
            .collect()
    }
}
