//! The `motor-phm` command line: offline simulation, estimation and prognosis, and the server.
//!
//! The subcommands and their file formats are a fixed contract (issues 2-4):
//! - `simulate --scenario FILE.json --out FILE.csv`
//! - `estimate --motor MOTOR.json --cycles FILE.csv` (one JSON object per cycle per line, with
//!   the integrator that produced it)
//! - `serve [flags]`: the REST and gRPC server (see [`crate::server::ServeArgs`])
//! - `healthcheck [--http-addr A] [--timeout-ms T]`: exit 0 when a server's `/healthz` answers
//!   `serving` (see [`healthcheck`])
//! - `prognose --motor MOTOR.json --cycles FILE.csv [--current-cycle N] [--method M] [--samples N]
//!   [--seed S] [--interval L]` (one JSON document, see [`prognose`])
//! - `token create --tenant T --role R | list | revoke ID [--database-url URL]` (see [`token`])

pub mod demo;
pub mod flights;
pub mod healthcheck;
pub mod prognose;
pub mod token;

use crate::codec::csv;
use crate::core::estimate::{CycleData, estimate_cycle, estimate_cycles};
use crate::core::physics::simulate::simulate_cycles;
use crate::core::spec::{MotorSpec, ScenarioSpec};
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Prognostics and health management of DC electric motors.
#[derive(Debug, Parser)]
#[command(name = "motor-phm", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate noisy cycles of a degrading motor and write them as CSV.
    Simulate {
        /// Scenario document: a MOTOR.json plus `cycles`, `seed` and `degradation`.
        #[arg(long)]
        scenario: PathBuf,
        /// Output CSV (`cycle,time,voltage,current,speed`).
        #[arg(long)]
        out: PathBuf,
        /// Write the scenario's true EOL (system and per component) to this JSON file; without
        /// it the truth goes to stderr as one JSON line.
        #[arg(long)]
        truth: Option<PathBuf>,
    },
    /// Run the motor's health estimator on every cycle of a CSV; one JSON line per cycle.
    Estimate {
        /// MOTOR.json.
        #[arg(long)]
        motor: PathBuf,
        /// Cycles CSV (`cycle,time,voltage,current,speed`).
        #[arg(long)]
        cycles: PathBuf,
    },
    /// Estimate every cycle, fit the degradation and predict system and component EOL/RUL;
    /// prints one JSON document.
    Prognose(prognose::PrognoseArgs),
    /// The whole offline pipeline on the embedded default (the paper's Sect. 3 motor, case 3
    /// to cycle 109): simulate, estimate, fit, predict; prints the prognosis and the truth.
    Demo(demo::DemoArgs),
    /// Run the hover pipeline (force KF, mixer, friction EKF, max thrust) on every flight of a
    /// flights CSV; one JSON line per flight.
    VehicleEstimate(flights::VehicleEstimateArgs),
    /// Estimate every flight, detect each rotor's first prediction time, fit eq 23 by RPF and
    /// predict rotor and vehicle EOL/RUL; one JSON document.
    VehiclePrognose(flights::VehiclePrognoseArgs),
    /// Serve the REST (axum) and gRPC (tonic) APIs over a SQLite database.
    Serve(crate::server::ServeArgs),
    /// Create, list or revoke API tokens in the server's database.
    Token(token::TokenArgs),
    /// Ask a running server's `GET /healthz`; exit 0 when it answers `serving`, 1 otherwise
    /// (the container image's HEALTHCHECK: no shell or curl needed).
    Healthcheck(healthcheck::HealthcheckArgs),
}

/// Entry point of the binary: parses the arguments, runs, and maps errors to exit code 1
/// with the error chain on stderr.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one parsed command.
///
/// # Errors
/// Any I/O, parse, validation or numerical error, with context naming the file.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Simulate {
            scenario,
            out,
            truth,
        } => simulate(&scenario, &out, truth.as_deref()),
        Command::Estimate { motor, cycles } => estimate(&motor, &cycles),
        Command::Prognose(args) => prognose::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::VehicleEstimate(args) => flights::run_estimate(&args),
        Command::VehiclePrognose(args) => flights::run_prognose(&args),
        Command::Serve(args) => serve(args),
        Command::Token(args) => token::run(args),
        Command::Healthcheck(args) => healthcheck::run(&args),
    }
}

/// Reads and validates a MOTOR.json file.
///
/// # Errors
/// I/O or [`crate::core::spec::SpecError`] with the file name.
pub fn read_motor(path: &std::path::Path) -> Result<MotorSpec> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    MotorSpec::from_json(&text)
        .with_context(|| format!("invalid motor document {}", path.display()))
}

/// Reads a cycles CSV file.
///
/// # Errors
/// I/O or [`csv::CsvError`] with the file name and line.
pub fn read_cycles(path: &std::path::Path) -> Result<Vec<(u32, CycleData)>> {
    let file = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    csv::read_cycles_csv(file).with_context(|| format!("invalid cycles CSV {}", path.display()))
}

fn serve(args: crate::server::ServeArgs) -> Result<()> {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| "motor_phm=info,tower_http=info".into());
    let builder = tracing_subscriber::fmt().with_env_filter(filter);
    match args.log_format {
        crate::server::LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .init(),
        crate::server::LogFormat::Text => builder.with_ansi(std::io::stdout().is_terminal()).init(),
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(crate::server::serve(args))
}

fn simulate(
    scenario: &std::path::Path,
    out: &std::path::Path,
    truth: Option<&std::path::Path>,
) -> Result<()> {
    let text = std::fs::read_to_string(scenario)
        .with_context(|| format!("reading {}", scenario.display()))?;
    if serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| v.get("vehicle").is_some()) {
        return simulate_vehicle(&text, scenario, out, truth);
    }
    let s = ScenarioSpec::from_json(&text)
        .with_context(|| format!("invalid scenario {}", scenario.display()))?;
    let m = &s.motor;
    let cycles = simulate_cycles(
        &m.model,
        &s.degradation,
        &m.cycle,
        m.integrator,
        m.measurement_noise_std,
        s.seed,
        s.cycles,
    );
    let data: Vec<(u32, CycleData)> = cycles
        .iter()
        .map(|c| (c.cycle, CycleData::from_trajectory(&c.data)))
        .collect();
    let csv = csv::write_cycles_csv(data.iter().map(|(c, d)| (*c, d)));
    std::fs::write(out, csv).with_context(|| format!("writing {}", out.display()))?;
    // The truth is searched well past the simulated cycles: the point is an EOL to compare a
    // prognosis at the last cycle with.
    let horizon = s.cycles.saturating_mul(20).max(10_000);
    let t = crate::core::truth::motor_truth(m, &s.degradation, horizon);
    let text = serde_json::to_string_pretty(&serde_json::json!({"kind": "motor", "motor": t}))?;
    write_truth(truth, &text)
}

/// A vehicle scenario (a document with a `vehicle`): hover-flight logs as CSV, the truth per
/// rotor and for the vehicle.
fn simulate_vehicle(
    text: &str,
    scenario: &std::path::Path,
    out: &std::path::Path,
    truth: Option<&std::path::Path>,
) -> Result<()> {
    use crate::core::vehicle::{VehicleScenario, simulate_flight, vehicle_truth};
    let s = VehicleScenario::from_json(text)
        .with_context(|| format!("invalid vehicle scenario {}", scenario.display()))?;
    let flights: Vec<_> = (0..s.flights).map(|t| simulate_flight(&s, t)).collect();
    std::fs::write(out, flights::write_flights_csv(&flights))
        .with_context(|| format!("writing {}", out.display()))?;
    let t = vehicle_truth(&s, s.flights.saturating_mul(20).max(1000));
    let text = serde_json::to_string_pretty(&serde_json::json!({"kind": "vehicle", "vehicle": t}))?;
    write_truth(truth, &text)
}

/// Writes the truth document to `path`, or to stderr as one line.
fn write_truth(path: Option<&std::path::Path>, text: &str) -> Result<()> {
    match path {
        Some(p) => std::fs::write(p, format!("{text}\n"))
            .with_context(|| format!("writing {}", p.display())),
        None => {
            let v: serde_json::Value = serde_json::from_str(text)?;
            eprintln!("truth: {v}");
            Ok(())
        }
    }
}

fn estimate(motor: &std::path::Path, cycles: &std::path::Path) -> Result<()> {
    let spec = read_motor(motor)?;
    // Read and estimated on all cores, a segment of the file at a time (each cycle's filter is
    // independent of the others'); where that cannot answer exactly as one reader would, the
    // file is read again by one, for its error.
    let file =
        std::fs::File::open(cycles).with_context(|| format!("reading {}", cycles.display()))?;
    // A segment's cycles are estimated together (side by side in the filter).
    let parallel = csv::map_cycles_csv_parallel(file, |cycles| {
        let data: Vec<&CycleData> = cycles.iter().map(|(_, d)| d).collect();
        estimate_cycles(&spec, &data)
    })
    .with_context(|| format!("reading {}", cycles.display()))?;
    let estimates = match parallel {
        Some(e) => e,
        None => read_cycles(cycles)?
            .iter()
            .map(|(cycle, data)| (*cycle, estimate_cycle(&spec, data)))
            .collect(),
    };
    /// One output line (keys in the order the JSON object always had: alphabetical).
    #[derive(serde::Serialize)]
    struct Line<'a> {
        cycle: u32,
        health: &'a std::collections::BTreeMap<
            crate::core::physics::HealthParameter,
            crate::core::estimate::MeanStd,
        >,
        integrator: crate::core::physics::Integrator,
        performance: f64,
    }
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    // In order, up to the first cycle whose estimate fails.
    for (cycle, e) in estimates {
        let e = e.with_context(|| format!("cycle {cycle}"))?;
        serde_json::to_writer(
            &mut out,
            &Line {
                cycle,
                health: &e.health,
                integrator: spec.integrator,
                performance: e.performance,
            },
        )?;
        out.write_all(b"\n")?;
    }
    out.flush()?;
    Ok(())
}
