//! `motor-phm prognose` through the real binary: simulate case 3 (cycles 0..=109), then prognose.

mod cli_common;

use cli_common::{run, simulate_case3};

/// Case 3 simulated with seed 7.
fn simulate(dir: &std::path::Path, cycles: u32) -> (std::path::PathBuf, std::path::PathBuf) {
    simulate_case3(dir, cycles, 7)
}

#[test]
fn prognose_prints_the_contract_document() {
    let dir = tempfile::tempdir().unwrap();
    let (motor, csv) = simulate(dir.path(), 110);
    let out = run(
        "prognose",
        &motor,
        &csv,
        &["--samples", "3000", "--seed", "3", "--interval", "0.9"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON document on stdout");
    assert_eq!(doc["current_cycle"], 109);
    assert_eq!(doc["interval"], 0.9);
    assert_eq!(doc["method"], "mcmc");
    assert_eq!(doc["seed"], 3);
    let eol = doc["system"]["eol"]["median"].as_u64().unwrap();
    assert!(eol.abs_diff(364) <= 6, "EOL {eol}");
    assert_eq!(doc["system"]["rul"]["median"].as_u64().unwrap(), eol - 109);
    assert_eq!(doc["critical_component"], "load_torque");
    let comps = doc["components"].as_array().unwrap();
    assert_eq!(comps[0]["parameter"], "torque_constant");
    for key in [
        "initial",
        "current",
        "threshold",
        "health_index",
        "eol",
        "rul",
    ] {
        assert!(comps[0].get(key).is_some(), "component lacks {key}");
    }
    let w = &doc["what_if"][0];
    assert!(w["replace"].is_array() && w["mode"].is_string() && w["system_eol"]["median"].is_u64());

    // --current-cycle inside the file ignores the later cycles.
    let out = run(
        "prognose",
        &motor,
        &csv,
        &[
            "--current-cycle",
            "60",
            "--samples",
            "500",
            "--method",
            "rpf",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["current_cycle"], 60);
    assert_eq!(doc["method"], "rpf");
    assert_eq!(doc["fit"]["observations"], 61);
}

#[test]
fn prognose_reports_bad_input_on_stderr() {
    let dir = tempfile::tempdir().unwrap();
    let (motor, csv) = simulate(dir.path(), 5);
    let out = run("prognose", &motor, &csv, &["--method", "kalman"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown method"));
    let broken = dir.path().join("broken.csv");
    let mut text = std::fs::read_to_string(&csv).unwrap();
    text = text.replacen("\n0,0.005,", "\n0,0.005,abc,", 1);
    std::fs::write(&broken, text).unwrap();
    let out = run("prognose", &motor, &broken, &[]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3"), "{err}");
    let out = run("prognose", &motor, &csv, &["--interval", "1.5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("interval"));
}
