//! `motor-phm prognose` through the real binary: simulate case 3 (cycles 0..=109), then prognose.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

fn simulate(dir: &std::path::Path, cycles: u32) -> (std::path::PathBuf, std::path::PathBuf) {
    let motor_text = include_str!("data/case3_motor.json").trim_end();
    let scenario = format!(
        "{}, \"cycles\": {cycles}, \"seed\": 7, \"degradation\": {{\"torque_constant\": {{\"kind\": \"linear\", \"slope\": -5.7974e-4}}, \"load_torque\": {{\"kind\": \"exponential\", \"rate\": 3.9e-3}}}}}}",
        motor_text.strip_suffix('}').unwrap()
    );
    let scenario_path = dir.join("scenario.json");
    std::fs::write(&scenario_path, scenario).unwrap();
    let csv = dir.join("cycles.csv");
    let st = Command::new(BIN)
        .args(["simulate", "--scenario"])
        .arg(&scenario_path)
        .arg("--out")
        .arg(&csv)
        .status()
        .unwrap();
    assert!(st.success());
    let motor = dir.join("motor.json");
    std::fs::write(&motor, motor_text).unwrap();
    (motor, csv)
}

#[test]
fn prognose_prints_the_contract_document() {
    let dir = tempfile::tempdir().unwrap();
    let (motor, csv) = simulate(dir.path(), 110);
    let out = Command::new(BIN)
        .args(["prognose", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .args(["--samples", "3000", "--seed", "3", "--interval", "0.9"])
        .output()
        .unwrap();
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
    let out = Command::new(BIN)
        .args(["prognose", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .args([
            "--current-cycle",
            "60",
            "--samples",
            "500",
            "--method",
            "rpf",
        ])
        .output()
        .unwrap();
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
    let out = Command::new(BIN)
        .args(["prognose", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .args(["--method", "kalman"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown method"));
    let broken = dir.path().join("broken.csv");
    let mut text = std::fs::read_to_string(&csv).unwrap();
    text = text.replacen("\n0,0.005,", "\n0,0.005,abc,", 1);
    std::fs::write(&broken, text).unwrap();
    let out = Command::new(BIN)
        .args(["prognose", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&broken)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3"), "{err}");
    let out = Command::new(BIN)
        .args(["prognose", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .args(["--interval", "1.5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("interval"));
}
