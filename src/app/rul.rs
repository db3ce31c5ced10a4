//! Latest RUL per motor (from jobs and the live particle filter), fleet RUL lists, what-if.

use super::motors::{MotorQuery, check_limit};
use super::numerics::{self, CycleEstimate, WhatIf};
use super::{App, AppError, AutoPrognosis, MotorEntry, Principal, records};
use crate::core::degradation::HealthPosterior;
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, PrognosisReport, ReplacementMode, WhatIfResult};
use crate::store::{LiveRecord, LiveVersion};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Where a motor's latest prognosis came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RulSource {
    /// A finished prognosis job.
    Job,
    /// The live particle filter (motors with `auto_prognosis`).
    Live,
}

impl RulSource {
    /// The API name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Job => "job",
            Self::Live => "live",
        }
    }

    /// Parses the API (and stored) name.
    pub fn parse(s: &str) -> Option<Self> {
        [Self::Job, Self::Live]
            .into_iter()
            .find(|v| v.as_str() == s)
    }
}

/// A motor's latest prognosis and how old it is.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RulView {
    /// Motor.
    pub motor_id: i64,
    /// Motor's name.
    pub name: String,
    /// Motor's fleet.
    pub fleet: Option<String>,
    /// Where the prognosis came from.
    pub source: RulSource,
    /// Job that computed it (job results).
    pub job_id: Option<i64>,
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// Last cycle uploaded.
    pub last_cycle: Option<u32>,
    /// Cycles uploaded since (`last_cycle − computed_at_cycle`, 0 if none).
    pub age_cycles: u32,
    /// System RUL (cycles from `computed_at_cycle`; a `null` bound is beyond the search
    /// horizon), as in the prognosis document.
    pub system_rul: CycleInterval,
    /// System EOL (cycle; `null` = beyond the horizon), as in the prognosis document.
    pub system_eol: CycleInterval,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// The full prognosis document (the CLI's `prognose` output).
    #[schema(value_type = PrognosisReport)]
    pub result: Arc<PrognosisReport>,
}

/// Journal entries after which an upload writes a new checkpoint of its motor's live filter
/// instead (the whole state, ~130 KB for 2,000 particles): the write per upload is one small
/// row, and a filter read back from the store replays fewer steps than this.
pub const LIVE_CHECKPOINT_EVERY: u64 = 32;

/// Motors whose decoded live filter the app keeps between uploads (~130 KB each for 2,000
/// particles, so ~33 MB); beyond this the least recently stored one is dropped. Its next
/// upload reads the store, replays at most one journal entry, and writes a checkpoint when it
/// replayed one: the per-upload cost before the cache, not more.
const LIVE_CACHE_MOTORS: usize = 256;

/// Where an upload's live filter comes from.
enum Stored {
    /// The live cache (the stored version is the cached one).
    Cached(Box<numerics::LiveFilter>),
    /// The store: checkpoint and journal.
    Record(LiveRecord),
    /// No filter yet.
    Nothing,
}

/// Decoded live filters by motor, each with the stored version it is ([`App::advance_live_filter`]).
#[derive(Default)]
pub(crate) struct LiveCache {
    entries: Mutex<LiveEntries>,
}

#[derive(Default)]
struct LiveEntries {
    /// Motor → (last use, stored version, filter).
    map: HashMap<i64, (u64, LiveVersion, numerics::LiveFilter)>,
    clock: u64,
}

impl LiveCache {
    /// The cached filter of a motor if it is the stored `version`; the entry is removed
    /// either way (the caller puts back what it then stores).
    fn take(&self, motor_id: i64, version: LiveVersion) -> Option<numerics::LiveFilter> {
        let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        e.map
            .remove(&motor_id)
            .filter(|(_, v, _)| *v == version)
            .map(|(_, _, f)| f)
    }

    /// The cached filter of a motor and the stored version it was, whatever the stored
    /// version is now; the entry is removed.
    fn take_any(&self, motor_id: i64) -> Option<(LiveVersion, numerics::LiveFilter)> {
        let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        e.map.remove(&motor_id).map(|(_, v, f)| (v, f))
    }

    /// Keeps a motor's filter as the stored `version`, dropping the least recently kept one
    /// beyond [`LIVE_CACHE_MOTORS`].
    fn put(&self, motor_id: i64, version: LiveVersion, filter: numerics::LiveFilter) {
        let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        e.clock += 1;
        let now = e.clock;
        e.map.insert(motor_id, (now, version, filter));
        if e.map.len() > LIVE_CACHE_MOTORS
            && let Some(oldest) = e
                .map
                .iter()
                .min_by_key(|(_, (t, _, _))| *t)
                .map(|(m, _)| *m)
        {
            e.map.remove(&oldest);
        }
    }
}

/// The live RUL an upload refreshed: the system part of the live filter's new report.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct LiveRul {
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// System RUL (cycles from `computed_at_cycle`; `null` bound = beyond the horizon).
    pub system_rul: CycleInterval,
    /// System EOL (cycle; `null` bound = beyond the horizon).
    pub system_eol: CycleInterval,
}

impl LiveRul {
    /// The summary of a live report.
    pub fn of(r: &PrognosisReport) -> Self {
        Self {
            computed_at_cycle: r.current_cycle,
            system_rul: r.system.rul,
            system_eol: r.system.eol,
        }
    }
}

/// The request of `POST /v1/motors/{id}/what-if` and gRPC `WhatIf`.
#[derive(Clone, Debug, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"replace": ["load_torque"], "mode": "frozen"}))]
pub struct WhatIfRequest {
    /// Health parameters whose components are replaced: `torque_constant`, `load_torque`,
    /// `friction` (each one of the motor's, no repeats).
    #[schema(min_items = 1, max_items = 3, value_type = Vec<HealthParameter>)]
    pub replace: Vec<String>,
    /// `frozen` (default: the replaced parameter stays nominal) or `restart` (it degrades
    /// again from the replacement cycle).
    #[serde(default)]
    pub mode: Option<ReplacementMode>,
    /// Replacement cycle (default: the fit's current cycle; not earlier).
    #[serde(default)]
    pub at_cycle: Option<u32>,
}

/// A live filter stepped over an upload's new cycles and not yet written
/// ([`App::step_live_filter`], [`App::store_live_step`]).
pub(crate) struct LiveStep {
    motor_id: i64,
    /// The newest cycle it folded (it folds the upload's cycles newer than its last one).
    newest: u32,
    /// The stored version it started from (`None`: no filter was stored).
    base: Option<LiveVersion>,
    filter: numerics::LiveFilter,
    folds: Vec<(u32, Vec<u8>)>,
    checkpoint: Option<Vec<u8>>,
    report: Option<PrognosisReport>,
}

impl App {
    /// Advances the live filter of a motor over freshly stored cycles (called by the upload
    /// under the motor's upload lock): [`Self::step_live_filter`] then
    /// [`Self::store_live_step`].
    pub(crate) async fn advance_live_filter(
        &self,
        entry: &MotorEntry,
        auto: &AutoPrognosis,
        new: Vec<(u32, CycleEstimate)>,
    ) -> Result<Option<LiveRul>, AppError> {
        match self.step_live_filter(entry, auto, new).await? {
            Some(step) => self.store_live_step(step).await,
            None => Ok(None),
        }
    }

    /// Steps the live filter of a motor over new cycles, in memory: nothing is written until
    /// [`Self::store_live_step`]. Cycles not newer than the filter's last cycle (backfill) are
    /// not fed to it: the filter moves forward only; `None` when no cycle is newer.
    ///
    /// The filter comes from the live cache when the stored version is the cached one, else
    /// from its checkpoint and journal. The cached entry is taken out: a step that is then
    /// not stored (the upload failed, or its cycles were not all new) leaves the motor's next
    /// upload to read the stored filter.
    pub(crate) async fn step_live_filter(
        &self,
        entry: &MotorEntry,
        auto: &AutoPrognosis,
        new: Vec<(u32, CycleEstimate)>,
    ) -> Result<Option<LiveStep>, AppError> {
        let motor_id = entry.motor_id;
        // A cached filter steps while the stored version is read; the step counts only if the
        // cached filter is the stored version (else another replica wrote since, and the
        // stored filter steps instead).
        if let Some((v, f)) = self.live_cache().take_any(motor_id) {
            let (version, step) = tokio::join!(
                self.store().live_version(motor_id),
                self.step_from(
                    entry,
                    auto,
                    new.clone(),
                    Some(v),
                    Stored::Cached(Box::new(f))
                )
            );
            if version? == Some(v) {
                return step;
            }
            // A step with no newer cycle put the stale filter back.
            let _ = self.live_cache().take(motor_id, v);
        }
        let (base, stored) = match self.store().get_live(motor_id).await? {
            Some(rec) => (Some(rec.version()), Stored::Record(rec)),
            None => (None, Stored::Nothing),
        };
        self.step_from(entry, auto, new, base, stored).await
    }

    /// [`Self::step_live_filter`] from a filter of stored version `base`.
    async fn step_from(
        &self,
        entry: &MotorEntry,
        auto: &AutoPrognosis,
        mut new: Vec<(u32, CycleEstimate)>,
        base: Option<LiveVersion>,
        stored: Stored,
    ) -> Result<Option<LiveStep>, AppError> {
        let motor_id = entry.motor_id;
        let last = base.map(|v| v.last_cycle);
        new.retain(|(c, _)| last.is_none_or(|l| *c > l));
        new.sort_by_key(|(c, _)| *c);
        if new.is_empty() {
            if let (Some(v), Stored::Cached(f)) = (base, stored) {
                self.live_cache().put(motor_id, v, *f);
            }
            return Ok(None);
        }
        let history = if base.is_none() {
            let first_new = new[0].0;
            let mut h = self.all_estimates(motor_id, None).await?;
            h.retain(|(c, _)| *c < first_new);
            h
        } else {
            Vec::new()
        };
        let spec = entry.spec.clone();
        let auto = auto.clone();
        let journal = base.map(|v| v.journal);
        let replayed = matches!(&stored, Stored::Record(r) if !r.journal.is_empty());
        let newest = new[new.len() - 1].0;
        // On a rayon worker, not a blocking thread: the report's parallel parts run in the
        // rayon pool, and its sequential parts then run there too, not on a third thread
        // beside the pool's two (the aim; its effect was within the noise, README round 8).
        let (filter, folds, checkpoint, report) = on_rayon(move || {
            let mut filter = match stored {
                Stored::Cached(f) => *f,
                Stored::Record(rec) => numerics::LiveFilter::restore(&rec.state, &rec.journal)?,
                Stored::Nothing => numerics::LiveFilter::start(&spec, &auto)?,
            };
            for (cycle, e) in &history {
                filter.fold(&spec, *cycle, e)?;
            }
            let folds = new
                .iter()
                .map(|(cycle, e)| filter.fold(&spec, *cycle, e))
                .collect::<Result<Vec<_>, AppError>>()?;
            let report = filter.report(&spec, &auto)?;
            // A new filter starts with a checkpoint; a long journal is folded into one, and
            // so is one this upload had to replay (the filter was not cached: after a
            // restart, or for more motors than the cache holds, each such upload would
            // otherwise replay a longer journal than the last).
            let checkpoint = match journal {
                None => Some(filter.checkpoint()?),
                Some(n) if replayed || n + folds.len() as u64 >= LIVE_CHECKPOINT_EVERY => {
                    Some(filter.checkpoint()?)
                }
                Some(_) => None,
            };
            Ok::<_, AppError>((filter, folds, checkpoint, report))
        })
        .await?;
        Ok(Some(LiveStep {
            motor_id,
            newest,
            base,
            filter,
            folds,
            checkpoint,
            report,
        }))
    }

    /// Writes a stepped filter: its journal entries, or a new checkpoint of it every
    /// [`LIVE_CHECKPOINT_EVERY`] entries, and its report as the motor's RUL; then keeps it in
    /// the live cache as the version now stored. Returns the report's system RUL.
    pub(crate) async fn store_live_step(
        &self,
        step: LiveStep,
    ) -> Result<Option<LiveRul>, AppError> {
        let LiveStep {
            motor_id,
            newest,
            base,
            filter,
            folds,
            checkpoint,
            report,
        } = step;
        let docs = report.as_ref().map(records::rul_docs).transpose()?;
        let rul = docs.as_ref().map(records::RulDocs::as_doc);
        // What is stored now, if this upload's write went in (it does not when another
        // replica got ahead: then the next upload reads the stored filter).
        let written = match (checkpoint, base) {
            (Some(state), _) => self
                .store()
                .put_live(motor_id, newest, &state, rul)
                .await?
                .then_some(LiveVersion {
                    checkpoint_cycle: newest,
                    last_cycle: newest,
                    journal: 0,
                }),
            (None, Some(base)) => self
                .store()
                .put_live_folds(motor_id, &folds, rul)
                .await?
                .then_some(LiveVersion {
                    checkpoint_cycle: base.checkpoint_cycle,
                    last_cycle: newest,
                    journal: base.journal + folds.len() as u64,
                }),
            (None, None) => unreachable!("a filter without a stored version writes a checkpoint"),
        };
        if let Some(v) = written {
            self.live_cache().put(motor_id, v, filter);
        }
        Ok(report.as_ref().map(LiveRul::of))
    }

    /// Posterior samples (at most `samples`) of a motor's stored live filter, if it has one.
    ///
    /// # Errors
    /// [`AppError::Internal`] for a corrupt state; [`AppError::Infeasible`] for a filter that
    /// has not stepped yet.
    pub(crate) async fn live_posterior(
        &self,
        motor_id: i64,
        samples: usize,
    ) -> Result<Option<HealthPosterior>, AppError> {
        let Some(rec) = self.store().get_live(motor_id).await? else {
            return Ok(None);
        };
        tokio::task::spawn_blocking(move || {
            numerics::LiveFilter::restore(&rec.state, &rec.journal)?
                .posterior(samples)
                .map(Some)
        })
        .await?
    }

    /// The latest prognosis of a motor with its age in cycles.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown motor; [`AppError::Infeasible`] for a motor
    /// without any prognosis yet (the motor exists: its RUL is not known yet, which the fleet
    /// list shows as status `no_prognosis`).
    pub async fn get_rul(&self, caller: &Principal, motor_id: i64) -> Result<RulView, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        let r = self.store().get_rul(motor_id).await?.ok_or_else(|| {
            AppError::infeasible(format!(
                "motor {motor_id} has no prognosis yet: run a prognosis job{}",
                if entry.auto_prognosis.is_some() {
                    " or upload more cycles (its live prognosis starts once enough cycles are in)"
                } else {
                    " or create the motor with auto_prognosis"
                }
            ))
        })?;
        records::rul_view(r)
    }

    /// Latest prognoses of the matching motors, most urgent (lowest system RUL lower bound)
    /// first.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_rul(
        &self,
        caller: &Principal,
        query: &MotorQuery,
        limit: u32,
    ) -> Result<Vec<RulView>, AppError> {
        check_limit(limit)?;
        let filter = query.filter(caller)?;
        if let Some(f) = &filter.fleet_id {
            self.get_fleet(caller, f).await?;
        }
        self.store()
            .list_rul(&filter, limit)
            .await?
            .into_iter()
            .map(records::rul_view)
            .collect()
    }

    /// What-if replacement on the motor's latest fit.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for an unknown health parameter or mode;
    /// [`AppError::Infeasible`] if the motor has no finished prognosis.
    pub async fn what_if(
        &self,
        caller: &Principal,
        motor_id: i64,
        request: WhatIfRequest,
    ) -> Result<WhatIfResult, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        if request.replace.is_empty() {
            return Err(AppError::invalid(
                "replace",
                "name at least one health parameter",
            ));
        }
        let mut replace = Vec::new();
        for (i, name) in request.replace.iter().enumerate() {
            let p = HealthParameter::parse(name).ok_or_else(|| {
                AppError::invalid(format!("replace[{i}]"), format!("unknown health parameter {name:?}: use torque_constant, load_torque or friction"))
            })?;
            if !entry.spec.health_parameters.contains(&p) {
                return Err(AppError::invalid(
                    format!("replace[{i}]"),
                    format!("{name} is not a health parameter of this motor"),
                ));
            }
            if replace.contains(&p) {
                return Err(AppError::invalid(
                    format!("replace[{i}]"),
                    format!("{name} is listed twice"),
                ));
            }
            replace.push(p);
        }
        let mode = request.mode.unwrap_or(ReplacementMode::Frozen);
        let job = self
            .store()
            .latest_succeeded_job(motor_id)
            .await?
            .ok_or_else(|| {
                AppError::infeasible(format!(
                    "motor {motor_id} has no finished prognosis: run one first"
                ))
            })?;
        let job_id = job.job_id;
        let job = records::job(job)?;
        let mut params = job.params;
        let current_cycle = job
            .result
            .as_ref()
            .ok_or_else(|| AppError::internal(format!("succeeded job {job_id} has no result")))?
            .current_cycle;
        params.current_cycle = Some(current_cycle);
        if let Some(at) = request.at_cycle
            && at < current_cycle
        {
            return Err(AppError::invalid(
                "at_cycle",
                format!("must not be before the fit's current cycle {current_cycle}"),
            ));
        }
        let posterior = self.store().get_posterior(job_id).await?.ok_or_else(|| {
            AppError::infeasible(format!(
                "the posterior of job {job_id} is not stored: run a new prognosis"
            ))
        })?;
        let what = WhatIf {
            replace,
            mode,
            at_cycle: request.at_cycle,
        };
        let spec = entry.spec.clone();
        // Decoding a stored posterior (10^4 samples) is CPU work too: off the runtime.
        tokio::task::spawn_blocking(move || {
            let posterior = records::posterior(job_id, posterior)?;
            numerics::what_if(&spec, &posterior, &params, &what)
        })
        .await?
    }
}

/// Runs `f` on a rayon worker and awaits its result. A panic in `f` is an internal error.
async fn on_rayon<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, AppError> + Send + 'static,
) -> Result<T, AppError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    rayon::spawn(move || {
        let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
            .unwrap_or_else(|_| Err(AppError::internal("the live filter step panicked")));
        let _ = tx.send(out);
    });
    rx.await
        .map_err(|_| AppError::internal("the live filter step was dropped"))?
}
