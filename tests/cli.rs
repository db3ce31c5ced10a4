//! The CLI contract, through the real binary: simulate → estimate on the paper's case 3.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

fn scenario(dir: &std::path::Path, cycles: u32) -> std::path::PathBuf {
    let motor = include_str!("data/case3_motor.json").trim_end();
    let text = format!(
        "{}, \"cycles\": {cycles}, \"seed\": 1, \"degradation\": {{\"torque_constant\": {{\"kind\": \"linear\", \"slope\": -5.7974e-4}}, \"load_torque\": {{\"kind\": \"exponential\", \"rate\": 3.9e-3}}}}}}",
        motor.strip_suffix('}').unwrap()
    );
    let path = dir.join("scenario.json");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn simulate_then_estimate_follows_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("cycles.csv");
    let st = Command::new(BIN)
        .args(["simulate", "--scenario"])
        .arg(scenario(dir.path(), 3))
        .arg("--out")
        .arg(&csv)
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("cycle,time,voltage,current,speed"));
    assert_eq!(text.lines().count(), 1 + 3 * 600);
    assert!(lines.next().unwrap().starts_with("0,0,10,"));

    let motor = dir.path().join("motor.json");
    std::fs::write(&motor, include_str!("data/case3_motor.json")).unwrap();
    let out = Command::new(BIN)
        .args(["estimate", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .output()
        .unwrap();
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
    let out = Command::new(BIN)
        .args(["estimate", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("model.inertia"));
    std::fs::write(&motor, include_str!("data/case3_motor.json")).unwrap();
    let out = Command::new(BIN)
        .args(["estimate", "--motor"])
        .arg(&motor)
        .arg("--cycles")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3") && err.contains("current"), "{err}");
}

#[test]
fn demo_runs_the_pipeline_on_the_embedded_default() {
    let out = Command::new(BIN)
        .args(["demo", "--case", "2", "--samples", "2000"])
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
