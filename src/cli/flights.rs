//! The vehicle commands of the CLI (the hover-flight CSV is `codec::flights`).
//!
//! Header `flight,time,altitude,roll,pitch,yaw,altitude_rate,roll_rate,pitch_rate,yaw_rate,v1,v2,v3,v4`,
//! one row per sample, the rows of a flight contiguous and in time order; dt is taken from
//! the (uniform) time column.
//!
//! ```text
//! motor-phm simulate --scenario QUAD_SCENARIO.json --out flights.csv [--truth truth.json]
//! motor-phm vehicle-estimate --vehicle VEHICLE.json --flights flights.csv   # one JSON line per flight
//! motor-phm vehicle-prognose --vehicle VEHICLE.json --flights flights.csv [--current-flight N]
//!     [--particles 3000] [--interval 0.9] [--seed 1]
//! ```

pub use crate::codec::flights::{HEADER, parse_flights_csv, write_flights_csv};
use crate::core::vehicle::{
    FlightEstimate, HoverFlight, VehiclePrognosisOptions, VehicleSpec, estimate_flight,
    vehicle_prognosis,
};
use anyhow::{Context, Result, bail};
use std::io::Write as _;
use std::path::PathBuf;

/// Reads a vehicle document.
///
/// # Errors
/// I/O or validation, with the file name.
pub fn read_vehicle(path: &std::path::Path) -> Result<VehicleSpec> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    VehicleSpec::from_json(&text)
        .with_context(|| format!("invalid vehicle document {}", path.display()))
}

/// Reads a flights CSV.
///
/// # Errors
/// I/O or [`CsvError`], with the file name.
pub fn read_flights(path: &std::path::Path) -> Result<Vec<HoverFlight>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_flights_csv(&text).with_context(|| format!("invalid flights CSV {}", path.display()))
}

/// Runs the online pipeline on every flight.
///
/// # Errors
/// A flight the pipeline cannot estimate, with its index.
pub fn estimate_all(spec: &VehicleSpec, flights: &[HoverFlight]) -> Result<Vec<FlightEstimate>> {
    flights
        .iter()
        .map(|f| estimate_flight(spec, f).with_context(|| format!("flight {}", f.flight)))
        .collect()
}

/// Arguments of `vehicle-estimate`.
#[derive(Debug, Clone, clap::Args)]
pub struct VehicleEstimateArgs {
    /// VEHICLE.json.
    #[arg(long)]
    pub vehicle: PathBuf,
    /// Flights CSV.
    #[arg(long)]
    pub flights: PathBuf,
}

/// Arguments of `vehicle-prognose`.
#[derive(Debug, Clone, clap::Args)]
pub struct VehiclePrognoseArgs {
    /// VEHICLE.json.
    #[arg(long)]
    pub vehicle: PathBuf,
    /// Flights CSV.
    #[arg(long)]
    pub flights: PathBuf,
    /// The flight the prognosis is made at (default: the last one).
    #[arg(long)]
    pub current_flight: Option<u32>,
    /// Particles per rotor.
    #[arg(long, default_value_t = 3000)]
    pub particles: usize,
    /// Interval level.
    #[arg(long, default_value_t = 0.9)]
    pub interval: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `vehicle-estimate`: one JSON line per flight.
///
/// # Errors
/// Files or a flight that cannot be estimated.
pub fn run_estimate(args: &VehicleEstimateArgs) -> Result<()> {
    let spec = read_vehicle(&args.vehicle)?;
    let flights = read_flights(&args.flights)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for e in estimate_all(&spec, &flights)? {
        writeln!(out, "{}", serde_json::to_string(&e)?)?;
    }
    out.flush()?;
    Ok(())
}

/// `vehicle-prognose`: one JSON document.
///
/// # Errors
/// Files, estimation or the prognosis.
pub fn run_prognose(args: &VehiclePrognoseArgs) -> Result<()> {
    let spec = read_vehicle(&args.vehicle)?;
    let flights = read_flights(&args.flights)?;
    if flights.is_empty() {
        bail!("{} has no flight", args.flights.display());
    }
    let current = args
        .current_flight
        .unwrap_or(flights[flights.len() - 1].flight);
    let upto: Vec<HoverFlight> = flights
        .into_iter()
        .filter(|f| f.flight <= current)
        .collect();
    let est = estimate_all(&spec, &upto)?;
    let opts = VehiclePrognosisOptions {
        current_flight: Some(current),
        particles: args.particles,
        interval: args.interval,
        seed: args.seed,
        ..VehiclePrognosisOptions::default()
    };
    let p = vehicle_prognosis(&spec, &est, &opts).context("vehicle prognosis")?;
    let stdout = std::io::stdout();
    let mut w = std::io::BufWriter::new(stdout.lock());
    serde_json::to_writer_pretty(&mut w, &p)?;
    writeln!(w)?;
    w.flush()?;
    Ok(())
}
