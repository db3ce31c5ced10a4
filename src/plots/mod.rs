//! Charts of the paper's figures as SVG documents, drawn with `plotters` (SVG backend).
//!
//! Pure functions from typed inputs (core types: per-cycle estimates, the EKF trace of a cycle,
//! the prognosis report and its posterior bands, RUL histories, the SKPF decision function) to
//! an SVG string. No I/O: the service serves the strings at `/v1/motors/{id}/plots/{name}.svg`
//! and `motor-phm demo --out DIR` writes them to files.
//!
//! | name | what | paper |
//! |---|---|---|
//! | `ekf-trace` | one cycle's state and health estimates with 95 % bands | Fig. 6 |
//! | `health` | health estimates over cycles, fitted median and interval, component threshold, current cycle | Fig. 7a/c/e, 10a/c |
//! | `performance` | S over cycles with its predictive band, failure threshold, current cycle, EOL distribution | Fig. 7b/d/f, 10e |
//! | `rul` | system and component RUL with interval bars, what-if replacements | Fig. 8 |
//! | `rul-history` | predicted RUL against cycle, the ideal line and the α-λ cone when the truth is known | Saxena et al. (2010) |
//! | `decision` | SKPF decision function d_k and its threshold | Fig. 10b/d |
//! | `characteristic` | torque-speed curves | Fig. 9a |
//!
//! Every chart has a title, axis labels with units and a legend, and its `<svg>` root carries
//! `role="img"`, a `<title>` and a `<desc>` (added after drawing: plotters writes neither).
//! Text that comes from users (motor names in titles) is XML-escaped by plotters and by
//! [`accessible`]. Non-finite values are dropped, never drawn.

use crate::core::degradation::particle::DecisionPoint;
use crate::core::estimate::{CycleEstimate, CycleTrace, MeanStd};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, HealthBand, PrognosisReport, WhatIfResult};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

/// The charts, by URL name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PlotKind {
    /// One cycle's EKF estimates (Fig. 6).
    EkfTrace,
    /// Health parameters over cycles with the fit (Fig. 7a).
    Health,
    /// System performance over cycles with the predictive band (Fig. 7b).
    Performance,
    /// System and component RUL, what-if (Fig. 8).
    Rul,
    /// Predicted RUL against cycle.
    RulHistory,
    /// SKPF decision function (Fig. 10b).
    Decision,
    /// Torque-speed characteristic (Fig. 9a).
    Characteristic,
}

impl PlotKind {
    /// Every chart.
    pub const ALL: [Self; 7] = [
        Self::EkfTrace,
        Self::Health,
        Self::Performance,
        Self::Rul,
        Self::RulHistory,
        Self::Decision,
        Self::Characteristic,
    ];

    /// The URL / file name (without `.svg`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::EkfTrace => "ekf-trace",
            Self::Health => "health",
            Self::Performance => "performance",
            Self::Rul => "rul",
            Self::RulHistory => "rul-history",
            Self::Decision => "decision",
            Self::Characteristic => "characteristic",
        }
    }

    /// Parses the URL name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == name)
    }
}

/// A chart could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    /// Nothing to draw (e.g. no estimates yet).
    #[error("nothing to plot: {0}")]
    NoData(String),
    /// The drawing backend failed.
    #[error("drawing failed: {0}")]
    Drawing(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Drawing(e.to_string())
    }
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Width of every chart (px).
pub const WIDTH: u32 = 860;
const PANEL_HEIGHT: u32 = 260;
const TITLE_HEIGHT: u32 = 36;
/// z for a central 95 % interval of a normal distribution.
const Z95: f64 = 1.959_963_984_540_054;

const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);
const PURPLE: RGBColor = RGBColor(148, 103, 189);
const GREY: RGBColor = RGBColor(90, 90, 90);

/// Symbol and unit of a health parameter, for axis labels.
pub fn parameter_label(p: HealthParameter) -> (&'static str, &'static str) {
    match p {
        HealthParameter::TorqueConstant => ("k_T", "N·m/A"),
        HealthParameter::LoadTorque => ("T_L", "N·m"),
        HealthParameter::Friction => ("b", "N·m·s/rad"),
    }
}

fn axis_label(p: HealthParameter) -> String {
    let (s, u) = parameter_label(p);
    format!("{s} ({u})")
}

/// Escapes text for XML character data and attribute values.
pub fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// Adds `role="img"`, `aria-labelledby`, a `<title>` and a `<desc>` to the root of an SVG
/// document that plotters wrote (it writes neither).
pub fn accessible(svg: &str, title: &str, desc: &str) -> String {
    let Some(start) = svg.find("<svg") else {
        return svg.to_owned();
    };
    let Some(end) = svg[start..].find('>').map(|e| start + e) else {
        return svg.to_owned();
    };
    let mut out = String::with_capacity(svg.len() + title.len() + desc.len() + 128);
    out.push_str(&svg[..end]);
    out.push_str(r#" role="img" aria-labelledby="chart-title chart-desc""#);
    out.push('>');
    out.push_str("\n<title id=\"chart-title\">");
    out.push_str(&xml_escape(title));
    out.push_str("</title>\n<desc id=\"chart-desc\">");
    out.push_str(&xml_escape(desc));
    out.push_str("</desc>");
    out.push_str(&svg[end + 1..]);
    out
}

/// A padded, non-empty range around finite values (`fallback` if there are none).
fn span(values: impl IntoIterator<Item = f64>, fallback: Range<f64>) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return fallback;
    }
    let pad = if hi > lo {
        0.06 * (hi - lo)
    } else {
        0.05 * lo.abs().max(1e-9)
    };
    (lo - pad)..(hi + pad)
}

fn clamp(v: f64, r: &Range<f64>) -> f64 {
    v.clamp(r.start, r.end)
}

/// A closed band polygon from (x, lower, upper) points (clamped to the y range).
fn band_polygon(points: &[(f64, f64, f64)], y: &Range<f64>) -> Vec<(f64, f64)> {
    let mut poly: Vec<(f64, f64)> = points.iter().map(|p| (p.0, clamp(p.2, y))).collect();
    poly.extend(points.iter().rev().map(|p| (p.0, clamp(p.1, y))));
    poly
}

fn finite3(p: &(f64, f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite() && p.2.is_finite()
}

fn font(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().into()
}

/// Draws the title row and returns the area below it.
fn titled<'a>(root: &Area<'a>, title: &str) -> Result<Area<'a>, PlotError> {
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(TITLE_HEIGHT);
    top.draw(&Text::new(
        title.to_owned(),
        (12, 10),
        font(18).color(&BLACK),
    ))?;
    Ok(body)
}

fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.85))
        .border_style(GREY)
        .label_font(font(12))
        .draw()
        .map_err(|e| PlotError::Drawing(e.to_string()))
}

fn render(
    height: u32,
    title: &str,
    desc: &str,
    draw: impl FnOnce(&Area<'_>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (WIDTH, height)).into_drawing_area();
        let body = titled(&root, title)?;
        draw(&body)?;
        root.present()?;
    }
    Ok(accessible(&buf, title, desc))
}

/// One quantity over time with a 95 % band: measured points (optional), filter mean, band.
struct TracePanel<'a> {
    y_label: String,
    measured: Option<&'a [f64]>,
    estimate: &'a [MeanStd],
    truth: Option<f64>,
}

/// `ekf-trace`: one cycle's EKF posterior after every sample (Fig. 6): speed and current with
/// the measurements, and every health parameter, each with its 95 % band; a vertical line at
/// the estimate time (the cycle's estimate is the posterior there). `truth`, if known, draws
/// the true health values.
///
/// # Errors
/// [`PlotError::NoData`] for an empty trace.
pub fn ekf_trace(
    title: &str,
    trace: &CycleTrace,
    truth: Option<&[(HealthParameter, f64)]>,
) -> Result<String, PlotError> {
    if trace.speed.is_empty() {
        return Err(PlotError::NoData("the cycle has no samples".into()));
    }
    let mut panels = vec![
        TracePanel {
            y_label: "speed ω (rad/s)".into(),
            measured: Some(&trace.measured_speed),
            estimate: &trace.speed,
            truth: None,
        },
        TracePanel {
            y_label: "current i (A)".into(),
            measured: Some(&trace.measured_current),
            estimate: &trace.current,
            truth: None,
        },
    ];
    for (j, p) in trace.parameters.iter().enumerate() {
        panels.push(TracePanel {
            y_label: axis_label(*p),
            measured: None,
            estimate: &trace.health[j],
            truth: truth.and_then(|t| t.iter().find(|(q, _)| q == p).map(|(_, v)| *v)),
        });
    }
    let t_est = trace.time(trace.estimate_index);
    let names: Vec<String> = trace
        .parameters
        .iter()
        .map(|p| parameter_label(*p).0.to_owned())
        .collect();
    let desc = format!(
        "EKF estimates within one cycle of {} samples (dt = {} s): speed and current with the measurements, and the health parameters {} with their 95 % bands; the cycle's estimate is taken at t = {:.3} s.",
        trace.speed.len(),
        trace.dt,
        names.join(", "),
        t_est
    );
    let height = TITLE_HEIGHT + PANEL_HEIGHT * panels.len() as u32;
    render(height, title, &desc, |body| {
        let areas = body.split_evenly((panels.len(), 1));
        let t_end = trace.time(trace.speed.len() - 1).max(trace.dt);
        for (panel, area) in panels.iter().zip(&areas) {
            let n = panel.estimate.len();
            let pts: Vec<(f64, f64, f64)> = panel
                .estimate
                .iter()
                .enumerate()
                .map(|(k, m)| (trace.time(k), m.mean - Z95 * m.std, m.mean + Z95 * m.std))
                .filter(finite3)
                .collect();
            // The prior is wide (100 % of nominal by default): scale the axis to the band after
            // the first 5 % of samples so the converged estimate is visible.
            let settle = n / 20;
            let y = span(
                pts.iter()
                    .skip(settle)
                    .flat_map(|p| [p.1, p.2])
                    .chain(panel.measured.into_iter().flatten().copied())
                    .chain(panel.truth),
                0.0..1.0,
            );
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(78)
                .build_cartesian_2d(0.0..t_end, y.clone())?;
            chart
                .configure_mesh()
                .x_desc("time in cycle (s)")
                .y_desc(panel.y_label.as_str())
                .label_style(font(12))
                .axis_desc_style(font(13))
                .draw()?;
            if let Some(m) = panel.measured {
                chart
                    .draw_series(m.iter().enumerate().filter(|(_, v)| v.is_finite()).map(
                        |(k, v)| Circle::new((trace.time(k), clamp(*v, &y)), 1, GREY.filled()),
                    ))?
                    .label("measured")
                    .legend(|(x, y)| Circle::new((x + 10, y), 3, GREY.filled()));
            }
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band_polygon(&pts, &y),
                    BLUE.mix(0.2).filled(),
                )))?
                .label("95 % band")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLUE.mix(0.2).filled())
                });
            chart
                .draw_series(LineSeries::new(
                    panel
                        .estimate
                        .iter()
                        .enumerate()
                        .filter(|(_, m)| m.mean.is_finite())
                        .map(|(k, m)| (trace.time(k), clamp(m.mean, &y))),
                    BLUE.stroke_width(2),
                ))?
                .label("EKF estimate")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            if let Some(v) = panel.truth.filter(|v| v.is_finite()) {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(0.0, v), (t_end, v)],
                        6,
                        4,
                        BLACK.stroke_width(1),
                    ))?
                    .label("true value")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
            }
            chart
                .draw_series(DashedLineSeries::new(
                    [(t_est, y.start), (t_est, y.end)],
                    4,
                    4,
                    RED.stroke_width(1),
                ))?
                .label(format!("estimate time {t_est:.2} s"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
            legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        Ok(())
    })
}

/// `health`: each health parameter's per-cycle estimates (mean), the fitted median and
/// predictive interval into the future (`bands`, from [`crate::core::prognosis::health_bands`]),
/// the component threshold and the current cycle (Fig. 7a/c/e). One panel per parameter.
///
/// # Errors
/// [`PlotError::NoData`] without estimates.
pub fn health(
    title: &str,
    estimates: &[(u32, CycleEstimate)],
    bands: &[HealthBand],
    report: Option<&PrognosisReport>,
) -> Result<String, PlotError> {
    let mut params: Vec<HealthParameter> = estimates
        .iter()
        .flat_map(|(_, e)| e.health.keys().copied())
        .collect();
    params.sort();
    params.dedup();
    if params.is_empty() {
        return Err(PlotError::NoData("no health estimates yet".into()));
    }
    let level = report.map_or(0.95, |r| r.interval);
    let desc = format!(
        "Health parameters {} estimated per cycle ({} cycles){}.",
        params
            .iter()
            .map(|p| parameter_label(*p).0)
            .collect::<Vec<_>>()
            .join(", "),
        estimates.len(),
        match report {
            Some(r) => format!(
                ", with the fitted median and {:.0} % predictive interval ({}), component thresholds and the current cycle {}",
                100.0 * level,
                r.method.as_str(),
                r.current_cycle
            ),
            None => String::new(),
        }
    );
    let height = TITLE_HEIGHT + PANEL_HEIGHT * params.len() as u32;
    render(height, title, &desc, |body| {
        let areas = body.split_evenly((params.len(), 1));
        let x_end = estimates
            .iter()
            .map(|(c, _)| f64::from(*c))
            .chain(
                bands
                    .iter()
                    .flat_map(|b| b.points.iter().map(|p| f64::from(p.cycle))),
            )
            .fold(1.0, f64::max);
        let x_start = estimates
            .iter()
            .map(|(c, _)| f64::from(*c))
            .fold(f64::INFINITY, f64::min)
            .min(x_end - 1.0)
            .max(0.0);
        for (p, area) in params.iter().zip(&areas) {
            let est: Vec<(f64, f64)> = estimates
                .iter()
                .filter_map(|(c, e)| e.mean(*p).map(|v| (f64::from(*c), v)))
                .filter(|(_, v)| v.is_finite())
                .collect();
            let band: Vec<(f64, f64, f64)> = bands
                .iter()
                .filter(|b| b.parameter == *p)
                .flat_map(|b| {
                    b.points
                        .iter()
                        .map(|q| (f64::from(q.cycle), q.lower, q.upper))
                })
                .filter(finite3)
                .collect();
            let median: Vec<(f64, f64)> = bands
                .iter()
                .filter(|b| b.parameter == *p)
                .flat_map(|b| b.points.iter().map(|q| (f64::from(q.cycle), q.median)))
                .filter(|q| q.1.is_finite())
                .collect();
            let comp = report.and_then(|r| r.components.iter().find(|c| c.parameter == *p));
            let threshold = comp.and_then(|c| c.threshold).filter(|v| v.is_finite());
            let y = span(
                est.iter()
                    .map(|e| e.1)
                    .chain(band.iter().flat_map(|b| [b.1, b.2]))
                    .chain(threshold)
                    .chain(comp.map(|c| c.initial)),
                0.0..1.0,
            );
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(78)
                .build_cartesian_2d(x_start..x_end, y.clone())?;
            chart
                .configure_mesh()
                .x_desc("cycle")
                .y_desc(axis_label(*p))
                .label_style(font(12))
                .axis_desc_style(font(13))
                .draw()?;
            if !band.is_empty() {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        band_polygon(&band, &y),
                        RED.mix(0.15).filled(),
                    )))?
                    .label(format!("{:.0} % predictive interval", 100.0 * level))
                    .legend(|(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], RED.mix(0.15).filled())
                    });
                chart
                    .draw_series(DashedLineSeries::new(
                        median.iter().map(|m| (m.0, clamp(m.1, &y))),
                        8,
                        4,
                        RED.stroke_width(2),
                    ))?
                    .label("fitted median")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
            }
            chart
                .draw_series(est.iter().map(|e| Circle::new(*e, 2, BLACK.filled())))?
                .label("EKF estimate per cycle")
                .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
            if let Some(thr) = threshold {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x_start, thr), (x_end, thr)],
                        3,
                        3,
                        BLUE.stroke_width(2),
                    ))?
                    .label(format!("component threshold {thr:.4}"))
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            }
            if let Some(r) = report {
                let c = f64::from(r.current_cycle);
                chart
                    .draw_series(LineSeries::new(
                        [(c, y.start), (c, y.end)],
                        GREY.stroke_width(1),
                    ))?
                    .label(format!("current cycle {}", r.current_cycle))
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    })
}

/// `performance`: system performance S over cycles (one point per estimated cycle), the
/// predictive band of the prognosis (median and interval), the failure threshold, the current
/// cycle, and the system EOL distribution: a histogram of `eol_samples` if given
/// ([`crate::core::prognosis::system_eol_samples`]), otherwise the EOL median and interval
/// (Fig. 7b/d/f, 10e). `truth` draws a known true S curve.
///
/// # Errors
/// [`PlotError::NoData`] without estimates and without a report.
pub fn performance(
    title: &str,
    estimates: &[(u32, CycleEstimate)],
    report: Option<&PrognosisReport>,
    eol_samples: Option<&[Option<u32>]>,
    truth: Option<&[(u32, f64)]>,
) -> Result<String, PlotError> {
    if estimates.is_empty() && report.is_none() {
        return Err(PlotError::NoData(
            "no estimates and no prognosis yet".into(),
        ));
    }
    let s_obs: Vec<(f64, f64)> = estimates
        .iter()
        .map(|(c, e)| (f64::from(*c), e.performance))
        .filter(|p| p.1.is_finite())
        .collect();
    let band: Vec<(f64, f64, f64)> = report
        .map(|r| {
            r.performance_band
                .points
                .iter()
                .map(|p| (f64::from(p.cycle), p.lower, p.upper))
                .filter(finite3)
                .collect()
        })
        .unwrap_or_default();
    let median: Vec<(f64, f64)> = report
        .map(|r| {
            r.performance_band
                .points
                .iter()
                .map(|p| (f64::from(p.cycle), p.median))
                .filter(|p| p.1.is_finite())
                .collect()
        })
        .unwrap_or_default();
    let eols: Vec<f64> = eol_samples
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| f64::from(*e))
        .collect();
    let x_end = s_obs
        .iter()
        .map(|p| p.0)
        .chain(band.iter().map(|p| p.0))
        .chain(eols.iter().copied())
        .chain(truth.into_iter().flatten().map(|t| f64::from(t.0)))
        .fold(1.0, f64::max);
    let x_start = s_obs
        .iter()
        .map(|p| p.0)
        .chain(band.iter().map(|p| p.0))
        .fold(f64::INFINITY, f64::min)
        .min(x_end - 1.0)
        .max(0.0);
    let level = report.map_or(0.95, |r| r.interval);
    let desc = match report {
        Some(r) => format!(
            "System performance S over {} estimated cycles, with the {:.0} % predictive band of the prognosis at cycle {}, the failure threshold {:.4} and the system EOL: median {}, interval [{}, {}].",
            s_obs.len(),
            100.0 * level,
            r.current_cycle,
            r.system.threshold,
            cycle_text(r.system.eol.median),
            cycle_text(r.system.eol.lower),
            cycle_text(r.system.eol.upper)
        ),
        None => format!(
            "System performance S over {} estimated cycles; no prognosis yet.",
            s_obs.len()
        ),
    };
    let height = TITLE_HEIGHT + PANEL_HEIGHT * 2 + 40;
    render(height, title, &desc, |body| {
        let (top, bottom) = body.split_vertically(PANEL_HEIGHT + 80);
        let threshold = report.map(|r| r.system.threshold);
        let y = span(
            s_obs
                .iter()
                .map(|p| p.1)
                .chain(band.iter().flat_map(|b| [b.1, b.2]))
                .chain(threshold)
                .chain(report.map(|r| r.system.initial))
                .chain(truth.into_iter().flatten().map(|t| t.1)),
            0.0..1.0,
        );
        let mut chart = ChartBuilder::on(&top)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(78)
            .build_cartesian_2d(x_start..x_end, y.clone())?;
        chart
            .configure_mesh()
            .x_desc("cycle")
            .y_desc("performance S (N·m)")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        if !band.is_empty() {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band_polygon(&band, &y),
                    RED.mix(0.15).filled(),
                )))?
                .label(format!("{:.0} % predictive interval", 100.0 * level))
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], RED.mix(0.15).filled())
                });
            chart
                .draw_series(DashedLineSeries::new(
                    median.iter().map(|m| (m.0, clamp(m.1, &y))),
                    8,
                    4,
                    RED.stroke_width(2),
                ))?
                .label("predicted median")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        if let Some(t) = truth {
            chart
                .draw_series(LineSeries::new(
                    t.iter()
                        .filter(|p| p.1.is_finite())
                        .map(|p| (f64::from(p.0), clamp(p.1, &y))),
                    BLACK.stroke_width(1),
                ))?
                .label("true S")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
        }
        chart
            .draw_series(s_obs.iter().map(|p| Circle::new(*p, 2, BLACK.filled())))?
            .label("S of the estimated health")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
        if let Some(thr) = threshold.filter(|v| v.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x_start, thr), (x_end, thr)],
                    3,
                    3,
                    GREEN.stroke_width(2),
                ))?
                .label(format!("failure threshold {thr:.4}"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN.stroke_width(2)));
        }
        if let Some(r) = report {
            let c = f64::from(r.current_cycle);
            chart
                .draw_series(LineSeries::new(
                    [(c, y.start), (c, y.end)],
                    GREY.stroke_width(1),
                ))?
                .label(format!("current cycle {}", r.current_cycle))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;

        // EOL distribution on the same cycle axis.
        let bins = 40usize;
        let width = ((x_end - x_start) / bins as f64).max(1.0);
        let mut counts = vec![0usize; bins + 1];
        for e in &eols {
            let b = (((e - x_start) / width).floor().max(0.0) as usize).min(bins);
            counts[b] += 1;
        }
        let total = eols.len().max(1) as f64;
        let density: Vec<f64> = counts.iter().map(|c| *c as f64 / total).collect();
        let ymax = density.iter().copied().fold(0.0, f64::max).max(0.05) * 1.15;
        let mut hist = ChartBuilder::on(&bottom)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(78)
            .build_cartesian_2d(x_start..x_end, 0.0..ymax)?;
        hist.configure_mesh()
            .x_desc("system EOL (cycle)")
            .y_desc("fraction of samples")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        if !eols.is_empty() {
            hist.draw_series(density.iter().enumerate().filter(|(_, d)| **d > 0.0).map(
                |(b, d)| {
                    let x0 = x_start + b as f64 * width;
                    Rectangle::new(
                        [(x0, 0.0), ((x0 + width).min(x_end), *d)],
                        PURPLE.mix(0.6).filled(),
                    )
                },
            ))?
            .label(format!(
                "EOL of {} samples ({} beyond the horizon)",
                eols.len(),
                eol_samples.map_or(0, |s| s.len() - eols.len())
            ))
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], PURPLE.mix(0.6).filled())
            });
        }
        if let Some(r) = report {
            let e = r.system.eol;
            if let (Some(m), Some(lo)) = (e.median, e.lower) {
                let hi = e.upper.map_or(x_end, f64::from);
                let yb = ymax * 0.9;
                hist.draw_series(std::iter::once(ErrorBar::new_horizontal(
                    yb,
                    f64::from(lo),
                    f64::from(m),
                    hi,
                    RED.stroke_width(2),
                    10,
                )))?
                .label(format!(
                    "EOL median {} [{}, {}]",
                    m,
                    lo,
                    cycle_text(e.upper)
                ))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
            }
        }
        legend(&mut hist, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

fn cycle_text(c: Option<u32>) -> String {
    c.map_or_else(|| "beyond the horizon".to_owned(), |v| v.to_string())
}

/// One bar of the RUL chart.
struct Bar {
    label: String,
    rul: CycleInterval,
    color: RGBColor,
}

/// `rul`: system RUL, each component's RUL, and the system RUL after each what-if replacement
/// of the report (and `what_if`, e.g. the motor's latest what-if request), with interval bars
/// (Fig. 8b, e). RULs beyond the search horizon are drawn to the axis end and say so.
///
/// # Errors
/// Never for a valid report; [`PlotError::Drawing`] if drawing fails.
pub fn rul(
    title: &str,
    report: &PrognosisReport,
    what_if: &[WhatIfResult],
) -> Result<String, PlotError> {
    let mut bars = vec![Bar {
        label: "system".into(),
        rul: report.system.rul,
        color: RED,
    }];
    for c in &report.components {
        if let Some(r) = c.rul {
            bars.push(Bar {
                label: format!("component {}", parameter_label(c.parameter).0),
                rul: r,
                color: BLUE,
            });
        }
    }
    for w in report.what_if.iter().chain(what_if) {
        let names: Vec<&str> = w.replace.iter().map(|p| parameter_label(*p).0).collect();
        let mode = match w.mode {
            crate::core::prognosis::ReplacementMode::Frozen => "frozen",
            crate::core::prognosis::ReplacementMode::Restart => "restart",
        };
        bars.push(Bar {
            label: format!("replace {} ({mode})", names.join("+")),
            rul: w.system_rul,
            color: GREEN,
        });
    }
    let finite_max = bars
        .iter()
        .flat_map(|b| [b.rul.median, b.rul.lower, b.rul.upper])
        .flatten()
        .max()
        .unwrap_or(1);
    // Room on the right for the legend.
    let x_end = f64::from(finite_max).max(1.0) * 1.5;
    let desc = format!(
        "Remaining useful life at cycle {} ({:.0} % intervals): {}.",
        report.current_cycle,
        100.0 * report.interval,
        bars.iter()
            .map(|b| format!(
                "{} {} [{}, {}]",
                b.label,
                cycle_text(b.rul.median),
                cycle_text(b.rul.lower),
                cycle_text(b.rul.upper)
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let n = bars.len();
    let height = TITLE_HEIGHT + 90 + 34 * n as u32;
    render(height, title, &desc, |body| {
        let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
        let mut chart = ChartBuilder::on(body)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(190)
            .build_cartesian_2d(0.0..x_end, (0..n).into_segmented())?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .x_desc("remaining useful life (cycles)")
            .y_desc("")
            .y_labels(n)
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                    labels.get(*i).cloned().unwrap_or_default()
                }
                SegmentValue::Last => String::new(),
            })
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        let cap = |v: Option<u32>| v.map_or(x_end, f64::from);
        for (color, label) in [
            (RED, "system RUL (median)"),
            (BLUE, "component RUL (median)"),
            (GREEN, "system RUL after replacement (median)"),
        ] {
            let sel: Vec<(usize, &Bar)> = bars
                .iter()
                .enumerate()
                .filter(|(_, b)| b.color == color)
                .collect();
            if sel.is_empty() {
                continue;
            }
            chart
                .draw_series(sel.iter().map(|(k, b)| {
                    let mut r = Rectangle::new(
                        [
                            (0.0, SegmentValue::Exact(*k)),
                            (cap(b.rul.median), SegmentValue::Exact(*k + 1)),
                        ],
                        b.color.mix(0.55).filled(),
                    );
                    r.set_margin(6, 6, 0, 0);
                    r
                }))?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.mix(0.55).filled())
                });
        }
        chart
            .draw_series(bars.iter().enumerate().filter_map(|(k, b)| {
                b.rul.lower.map(|lo| {
                    ErrorBar::new_horizontal(
                        SegmentValue::CenterOf(k),
                        f64::from(lo),
                        cap(b.rul.median),
                        cap(b.rul.upper),
                        BLACK.stroke_width(2),
                        10,
                    )
                })
            }))?
            .label(format!("{:.0} % interval", 100.0 * report.interval))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        chart.draw_series(bars.iter().enumerate().map(|(k, b)| {
            let text = match b.rul.median {
                Some(m) => format!(
                    "{m} [{}, {}]",
                    cycle_text(b.rul.lower),
                    cycle_text(b.rul.upper)
                ),
                None => "beyond the horizon".to_owned(),
            };
            Text::new(text, (x_end * 0.01, SegmentValue::CenterOf(k)), font(11))
        }))?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One predicted RUL of a motor's history.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RulHistoryPoint {
    /// Cycle the prediction was made at.
    pub cycle: u32,
    /// Predicted system RUL.
    pub rul: CycleInterval,
}

/// `rul-history`: predicted system RUL (median with interval bars) against the cycle it was
/// made at; when the true EOL is known, the ideal line EOL* − t and the α-λ cone
/// (1 ± α)(EOL* − t) of Saxena et al. (2010).
///
/// # Errors
/// [`PlotError::NoData`] for an empty history.
pub fn rul_history(
    title: &str,
    history: &[RulHistoryPoint],
    true_eol: Option<u32>,
    alpha: f64,
) -> Result<String, PlotError> {
    if history.is_empty() {
        return Err(PlotError::NoData("no prognosis yet".into()));
    }
    let x_start = history.iter().map(|p| p.cycle).min().unwrap_or(0);
    let x_end = history
        .iter()
        .map(|p| p.cycle)
        .chain(true_eol)
        .max()
        .unwrap_or(1)
        .max(x_start + 1);
    let (x0, x1) = (f64::from(x_start), f64::from(x_end));
    let y_max = history
        .iter()
        .flat_map(|p| [p.rul.upper, p.rul.median])
        .flatten()
        .map(f64::from)
        .chain(true_eol.map(|e| (1.0 + alpha) * (f64::from(e) - x0)))
        .fold(1.0, f64::max)
        * 1.08;
    let desc = format!(
        "Predicted system RUL (median and interval) at {} cycles from {} to {}{}.",
        history.len(),
        x_start,
        history.iter().map(|p| p.cycle).max().unwrap_or(0),
        match true_eol {
            Some(e) =>
                format!(", against the true RUL (EOL {e}) and the α-λ cone with α = {alpha}"),
            None => String::new(),
        }
    );
    render(TITLE_HEIGHT + PANEL_HEIGHT + 80, title, &desc, |body| {
        let mut chart = ChartBuilder::on(body)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(78)
            .build_cartesian_2d(x0..x1, 0.0..y_max)?;
        chart
            .configure_mesh()
            .x_desc("cycle of the prediction")
            .y_desc("system RUL (cycles)")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        if let Some(e) = true_eol {
            let e = f64::from(e);
            let line = |k: f64| [(x0, k * (e - x0)), (e.min(x1), k * (e - e.min(x1)))];
            chart
                .draw_series(std::iter::once(Polygon::new(
                    vec![
                        line(1.0 + alpha)[0],
                        line(1.0 + alpha)[1],
                        line(1.0 - alpha)[0],
                    ],
                    GREEN.mix(0.12).filled(),
                )))?
                .label(format!("α-λ cone, α = {alpha}"))
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], GREEN.mix(0.12).filled())
                });
            chart
                .draw_series(LineSeries::new(line(1.0), BLACK.stroke_width(2)))?
                .label("true RUL")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
            for k in [1.0 + alpha, 1.0 - alpha] {
                chart.draw_series(DashedLineSeries::new(line(k), 5, 4, GREEN.stroke_width(1)))?;
            }
        }
        let cap = |v: Option<u32>| v.map_or(y_max, f64::from);
        chart
            .draw_series(history.iter().filter_map(|p| {
                p.rul.lower.map(|lo| {
                    ErrorBar::new_vertical(
                        f64::from(p.cycle),
                        f64::from(lo),
                        cap(p.rul.median),
                        cap(p.rul.upper),
                        BLUE.stroke_width(1),
                        8,
                    )
                })
            }))?
            .label("interval")
            .legend(|(x, y)| PathElement::new([(x + 10, y - 6), (x + 10, y + 6)], BLUE));
        chart
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .map(|p| (f64::from(p.cycle), cap(p.rul.median))),
                BLUE.stroke_width(2),
            ))?
            .label("predicted median")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        chart.draw_series(
            history
                .iter()
                .map(|p| Circle::new((f64::from(p.cycle), cap(p.rul.median)), 3, BLUE.filled())),
        )?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// `decision`: the SKPF decision function d_k per cycle (eq 18), its threshold and the
/// cycles flagged as anomalies (Fig. 10b/d).
///
/// # Errors
/// [`PlotError::NoData`] without points (not an SKPF fit).
pub fn decision(title: &str, points: &[DecisionPoint]) -> Result<String, PlotError> {
    let pts: Vec<&DecisionPoint> = points.iter().filter(|p| p.value.is_finite()).collect();
    if pts.is_empty() {
        return Err(PlotError::NoData(
            "no decision function: only the shifting-kernel particle filter (skpf) has one".into(),
        ));
    }
    let x0 = f64::from(pts.iter().map(|p| p.cycle).min().unwrap_or(0));
    let x1 = f64::from(pts.iter().map(|p| p.cycle).max().unwrap_or(1)).max(x0 + 1.0);
    let y = span(
        pts.iter()
            .map(|p| p.value)
            .chain(pts.iter().filter_map(|p| p.threshold)),
        0.0..1.0,
    );
    let anomalies = pts.iter().filter(|p| p.anomaly).count();
    let desc = format!(
        "SKPF decision function d_k over {} cycles ({} to {}), its threshold, and {} cycles flagged as anomalies.",
        pts.len(),
        x0,
        x1,
        anomalies
    );
    render(TITLE_HEIGHT + PANEL_HEIGHT + 60, title, &desc, |body| {
        let mut chart = ChartBuilder::on(body)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(78)
            .build_cartesian_2d(x0..x1, y.clone())?;
        chart
            .configure_mesh()
            .x_desc("cycle")
            .y_desc("decision function d_k (nats)")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (f64::from(p.cycle), p.value)),
                BLUE.stroke_width(1),
            ))?
            .label("d_k")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart.draw_series(
            pts.iter()
                .map(|p| Circle::new((f64::from(p.cycle), p.value), 2, BLUE.filled())),
        )?;
        let thr: Vec<(f64, f64)> = pts
            .iter()
            .filter_map(|p| p.threshold.map(|t| (f64::from(p.cycle), clamp(t, &y))))
            .collect();
        if !thr.is_empty() {
            chart
                .draw_series(DashedLineSeries::new(thr, 4, 4, RED.stroke_width(2)))?
                .label("anomaly threshold")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
        chart
            .draw_series(
                pts.iter().filter(|p| p.anomaly).map(|p| {
                    TriangleMarker::new((f64::from(p.cycle), p.value), 6, ORANGE.filled())
                }),
            )?
            .label(format!("anomaly ({anomalies})"))
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, ORANGE.filled()));
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

/// One torque-speed curve.
#[derive(Clone, Debug, PartialEq)]
pub struct TorqueSpeedCurve {
    /// Legend text (e.g. "cycle 100").
    pub label: String,
    /// (speed ω in rad/s, torque in N·m) points.
    pub points: Vec<(f64, f64)>,
}

/// `characteristic`: torque-speed curves (Fig. 9a), with the operating speed ω* and the
/// torque threshold marked when given.
///
/// # Errors
/// [`PlotError::NoData`] without points.
pub fn characteristic(
    title: &str,
    curves: &[TorqueSpeedCurve],
    operating_speed: Option<f64>,
    threshold: Option<f64>,
) -> Result<String, PlotError> {
    let all = || {
        curves
            .iter()
            .flat_map(|c| c.points.iter())
            .filter(|p| p.0.is_finite() && p.1.is_finite())
    };
    if all().next().is_none() {
        return Err(PlotError::NoData("no characteristic curve".into()));
    }
    let x = span(all().map(|p| p.0).chain(operating_speed), 0.0..1.0);
    let y = span(all().map(|p| p.1).chain(threshold), 0.0..1.0);
    let desc = format!(
        "Torque-speed characteristic: {} curves ({}){}{}.",
        curves.len(),
        curves
            .iter()
            .map(|c| c.label.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        operating_speed.map_or(String::new(), |w| format!(", operating speed {w} rad/s")),
        threshold.map_or(String::new(), |t| format!(", torque threshold {t} N·m"))
    );
    render(TITLE_HEIGHT + PANEL_HEIGHT + 80, title, &desc, |body| {
        let mut chart = ChartBuilder::on(body)
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(78)
            .build_cartesian_2d(x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc("speed ω (rad/s)")
            .y_desc("output torque (N·m)")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()?;
        let n = curves.len().max(2) as f64 - 1.0;
        for (i, c) in curves.iter().enumerate() {
            // From blue (first) to red (last): the curve ages.
            let f = i as f64 / n;
            let color = RGBColor(
                (31.0 + f * (214.0 - 31.0)) as u8,
                (119.0 + f * (39.0 - 119.0)) as u8,
                (180.0 + f * (40.0 - 180.0)) as u8,
            );
            chart
                .draw_series(LineSeries::new(
                    c.points
                        .iter()
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .copied(),
                    color.stroke_width(2),
                ))?
                .label(c.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        if let Some(w) = operating_speed.filter(|v| v.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(w, y.start), (w, y.end)],
                    4,
                    4,
                    GREY.stroke_width(1),
                ))?
                .label(format!("operating speed ω* = {w} rad/s"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
        }
        if let Some(t) = threshold.filter(|v| v.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x.start, t), (x.end, t)],
                    3,
                    3,
                    GREEN.stroke_width(2),
                ))?
                .label(format!("threshold {t} N·m"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}
