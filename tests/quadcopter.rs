//! The quadcopter of Sect. 5 through the real CLI: simulate 48 hover flights (flight logs, not
//! rotor speeds) with rotor 4 wearing after about flight 30, estimate every flight, and
//! predict at flight 39: rotors 1-3 healthy, rotor 4's true EOL inside its 90 % interval, the
//! vehicle's EOL from the four rotors together under the hover-thrust sum.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

fn example(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(name)
}

#[test]
fn hover_flights_to_rotor_and_vehicle_prognosis() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("flights.csv");
    let truth = dir.path().join("truth.json");
    let o = Command::new(BIN)
        .args(["simulate", "--scenario"])
        .arg(example("quadcopter_scenario.json"))
        .arg("--out")
        .arg(&csv)
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("flight,time,altitude,roll,pitch,yaw,"));
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    let t = &t["vehicle"];
    let rotor4_eol = t["rotor_eol"][3].as_u64().unwrap();
    assert!(
        t["rotor_eol"][0].is_null() && t["rotor_eol"][1].is_null() && t["rotor_eol"][2].is_null()
    );
    assert!(
        (40..=48).contains(&rotor4_eol),
        "rotor 4 truth {rotor4_eol}"
    );
    assert!((t["per_motor_threshold"].as_f64().unwrap() - 0.2133).abs() < 1e-4);

    let est = Command::new(BIN)
        .arg("vehicle-estimate")
        .arg("--vehicle")
        .arg(example("quadcopter_vehicle.json"))
        .arg("--flights")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        est.status.success(),
        "{}",
        String::from_utf8_lossy(&est.stderr)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&est.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 48);
    // Stage 1 + mixer: the hover speed √(m g / 4c) = 1809 rad/s on every rotor.
    for r in lines[0]["rotor_speed"].as_array().unwrap() {
        assert!((r.as_f64().unwrap() - 1809.1).abs() < 5.0, "{r}");
    }

    let o = Command::new(BIN)
        .arg("vehicle-prognose")
        .arg("--vehicle")
        .arg(example("quadcopter_vehicle.json"))
        .arg("--flights")
        .arg(&csv)
        .args(["--current-flight", "39"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(p["current_flight"], 39);
    assert_eq!(p["interval"], 0.9);
    let rotors = p["rotors"].as_array().unwrap();
    for r in &rotors[..3] {
        assert_eq!(r["healthy"], true, "{r}");
        assert!(r["eol"]["lower"].is_null(), "{r}");
    }
    let r4 = &rotors[3];
    assert_eq!(r4["healthy"], false);
    let fpt = r4["first_prediction_time"].as_u64().unwrap();
    assert!((25..=38).contains(&fpt), "FPT {fpt}");
    let lo = r4["eol"]["lower"].as_u64().unwrap();
    let hi = r4["eol"]["upper"].as_u64().unwrap_or(u64::MAX);
    assert!(
        lo <= rotor4_eol && rotor4_eol <= hi,
        "rotor 4 EOL [{lo}, {hi}] vs truth {rotor4_eol}"
    );
    let v = &p["vehicle"];
    assert_eq!(v["critical_member"], "rotor 4");
    let vlo = v["eol"]["lower"].as_u64().unwrap();
    assert!(
        vlo > lo,
        "the vehicle outlives its worst rotor's own threshold"
    );
    assert!(v["what_if"][3]["added_life_median"].as_f64().unwrap() > 0.0);
}
