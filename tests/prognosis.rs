//! System prognosis on the paper's Sect. 3 cases ("Must show" list of issue 3).
//!
//! Two data paths: synthetic per-cycle estimates (the true health of `simulate::health_at` plus
//! Gaussian noise with the EKF's spread at 1.5 s: 0.0012 on k_T, 0.0006 on T_L), which is fast
//! enough for the 50-seed coverage check, and the real EKF on simulated noisy cycles.

use motor_phm::core::degradation::Observation;
use motor_phm::core::physics::simulate::{health_at, paper_case};
use motor_phm::core::physics::{HealthParameter, MotorParams};
use motor_phm::core::prognosis::{
    Method, PrognosisOptions, PrognosisReport, ReplacementMode, prognose_observations,
};
use motor_phm::core::spec::MotorSpec;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const MOTOR: &str = r#"{"name": "sim",
 "model": {"resistance": 11.2, "inductance": 0.1215, "inertia": 0.022145,
           "friction": 0.002953, "torque_constant": 1.28, "load_torque": 0.05},
 "health_parameters": HP,
 "performance": {"kind": "max_output_torque"},
 "failure": {"fraction_of_initial": 0.7},
 "integrator": "euler",
 "cycle": {"dt": 0.005, "duration": 3.0, "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}},
 "measurement_noise_std": {"speed": 0.1, "current": 0.01}}"#;

fn spec(case: u8) -> MotorSpec {
    let hp = match case {
        1 => r#"["torque_constant"]"#,
        2 => r#"["load_torque"]"#,
        _ => r#"["torque_constant", "load_torque"]"#,
    };
    MotorSpec::from_json(&MOTOR.replace("HP", hp)).unwrap()
}

/// Synthetic EKF estimates of cycles 0..=last: truth plus N(0, σ) with correlation `rho`.
fn synthetic(case: u8, last: u32, seed: u64, rho: f64) -> Vec<Observation> {
    let s = spec(case);
    let deg = paper_case(case);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..=last)
        .map(|k| {
            let truth = health_at(&MotorParams::PAPER_SIMULATION, &deg, f64::from(k));
            let a: f64 = StandardNormal.sample(&mut rng);
            let b: f64 = StandardNormal.sample(&mut rng);
            let noise = [a, rho * a + (1.0 - rho * rho).sqrt() * b];
            let values = s
                .health_parameters
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    let sd = if *p == HealthParameter::TorqueConstant {
                        0.0012
                    } else {
                        0.0006
                    };
                    truth.get(*p) + sd * noise[j]
                })
                .collect();
            Observation {
                cycle: k,
                values,
                covariance: None,
            }
        })
        .collect()
}

fn run(case: u8, data: &[Observation], opts: &PrognosisOptions) -> PrognosisReport {
    prognose_observations(&spec(case), data, opts, &|_| true)
        .unwrap()
        .report
}

fn what_if_median(r: &PrognosisReport, p: HealthParameter, mode: ReplacementMode) -> u32 {
    let w = r
        .what_if
        .iter()
        .find(|w| w.mode == mode && w.replace == [p])
        .expect("single replacement in the report");
    w.system_eol.median.expect("fails within the horizon")
}

fn within(x: u32, target: u32, tol: u32) -> bool {
    x.abs_diff(target) <= tol
}

/// The true EOL of case 3 from `from` on, when the health follows `kt(t)` and `tl(t)`: the
/// first cycle whose noise-free S (the motor's own performance model, Euler) falls below
/// 0.7 S0. This is the simulator's truth, independent of any fit or sample.
fn true_eol(from: u32, kt: impl Fn(f64) -> f64, tl: impl Fn(f64) -> f64) -> u32 {
    let s = spec(3);
    let perf = s.performance_model();
    let (_, thr) = s.initial_performance_and_threshold();
    (from..5000)
        .find(|&t| {
            let t = f64::from(t);
            let p = s
                .model
                .with(HealthParameter::TorqueConstant, kt(t))
                .with(HealthParameter::LoadTorque, tl(t));
            perf.evaluate(&p) < thr
        })
        .expect("fails within the horizon")
}

/// Case 3's k_T (linear) and T_L (exponential) at cycle t, degrading from `onset` on.
fn case3_kt(t: f64, onset: f64) -> f64 {
    1.28 - 5.7974e-4 * (t - onset).max(0.0)
}
fn case3_tl(t: f64, onset: f64) -> f64 {
    0.05 * (3.9e-3 * (t - onset).max(0.0)).exp()
}

#[test]
fn what_if_truths_come_from_the_simulator() {
    // The what-if numbers the tests compare against, recomputed here from the degradation
    // laws of paper case 3 (and independently by `tests/data/golden.py`): replacing at cycle
    // 109 in `frozen` mode keeps the part new, in `restart` mode it degrades again from 109.
    let k = |t| case3_kt(t, 0.0);
    let l = |t| case3_tl(t, 0.0);
    assert_eq!(true_eol(0, k, l), 364);
    assert_eq!(true_eol(109, |_| 1.28, l), 527, "k_T replaced, frozen");
    assert_eq!(true_eol(109, k, |_| 0.05), 682, "T_L replaced, frozen");
    assert_eq!(true_eol(109, |t| case3_kt(t, 109.0), l), 404, "k_T restart");
    assert_eq!(true_eol(109, k, |t| case3_tl(t, 109.0)), 430, "T_L restart");
    // T_L replaced at cycle 200 (restart): the original bearing until 200, a new one after.
    let tl_200 = |t: f64| if t < 200.0 { l(t) } else { case3_tl(t, 200.0) };
    assert_eq!(true_eol(109, k, tl_200), 481, "T_L restart at 200");
}

/// Every number of the issue's case-3 list, with the default options (10⁴ samples, MCMC).
///
/// Where the numbers come from (all recomputed by `tests/data/golden.py`, which shares no code
/// with the crate; the EOLs also by `what_if_truths_come_from_the_simulator` below):
/// - 364: the first cycle whose noise-free S (Euler, 5 ms) of the true case-3 health falls
///   below 0.7 S0, S0 = 0.99741 (the healthy motor's sampled peak output torque).
/// - 0.9263: S of the true health at cycle 109. 682 / 526: the cycles the true laws cross the
///   component thresholds: (1.28 − 0.8846) / 5.7974e-4 = 682.0 and ln(0.3892 / 0.05) / 3.9e-3
///   = 526.2.
/// - 0.8846 / 0.3892: the k_T and T_L values at which S alone reaches 0.7 S0 (bisection).
/// - HI 0.160 / 0.078: (h0 − h(109)) / (h0 − threshold) with the true h(109).
/// - what-if 527 / 682 (frozen), 404 / 430 (restart at 109): the true EOLs with the replaced
///   part new from 109 on, kept new or degrading again by its law.
/// The tolerances are the estimates' own uncertainty (the 95 % interval is ±4-5 cycles), not
/// fitted to a run.
fn check_case3(r: &PrognosisReport) {
    use HealthParameter::{LoadTorque, TorqueConstant};
    assert_eq!(r.current_cycle, 109);
    let eol = r.system.eol;
    assert!(within(eol.median.unwrap(), 364, 6), "system EOL {eol:?}");
    assert!(
        eol.contains(364),
        "95 % interval {eol:?} misses the true EOL 364"
    );
    assert_eq!(r.system.rul.median.unwrap(), eol.median.unwrap() - 109);
    assert!(
        (r.system.current - 0.9263).abs() < 1e-3,
        "S now {}",
        r.system.current
    );
    assert!((r.system.initial - 0.99741).abs() < 1e-5);
    assert!((r.system.threshold - 0.7 * r.system.initial).abs() < 1e-12);
    let kt = &r.components[0];
    let tl = &r.components[1];
    assert_eq!((kt.parameter, tl.parameter), (TorqueConstant, LoadTorque));
    assert!(
        within(kt.eol.unwrap().median.unwrap(), 682, 15),
        "k_T EOL {:?}",
        kt.eol
    );
    assert!(
        within(tl.eol.unwrap().median.unwrap(), 526, 15),
        "T_L EOL {:?}",
        tl.eol
    );
    assert!(
        (kt.health_index.unwrap() - 0.160).abs() < 0.004,
        "HI k_T {:?}",
        kt.health_index
    );
    assert!(
        (tl.health_index.unwrap() - 0.078).abs() < 0.004,
        "HI T_L {:?}",
        tl.health_index
    );
    assert!(
        (kt.threshold.unwrap() - 0.8846).abs() < 5e-4
            && (tl.threshold.unwrap() - 0.3892).abs() < 5e-4
    );
    assert!(within(
        what_if_median(r, TorqueConstant, ReplacementMode::Frozen),
        527,
        15
    ));
    assert!(within(
        what_if_median(r, LoadTorque, ReplacementMode::Frozen),
        682,
        15
    ));
    assert!(within(
        what_if_median(r, TorqueConstant, ReplacementMode::Restart),
        404,
        8
    ));
    assert!(within(
        what_if_median(r, LoadTorque, ReplacementMode::Restart),
        430,
        8
    ));
    for ranking in &r.replacement_ranking {
        assert_eq!(
            ranking.ranked[0], LoadTorque,
            "best single replacement ({:?})",
            ranking.mode
        );
    }
    assert_eq!(r.critical_component, Some(LoadTorque));
    // Survival is non-increasing in N; the S band is ordered and brackets the threshold crossing.
    let p: Vec<f64> = r.system.survival.iter().map(|s| s.probability).collect();
    assert!(p.windows(2).all(|w| w[0] >= w[1]));
    let band = &r.performance_band.points;
    assert!(
        band.iter()
            .all(|b| b.lower <= b.median && b.median <= b.upper)
    );
    assert!(
        band.first().unwrap().median > r.system.threshold
            && band.last().unwrap().median < r.system.threshold
    );
}

#[test]
fn case3_from_synthetic_estimates_meets_every_check_of_the_issue() {
    let data = synthetic(3, 109, 1, 0.0);
    let out =
        prognose_observations(&spec(3), &data, &PrognosisOptions::default(), &|_| true).unwrap();
    check_case3(&out.report);
    let d = out.report.fit.mcmc.as_ref().unwrap();
    assert_eq!(out.posterior.len(), 10_000);
    assert!(
        d.max_split_r_hat < 1.05 && d.min_effective_sample_size > 1000.0,
        "{d:?}"
    );
    // The report is the CLI document: it round-trips through JSON with the contract's keys.
    let json = serde_json::to_value(&out.report).unwrap();
    for key in [
        "current_cycle",
        "interval",
        "method",
        "seed",
        "system",
        "components",
        "critical_component",
        "what_if",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert_eq!(json["method"], "mcmc");
    assert_eq!(
        json["system"]["eol"]["median"],
        out.report.system.eol.median.unwrap()
    );
    let back: PrognosisReport = serde_json::from_value(json).unwrap();
    assert_eq!(back, out.report);
}

#[test]
fn cases_1_and_2_predicted_from_cycle_109() {
    let fast = PrognosisOptions {
        samples: 4000,
        what_if_samples: 200,
        ..Default::default()
    };
    for (case, truth, tol) in [(1u8, 682u32, 15u32), (2, 622, 20)] {
        // The real EKF (the default options) and the synthetic estimates.
        let ekf = motor_phm::core::prognosis::prognose(
            &spec(case),
            &ekf_estimates(case, 109, 2),
            &PrognosisOptions::default(),
            &|_| true,
        )
        .unwrap()
        .report;
        let e = ekf.system.eol;
        assert!(
            within(e.median.unwrap(), truth, tol) && e.contains(truth),
            "case {case}, EKF: {e:?} vs {truth}"
        );
        let r = run(case, &synthetic(case, 109, 2, 0.0), &fast);
        let eol = r.system.eol;
        assert!(
            within(eol.median.unwrap(), truth, tol),
            "case {case}: {eol:?} vs {truth}"
        );
        assert!(
            eol.contains(truth),
            "case {case}: interval {eol:?} misses {truth}"
        );
        assert_eq!(r.components.len(), 1);
        // One component: its own EOL is the system EOL (its threshold is defined that way).
        let c = r.components[0].eol.unwrap().median.unwrap();
        assert!(
            c.abs_diff(eol.median.unwrap()) <= 1,
            "component {c} vs system {eol:?}"
        );
    }
}

#[test]
fn case3_95_percent_interval_covers_the_true_eol_over_50_seeds() {
    // Correlated estimator errors (the EKF's are, ρ ≈ −0.3) in two thirds of the runs: the joint
    // fit must cover either way.
    let opts = PrognosisOptions {
        samples: 4000,
        mcmc_burn_in: 1500,
        what_if_samples: 10,
        band_samples: 10,
        ..Default::default()
    };
    use motor_phm::core::prognosis::report_from_posterior;
    let (mut covered, mut covered_50) = (0, 0);
    let (mut widths, mut medians) = (Vec::new(), Vec::new());
    let seeds = 50;
    for seed in 0..seeds {
        let rho = [0.0, -0.3, 0.5][(seed % 3) as usize];
        let mut o = opts.clone();
        o.seed = 1000 + seed;
        let out =
            prognose_observations(&spec(3), &synthetic(3, 109, 100 + seed, rho), &o, &|_| true)
                .unwrap();
        let e = out.report.system.eol;
        covered += usize::from(e.contains(364));
        widths.push(f64::from(e.upper.unwrap() - e.lower.unwrap()));
        medians.push(f64::from(e.median.unwrap()));
        let half = PrognosisOptions {
            interval: 0.5,
            ..o.clone()
        };
        let r50 = report_from_posterior(
            &spec(3),
            &out.posterior,
            &half,
            out.report.fit.clone(),
            &|_| true,
        )
        .unwrap();
        covered_50 += usize::from(r50.system.eol.contains(364));
    }
    let picp = covered as f64 / seeds as f64;
    let picp_50 = covered_50 as f64 / seeds as f64;
    let n = widths.len() as f64;
    let mean_width = widths.iter().sum::<f64>() / n;
    let m = medians.iter().sum::<f64>() / n;
    let sd_medians = (medians.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    println!(
        "case 3 (synthetic) over {seeds} seeds: the 95 % EOL interval covers 364 in {covered}/{seeds} = {picp:.2}, \
         the 50 % one in {covered_50}/{seeds} = {picp_50:.2}; mean 95 % width {mean_width:.1}, \
         sd of the medians {sd_medians:.2}; widths {widths:?}"
    );
    assert!(picp >= 0.9, "95 % coverage {picp}");
    // As in the real-EKF test: integer bounds are inclusive, so coverage runs above the level;
    // a 50 % interval covering almost always (or rarely) means a mis-scaled posterior.
    assert!((0.3..=0.9).contains(&picp_50), "50 % coverage {picp_50}");
    // Width: for a calibrated posterior the spread of the point estimate over replications is
    // the posterior std σ, so the 95 % interval is about 2 · 1.96 σ ≈ 3.9 · sd(medians) wide.
    // Allow a factor 2 (the sd of 50 medians is itself uncertain by ~10 %; integer bounds add
    // up to 2 cycles). An interval twice too wide or more fails, however well it covers.
    assert!(
        mean_width <= 2.0 * 3.92 * sd_medians + 2.0,
        "mean 95 % width {mean_width} against 3.92 · sd(medians) = {}",
        3.92 * sd_medians
    );
}

#[test]
fn particle_filter_methods_on_case3() {
    let data = synthetic(3, 109, 1, 0.0);
    for method in [Method::Rpf, Method::Skpf] {
        let r = run(
            3,
            &data,
            &PrognosisOptions {
                method,
                what_if_samples: 500,
                ..Default::default()
            },
        );
        let eol = r.system.eol;
        assert!(within(eol.median.unwrap(), 364, 8), "{method:?}: {eol:?}");
        assert!(
            eol.lower.unwrap() <= 366 && eol.upper.unwrap() >= 362,
            "{method:?}: {eol:?}"
        );
        assert!(r.fit.effective_sample_size.unwrap() > 1000.0);
        assert_eq!(r.method, method);
    }
    // Default SIR (Gordon roughening) keeps a diverse cloud and a sound EOL.
    let rough = run(
        3,
        &data,
        &PrognosisOptions {
            method: Method::Pf,
            what_if_samples: 100,
            ..Default::default()
        },
    );
    let eol = rough.system.eol;
    assert!(within(eol.median.unwrap(), 364, 10), "SIR: {eol:?}");
    assert!(
        rough.fit.distinct_particles.unwrap() > 1000,
        "{:?}",
        rough.fit.distinct_particles
    );
    // Textbook SIR (no roughening) never rejuvenates its static parameters: it collapses to
    // very few distinct particles, and its interval is much narrower than the regularized
    // filter's.
    let sir = run(
        3,
        &data,
        &PrognosisOptions {
            method: Method::Pf,
            what_if_samples: 100,
            particle: motor_phm::core::degradation::particle::ParticleOptions {
                roughening: 0.0,
                ..Default::default()
            },
            ..Default::default()
        },
    );
    let rpf = run(
        3,
        &data,
        &PrognosisOptions {
            method: Method::Rpf,
            what_if_samples: 100,
            ..Default::default()
        },
    );
    let width = |r: &PrognosisReport| r.system.eol.upper.unwrap() - r.system.eol.lower.unwrap();
    assert!(
        sir.fit.distinct_particles.unwrap() < 100,
        "{:?}",
        sir.fit.distinct_particles
    );
    assert!(
        sir.fit.warnings.iter().any(|w| w.contains("collapsed")),
        "{:?}",
        sir.fit.warnings
    );
    assert!(rpf.fit.warnings.is_empty(), "{:?}", rpf.fit.warnings);
    assert!(
        width(&sir) < width(&rpf),
        "SIR {:?} vs RPF {:?}",
        sir.system.eol,
        rpf.system.eol
    );
}

#[test]
fn stored_posterior_redoes_what_if_and_rejects_bad_requests() {
    use motor_phm::core::prognosis::{PrognosisError, WhatIfOptions, WhatIfRequest, what_if};
    let s = spec(3);
    let out = prognose_observations(
        &s,
        &synthetic(3, 109, 3, 0.0),
        &PrognosisOptions {
            samples: 3000,
            ..Default::default()
        },
        &|_| true,
    )
    .unwrap();
    let stored: motor_phm::core::degradation::HealthPosterior =
        serde_json::from_str(&serde_json::to_string(&out.posterior).unwrap()).unwrap();
    let req: WhatIfRequest =
        serde_json::from_str(r#"{"replace": ["load_torque"], "mode": "restart"}"#).unwrap();
    let w = what_if(&s, &stored, &req, &WhatIfOptions::default()).unwrap();
    let in_report = what_if_median(
        &out.report,
        HealthParameter::LoadTorque,
        ReplacementMode::Restart,
    );
    assert!(
        w.system_eol.median.unwrap().abs_diff(in_report) <= 2,
        "{w:?} vs {in_report}"
    );
    assert_eq!(w.samples, 3000);
    // Replacing later gives a later EOL than replacing now (restart mode).
    let later = WhatIfRequest {
        at_cycle: Some(200),
        ..req.clone()
    };
    let wl = what_if(&s, &stored, &later, &WhatIfOptions::default()).unwrap();
    assert!(wl.system_eol.median > w.system_eol.median);
    // The truth (`what_if_truths_come_from_the_simulator`): 481. Tolerance: the what-if at 109
    // is asserted within ±8 of its truth; at 200 the extrapolation runs 91 cycles further
    // before the replacement, so ±12, and the 95 % interval must contain the truth.
    let tl_200 = |t: f64| {
        if t < 200.0 {
            case3_tl(t, 0.0)
        } else {
            case3_tl(t, 200.0)
        }
    };
    let truth = true_eol(109, |t| case3_kt(t, 0.0), tl_200);
    let e = wl.system_eol;
    assert!(
        within(e.median.unwrap(), truth, 12) && e.contains(truth),
        "restart of T_L at 200: {e:?} vs the true {truth}"
    );
    assert_eq!(wl.at_cycle, 200);
    let early = WhatIfRequest {
        at_cycle: Some(50),
        ..req.clone()
    };
    assert!(matches!(
        what_if(&s, &stored, &early, &WhatIfOptions::default()),
        Err(PrognosisError::InvalidInput {
            field: "at_cycle",
            ..
        })
    ));
    let none = WhatIfRequest {
        replace: vec![],
        ..req
    };
    assert!(matches!(
        what_if(&s, &stored, &none, &WhatIfOptions::default()),
        Err(PrognosisError::InvalidInput {
            field: "replace",
            ..
        })
    ));
    assert!(
        serde_json::from_str::<WhatIfRequest>(r#"{"replace": ["magnet"], "mode": "frozen"}"#)
            .is_err()
    );
}

#[test]
fn prognosis_is_seeded_cancellable_and_validates_input() {
    use motor_phm::core::prognosis::PrognosisError;
    let s = spec(3);
    let data = synthetic(3, 60, 4, 0.0);
    let opts = PrognosisOptions {
        samples: 500,
        mcmc_burn_in: 500,
        what_if_samples: 50,
        ..Default::default()
    };
    let a = prognose_observations(&s, &data, &opts, &|_| true).unwrap();
    let b = prognose_observations(&s, &data, &opts, &|_| true).unwrap();
    assert_eq!(a, b);
    let progress = std::cell::RefCell::new(Vec::new());
    prognose_observations(&s, &data, &opts, &|f| {
        progress.borrow_mut().push(f);
        true
    })
    .unwrap();
    let p = progress.into_inner();
    assert!(
        p.windows(2).all(|w| w[0] <= w[1] + 1e-12) && *p.last().unwrap() == 1.0,
        "progress not monotone to 1"
    );
    assert_eq!(
        prognose_observations(&s, &data, &opts, &|f| f < 0.7),
        Err(PrognosisError::Cancelled)
    );
    // A current cycle inside the data ignores later cycles.
    let at40 = prognose_observations(
        &s,
        &data,
        &PrognosisOptions {
            current_cycle: Some(40),
            ..opts.clone()
        },
        &|_| true,
    )
    .unwrap();
    assert_eq!(at40.report.fit.observations, 41);
    assert_eq!(at40.report.current_cycle, 40);
    let bad = PrognosisOptions {
        interval: 1.5,
        ..opts.clone()
    };
    assert!(matches!(
        prognose_observations(&s, &data, &bad, &|_| true),
        Err(PrognosisError::InvalidInput {
            field: "interval",
            ..
        })
    ));
    assert!(matches!(
        prognose_observations(&s, &data[..3], &opts, &|_| true),
        Err(PrognosisError::TooFewObservations { .. })
    ));
    let mut nan = data;
    nan[5].values[1] = f64::NAN;
    assert!(matches!(
        prognose_observations(&s, &nan, &opts, &|_| true),
        Err(PrognosisError::InvalidInput {
            field: "observations",
            ..
        })
    ));
}

/// The real EKF on simulated noisy cycles of case 3 (Euler, noise 0.1 rad/s / 0.01 A, seed 1).
fn ekf_estimates(
    case: u8,
    last: u32,
    seed: u64,
) -> Vec<(u32, motor_phm::core::estimate::CycleEstimate)> {
    use motor_phm::core::estimate::{CycleData, estimate_cycle};
    use motor_phm::core::physics::simulate::simulate_cycles;
    let s = spec(case);
    simulate_cycles(
        &s.model,
        &paper_case(case),
        &s.cycle,
        s.integrator,
        s.measurement_noise_std,
        seed,
        last + 1,
    )
    .iter()
    .map(|c| {
        (
            c.cycle,
            estimate_cycle(&s, &CycleData::from_trajectory(&c.data)).unwrap(),
        )
    })
    .collect()
}

#[test]
fn case3_end_to_end_with_the_real_ekf_meets_every_check_of_the_issue() {
    use motor_phm::core::prognosis::prognose;
    let est = ekf_estimates(3, 109, 1);
    let out = prognose(&spec(3), &est, &PrognosisOptions::default(), &|_| true).unwrap();
    println!("{}", serde_json::to_string(&out.report.system).unwrap());
    println!("{:?}", out.report.fit.noise_std);
    println!("{:?}", out.report.fit.noise_correlation);
    check_case3(&out.report);
}

#[test]
fn case3_coverage_over_50_seeds_with_the_real_ekf() {
    use motor_phm::core::prognosis::{prognose, report_from_posterior};
    let opts = PrognosisOptions {
        samples: 4000,
        mcmc_burn_in: 1500,
        what_if_samples: 10,
        band_samples: 10,
        ..Default::default()
    };
    let seeds = 50u64;
    let (mut covered, mut covered_50) = (0, 0);
    let mut medians = Vec::new();
    for seed in 0..seeds {
        let est = ekf_estimates(3, 109, 500 + seed);
        let out = prognose(
            &spec(3),
            &est,
            &PrognosisOptions {
                seed,
                ..opts.clone()
            },
            &|_| true,
        )
        .unwrap();
        let r = &out.report;
        covered += usize::from(r.system.eol.contains(364));
        medians.push(r.system.eol.median.unwrap());
        // Calibration check at another level from the same posterior.
        let half = PrognosisOptions {
            interval: 0.5,
            ..opts.clone()
        };
        let r50 = report_from_posterior(&spec(3), &out.posterior, &half, r.fit.clone(), &|_| true)
            .unwrap();
        covered_50 += usize::from(r50.system.eol.contains(364));
    }
    let picp = covered as f64 / seeds as f64;
    let picp_50 = covered_50 as f64 / seeds as f64;
    println!(
        "case 3, real EKF: the 95 % EOL interval covers 364 in {covered}/{seeds} = {picp:.2}, the 50 % one in {covered_50}/{seeds} = {picp_50:.2}; medians {medians:?}"
    );
    assert!(picp >= 0.9, "95 % coverage {picp}");
    // Integer EOL bounds are inclusive, so intervals cover somewhat more than their level; a
    // 50 % interval covering almost always (or rarely) would mean a mis-scaled posterior.
    assert!((0.3..=0.9).contains(&picp_50), "50 % coverage {picp_50}");
}

#[test]
fn incremental_particle_filter_matches_the_batch_fit_through_stored_state() {
    use motor_phm::core::degradation::particle::{ParticleFilter, ParticleOptions, PfKind};
    use motor_phm::core::prognosis::{
        observation_from_estimate, particle_filter_for, prognose, rul_summary,
    };
    use std::collections::BTreeMap;
    let s = spec(3);
    let est = ekf_estimates(3, 109, 2);
    let samples = 3000;
    let batch = prognose(
        &s,
        &est,
        &PrognosisOptions {
            method: Method::Skpf,
            samples,
            seed: 9,
            what_if_samples: 50,
            ..Default::default()
        },
        &|_| true,
    )
    .unwrap();
    // The service: one upload per cycle, the filter state stored as JSON in between.
    let pf = particle_filter_for(
        &s,
        PfKind::ShiftingKernel,
        &BTreeMap::new(),
        ParticleOptions {
            particles: samples,
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    let mut stored = serde_json::to_string(&pf).unwrap();
    for (cycle, e) in &est {
        let mut pf: ParticleFilter = serde_json::from_str(&stored).unwrap();
        pf.step(&observation_from_estimate(&s, *cycle, e).unwrap())
            .unwrap();
        stored = serde_json::to_string(&pf).unwrap();
    }
    let pf: ParticleFilter = serde_json::from_str(&stored).unwrap();
    assert_eq!(
        pf.posterior(samples).unwrap(),
        batch.posterior,
        "incremental and batch filters differ"
    );
    let quick = rul_summary(&s, &pf, 500, 0.95).unwrap();
    let full = batch.report.system.eol;
    assert_eq!(quick.current_cycle, 109);
    assert!(
        quick
            .system_eol
            .median
            .unwrap()
            .abs_diff(full.median.unwrap())
            <= 2,
        "{quick:?} vs {full:?}"
    );
    assert!(quick.system_eol.contains(364), "{quick:?}");
    assert!((quick.performance - 0.9263).abs() < 2e-3);
    assert_eq!(quick.components.len(), 2);
}

#[test]
fn first_prediction_time_starts_the_fit_at_the_onset() {
    use motor_phm::core::physics::simulate::DegradationScenario;
    use motor_phm::core::prognosis::FirstPredictionTime;
    use std::collections::BTreeMap;
    // A bearing that is healthy until cycle 80, then degrades exponentially.
    let s = spec(2);
    let deg = BTreeMap::from([(
        HealthParameter::LoadTorque,
        DegradationScenario::Exponential {
            rate: 8e-3,
            onset: 80.0,
        },
    )]);
    let perf = s.performance_model();
    let (_, thr) = s.initial_performance_and_threshold();
    let truth = (0..5000u32)
        .find(|&t| perf.evaluate(&health_at(&s.model, &deg, f64::from(t))) < thr)
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let data: Vec<Observation> = (0..=200u32)
        .map(|k| {
            let z: f64 = StandardNormal.sample(&mut rng);
            Observation {
                cycle: k,
                values: vec![health_at(&s.model, &deg, f64::from(k)).load_torque + 0.0006 * z],
                covariance: None,
            }
        })
        .collect();
    let base = PrognosisOptions {
        samples: 3000,
        what_if_samples: 50,
        ..Default::default()
    };
    let auto = prognose_observations(
        &s,
        &data,
        &PrognosisOptions {
            first_prediction_time: FirstPredictionTime::Auto,
            ..base.clone()
        },
        &|_| true,
    )
    .unwrap()
    .report;
    let off = prognose_observations(&s, &data, &base, &|_| true)
        .unwrap()
        .report;
    let fpt = auto.fit.fit_start;
    println!(
        "true EOL {truth}; FPT {fpt}: {:?}; from cycle 0: {:?}",
        auto.system.eol, off.system.eol
    );
    assert!((80..=110).contains(&fpt), "FPT {fpt}");
    let err = |r: &PrognosisReport| r.system.eol.median.unwrap().abs_diff(truth);
    assert!(
        err(&auto) < err(&off),
        "the fit from the FPT must beat the fit from cycle 0"
    );
    assert!(
        auto.system.eol.contains(truth),
        "{:?} vs {truth}",
        auto.system.eol
    );
}

#[test]
fn three_health_parameters_with_a_stable_friction() {
    use motor_phm::core::prognosis::prognose;
    // All three parameters estimated; only k_T and T_L degrade (case 3), b stays nominal.
    let s = MotorSpec::from_json(
        &MOTOR.replace("HP", r#"["torque_constant", "load_torque", "friction"]"#),
    )
    .unwrap();
    use motor_phm::core::estimate::{CycleData, estimate_cycle};
    use motor_phm::core::physics::simulate::simulate_cycles;
    let est: Vec<_> = simulate_cycles(
        &s.model,
        &paper_case(3),
        &s.cycle,
        s.integrator,
        s.measurement_noise_std,
        3,
        110,
    )
    .iter()
    .map(|c| {
        (
            c.cycle,
            estimate_cycle(&s, &CycleData::from_trajectory(&c.data)).unwrap(),
        )
    })
    .collect();
    let r = prognose(
        &s,
        &est,
        &PrognosisOptions {
            samples: 4000,
            what_if_samples: 300,
            ..Default::default()
        },
        &|_| true,
    )
    .unwrap()
    .report;
    // T_L and b are nearly confounded in one cycle (both load the shaft at steady speed): the
    // intervals widen, but must still hold the truth, and the chains must still agree.
    assert!(r.system.eol.contains(364), "{:?}", r.system.eol);
    let d = r.fit.mcmc.as_ref().unwrap();
    assert!(
        d.max_split_r_hat < 1.05 && d.min_effective_sample_size > 100.0,
        "{d:?}"
    );
    assert_eq!(
        d.parameter_names.len(),
        2 + 2 + 2 + 6,
        "3 models × 2 + 3×3 noise Cholesky"
    );
    assert!(within(
        r.components[0].eol.unwrap().median.unwrap(),
        682,
        15
    ));
    assert!(r.components[1].eol.unwrap().contains(526));
    // Higher friction raises the current and with it the peak torque: b alone never fails S.
    assert_eq!(r.components[2].parameter, HealthParameter::Friction);
    assert!(r.components[2].threshold.is_none() && r.components[2].eol.is_none());
    assert_eq!(r.critical_component, Some(HealthParameter::LoadTorque));
}

#[test]
fn skpf_with_the_real_ekf_is_not_derailed_by_outlying_estimates() {
    use motor_phm::core::prognosis::prognose;
    let mut flagged = 0;
    for (case, truth) in [(1u8, 682u32), (2, 622), (3, 364)] {
        for seed in [1u64, 2] {
            let est = ekf_estimates(case, 109, seed);
            let o = PrognosisOptions {
                method: Method::Skpf,
                seed,
                what_if_samples: 10,
                ..Default::default()
            };
            let r = prognose(&spec(case), &est, &o, &|_| true).unwrap().report;
            let e = r.system.eol;
            let anomalies = r.fit.anomalies.as_ref().unwrap();
            println!("case {case} seed {seed}: {e:?}, anomalies {anomalies:?}");
            flagged += anomalies.len();
            assert!(
                e.contains(truth),
                "case {case} seed {seed}: {e:?} vs {truth}"
            );
            assert!(
                e.upper.unwrap() - e.lower.unwrap() < truth / 10,
                "case {case} seed {seed}: {e:?}"
            );
        }
    }
    // The EKF estimates have occasional outliers: some cycles are flagged (eq 18), but a single
    // flag does not shift the kernel.
    assert!(
        flagged > 0,
        "no cycle flagged: the check would not exercise the outlier path"
    );
}

#[test]
fn phm_metrics_of_a_case3_prediction_run() {
    use motor_phm::core::metrics::{
        RulPrediction, alpha_lambda_point, crps, cumulative_relative_accuracy, lambda_time,
        phm08_total, picp, prognostic_horizon, relative_accuracy,
    };
    use motor_phm::core::prognosis::system_eol_samples;
    // Predictions of one motor at cycles 30, 50, …, 150 (the data up to each), true EOL 364.
    let eol = 364.0;
    let data = synthetic(3, 150, 21, -0.3);
    let opts = PrognosisOptions {
        samples: 2000,
        mcmc_burn_in: 1000,
        what_if_samples: 10,
        band_samples: 10,
        ..Default::default()
    };
    let mut run = Vec::new();
    let mut intervals = Vec::new();
    let mut crps_last = f64::NAN;
    for t in (30..=150).step_by(20) {
        let out = prognose_observations(
            &spec(3),
            &data,
            &PrognosisOptions {
                current_cycle: Some(t),
                ..opts.clone()
            },
            &|_| true,
        )
        .unwrap();
        let rul = out.report.system.rul;
        run.push(RulPrediction {
            time: f64::from(t),
            predicted: f64::from(rul.median.unwrap()),
            truth: eol - f64::from(t),
        });
        intervals.push((f64::from(rul.lower.unwrap()), f64::from(rul.upper.unwrap())));
        let samples: Vec<f64> = system_eol_samples(&spec(3), &out.posterior, t, 5000)
            .unwrap()
            .iter()
            .map(|e| f64::from(e.unwrap() - t))
            .collect();
        crps_last = crps(&samples, eol - f64::from(t));
    }
    let truths: Vec<f64> = run.iter().map(|p| p.truth).collect();
    let (coverage, width) = picp(&intervals, &truths);
    let ph = prognostic_horizon(&run, 0.05, eol).expect("the run settles inside ±5 % of the EOL");
    let cra = cumulative_relative_accuracy(&run, None);
    println!(
        "PH(α=0.05) {ph}, CRA {cra:.4}, PHM08 {:.3}, PICP {coverage:.2} (mean width {width:.1}), CRPS at 150 {crps_last:.2}",
        phm08_total(&run)
    );
    // With 30 cycles of data the EOL is already within ±5 % of 364: the horizon is the whole run.
    assert_eq!(ph, eol - 30.0);
    assert!(cra > 0.97, "CRA {cra}");
    assert!(coverage >= 5.0 / 7.0, "PICP {coverage}");
    // α-λ accuracy (α = 0.1) at the prediction nearest to λ = 0.5.
    let t_half = lambda_time(30.0, eol, 0.5);
    let near = run
        .iter()
        .min_by(|a, b| (a.time - t_half).abs().total_cmp(&(b.time - t_half).abs()))
        .unwrap();
    assert!(alpha_lambda_point(near, 0.1) && relative_accuracy(near) > 0.9);
    assert!(crps_last < 3.0, "CRPS {crps_last} cycles");
}

#[test]
fn particle_filter_priors_come_from_the_options() {
    use motor_phm::core::degradation::Prior;
    use motor_phm::core::degradation::particle::ComponentPrior;
    use std::collections::BTreeMap;
    let data = synthetic(2, 109, 5, 0.0);
    let base = PrognosisOptions {
        method: Method::Rpf,
        samples: 3000,
        what_if_samples: 10,
        ..Default::default()
    };
    // A prior that pins the bearing's rate to a wrong value (5e-3 instead of 3.3e-3) moves the EOL.
    let pinned = ComponentPrior {
        nominal: 0.05,
        local: vec![
            Prior::Normal {
                mean: 0.05,
                std: 5e-4,
            },
            Prior::Uniform {
                low: 4.999e-3,
                high: 5.001e-3,
            },
        ],
        fixed_level: false,
        noise_std: Prior::LogUniform {
            low: 1e-4,
            high: 1e-2,
        },
    };
    let opts = PrognosisOptions {
        priors: BTreeMap::from([(HealthParameter::LoadTorque, pinned)]),
        ..base.clone()
    };
    let free = run(2, &data, &base).system.eol.median.unwrap();
    let wrong = run(2, &data, &opts).system.eol.median.unwrap();
    assert!(within(free, 622, 20), "default prior: {free}");
    assert!(
        wrong + 100 < free,
        "pinned rate 5e-3 should fail far earlier: {wrong} vs {free}"
    );
    let bad = ComponentPrior {
        local: vec![Prior::Uniform {
            low: 0.0,
            high: 1.0,
        }],
        ..ComponentPrior::default_for(
            &motor_phm::core::degradation::ComponentModel::default_for(HealthParameter::LoadTorque),
            0.05,
        )
    };
    let err = prognose_observations(
        &spec(2),
        &data,
        &PrognosisOptions {
            priors: BTreeMap::from([(HealthParameter::LoadTorque, bad)]),
            ..base
        },
        &|_| true,
    );
    assert!(
        matches!(
            err,
            Err(motor_phm::core::prognosis::PrognosisError::Filter(_))
        ),
        "{err:?}"
    );
}

#[test]
fn prognosis_is_identical_with_one_and_two_threads() {
    // The per-sample EOL searches, what-ifs and the S band run on the rayon pool in fixed
    // chunks: the report and the posterior must not depend on the number of threads.
    let data = synthetic(3, 109, 1, 0.0);
    let opts = PrognosisOptions {
        samples: 3000,
        what_if_samples: 600,
        ..Default::default()
    };
    let run_with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| prognose_observations(&spec(3), &data, &opts, &|_| true).unwrap())
    };
    let one = run_with(1);
    let two = run_with(2);
    assert_eq!(one, two);
    assert_eq!(
        serde_json::to_string(&one.report).unwrap(),
        serde_json::to_string(&two.report).unwrap()
    );
    // And the same as the default pool.
    let default = prognose_observations(&spec(3), &data, &opts, &|_| true).unwrap();
    assert_eq!(default, one);
}
