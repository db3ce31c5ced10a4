//! Fleets and motors: create, read, list, retire.

use super::{App, AppError, AutoPrognosis, MotorEntry, Principal, records};
use crate::codec::json::struct_fields;
use crate::core::prognosis::Method;
use crate::core::spec::MotorSpec;
use crate::store::{Fleet, Labels, MotorFilter, NewMotor, StoreError};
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

/// Checks labels (of a motor or a fleet, from either transport): keys 1-64 characters.
///
/// # Errors
/// [`AppError::InvalidInput`] naming `field.key`.
pub fn validate_labels(field: &str, labels: &Labels) -> Result<(), AppError> {
    for k in labels.keys() {
        if k.is_empty() || k.chars().count() > 64 {
            return Err(AppError::invalid(
                format!("{field}.{k}"),
                "label keys must be 1-64 characters",
            ));
        }
    }
    Ok(())
}

fn parse_labels(field: &str, v: &Value) -> Result<Labels, AppError> {
    let obj = v
        .as_object()
        .ok_or_else(|| AppError::invalid(field, "must be an object of string values"))?;
    let mut out = Labels::new();
    for (k, v) in obj {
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

fn parse_auto_prognosis(v: Value) -> Result<AutoPrognosis, AppError> {
    let a: AutoPrognosis = serde_path_to_error::deserialize(v).map_err(|e| {
        let path = crate::core::spec::field_path(e.path());
        let field = if path == "." {
            "auto_prognosis".to_owned()
        } else {
            format!("auto_prognosis.{path}")
        };
        AppError::invalid(field, e.into_inner().to_string())
    })?;
    Ok(a)
}

/// Which motors a list shows, as a client asks for them (REST query parameters, gRPC fields):
/// the app validates it and scopes it to the caller's tenant.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MotorQuery {
    /// Only this fleet.
    pub fleet: Option<String>,
    /// `key=value` selectors, ANDed, on the motor's or its fleet's labels.
    pub labels: Vec<String>,
    /// Include retired motors.
    pub include_retired: bool,
}

impl MotorQuery {
    /// The store filter of this query for the caller's tenant.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] on `fleet` or `label`.
    pub fn filter(&self, caller: &Principal) -> Result<MotorFilter, AppError> {
        if let Some(f) = &self.fleet {
            validate_fleet_id("fleet", f)?;
        }
        Ok(MotorFilter {
            tenant: caller.tenant.clone(),
            fleet_id: self.fleet.clone(),
            labels: parse_selector(&self.labels)?,
            include_retired: self.include_retired,
        })
    }
}

/// One page of a keyset-paged list: the items and the cursor of the next page (the key of
/// the last item, when the page is full).
#[derive(Clone, Debug, PartialEq)]
pub struct Page<T, C> {
    /// The items, in list order.
    pub items: Vec<T>,
    /// Pass as `after` for the next page; `None` on the last page.
    pub next_after: Option<C>,
}

impl<T, C> Page<T, C> {
    /// A page of at most `limit` items; full pages carry the key of their last item.
    pub fn of(items: Vec<T>, limit: u32, key: impl Fn(&T) -> C) -> Self {
        let next_after = (items.len() == limit as usize)
            .then(|| items.last().map(key))
            .flatten();
        Self { items, next_after }
    }

    /// The same page with a cursor computed elsewhere (rows left out of `items`).
    pub fn with_cursor(items: Vec<T>, next_after: Option<C>) -> Self {
        Self { items, next_after }
    }
}

/// Checks live-RUL options (from either transport).
///
/// # Errors
/// [`AppError::InvalidInput`] on `auto_prognosis.*`.
pub fn validate_auto_prognosis(a: &AutoPrognosis) -> Result<(), AppError> {
    if a.method == Method::Mcmc {
        return Err(AppError::invalid(
            "auto_prognosis.method",
            "\"mcmc\" is not a particle filter: use pf, rpf or skpf",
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
    Ok(())
}

/// What a new motor is made of, parsed by the transport: the motor document and the
/// service's own fields. The app validates all of it ([`App::create_motor`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NewMotorInput {
    /// The MOTOR.json document, decoded (the core validates it).
    pub spec: MotorSpec,
    /// Fleet id.
    pub fleet: Option<String>,
    /// Create the fleet if it does not exist (otherwise an unknown fleet is not found).
    pub create_fleet: bool,
    /// The motor's labels.
    pub labels: Labels,
    /// Live-RUL options.
    pub auto_prognosis: Option<AutoPrognosis>,
}

/// The service's own fields of the `POST /v1/motors` body, beside the MOTOR.json fields
/// (each optional; `labels` and `auto_prognosis` are checked further by
/// [`NewMotorInput::from_document`], which names the path of a bad value inside them).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ServiceFields {
    fleet: Option<String>,
    labels: Option<Value>,
    auto_prognosis: Option<Value>,
    create_fleet: Option<bool>,
}

/// Longest unknown field name quoted in the unknown-field error (the list of accepted
/// fields after it must survive the message's length limit).
const MAX_QUOTED_FIELD: usize = 24;

impl NewMotorInput {
    /// Every top-level field of the `POST /v1/motors` body: the MOTOR.json document's, then
    /// the service's (`fleet`, `labels`, `auto_prognosis`, `create_fleet`), read from the
    /// types' own `Deserialize` derives.
    pub fn accepted_fields() -> Vec<&'static str> {
        struct_fields::<MotorSpec>()
            .iter()
            .chain(struct_fields::<ServiceFields>())
            .copied()
            .collect()
    }

    /// Parses the REST body: a MOTOR.json document with the optional service fields `fleet`,
    /// `create_fleet`, `labels` and `auto_prognosis` (removed before the core decodes the
    /// rest). The same document the CLI reads is accepted unchanged. An unknown field is
    /// refused with the list of every accepted one.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the JSON path of the bad field.
    pub fn from_document(bytes: &[u8]) -> Result<Self, AppError> {
        let mut document: Value =
            crate::codec::json::parse(bytes).map_err(|e| AppError::invalid(e.field, e.reason))?;
        let obj = document
            .as_object_mut()
            .ok_or_else(|| AppError::invalid(".", "the motor document must be a JSON object"))?;
        let spec_fields = struct_fields::<MotorSpec>();
        let service_fields = struct_fields::<ServiceFields>();
        if let Some(unknown) = obj
            .keys()
            .find(|k| !spec_fields.contains(&k.as_str()) && !service_fields.contains(&k.as_str()))
        {
            let quoted = match unknown.char_indices().nth(MAX_QUOTED_FIELD) {
                Some((i, _)) => format!("{}…", &unknown[..i]),
                None => unknown.clone(),
            };
            let accepted: Vec<String> = Self::accepted_fields()
                .iter()
                .map(|f| format!("`{f}`"))
                .collect();
            return Err(AppError::invalid(
                unknown.clone(),
                format!(
                    "unknown field `{quoted}`, expected one of {}",
                    accepted.join(", ")
                ),
            ));
        }
        let mut service = serde_json::Map::new();
        for f in service_fields {
            if let Some(v) = obj.remove(*f) {
                service.insert((*f).to_owned(), v);
            }
        }
        let service: ServiceFields = serde_path_to_error::deserialize(Value::Object(service))
            .map_err(|e| {
                AppError::invalid(
                    crate::core::spec::field_path(e.path()),
                    e.into_inner().to_string(),
                )
            })?;
        let labels = match &service.labels {
            None => Labels::new(),
            Some(v) => parse_labels("labels", v)?,
        };
        let auto_prognosis = service
            .auto_prognosis
            .map(parse_auto_prognosis)
            .transpose()?;
        let spec = MotorSpec::from_value(document)?;
        Ok(Self {
            spec,
            fleet: service.fleet,
            create_fleet: service.create_fleet.unwrap_or(false),
            labels,
            auto_prognosis,
        })
    }
}

impl App {
    /// Creates a motor. The spec is validated by the core (every transport builds the same
    /// [`MotorSpec`]); the fleet id, labels and live-RUL options here. The fleet must exist
    /// unless `create_fleet` asks to create it (a typo in a fleet id would otherwise start a
    /// new fleet silently).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field; [`AppError::NotFound`] for a fleet that
    /// does not exist (without `create_fleet`).
    pub async fn create_motor(
        &self,
        caller: &Principal,
        input: NewMotorInput,
    ) -> Result<Arc<MotorEntry>, AppError> {
        let NewMotorInput {
            spec,
            fleet,
            create_fleet,
            labels,
            auto_prognosis,
        } = input;
        if let Some(f) = &fleet {
            validate_fleet_id("fleet", f)?;
        }
        validate_labels("labels", &labels)?;
        if let Some(a) = &auto_prognosis {
            validate_auto_prognosis(a)?;
        }
        spec.validate()?;
        self.check_motor_limits(&spec, auto_prognosis.as_ref())?;
        let row = self
            .store()
            .insert_motor(&NewMotor {
                tenant: caller.tenant.clone(),
                fleet_id: fleet,
                create_fleet,
                name: spec.name.clone(),
                spec: records::encode(&spec)?,
                labels,
                auto_prognosis: auto_prognosis.as_ref().map(records::encode).transpose()?,
            })
            .await
            .map_err(|e| match e {
                StoreError::MissingFleet(f) => AppError::not_found_hint(
                    "fleet",
                    &f,
                    format!(
                        "create it first (PUT /v1/fleets/{f}, gRPC PutFleet) or set \
                         create_fleet to true to create it with the motor"
                    ),
                ),
                other => other.into(),
            })?;
        Ok(Arc::new(records::motor_entry(row)?))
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
    pub async fn get_motor(
        &self,
        caller: &Principal,
        motor_id: i64,
    ) -> Result<Arc<MotorEntry>, AppError> {
        self.motor_of(caller, motor_id).await
    }

    /// Motors matching `query`, after id `after`, at most `limit` (≤ [`MAX_PAGE`]).
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad limit, fleet id or selector.
    pub async fn list_motors(
        &self,
        caller: &Principal,
        query: &MotorQuery,
        after: i64,
        limit: u32,
    ) -> Result<Page<Arc<MotorEntry>, i64>, AppError> {
        check_limit(limit)?;
        let filter = query.filter(caller)?;
        let rows = self.store().list_motors(&filter, after, limit).await?;
        let items = rows
            .into_iter()
            .map(|r| records::motor_entry(r).map(Arc::new))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Page::of(items, limit, |m| m.motor_id))
    }

    /// Retires a motor: it keeps its history and stops accepting cycles and jobs.
    ///
    /// # Errors
    /// [`AppError::NotFound`]; [`AppError::Conflict`] if already retired.
    pub async fn retire_motor(
        &self,
        caller: &Principal,
        motor_id: i64,
    ) -> Result<Arc<MotorEntry>, AppError> {
        self.motor_of(caller, motor_id).await?;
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
    pub async fn put_fleet(
        &self,
        caller: &Principal,
        fleet_id: &str,
        labels: &Labels,
    ) -> Result<Fleet, AppError> {
        validate_fleet_id("fleet_id", fleet_id)?;
        validate_labels("labels", labels)?;
        Ok(self
            .store()
            .put_fleet(&caller.tenant, fleet_id, labels)
            .await?)
    }

    /// One fleet.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn get_fleet(&self, caller: &Principal, fleet_id: &str) -> Result<Fleet, AppError> {
        self.store()
            .get_fleet(&caller.tenant, fleet_id)
            .await?
            .ok_or_else(|| AppError::not_found("fleet", fleet_id))
    }

    /// The caller's tenant's fleets.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_fleets(&self, caller: &Principal) -> Result<Vec<Fleet>, AppError> {
        Ok(self.store().list_fleets(&caller.tenant).await?)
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
