//! Shared helpers of the CLI tests: run the real binary on simulated paper case-3 data.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

/// Writes the case-3 motor and scenario (`cycles` cycles, noise `seed`) into `dir`, runs
/// `motor-phm simulate`, and returns the paths of the motor document and the cycles CSV.
pub fn simulate_case3(dir: &Path, cycles: u32, seed: u64) -> (PathBuf, PathBuf) {
    let motor_text = include_str!("../data/case3_motor.json").trim_end();
    let scenario = format!(
        "{}, \"cycles\": {cycles}, \"seed\": {seed}, \"degradation\": {{\"torque_constant\": {{\"kind\": \"linear\", \"slope\": -5.7974e-4}}, \"load_torque\": {{\"kind\": \"exponential\", \"rate\": 3.9e-3}}}}}}",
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

/// Runs `motor-phm <subcommand> --motor MOTOR --cycles CSV [extra…]`.
pub fn run(subcommand: &str, motor: &Path, csv: &Path, extra: &[&str]) -> Output {
    Command::new(BIN)
        .arg(subcommand)
        .arg("--motor")
        .arg(motor)
        .arg("--cycles")
        .arg(csv)
        .args(extra)
        .output()
        .unwrap()
}
