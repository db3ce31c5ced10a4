//! The live-RUL step without the service around it: what one upload of a motor with
//! `auto_prognosis` (PF, 2,000 particles, 500 report samples) costs in the numerics. A plain
//! `harness = false` main that prints per-upload quantiles:
//!
//! - `one-call`: [`live_step`] from the stored state: decode, fold the cycle, report, encode
//!   (what every upload did before the live cache and journal);
//! - `in memory`: [`LiveFilter::fold`] and [`LiveFilter::report`] on the kept filter (what an
//!   upload does now between checkpoints);
//! - `checkpoint` (encode the whole state) and `restore` (decode a checkpoint and replay a
//!   journal of `LIVE_CHECKPOINT_EVERY − 1` entries: the worst read after a restart).
//!
//! Run: `cargo bench --bench live`. `LIVE_BENCH_REPORTS=path` writes every in-memory report
//! (one JSON line each), to compare the numbers of two builds.

use motor_phm::app::AutoPrognosis;
use motor_phm::app::numerics::{LiveFilter, estimate_cycle, live_step};
use motor_phm::app::rul::LIVE_CHECKPOINT_EVERY;
use motor_phm::core::estimate::{CycleData, CycleEstimate};
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use motor_phm::core::spec::MotorSpec;
use std::io::Write as _;
use std::time::{Duration, Instant};

/// The p-quantile of sorted durations, in ms.
fn ms(sorted: &[Duration], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize].as_secs_f64() * 1e3
}

fn print(what: &str, mut v: Vec<Duration>) {
    v.sort();
    println!(
        "live {what}: p50 {:.3} ms, p99 {:.3} ms ({} runs)",
        ms(&v, 0.5),
        ms(&v, 0.99),
        v.len()
    );
}

fn main() {
    let spec = MotorSpec::from_json(include_str!("../tests/data/case3_motor.json")).unwrap();
    let sims: Vec<CycleEstimate> = simulate_cycles(
        &MotorParams::PAPER_SIMULATION,
        &paper_case(3),
        &CycleConfig::paper_simulation(),
        Integrator::Euler,
        NoiseStd::default(),
        1,
        110,
    )
    .into_iter()
    .map(|c| estimate_cycle(&spec, &CycleData::from_trajectory(&c.data)).unwrap())
    .collect();
    // As the service load generator's `live` phase: 200 uploads, the 110 simulated cycles
    // over again from cycle 110 on.
    let estimates: Vec<(u32, CycleEstimate)> = (0..200u32)
        .map(|k| (k, sims[k as usize % sims.len()].clone()))
        .collect();
    let auto: AutoPrognosis =
        serde_json::from_value(serde_json::json!({"method": "pf", "samples": 2000})).unwrap();
    let mut reports = std::env::var("LIVE_BENCH_REPORTS")
        .ok()
        .map(|p| std::io::BufWriter::new(std::fs::File::create(p).unwrap()));

    let mut state: Option<Vec<u8>> = None;
    let mut one_call = Vec::new();
    for k in 0..estimates.len() {
        let t = Instant::now();
        let (s, _) = live_step(&spec, &auto, state.take(), &[], &estimates[k..=k])
            .unwrap()
            .unwrap();
        if k >= 4 {
            one_call.push(t.elapsed());
        }
        state = Some(s);
    }
    print("one-call (decode, fold, report, encode)", one_call);

    let mut filter = LiveFilter::start(&spec, &auto).unwrap();
    let (mut in_memory, mut checkpoints, mut restores) = (Vec::new(), Vec::new(), Vec::new());
    let mut journal = Vec::new();
    let mut checkpoint = None;
    for (k, (cycle, e)) in estimates.iter().enumerate() {
        let t = Instant::now();
        let fold = filter.fold(&spec, *cycle, e).unwrap();
        let report = filter.report(&spec, &auto).unwrap();
        if k >= 4 {
            in_memory.push(t.elapsed());
            if let Some(w) = reports.as_mut() {
                serde_json::to_writer(&mut *w, &report.unwrap()).unwrap();
                w.write_all(b"\n").unwrap();
            }
        }
        journal.push(fold);
        if journal.len() as u64 == LIVE_CHECKPOINT_EVERY {
            let t = Instant::now();
            checkpoint = Some(filter.checkpoint().unwrap());
            checkpoints.push(t.elapsed());
            journal.clear();
        } else if journal.len() as u64 == LIVE_CHECKPOINT_EVERY - 1
            && let Some(cp) = &checkpoint
        {
            let t = Instant::now();
            let restored = LiveFilter::restore(cp, &journal).unwrap();
            restores.push(t.elapsed());
            assert_eq!(restored, filter);
        }
    }
    print("in memory (fold, report)", in_memory);
    print("checkpoint (encode the state)", checkpoints);
    print(
        &format!(
            "restore (decode a checkpoint, replay {} entries)",
            LIVE_CHECKPOINT_EVERY - 1
        ),
        restores,
    );
    println!(
        "live state: {} B checkpoint, {} B per journal entry",
        checkpoint.as_ref().map_or(0, Vec::len),
        journal.first().map_or(0, |j| j.1.len())
    );
}
