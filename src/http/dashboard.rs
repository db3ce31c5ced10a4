//! What people look at: the server-rendered dashboard (`/`, `/motors/{id}`), the charts
//! (`/v1/motors/{id}/plots/{name}.svg`) and Prometheus metrics (`/metrics`).
//!
//! The pages are plain HTML with inline CSS and a few lines of inline JavaScript (sorting the
//! fleet table; writing each chart's rendered size into `data-` attributes once loaded, which
//! the browser test reads). No build step, no requests beyond this server. Every user text
//! (names, labels, fleet ids) is HTML-escaped.

use super::error::HttpResult;
use super::extract::{parse_id, query_pairs};
use crate::app::overview::{MotorOverview, MotorStatus};
use crate::app::{App, AppError, Principal};
use crate::core::prognosis::{CycleInterval, Method, ReplacementMode};
use crate::plots::{PlotKind, parameter_label, xml_escape as esc};
use crate::store::MotorFilter;
use axum::Extension;
use axum::extract::{Path, RawQuery, State};
use axum::http::{HeaderValue, header};
use axum::response::{Html, IntoResponse, Response};
use std::fmt::Write;

/// Prometheus metrics in the text exposition format.
pub async fn metrics(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
) -> HttpResult<Response> {
    let body = app.render_metrics(&caller).await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        body,
    )
        .into_response())
}

/// One chart of a motor.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/plots/{file}", tag = "motors",
    params(("motor_id" = i64, Path, description = "Motor id"),
           ("file" = String, Path, pattern = "^(ekf-trace|health|performance|rul|rul-history|decision|characteristic)\\.svg$", description = "NAME.svg, NAME one of ekf-trace, health, performance, rul, rul-history, decision, characteristic")),
    responses((status = 200, description = "SVG document (image/svg+xml) with <title> and <desc>", content_type = "image/svg+xml", body = String),
              (status = 400, description = "Unknown chart name", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody),
              (status = 422, description = "Nothing to draw yet (no cycles, no prognosis, not an SKPF fit)", body = super::error::ErrorBody)))]
pub async fn motor_plot(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path((id, file)): Path<(String, String)>,
) -> HttpResult<Response> {
    let motor_id = parse_id("motor_id", &id)?;
    let kind = file
        .strip_suffix(".svg")
        .and_then(PlotKind::parse)
        .ok_or_else(|| {
            AppError::invalid(
                "file",
                format!(
                    "{file:?} is not a chart: use one of {}",
                    PlotKind::ALL
                        .iter()
                        .map(|k| format!("{}.svg", k.as_str()))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })?;
    let svg = app.motor_plot(&caller, motor_id, kind).await?;
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("image/svg+xml"),
            ),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        svg,
    )
        .into_response())
}

const STYLE: &str = r#"
body { font-family: system-ui, sans-serif; margin: 1.5rem; color: #1a1a1a; }
h1 { font-size: 1.4rem; margin: 0 0 .5rem; } h2 { font-size: 1.15rem; margin: 1.5rem 0 .5rem; }
table { border-collapse: collapse; font-size: .9rem; }
caption { text-align: left; font-weight: 600; padding: .3rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .5rem; text-align: left; vertical-align: top; }
th button { all: unset; cursor: pointer; font-weight: 600; }
th button::after { content: " ↕"; color: #888; }
th[aria-sort=ascending] button::after { content: " ↑"; } th[aria-sort=descending] button::after { content: " ↓"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.status { border-radius: .6rem; padding: .05rem .5rem; font-weight: 600; white-space: nowrap; }
.status-failed { background: #d62728; color: #fff; } .status-due { background: #ff7f0e; color: #000; }
.status-healthy { background: #2ca02c; color: #fff; } .status-no_prognosis { background: #ddd; color: #000; }
.muted { color: #666; } .label { background: #eef; border-radius: .3rem; padding: 0 .3rem; margin-right: .2rem; }
figure { margin: 1rem 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
nav a { margin-right: 1rem; }
"#;

/// Sorting the fleet table by a column (numbers by their `data-sort` value), and recording
/// each chart's rendered size in `data-rendered-width/height` once it has loaded.
const SCRIPT: &str = r#"
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th button').forEach(function (btn, col) {
    btn.addEventListener('click', function () {
      var th = btn.parentElement, asc = th.getAttribute('aria-sort') !== 'ascending';
      table.querySelectorAll('th').forEach(function (h) { h.removeAttribute('aria-sort'); });
      th.setAttribute('aria-sort', asc ? 'ascending' : 'descending');
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.sort, y = b.cells[col].dataset.sort;
        var nx = parseFloat(x), ny = parseFloat(y);
        var c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : String(x).localeCompare(String(y));
        return asc ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
function sized(img) {
  var r = img.getBoundingClientRect();
  img.dataset.renderedWidth = Math.round(r.width);
  img.dataset.renderedHeight = Math.round(r.height);
  img.dataset.naturalWidth = img.naturalWidth;
}
document.querySelectorAll('img.chart').forEach(function (img) {
  if (img.complete) { sized(img); } else { img.addEventListener('load', function () { sized(img); }); img.addEventListener('error', function () { img.dataset.error = 'failed'; }); }
});
"#;

fn page(title: &str, body: &str) -> Html<String> {
    Html(format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><style>{STYLE}</style></head><body>\n{body}\n<script>{SCRIPT}</script></body></html>\n",
        esc(title)
    ))
}

fn interval_text(r: CycleInterval) -> String {
    let t = |v: Option<u32>| v.map_or_else(|| "∞".to_owned(), |x| x.to_string());
    format!("{} [{}, {}]", t(r.median), t(r.lower), t(r.upper))
}

fn age_text(seconds: f64) -> String {
    let s = seconds.max(0.0);
    if s < 90.0 {
        format!("{s:.0} s")
    } else if s < 5400.0 {
        format!("{:.0} min", s / 60.0)
    } else if s < 2.0 * 86400.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.1} d", s / 86400.0)
    }
}

fn status_badge(s: MotorStatus) -> String {
    let text = match s {
        MotorStatus::NoPrognosis => "no prognosis",
        other => other.as_str(),
    };
    format!("<span class=\"status status-{}\">{text}</span>", s.as_str())
}

fn labels_html(m: &MotorOverview) -> String {
    if m.labels.is_empty() {
        return "<span class=\"muted\">—</span>".into();
    }
    m.labels
        .iter()
        .map(|(k, v)| format!("<span class=\"label\">{}={}</span>", esc(k), esc(v)))
        .collect()
}

/// The fleet table row of a motor. `data-sort` carries each cell's sort value.
fn fleet_row(rank: usize, m: &MotorOverview) -> String {
    let mut row = String::new();
    let p = m.prognosis.as_ref();
    let hi = p.map(|p| p.health_index()).unwrap_or_default();
    let hi_html = if hi.is_empty() {
        "<span class=\"muted\">—</span>".to_owned()
    } else {
        hi.iter()
            .map(|(param, v)| {
                format!(
                    "{} {}",
                    parameter_label(*param).0,
                    v.map_or_else(|| "—".to_owned(), |x| format!("{x:.3}"))
                )
            })
            .collect::<Vec<_>>()
            .join("<br>")
    };
    let hi_max = hi
        .iter()
        .filter_map(|(_, v)| *v)
        .fold(f64::NEG_INFINITY, f64::max);
    let remaining = p.and_then(|p| p.remaining_lower());
    let _ = write!(
        row,
        "<tr data-motor-id=\"{id}\" data-risk-rank=\"{rank}\" data-status=\"{status}\">\
         <td data-sort=\"{name_s}\"><a href=\"/motors/{id}\">{name}</a> <span class=\"muted\">#{id}</span></td>\
         <td data-sort=\"{fleet}\">{fleet_html}</td>\
         <td data-sort=\"{labels_s}\">{labels}</td>\
         <td class=\"num\" data-sort=\"{last}\">{last_html}</td>\
         <td data-sort=\"{hi_max}\">{hi_html}</td>\
         <td class=\"num\" data-sort=\"{rul_s}\">{rul_html}</td>\
         <td data-sort=\"{crit}\">{crit}</td>\
         <td class=\"num\" data-sort=\"{age_s}\">{age_html}</td>\
         <td data-sort=\"{rank}\">{badge}</td></tr>",
        id = m.motor_id,
        status = m.status.as_str(),
        name_s = esc(&m.name),
        name = esc(&m.name),
        fleet = esc(m.fleet.as_deref().unwrap_or("")),
        fleet_html = m
            .fleet
            .as_deref()
            .map_or_else(|| "<span class=\"muted\">—</span>".to_owned(), esc),
        labels_s = esc(&m
            .labels
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(",")),
        labels = labels_html(m),
        last = m.last_cycle.map_or(-1, i64::from),
        last_html = m
            .last_cycle
            .map_or_else(|| "—".to_owned(), |c| c.to_string()),
        hi_max = if hi_max.is_finite() { hi_max } else { -1.0 },
        rul_s = remaining.map_or(f64::MAX, f64::from),
        rul_html = p.map_or_else(
            || "<span class=\"muted\">—</span>".to_owned(),
            |p| format!(
                "{}<br><span class=\"muted\">at cycle {}</span>",
                interval_text(p.system_rul()),
                p.computed_at_cycle
            )
        ),
        crit = p
            .and_then(|p| p.summary.critical_component)
            .map_or("—", |c| parameter_label(c).0),
        age_s = p.map_or(-1.0, |p| p.age_seconds),
        age_html = p.map_or_else(
            || "—".to_owned(),
            |p| format!(
                "{} cycles<br><span class=\"muted\">{} ago ({})</span>",
                p.age_cycles,
                age_text(p.age_seconds),
                esc(&p.source)
            )
        ),
        badge = status_badge(m.status),
    );
    row
}

async fn jobs_section(app: &App, caller: &Principal) -> Result<String, AppError> {
    let jobs = app.active_jobs(caller).await?;
    let mut s = String::from("<h2 id=\"jobs\">Running jobs</h2>\n");
    if jobs.is_empty() {
        s.push_str(
            "<p class=\"muted\" id=\"no-jobs\">No prognosis job is queued or running.</p>\n",
        );
        return Ok(s);
    }
    s.push_str(
        "<table id=\"jobs-table\"><caption>Queued and running prognosis jobs, oldest first</caption>\
         <thead><tr><th scope=\"col\">Job</th><th scope=\"col\">Motor</th><th scope=\"col\">Status</th>\
         <th scope=\"col\">Progress</th><th scope=\"col\">Created</th></tr></thead><tbody>\n",
    );
    for j in jobs {
        let pct = (100.0 * j.progress).round();
        let _ = writeln!(
            s,
            "<tr data-job-id=\"{id}\"><td>{id}</td><td><a href=\"/motors/{m}\">#{m}</a></td><td>{st}</td>\
             <td><progress max=\"1\" value=\"{p}\" aria-label=\"job {id} progress\">{pct} %</progress> {pct} %</td><td>{c}</td></tr>",
            id = j.job_id,
            m = j.motor_id,
            st = j.status.as_str(),
            p = j.progress,
            c = esc(&j.created_at),
        );
    }
    s.push_str("</tbody></table>\n");
    Ok(s)
}

/// `GET /`: the fleet table (every motor, riskiest first) and the running jobs.
/// Query: `fleet=ID`, `label=k=v` (repeatable), as on `GET /v1/motors`.
pub async fn index(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    RawQuery(raw): RawQuery,
) -> HttpResult<Html<String>> {
    let mut filter = MotorFilter::default();
    let mut selectors = Vec::new();
    for (k, v) in query_pairs(raw.as_deref()) {
        match k.as_str() {
            "fleet" => filter.fleet_id = Some(v),
            "label" => selectors.push(v),
            other => {
                return Err(
                    AppError::invalid(other, "unknown parameter: use fleet or label").into(),
                );
            }
        }
    }
    filter.labels = crate::app::motors::parse_selector(&selectors)?;
    let motors = app.fleet_overview(&caller, &filter).await?;
    let mut body = String::new();
    let scope = filter
        .fleet_id
        .as_deref()
        .map_or_else(|| "all fleets".to_owned(), |f| format!("fleet {}", esc(f)));
    let _ = writeln!(
        body,
        "<h1>motor-phm — {scope}</h1>\n<nav><a href=\"/\">Fleet</a><a href=\"#jobs\">Jobs</a>\
         <a href=\"/metrics\">Metrics</a><a href=\"/swagger-ui/\">API</a></nav>"
    );
    let counts = |s: MotorStatus| motors.iter().filter(|m| m.status == s).count();
    let _ = writeln!(
        body,
        "<p id=\"summary\">{} motors: {} failed, {} due (remaining life ≤ {} cycles at the lower bound), {} healthy, {} without a prognosis.</p>",
        motors.len(),
        counts(MotorStatus::Failed),
        counts(MotorStatus::Due),
        crate::app::overview::DUE_WITHIN_CYCLES,
        counts(MotorStatus::Healthy),
        counts(MotorStatus::NoPrognosis),
    );
    body.push_str(
        "<table class=\"sortable\" id=\"fleet\"><caption>Motors, riskiest first (status, then the lower bound of the remaining life). \
         Select a column header to sort.</caption><thead><tr>",
    );
    for h in [
        "Motor",
        "Fleet",
        "Labels",
        "Last cycle",
        "Health index",
        "System RUL, cycles (median [interval])",
        "Critical component",
        "Prognosis age",
        "Status",
    ] {
        let _ = write!(
            body,
            "<th scope=\"col\"><button type=\"button\">{h}</button></th>"
        );
    }
    body.push_str("</tr></thead><tbody>\n");
    for (rank, m) in motors.iter().enumerate() {
        body.push_str(&fleet_row(rank, m));
        body.push('\n');
    }
    body.push_str("</tbody></table>\n");
    body.push_str(&jobs_section(&app, &caller).await?);
    Ok(page("motor-phm dashboard", &body))
}

/// `GET /motors/{id}`: one motor's status, charts, what-if results and replacement ranking.
pub async fn motor_page(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
) -> HttpResult<Html<String>> {
    let motor_id = parse_id("motor_id", &id)?;
    let m = app.motor_overview(&caller, motor_id).await?;
    let name = esc(&m.name);
    let mut body = String::new();
    let _ = writeln!(
        body,
        "<nav><a href=\"/\">← Fleet</a><a href=\"/v1/motors/{motor_id}\">JSON</a></nav>\n\
         <h1>{name} <span class=\"muted\">motor #{motor_id}</span> {}</h1>",
        status_badge(m.status)
    );
    let _ = writeln!(
        body,
        "<p>Fleet: {} · Labels: {} · Cycles stored: {} · Last cycle: {}</p>",
        m.fleet.as_deref().map_or_else(|| "—".to_owned(), esc),
        labels_html(&m),
        m.cycles,
        m.last_cycle
            .map_or_else(|| "—".to_owned(), |c| c.to_string()),
    );
    let mut charts: Vec<PlotKind> = Vec::new();
    if m.cycles > 0 {
        charts.extend([PlotKind::EkfTrace, PlotKind::Health, PlotKind::Performance]);
        let entry = app.motor_entry(motor_id).await?;
        if matches!(
            entry.spec.performance,
            crate::core::physics::performance::PerformanceModel::TorqueAtSpeed { .. }
        ) {
            charts.push(PlotKind::Characteristic);
        }
    }
    if let Some((p, r)) = m
        .prognosis
        .as_ref()
        .and_then(|p| p.report.as_deref().map(|r| (p, r)))
    {
        let _ = writeln!(
            body,
            "<p id=\"prognosis\">Latest prognosis ({src}{job}) at cycle {c}, {age} cycles and {ago} ago: \
             system RUL {rul} cycles, system EOL {eol}, S now {s:.4} (threshold {thr:.4}), \
             critical component {crit}, method {method}.</p>",
            src = esc(&p.source),
            job = p.job_id.map_or(String::new(), |j| format!(", job {j}")),
            c = p.computed_at_cycle,
            age = p.age_cycles,
            ago = age_text(p.age_seconds),
            rul = interval_text(r.system.rul),
            eol = interval_text(r.system.eol),
            s = r.system.current,
            thr = r.system.threshold,
            crit = r.critical_component.map_or("—", |c| parameter_label(c).0),
            method = r.method.as_str(),
        );
        body.push_str(
            "<table id=\"components\"><caption>Components</caption><thead><tr><th scope=\"col\">Component</th>\
             <th scope=\"col\">Now</th><th scope=\"col\">Threshold</th><th scope=\"col\">Health index</th>\
             <th scope=\"col\">RUL, cycles</th></tr></thead><tbody>\n",
        );
        for c in &r.components {
            let (sym, unit) = parameter_label(c.parameter);
            let _ = writeln!(
                body,
                "<tr><th scope=\"row\">{sym} ({unit})</th><td class=\"num\">{:.5}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                c.current,
                c.threshold
                    .map_or_else(|| "—".to_owned(), |t| format!("{t:.5}")),
                c.health_index
                    .map_or_else(|| "—".to_owned(), |h| format!("{h:.3}")),
                c.rul.map_or_else(|| "—".to_owned(), interval_text),
            );
        }
        body.push_str("</tbody></table>\n");
        body.push_str(
            "<table id=\"what-if\"><caption>What-if: replacing components now (system RUL after replacement)</caption>\
             <thead><tr><th scope=\"col\">Replace</th><th scope=\"col\">Mode</th><th scope=\"col\">At cycle</th>\
             <th scope=\"col\">System RUL, cycles</th><th scope=\"col\">Added life, cycles (median [interval])</th></tr></thead><tbody>\n",
        );
        for w in &r.what_if {
            let names: Vec<&str> = w.replace.iter().map(|p| parameter_label(*p).0).collect();
            let _ = writeln!(
                body,
                "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                names.join(" + "),
                match w.mode {
                    ReplacementMode::Frozen => "frozen",
                    ReplacementMode::Restart => "restart",
                },
                w.at_cycle,
                interval_text(w.system_rul),
                w.added_life.map_or_else(
                    || "—".to_owned(),
                    |a| format!("{:.0} [{:.0}, {:.0}]", a.median, a.lower, a.upper)
                ),
            );
        }
        body.push_str("</tbody></table>\n");
        if let Some(best) = r.replacement_ranking.first().and_then(|k| k.ranked.first()) {
            let _ = writeln!(
                body,
                "<p id=\"best-replacement\">Best single replacement: {}.</p>",
                parameter_label(*best).0
            );
        }
        charts.extend([PlotKind::Rul, PlotKind::RulHistory]);
        if r.method == Method::Skpf && r.fit.decision.as_ref().is_some_and(|d| !d.is_empty()) {
            charts.push(PlotKind::Decision);
        }
    } else {
        body.push_str("<p id=\"prognosis\" class=\"muted\">No prognosis yet: start one with <code>POST /v1/motors/{id}/prognoses</code> or create the motor with <code>auto_prognosis</code>.</p>\n");
    }
    body.push_str("<h2>Charts</h2>\n");
    if charts.is_empty() {
        body.push_str("<p class=\"muted\">No cycles uploaded yet.</p>\n");
    }
    for k in charts {
        let alt = match k {
            PlotKind::EkfTrace => "EKF estimates within the last cycle with 95 % bands",
            PlotKind::Health => "Health parameters over cycles with the fitted median and interval",
            PlotKind::Performance => {
                "System performance over cycles with the predictive band, threshold and EOL distribution"
            }
            PlotKind::Rul => "System and component RUL with intervals and what-if replacements",
            PlotKind::RulHistory => "Predicted system RUL against the cycle it was made at",
            PlotKind::Decision => "SKPF decision function and threshold",
            PlotKind::Characteristic => "Torque-speed characteristic",
        };
        let _ = writeln!(
            body,
            "<figure><img class=\"chart\" id=\"chart-{n}\" src=\"/v1/motors/{motor_id}/plots/{n}.svg\" alt=\"{alt}\" loading=\"eager\">\
             <figcaption>{alt} (<a href=\"/v1/motors/{motor_id}/plots/{n}.svg\">{n}.svg</a>)</figcaption></figure>",
            n = k.as_str(),
        );
    }
    Ok(page(&format!("{} — motor-phm", m.name), &body))
}

/// One entry of a motor's RUL history.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct RulHistoryItem {
    /// `job` or `live`.
    #[schema(pattern = "^(job|live)$")]
    pub source: String,
    /// The job, for job results.
    pub job_id: Option<i64>,
    /// Cycle the prediction was made at.
    pub cycle: u32,
    /// System RUL `{median, lower, upper}` from `cycle` (`null`: beyond the search horizon).
    pub system_rul: CycleInterval,
    /// When it was computed (RFC 3339, UTC).
    pub computed_at: String,
}

/// `GET /v1/motors/{id}/rul/history` answer.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct RulHistory {
    /// Ascending by cycle.
    pub items: Vec<RulHistoryItem>,
}

/// A motor's RUL history: every succeeded prognosis job and the current live result, with
/// the cycle each was made at and its wall-clock time, ascending by cycle; optionally only
/// those computed within `since`..`until`.
#[utoipa::path(get, path = "/v1/motors/{motor_id}/rul/history", tag = "rul", params(("motor_id" = i64, Path, description = "Motor id"),
        ("since" = Option<String>, Query, format = DateTime, description = "Only entries computed at or after this time (RFC 3339; inclusive)"),
        ("until" = Option<String>, Query, format = DateTime, description = "Only entries computed before this time (RFC 3339; exclusive, later than `since`)")),
    responses((status = 200, description = "Predictions, ascending by cycle", body = RulHistory), (status = 400, description = "Bad parameter; `field` names it", body = super::error::ErrorBody),
              (status = 404, description = "Unknown motor", body = super::error::ErrorBody)))]
pub async fn rul_history(
    State(app): State<App>,
    Extension(caller): Extension<Principal>,
    Path(id): Path<String>,
    RawQuery(raw): RawQuery,
) -> HttpResult<axum::Json<RulHistory>> {
    let q = super::extract::Query::new(raw.as_deref());
    q.only(&["since", "until"])?;
    let computed = crate::app::time::TimeRange::parse(q.get("since"), q.get("until"))?;
    let items: Vec<RulHistoryItem> = app
        .rul_history(&caller, parse_id("motor_id", &id)?, computed)
        .await?
        .into_iter()
        .map(|e| RulHistoryItem {
            source: e.source.as_str().to_owned(),
            job_id: e.job_id,
            cycle: e.cycle,
            system_rul: e.rul,
            computed_at: e.at,
        })
        .collect();
    Ok(axum::Json(RulHistory { items }))
}

/// One row of the RUL summary (`GET /v1/rul`, default view).
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct RulSummaryRow {
    /// Motor.
    pub motor_id: i64,
    /// Name.
    pub name: String,
    /// Fleet.
    pub fleet: Option<String>,
    /// The motor's labels.
    #[schema(value_type = std::collections::BTreeMap<String, String>)]
    pub labels: crate::store::Labels,
    /// `failed`, `due`, `healthy` or `no_prognosis`.
    #[schema(pattern = "^(failed|due|healthy|no_prognosis)$")]
    pub status: String,
    /// Last uploaded cycle.
    pub last_cycle: Option<u32>,
    /// `job` or `live` (`null` without a prognosis).
    #[schema(pattern = "^(job|live)$")]
    pub source: Option<String>,
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: Option<u32>,
    /// Cycles uploaded since.
    pub age_cycles: Option<u32>,
    /// Seconds since it was written.
    pub age_seconds: Option<f64>,
    /// System RUL `{median, lower, upper}` from `computed_at_cycle` (`null` bound: beyond the
    /// horizon).
    pub system_rul: Option<CycleInterval>,
    /// The lower bound less the age: cycles left at the pessimistic end (`null`: beyond).
    pub remaining_lower: Option<u32>,
    /// The EOL search horizon (cycles after `computed_at_cycle`), given when a bound of the
    /// RUL is beyond it.
    pub horizon: Option<u32>,
    /// Critical component.
    pub critical_component: Option<String>,
    /// Health index per component: (h₀ − h)/(h₀ − h_threshold), 0 healthy, 1 failed (`null`
    /// where it is not defined); empty without a prognosis.
    pub health_index: std::collections::BTreeMap<String, Option<f64>>,
    /// Sort key of this row, the `after` cursor of the next page.
    pub cursor: String,
}

fn cursor_of(m: &MotorOverview) -> String {
    let (s, r, id) = m.cursor();
    format!("{s}.{r}.{id}")
}

fn parse_cursor(s: &str) -> Result<(u8, u64, i64), AppError> {
    let bad = || {
        AppError::invalid(
            "after",
            format!("{s:?} is not a cursor of this list: use a row's `cursor` or the `next` link"),
        )
    };
    let mut it = s.split('.');
    let a = it.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
    let b = it.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
    let c = it.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
    if it.next().is_some() {
        return Err(bad());
    }
    Ok((a, b, c))
}

/// The summary view of the RUL list: every motor matching the filter, with or without a
/// prognosis, riskiest first, keyset-paged by `after`; `next` is the link of the next page.
///
/// # Errors
/// [`AppError::InvalidInput`] for a bad cursor or limit; [`AppError::NotFound`] for an
/// unknown fleet.
pub async fn rul_summary(
    app: &App,
    caller: &Principal,
    filter: &MotorFilter,
    after: Option<&str>,
    limit: u32,
    path: &str,
    query_without_after: &str,
) -> Result<RulSummaryPage, AppError> {
    if !(1..=1000).contains(&limit) {
        return Err(AppError::invalid(
            "limit",
            format!("must be in 1..=1000, got {limit}"),
        ));
    }
    let after = after.map(parse_cursor).transpose()?;
    let horizon = crate::core::prognosis::PrognosisOptions::default().horizon;
    let page = app.fleet_page(caller, filter, after, limit).await?;
    let more = page.more;
    let mut rows = Vec::with_capacity(page.motors.len());
    for m in &page.motors {
        let p = m.prognosis.as_ref();
        let rul = p.map(|p| p.system_rul());
        rows.push(RulSummaryRow {
            motor_id: m.motor_id,
            name: m.name.clone(),
            fleet: m.fleet.clone(),
            labels: m.labels.clone(),
            status: m.status.as_str().to_owned(),
            last_cycle: m.last_cycle,
            source: p.map(|p| p.source.clone()),
            computed_at_cycle: p.map(|p| p.computed_at_cycle),
            age_cycles: p.map(|p| p.age_cycles),
            age_seconds: p.map(|p| p.age_seconds),
            system_rul: rul,
            remaining_lower: p.and_then(|p| p.remaining_lower()),
            horizon: rul
                .filter(|r| r.median.is_none() || r.lower.is_none() || r.upper.is_none())
                .map(|_| horizon),
            critical_component: p
                .and_then(|p| p.summary.critical_component)
                .map(|c| c.as_str().to_owned()),
            health_index: p
                .map(|p| {
                    p.health_index()
                        .into_iter()
                        .map(|(k, v)| (k.as_str().to_owned(), v))
                        .collect()
                })
                .unwrap_or_default(),
            cursor: cursor_of(m),
        });
    }
    let next = if more {
        rows.last().map(|r| {
            let sep = if query_without_after.is_empty() {
                ""
            } else {
                "&"
            };
            format!("{path}?{query_without_after}{sep}after={}", r.cursor)
        })
    } else {
        None
    };
    Ok(RulSummaryPage {
        view: SummaryView::Summary,
        items: rows,
        next,
    })
}

/// `summary`: the tag of [`RulSummaryPage`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SummaryView {
    /// The summary view.
    Summary,
}

/// `GET /v1/rul` (default view `summary`): one row per motor, riskiest first.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct RulSummaryPage {
    /// `summary`.
    pub view: SummaryView,
    /// Rows, riskiest first.
    pub items: Vec<RulSummaryRow>,
    /// The link of the next page (the query with a new `after`); `null` on the last page.
    pub next: Option<String>,
}
