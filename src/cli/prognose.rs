//! `motor-phm prognose`: per-cycle EKF estimates of a cycles CSV, degradation fit, system
//! prognosis; prints one JSON document (the [`PrognosisReport`]).
//!
//! ```text
//! motor-phm prognose --motor MOTOR.json --cycles FILE.csv [--current-cycle N]
//!     [--method mcmc|pf|rpf|skpf] [--samples N] [--seed S] [--interval 0.95]
//! ```
//! The CSV holds the cycles up to the current one; `--current-cycle` defaults to the last cycle
//! present, and rows of later cycles are ignored.
//!
//! [`PrognosisReport`]: crate::core::prognosis::PrognosisReport

use crate::core::estimate::estimate_cycle;
use crate::core::prognosis::{Method, PrognosisOptions, prognose};
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `prognose`.
#[derive(Debug, Clone, clap::Args)]
pub struct PrognoseArgs {
    /// MOTOR.json.
    #[arg(long)]
    pub motor: PathBuf,
    /// Cycles CSV (`cycle,time,voltage,current,speed`), cycles up to the current one.
    #[arg(long)]
    pub cycles: PathBuf,
    /// The cycle the prognosis is made at (default: the last cycle in the CSV).
    #[arg(long)]
    pub current_cycle: Option<u32>,
    /// Degradation fitter: mcmc, pf, rpf or skpf.
    #[arg(long, default_value = "mcmc", value_parser = parse_method)]
    pub method: Method,
    /// Posterior samples (MCMC draws or particles).
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Level of the predictive intervals, in (0, 1).
    #[arg(long, default_value_t = 0.95)]
    pub interval: f64,
}

fn parse_method(s: &str) -> Result<Method, String> {
    Method::parse(s).ok_or_else(|| format!("unknown method {s:?}: expected mcmc, pf, rpf or skpf"))
}

/// Runs `prognose` and prints the report as one JSON document on stdout.
///
/// # Errors
/// Unreadable or invalid files (with the file name and CSV line), a cycle the EKF cannot
/// estimate (with its index), or a failed prognosis.
pub fn run(args: &PrognoseArgs) -> Result<()> {
    let spec = super::read_motor(&args.motor)?;
    let cycles = super::read_cycles(&args.cycles)?;
    let Some(last) = cycles.last().map(|c| c.0) else {
        bail!("{} has no cycle", args.cycles.display());
    };
    let current = args.current_cycle.unwrap_or(last);
    let mut estimates = Vec::with_capacity(cycles.len());
    for (cycle, data) in cycles.iter().filter(|(c, _)| *c <= current) {
        let e = estimate_cycle(&spec, data).with_context(|| format!("estimating cycle {cycle}"))?;
        estimates.push((*cycle, e));
    }
    if estimates.is_empty() {
        bail!(
            "no cycle of {} is at or before --current-cycle {current}",
            args.cycles.display()
        );
    }
    let opts = PrognosisOptions {
        current_cycle: Some(current),
        method: args.method,
        samples: args.samples,
        seed: args.seed,
        interval: args.interval,
        ..PrognosisOptions::default()
    };
    let out = prognose(&spec, &estimates, &opts, &|_| true).context("prognosis")?;
    let stdout = std::io::stdout();
    let mut w = std::io::BufWriter::new(stdout.lock());
    serde_json::to_writer_pretty(&mut w, &out.report)?;
    writeln!(w)?;
    w.flush()?;
    Ok(())
}
