//! `motor-phm demo`: the whole offline pipeline on the embedded default, the paper's Sect. 3
//! motor. Simulates noisy cycles of case 1, 2 or 3 up to the current cycle, estimates every
//! cycle with the EKF, fits and predicts, and prints the prognosis next to the true EOL.

use crate::core::degradation::particle::{ParticleOptions, PfKind};
use crate::core::estimate::{CycleData, CycleEstimate, estimate_cycle, estimate_cycle_trace};
use crate::core::physics::simulate::{health_at, paper_case, simulate_cycles};
use crate::core::prognosis::{
    Method, Prognosis, PrognosisOptions, health_bands, observation_from_estimate,
    particle_filter_for, prognose, rul_summary, system_eol_samples,
};
use crate::core::spec::{MotorSpec, PAPER_SECT3_MOTOR};
use crate::plots::{self, RulHistoryPoint};
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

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
    /// Also write the charts (SVG) of the study into this directory: ekf-trace, health,
    /// performance, rul, rul-history, decision.
    #[arg(long)]
    pub out: Option<PathBuf>,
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
    drop(w);
    if let Some(dir) = &args.out {
        let study = Study {
            spec: &spec,
            degradation: &degradation,
            cycles: &cycles,
            estimates: &estimates,
            prognosis: &out,
            true_eol,
            seed: args.seed,
            name: format!("Sect. 3 motor, case {}", args.case),
        };
        let written = write_plots(&study, dir)?;
        for path in written {
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// Everything the charts of one simulated study need.
struct Study<'a> {
    spec: &'a MotorSpec,
    degradation: &'a BTreeMap<
        crate::core::physics::HealthParameter,
        crate::core::physics::simulate::DegradationScenario,
    >,
    cycles: &'a [crate::core::physics::simulate::SimulatedCycle],
    estimates: &'a [(u32, CycleEstimate)],
    prognosis: &'a Prognosis,
    true_eol: Option<u32>,
    seed: u64,
    name: String,
}

/// Writes the study's charts into `dir` (created if missing) and returns their paths.
fn write_plots(s: &Study<'_>, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let report = &s.prognosis.report;
    let posterior = &s.prognosis.posterior;
    let current = report.current_cycle;
    let mut written = Vec::new();
    let mut put = |name: &str, svg: String| -> Result<()> {
        let path = dir.join(format!("{name}.svg"));
        std::fs::write(&path, svg).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
        Ok(())
    };

    // Fig. 6: the EKF inside the current cycle, against the true health of that cycle.
    let last = s.cycles.last().context("no cycle simulated")?;
    let trace = estimate_cycle_trace(s.spec, &CycleData::from_trajectory(&last.data))?;
    let truth_params = health_at(&s.spec.model, s.degradation, f64::from(last.cycle));
    let truth: Vec<_> = s
        .spec
        .health_parameters
        .iter()
        .map(|p| (*p, truth_params.get(*p)))
        .collect();
    put(
        "ekf-trace",
        plots::ekf_trace(
            &format!("EKF within cycle {} — {}", last.cycle, s.name),
            &trace,
            Some(&truth),
        )?,
    )?;

    // Fig. 7a/c/e: the fitted health trajectories to past the upper EOL bound.
    let band_end = report
        .performance_band
        .points
        .last()
        .map_or(current + 1, |p| p.cycle);
    let cycles: Vec<u32> = (posterior.fit_start..=band_end)
        .step_by(((band_end - posterior.fit_start) / 120).max(1) as usize)
        .collect();
    let bands = health_bands(posterior, &cycles, 400, report.interval);
    put(
        "health",
        plots::health(
            &format!("Health parameters — {}", s.name),
            s.estimates,
            &bands,
            Some(report),
        )?,
    )?;

    // Fig. 7b/d/f: S with its band, the true S and the EOL distribution.
    let eols = system_eol_samples(s.spec, posterior, current, 5000)?;
    let perf = s.spec.performance_model();
    let true_s: Vec<(u32, f64)> = cycles
        .iter()
        .map(|&t| {
            (
                t,
                perf.evaluate(&health_at(&s.spec.model, s.degradation, f64::from(t))),
            )
        })
        .collect();
    put(
        "performance",
        plots::performance(
            &format!("System performance — {}", s.name),
            s.estimates,
            Some(report),
            Some(&eols),
            Some(&true_s),
        )?,
    )?;

    // Fig. 8: RUL bars with the report's what-if scenarios.
    put(
        "rul",
        plots::rul(&format!("RUL at cycle {current} — {}", s.name), report, &[])?,
    )?;

    // RUL history and the SKPF decision function: a shifting-kernel particle filter stepped
    // through the cycles, as the service's live RUL does, summarised every few cycles.
    let mut pf = particle_filter_for(
        s.spec,
        PfKind::ShiftingKernel,
        &BTreeMap::new(),
        ParticleOptions {
            particles: 2000,
            seed: s.seed,
            ..ParticleOptions::default()
        },
    )?;
    let every = (s.estimates.len() / 12).max(1);
    let mut history = Vec::new();
    for (k, (c, e)) in s.estimates.iter().enumerate() {
        pf.step(&observation_from_estimate(s.spec, *c, e)?)?;
        if k >= 10 && (k % every == 0 || k + 1 == s.estimates.len()) {
            let r = rul_summary(s.spec, &pf, 300, report.interval)?;
            history.push(RulHistoryPoint {
                cycle: r.current_cycle,
                rul: r.system_rul,
            });
        }
    }
    put(
        "rul-history",
        plots::rul_history(
            &format!("Predicted system RUL (live SKPF) — {}", s.name),
            &history,
            s.true_eol,
            0.2,
        )?,
    )?;
    put(
        "decision",
        plots::decision(
            &format!("SKPF decision function — {}", s.name),
            &pf.decision,
        )?,
    )?;
    Ok(written)
}
