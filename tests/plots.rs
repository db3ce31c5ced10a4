//! SVG charts: each one parses as XML, has a nonzero size, a `<title>` and `<desc>`, axis
//! labels with units, and the series it promises (legend entries and drawn elements), on
//! inputs computed by the real pipeline (simulated Sect. 3 cycles, EKF, fit, prognosis).

use motor_phm::core::degradation::particle::{ParticleOptions, PfKind};
use motor_phm::core::estimate::{CycleData, CycleEstimate, estimate_cycle, estimate_cycle_trace};
use motor_phm::core::physics::simulate::{paper_case, simulate_cycles};
use motor_phm::core::prognosis::{
    Method, Prognosis, PrognosisOptions, health_bands, observation_from_estimate,
    particle_filter_for, prognose, rul_summary, system_eol_samples,
};
use motor_phm::core::spec::{MotorSpec, PAPER_SECT3_MOTOR};
use motor_phm::plots::{self, PlotKind, RulHistoryPoint, TorqueSpeedCurve};
use std::collections::BTreeMap;
use std::sync::OnceLock;

struct Study {
    spec: MotorSpec,
    data: Vec<CycleData>,
    estimates: Vec<(u32, CycleEstimate)>,
    prognosis: Prognosis,
}

/// Case 3 to cycle 79 with a small MCMC fit, computed once for all tests.
fn study() -> &'static Study {
    static S: OnceLock<Study> = OnceLock::new();
    S.get_or_init(|| {
        let spec = MotorSpec::from_json(PAPER_SECT3_MOTOR).unwrap();
        let cycles = simulate_cycles(
            &spec.model,
            &paper_case(3),
            &spec.cycle,
            spec.integrator,
            spec.measurement_noise_std,
            7,
            80,
        );
        let data: Vec<CycleData> = cycles
            .iter()
            .map(|c| CycleData::from_trajectory(&c.data))
            .collect();
        let estimates = cycles
            .iter()
            .zip(&data)
            .map(|(c, d)| (c.cycle, estimate_cycle(&spec, d).unwrap()))
            .collect::<Vec<_>>();
        let opts = PrognosisOptions {
            method: Method::Mcmc,
            samples: 1000,
            mcmc_burn_in: 500,
            seed: 7,
            ..PrognosisOptions::default()
        };
        let prognosis = prognose(&spec, &estimates, &opts, &|_| true).unwrap();
        Study {
            spec,
            data,
            estimates,
            prognosis,
        }
    })
}

/// A parsed chart and the text of its `<text>` elements.
struct Svg {
    doc: String,
}

impl Svg {
    fn parse(doc: String) -> Self {
        // Parses, or the test fails with the parser's message.
        roxmltree::Document::parse(&doc).unwrap_or_else(|e| panic!("invalid SVG: {e}"));
        Self { doc }
    }

    fn with<T>(&self, f: impl FnOnce(&roxmltree::Document<'_>) -> T) -> T {
        f(&roxmltree::Document::parse(&self.doc).unwrap())
    }

    fn size(&self) -> (f64, f64) {
        self.with(|d| {
            let root = d.root_element();
            assert_eq!(root.tag_name().name(), "svg");
            let n = |a: &str| root.attribute(a).unwrap().parse::<f64>().unwrap();
            (n("width"), n("height"))
        })
    }

    fn count(&self, tag: &str) -> usize {
        self.with(|d| {
            d.descendants()
                .filter(|n| n.tag_name().name() == tag)
                .count()
        })
    }

    fn texts(&self) -> Vec<String> {
        self.with(|d| {
            d.descendants()
                .filter(|n| n.tag_name().name() == "text")
                .filter_map(|n| n.text().map(|t| t.trim().to_owned()))
                .collect()
        })
    }

    fn child_text(&self, tag: &str) -> String {
        self.with(|d| {
            d.root_element()
                .children()
                .find(|n| n.tag_name().name() == tag)
                .and_then(|n| n.text())
                .unwrap_or_else(|| panic!("no <{tag}> under the root"))
                .to_owned()
        })
    }

    /// Checks the common contract: nonzero size, role, title and description, and every
    /// expected text (legend entries, axis labels with units) present.
    fn check(&self, title: &str, expected: &[&str]) {
        let (w, h) = self.size();
        assert!(w > 100.0 && h > 100.0, "size {w}x{h}");
        self.with(|d| assert_eq!(d.root_element().attribute("role"), Some("img")));
        assert_eq!(self.child_text("title"), title);
        assert!(self.child_text("desc").len() > 20);
        let texts = self.texts();
        assert!(texts.iter().any(|t| t == title), "the title is drawn");
        for e in expected {
            assert!(
                texts.iter().any(|t| t.contains(e)),
                "missing text {e:?} in {texts:?}"
            );
        }
    }
}

#[test]
fn trace_equals_the_cycle_estimate_at_the_estimate_time() {
    let s = study();
    let d = &s.data[40];
    let trace = estimate_cycle_trace(&s.spec, d).unwrap();
    let e = estimate_cycle(&s.spec, d).unwrap();
    assert_eq!(
        trace.speed.len(),
        d.speed.len(),
        "the whole cycle is traced"
    );
    let k = trace.estimate_index;
    assert_eq!(k, 300, "1.5 s at dt = 5 ms");
    for (j, p) in trace.parameters.iter().enumerate() {
        let m = e.health[p];
        assert_eq!(trace.health[j][k].mean, m.mean);
        assert_eq!(trace.health[j][k].std, m.std);
        // The prior is wide; the filter converges: the std shrinks by orders of magnitude.
        assert!(trace.health[j][k].std < 0.05 * trace.health[j][0].std);
    }
}

#[test]
fn ekf_trace_chart() {
    let s = study();
    let trace = estimate_cycle_trace(&s.spec, &s.data[40]).unwrap();
    let title = "EKF within cycle 40";
    let svg = Svg::parse(plots::ekf_trace(title, &trace, None).unwrap());
    svg.check(
        title,
        &[
            "speed ω (rad/s)",
            "current i (A)",
            "k_T (N·m/A)",
            "T_L (N·m)",
            "time in cycle (s)",
            "measured",
            "EKF estimate",
            "95 % band",
            "estimate time 1.50 s",
        ],
    );
    // Four panels (ω, i, k_T, T_L), each with one band polygon; measured points for ω and i.
    assert_eq!(svg.count("polygon"), 4);
    assert!(svg.count("circle") >= 2 * 600);
}

#[test]
fn health_chart() {
    let s = study();
    let r = &s.prognosis.report;
    let cycles: Vec<u32> = (0..=400).step_by(10).collect();
    let bands = health_bands(&s.prognosis.posterior, &cycles, 200, r.interval);
    assert_eq!(bands.len(), 2);
    // The fitted k_T median decreases (linear degradation), T_L increases.
    let kt = &bands[0].points;
    assert!(kt.last().unwrap().median < kt[0].median);
    assert!(bands[1].points.last().unwrap().median > bands[1].points[0].median);
    assert!(
        kt.iter()
            .all(|p| p.lower <= p.median && p.median <= p.upper)
    );
    let title = "Health <of> \"M&1\"";
    let svg = Svg::parse(plots::health(title, &s.estimates, &bands, Some(r)).unwrap());
    svg.check(
        title,
        &[
            "k_T (N·m/A)",
            "T_L (N·m)",
            "cycle",
            "EKF estimate per cycle",
            "fitted median",
            "95 % predictive interval",
            "component threshold",
            "current cycle 79",
        ],
    );
    assert_eq!(svg.count("polygon"), 2, "one interval band per parameter");
    assert!(svg.count("circle") >= 2 * s.estimates.len());
}

#[test]
fn performance_chart() {
    let s = study();
    let r = &s.prognosis.report;
    let eols = system_eol_samples(&s.spec, &s.prognosis.posterior, r.current_cycle, 5000).unwrap();
    let title = "System performance";
    let svg =
        Svg::parse(plots::performance(title, &s.estimates, Some(r), Some(&eols), None).unwrap());
    svg.check(
        title,
        &[
            "performance S (N·m)",
            "system EOL (cycle)",
            "fraction of samples",
            "S of the estimated health",
            "predicted median",
            "failure threshold",
            "current cycle 79",
            "EOL of 1000 samples",
            "EOL median",
        ],
    );
    // Histogram bars exist (rects beyond the background and legend boxes).
    assert!(svg.count("rect") > 5);
    // Without a report it still draws the observations.
    let bare = Svg::parse(plots::performance(title, &s.estimates, None, None, None).unwrap());
    bare.check(title, &["S of the estimated health"]);
    assert!(plots::performance(title, &[], None, None, None).is_err());
}

#[test]
fn rul_chart_has_system_components_and_what_if() {
    let s = study();
    let r = &s.prognosis.report;
    let title = "RUL";
    let svg = Svg::parse(plots::rul(title, r, &[]).unwrap());
    svg.check(
        title,
        &[
            "remaining useful life (cycles)",
            "system",
            "component k_T",
            "component T_L",
            "replace T_L (frozen)",
            "replace k_T (restart)",
            "95 % interval",
        ],
    );
    let rul = r.system.rul;
    let median = format!(
        "{} [{}, {}]",
        rul.median.unwrap(),
        rul.lower.unwrap(),
        rul.upper.unwrap()
    );
    assert!(svg.texts().contains(&median), "the system RUL is printed");
}

#[test]
fn rul_history_chart_with_truth_cone() {
    let s = study();
    let mut pf = particle_filter_for(
        &s.spec,
        PfKind::ShiftingKernel,
        &BTreeMap::new(),
        ParticleOptions {
            particles: 500,
            seed: 3,
            ..ParticleOptions::default()
        },
    )
    .unwrap();
    let mut history = Vec::new();
    for (c, e) in &s.estimates {
        pf.step(&observation_from_estimate(&s.spec, *c, e).unwrap())
            .unwrap();
        if *c >= 20 && c % 20 == 19 {
            let r = rul_summary(&s.spec, &pf, 100, 0.95).unwrap();
            history.push(RulHistoryPoint {
                cycle: r.current_cycle,
                rul: r.system_rul,
            });
        }
    }
    assert_eq!(history.len(), 3);
    let title = "RUL history";
    let svg = Svg::parse(plots::rul_history(title, &history, Some(364), 0.2).unwrap());
    svg.check(
        title,
        &[
            "cycle of the prediction",
            "system RUL (cycles)",
            "predicted median",
            "interval",
            "true RUL",
            "α-λ cone, α = 0.2",
        ],
    );
    assert_eq!(svg.count("polygon"), 1, "the cone");
    let no_truth = Svg::parse(plots::rul_history(title, &history, None, 0.2).unwrap());
    assert_eq!(no_truth.count("polygon"), 0);
    assert!(!no_truth.texts().iter().any(|t| t.contains("true RUL")));

    let svg = Svg::parse(plots::decision("Decision", &pf.decision).unwrap());
    svg.check(
        "Decision",
        &[
            "decision function d_k (nats)",
            "d_k",
            "anomaly threshold",
            "anomaly (",
        ],
    );
    assert!(svg.count("circle") >= s.estimates.len());
    assert!(plots::decision("Decision", &[]).is_err());
}

#[test]
fn characteristic_chart() {
    // A DC motor's steady torque-speed line T(ω) = k_T (V − k_T ω)/R at two health states.
    let line = |kt: f64| -> Vec<(f64, f64)> {
        (0..=20)
            .map(|k| {
                let w = 10.0 * f64::from(k);
                (w, kt * (12.0 - kt * w) / 2.0)
            })
            .collect()
    };
    let curves = [
        TorqueSpeedCurve {
            label: "cycle 0".into(),
            points: line(0.05),
        },
        TorqueSpeedCurve {
            label: "cycle 600".into(),
            points: line(0.04),
        },
    ];
    let title = "Characteristic";
    let svg = Svg::parse(plots::characteristic(title, &curves, Some(150.0), Some(0.1)).unwrap());
    svg.check(
        title,
        &[
            "speed ω (rad/s)",
            "output torque (N·m)",
            "cycle 0",
            "cycle 600",
            "operating speed ω* = 150 rad/s",
            "threshold 0.1 N·m",
        ],
    );
}

#[test]
fn user_text_is_escaped_and_names_round_trip() {
    let s = study();
    let title = "</title><script>alert(1)</script> & 'x'";
    let doc = plots::rul(title, &s.prognosis.report, &[]).unwrap();
    assert!(!doc.contains("<script>"));
    let svg = Svg::parse(doc);
    assert_eq!(svg.child_text("title"), title);
    assert_eq!(svg.count("script"), 0);
}

#[test]
fn plot_names_round_trip() {
    for k in PlotKind::ALL {
        assert_eq!(PlotKind::parse(k.as_str()), Some(k));
    }
    assert_eq!(PlotKind::parse("nope"), None);
}
