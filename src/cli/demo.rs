//! `motor-phm demo`: the whole offline pipeline on the embedded default, the paper's Sect. 3
//! motor. Simulates noisy cycles of case 1, 2 or 3 up to the current cycle, estimates every
//! cycle with the EKF, fits and predicts, and prints the prognosis next to the true EOL.

use crate::core::estimate::{CycleData, estimate_cycle};
use crate::core::physics::simulate::{health_at, paper_case, simulate_cycles};
use crate::core::prognosis::{Method, PrognosisOptions, prognose};
use crate::core::spec::{MotorSpec, PAPER_SECT3_MOTOR};
use anyhow::{Context, Result, bail};
use std::io::Write;

/// Arguments of `demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Paper case: 1 magnet, 2 bearing, 3 both.
    #[arg(long, default_value_t = 3)]
    pub case: u8,
    /// Last observed cycle.
    #[arg(long, default_value_t = 109)]
    pub current_cycle: u32,
    /// mcmc, pf, rpf or skpf.
    #[arg(long, default_value = "mcmc", value_parser = |s: &str| Method::parse(s).ok_or_else(|| format!("unknown method {s:?}")))]
    pub method: Method,
    /// Posterior samples.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Seed of the measurement noise and of the fit.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs the demo and prints `{"truth": {...}, "prognosis": {...}}`.
///
/// # Errors
/// A case other than 1-3, or a numerical failure.
pub fn run(args: &DemoArgs) -> Result<()> {
    if !(1..=3).contains(&args.case) {
        bail!("--case must be 1, 2 or 3, got {}", args.case);
    }
    let spec = MotorSpec::from_json(PAPER_SECT3_MOTOR).context("embedded motor")?;
    let degradation = paper_case(args.case);
    let cycles = simulate_cycles(
        &spec.model,
        &degradation,
        &spec.cycle,
        spec.integrator,
        spec.measurement_noise_std,
        args.seed,
        args.current_cycle + 1,
    );
    let mut estimates = Vec::with_capacity(cycles.len());
    for c in &cycles {
        estimates.push((
            c.cycle,
            estimate_cycle(&spec, &CycleData::from_trajectory(&c.data))?,
        ));
    }
    let opts = PrognosisOptions {
        current_cycle: Some(args.current_cycle),
        method: args.method,
        samples: args.samples,
        seed: args.seed,
        ..PrognosisOptions::default()
    };
    let out = prognose(&spec, &estimates, &opts, &|_| true).context("prognosis")?;
    // The true EOL: first cycle whose noise-free S is below the threshold.
    let perf = spec.performance_model();
    let (_, threshold) = spec.initial_performance_and_threshold();
    let true_eol = (0..100_000u32)
        .find(|&t| perf.evaluate(&health_at(&spec.model, &degradation, f64::from(t))) < threshold);
    let doc = serde_json::json!({
        "truth": {"case": args.case, "eol": true_eol, "rul": true_eol.map(|e| i64::from(e) - i64::from(args.current_cycle))},
        "prognosis": out.report,
    });
    let stdout = std::io::stdout();
    let mut w = std::io::BufWriter::new(stdout.lock());
    serde_json::to_writer_pretty(&mut w, &doc)?;
    writeln!(w)?;
    w.flush()?;
    Ok(())
}
