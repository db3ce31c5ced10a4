//! Fleets and motors: create, read, list, retire.

use super::{App, AppError, AutoPrognosis, MotorEntry, entry_of};
use crate::core::spec::MotorSpec;
use crate::store::{Fleet, Labels, MotorFilter, NewMotor};
use serde_json::Value;
use std::sync::Arc;

/// Largest page of a list.
pub const MAX_PAGE: u32 = 1000;

/// Checks a fleet id: 1-64 characters of `A-Z a-z 0-9 . _ -`.
///
/// # Errors
/// [`AppError::InvalidInput`] on `field`.
pub fn validate_fleet_id(field: &str, id: &str) -> Result<(), AppError> {
    let ok = !id.is_empty()
        && id.len() <= 64
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(AppError::invalid(
            field,
            "must be 1-64 characters of A-Z, a-z, 0-9, '.', '_', '-'",
        ))
    }
}

/// Parses labels: a JSON object of string values, keys 1-64 characters.
///
/// # Errors
/// [`AppError::InvalidInput`] naming `field.key`.
pub fn parse_labels(field: &str, v: &Value) -> Result<Labels, AppError> {
    let obj = v
        .as_object()
        .ok_or_else(|| AppError::invalid(field, "must be an object of string values"))?;
    let mut out = Labels::new();
    for (k, v) in obj {
        if k.is_empty() || k.len() > 64 {
            return Err(AppError::invalid(
                format!("{field}.{k}"),
                "label keys must be 1-64 characters",
            ));
        }
        let s = v.as_str().ok_or_else(|| {
            AppError::invalid(format!("{field}.{k}"), "label values must be strings")
        })?;
        out.insert(k.clone(), s.to_owned());
    }
    Ok(out)
}

/// Parses a label selector `key=value` (several are ANDed).
///
/// # Errors
/// [`AppError::InvalidInput`] on `label`.
pub fn parse_selector(selectors: &[String]) -> Result<Labels, AppError> {
    let mut out = Labels::new();
    for s in selectors {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| AppError::invalid("label", format!("{s:?} must be key=value")))?;
        if k.is_empty() {
            return Err(AppError::invalid(
                "label",
                format!("{s:?} has an empty key"),
            ));
        }
        out.insert(k.to_owned(), v.to_owned());
    }
    Ok(out)
}

/// Checks live-RUL options.
///
/// # Errors
/// [`AppError::InvalidInput`] on `auto_prognosis.*`.
pub fn parse_auto_prognosis(v: Value) -> Result<AutoPrognosis, AppError> {
    let a: AutoPrognosis = serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            "auto_prognosis".to_owned()
        } else {
            format!("auto_prognosis.{path}")
        };
        AppError::invalid(field, e.into_inner().to_string())
    })?;
    if !["pf", "rpf", "skpf"].contains(&a.method.as_str()) {
        return Err(AppError::invalid(
            "auto_prognosis.method",
            format!(
                "{:?} is not a particle filter: use pf, rpf or skpf",
                a.method
            ),
        ));
    }
    if !(100..=100_000).contains(&a.samples) {
        return Err(AppError::invalid(
            "auto_prognosis.samples",
            "must be within 100..=100000",
        ));
    }
    if a.report_samples < 50 || a.report_samples > a.samples {
        return Err(AppError::invalid(
            "auto_prognosis.report_samples",
            "must be within 50..=samples",
        ));
    }
    if !(a.interval > 0.0 && a.interval < 1.0) {
        return Err(AppError::invalid(
            "auto_prognosis.interval",
            "must be in (0, 1)",
        ));
    }
    Ok(a)
}

impl App {
    /// Creates a motor from a MOTOR.json document with the optional service fields `fleet`,
    /// `labels` and `auto_prognosis` (removed before the core validates the rest).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field.
    pub async fn create_motor(&self, mut document: Value) -> Result<Arc<MotorEntry>, AppError> {
        let obj = document
            .as_object_mut()
            .ok_or_else(|| AppError::invalid(".", "the motor document must be a JSON object"))?;
        let fleet = match obj.remove("fleet") {
            None | Some(Value::Null) => None,
            Some(Value::String(s)) => {
                validate_fleet_id("fleet", &s)?;
                Some(s)
            }
            Some(_) => return Err(AppError::invalid("fleet", "must be a string")),
        };
        let labels = match obj.remove("labels") {
            None | Some(Value::Null) => Labels::new(),
            Some(v) => parse_labels("labels", &v)?,
        };
        let auto = match obj.remove("auto_prognosis") {
            None | Some(Value::Null) => None,
            Some(v) => Some(parse_auto_prognosis(v)?),
        };
        let spec = MotorSpec::from_value(document.clone())?;
        self.check_motor_limits(&spec, auto.as_ref())?;
        let row = self
            .store()
            .insert_motor(&NewMotor {
                fleet_id: fleet,
                name: spec.name.clone(),
                spec: document,
                labels,
                auto_prognosis: auto
                    .as_ref()
                    .map(|a| serde_json::to_value(a).unwrap_or(Value::Null)),
            })
            .await?;
        let entry = Arc::new(entry_of(row)?);
        Ok(entry)
    }

    /// The service's limits on a (valid) motor document: its cycle has at most
    /// `max_samples_per_cycle` samples, its healthy S and failure threshold are finite, and a
    /// live filter's step (particles × samples per cycle) is within `max_job_work`.
    fn check_motor_limits(
        &self,
        spec: &MotorSpec,
        auto: Option<&AutoPrognosis>,
    ) -> Result<(), AppError> {
        let cfg = self.config();
        let n = spec.cycle.samples();
        if n > cfg.max_samples_per_cycle {
            return Err(AppError::invalid(
                "cycle.duration",
                format!(
                    "a cycle of {} s at dt {} s has {n} samples, more than the limit of {} \
                     samples per cycle (serve --max-samples-per-cycle)",
                    spec.cycle.duration, spec.cycle.dt, cfg.max_samples_per_cycle
                ),
            ));
        }
        let (s0, threshold) = spec.initial_performance_and_threshold();
        if !(s0.is_finite() && threshold.is_finite()) {
            return Err(AppError::infeasible(format!(
                "the healthy performance S0 = {s0} or its failure threshold {threshold} is not \
                 finite for these parameters and this cycle"
            )));
        }
        if let Some(a) = auto {
            check_job_work(cfg, "auto_prognosis.samples", a.samples, n)?;
        }
        Ok(())
    }

    /// One motor.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn get_motor(&self, motor_id: i64) -> Result<Arc<MotorEntry>, AppError> {
        self.motor_entry(motor_id).await
    }

    /// Motors matching `filter`, after id `after`, at most `limit` (≤ [`MAX_PAGE`]).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad limit or fleet id.
    pub async fn list_motors(
        &self,
        filter: &MotorFilter,
        after: i64,
        limit: u32,
    ) -> Result<Vec<crate::store::Motor>, AppError> {
        check_limit(limit)?;
        if let Some(f) = &filter.fleet_id {
            validate_fleet_id("fleet", f)?;
        }
        Ok(self.store().list_motors(filter, after, limit).await?)
    }

    /// Retires a motor: it keeps its history and stops accepting cycles and jobs.
    ///
    /// # Errors
    /// [`AppError::NotFound`]; [`AppError::Conflict`] if already retired.
    pub async fn retire_motor(&self, motor_id: i64) -> Result<Arc<MotorEntry>, AppError> {
        self.motor_entry(motor_id).await?;
        let changed = self.store().retire_motor(motor_id).await?;
        self.forget_motor(motor_id);
        if !changed {
            return Err(AppError::conflict(
                None,
                format!("motor {motor_id} is already retired"),
            ));
        }
        self.motor_entry(motor_id).await
    }

    /// Creates a fleet or replaces its labels.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad id.
    pub async fn put_fleet(&self, fleet_id: &str, labels: &Labels) -> Result<Fleet, AppError> {
        validate_fleet_id("fleet_id", fleet_id)?;
        Ok(self.store().put_fleet(fleet_id, labels).await?)
    }

    /// One fleet.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn get_fleet(&self, fleet_id: &str) -> Result<Fleet, AppError> {
        self.store()
            .get_fleet(fleet_id)
            .await?
            .ok_or_else(|| AppError::not_found("fleet", fleet_id))
    }

    /// All fleets.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_fleets(&self) -> Result<Vec<Fleet>, AppError> {
        Ok(self.store().list_fleets().await?)
    }
}

/// Checks the work of a fit or a live-filter step: `samples` posterior samples (or particles)
/// × `cycle_samples` samples per cycle ≤ `max_job_work`.
///
/// # Errors
/// [`AppError::TooLarge`] naming both factors and the limit.
pub fn check_job_work(
    cfg: &super::AppConfig,
    field: &str,
    samples: u32,
    cycle_samples: usize,
) -> Result<(), AppError> {
    let work = u64::from(samples).saturating_mul(cycle_samples as u64);
    if work > cfg.max_job_work {
        return Err(AppError::TooLarge {
            what: format!(
                "{field}: {samples} samples × {cycle_samples} samples per cycle = {work} sample-steps"
            ),
            limit: format!("{} sample-steps (serve --max-job-work)", cfg.max_job_work),
        });
    }
    Ok(())
}

/// Checks a page size.
///
/// # Errors
/// [`AppError::InvalidInput`] on `limit`.
pub fn check_limit(limit: u32) -> Result<(), AppError> {
    if limit == 0 || limit > MAX_PAGE {
        return Err(AppError::invalid(
            "limit",
            format!("must be within 1..={MAX_PAGE}"),
        ));
    }
    Ok(())
}
