//! The CLI contract, through the real binary: simulate → estimate on the paper's case 3.

mod cli_common;

use cli_common::{BIN, run, simulate_case3};
use std::process::Command;

#[test]
fn simulate_then_estimate_follows_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let (motor, csv) = simulate_case3(dir.path(), 3, 1);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("cycle,time,voltage,current,speed"));
    assert_eq!(text.lines().count(), 1 + 3 * 600);
    assert!(lines.next().unwrap().starts_with("0,0,10,"));

    let out = run("estimate", &motor, &csv, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 3);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["cycle"], i as u64);
        let kt = &r["health"]["torque_constant"];
        assert!(
            (kt["mean"].as_f64().unwrap() - (1.28 - 5.7974e-4 * i as f64)).abs() < 0.005,
            "{r}"
        );
        assert!(kt["std"].as_f64().unwrap() > 0.0);
        assert!(r["health"]["load_torque"]["mean"].as_f64().is_some());
        assert!((r["performance"].as_f64().unwrap() - 0.9974).abs() < 0.01);
        assert_eq!(r["integrator"], "euler");
    }
}

#[test]
fn bad_inputs_are_clear_errors_naming_field_or_line() {
    let dir = tempfile::tempdir().unwrap();
    let motor = dir.path().join("motor.json");
    std::fs::write(
        &motor,
        include_str!("data/case3_motor.json").replace("\"inertia\": 0.022145", "\"inertia\": -2"),
    )
    .unwrap();
    let csv = dir.path().join("c.csv");
    std::fs::write(
        &csv,
        "cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,x,0\n",
    )
    .unwrap();
    let out = run("estimate", &motor, &csv, &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("model.inertia"));
    std::fs::write(&motor, include_str!("data/case3_motor.json")).unwrap();
    let out = run("estimate", &motor, &csv, &[]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3") && err.contains("current"), "{err}");
}

#[test]
fn demo_runs_the_pipeline_on_the_embedded_default() {
    let out = Command::new(BIN)
        .args([
            "demo",
            "--study",
            "sect3",
            "--json",
            "--case",
            "2",
            "--samples",
            "2000",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["truth"]["eol"], 622);
    let median = doc["prognosis"]["system"]["eol"]["median"]
        .as_i64()
        .unwrap();
    assert!((median - 622).abs() <= 20, "case 2 EOL median {median}");
    assert_eq!(doc["prognosis"]["current_cycle"], 109);
    let bad = Command::new(BIN)
        .args(["demo", "--case", "4"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--case"));
}
