//! The reaction wheel of Sect. 4 as a product, through the real CLI: the Table 3 wheel document
//! under `examples/`, the unstable-Euler rejection, the trend-change scenario (the default
//! prognosis detects the change, refits from it and says so) and the ALT scenario (the SKPF
//! decision trace flags the change after cycle 500 and the 95 % interval holds the true EOL).

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

fn example(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples")
            .join(name),
    )
    .unwrap()
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

/// Simulates `scenario` (with `seed`) into `dir`; returns (cycles CSV, truth).
fn simulate(dir: &Path, scenario: &str, seed: u64) -> (String, Value) {
    let mut s: Value = serde_json::from_str(&example(scenario)).unwrap();
    s["seed"] = seed.into();
    let sp = dir.join("scenario.json");
    std::fs::write(&sp, s.to_string()).unwrap();
    let csv = dir.join("cycles.csv");
    let truth = dir.join("truth.json");
    let o = run(&[
        "simulate",
        "--scenario",
        sp.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: Value = serde_json::from_str(&std::fs::read_to_string(truth).unwrap()).unwrap();
    (csv.to_str().unwrap().to_string(), t)
}

fn motor_path(dir: &Path) -> String {
    let p = dir.join("motor.json");
    std::fs::write(&p, example("reaction_wheel_motor.json")).unwrap();
    p.to_str().unwrap().to_string()
}

fn prognose(motor: &str, csv: &str, method: &str) -> Value {
    let o = run(&[
        "prognose", "--motor", motor, "--cycles", csv, "--method", method,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn table3_wheel_document_is_accepted_and_euler_at_2_hz_is_rejected_with_the_fix() {
    let doc = example("reaction_wheel_motor.json");
    let spec = motor_phm::core::spec::MotorSpec::from_json(&doc).unwrap();
    let (s0, thr) = spec.initial_performance_and_threshold();
    assert!(
        (s0 - 0.0140).abs() < 2e-4 && thr == 0.005,
        "S0 {s0} threshold {thr}"
    );
    let dir = tempfile::tempdir().unwrap();
    let euler = doc.replace("\"integrator\": \"exact\"", "\"integrator\": \"euler\"");
    assert_ne!(euler, doc);
    let p = dir.path().join("euler.json");
    std::fs::write(&p, &euler).unwrap();
    let csv = dir.path().join("none.csv");
    std::fs::write(
        &csv,
        "cycle,time,voltage,current,speed\n0,0,24,0,0\n0,0.5,24,1,1\n",
    )
    .unwrap();
    let o = run(&[
        "estimate",
        "--motor",
        p.to_str().unwrap(),
        "--cycles",
        csv.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("integrator") && err.contains("\"exact\"") && err.contains("spectral radius"),
        "{err}"
    );
    let e = motor_phm::core::spec::MotorSpec::from_json(&euler).unwrap_err();
    assert_eq!(e.field, "integrator");
}

#[test]
fn noise_free_scenario_simulates_but_the_estimator_needs_noise() {
    let dir = tempfile::tempdir().unwrap();
    let mut s: Value = serde_json::from_str(&example("reaction_wheel_scenario.json")).unwrap();
    s["measurement_noise_std"] = serde_json::json!({"speed": 0.0, "current": 0.0});
    s["cycles"] = 3.into();
    s["estimator"]
        .as_object_mut()
        .unwrap()
        .remove("measurement_noise_std");
    let sp = dir.path().join("s.json");
    std::fs::write(&sp, s.to_string()).unwrap();
    let csv = dir.path().join("c.csv");
    let o = run(&[
        "simulate",
        "--scenario",
        sp.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // No --truth: the truth is one JSON line on stderr.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("truth:") && err.contains("system_eol"),
        "{err}"
    );
    // The same document as a motor: the EKF's R would be 0.
    let mp = dir.path().join("m.json");
    let mut m = s.clone();
    for k in ["cycles", "seed", "degradation"] {
        m.as_object_mut().unwrap().remove(k);
    }
    std::fs::write(&mp, m.to_string()).unwrap();
    let o = run(&[
        "estimate",
        "--motor",
        mp.to_str().unwrap(),
        "--cycles",
        csv.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("measurement_noise_std.speed"));
}

#[test]
fn trend_change_is_detected_refitted_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, truth) = simulate(dir.path(), "reaction_wheel_scenario.json", 1);
    let eol_true = truth["motor"]["system_eol"].as_u64().unwrap();
    assert!((690..=720).contains(&eol_true), "truth {eol_true}");
    let motor = motor_path(dir.path());
    let r = prognose(&motor, &csv, "mcmc");
    let fit = &r["fit"];
    let tc = &fit["trend_change"];
    assert_eq!(tc["initial_check"]["misfit"], true, "{tc}");
    assert_eq!(tc["initial_check"]["parameter"], "friction");
    let change = tc["change_cycle"].as_u64().unwrap();
    assert!(
        (410..=460).contains(&change),
        "change at {change} (truth 430)"
    );
    assert_eq!(tc["refit_check"]["misfit"], false, "{tc}");
    assert_eq!(fit["fit_start"].as_u64().unwrap(), change);
    let w = fit["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .any(|w| w.as_str().unwrap().starts_with("trend change")),
        "{w:?}"
    );
    // The refit is right to within a few percent of the remaining life (before the check the
    // default answered 200+ cycles late, silently).
    let median = r["system"]["eol"]["median"].as_u64().unwrap();
    let rul_true = eol_true - 599;
    assert!(
        median.abs_diff(eol_true) * 20 <= rul_true,
        "median EOL {median} vs truth {eol_true}"
    );
}

#[test]
fn alt_scenario_decision_trace_flags_the_change_after_500_and_covers_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, truth) = simulate(dir.path(), "reaction_wheel_alt_scenario.json", 1);
    let eol_true = truth["motor"]["system_eol"].as_u64().unwrap();
    let motor = motor_path(dir.path());
    let r = prognose(&motor, &csv, "skpf");
    assert_eq!(r["current_cycle"], 657);
    let fit = &r["fit"];
    let decision = fit["decision"].as_array().unwrap();
    assert_eq!(decision.len(), 658);
    let flagged: Vec<u64> = fit["anomalies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let before = flagged.iter().filter(|c| **c < 500).count();
    let after: Vec<u64> = flagged.iter().copied().filter(|c| *c >= 500).collect();
    // Few false flags in the 500 normal cycles (threshold 4 nats above the baseline) …
    assert!(before <= 25, "{before} flags before 500: {flagged:?}");
    // … and the change is flagged within 60 cycles of its onset, and more densely than before.
    assert!(after.first().is_some_and(|c| *c < 560), "{flagged:?}");
    let rate_before = before as f64 / 500.0;
    let rate_after = after.len() as f64 / 158.0;
    assert!(
        rate_after > 1.5 * rate_before,
        "flag rates {rate_before} / {rate_after}"
    );
    // The decision function itself: above its threshold at the flagged cycles.
    for d in decision.iter().filter(|d| d["anomaly"] == true) {
        assert!(d["value"].as_f64().unwrap() > d["threshold"].as_f64().unwrap());
    }
    let eol = &r["system"]["eol"];
    let (lo, hi) = (
        eol["lower"].as_u64().unwrap(),
        eol["upper"].as_u64().unwrap(),
    );
    assert!(
        lo <= eol_true && eol_true <= hi,
        "EOL [{lo}, {hi}] vs truth {eol_true}"
    );
}
