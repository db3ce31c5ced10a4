//! Motor EKF cost: one filter step, a whole 600-sample cycle, and `estimate_cycle` as the
//! service calls it (validation + filter up to 1.5 s + performance of the estimate).
//!
//! Run: `cargo bench --bench ekf`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use motor_phm::core::estimate::motor::{
    CycleSamples, FilterState, MotorFilter, run_cycle, run_cycles,
};
use motor_phm::core::estimate::{CycleData, estimate_cycle, estimate_cycles, run_settings};
use motor_phm::core::physics::simulate::{NoiseStd, health_at, paper_case, simulate_noisy_cycle};
use motor_phm::core::physics::{CycleConfig, HealthParameter, Integrator, MotorParams};
use motor_phm::core::spec::MotorSpec;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let spec = MotorSpec::from_json(include_str!("../tests/data/case3_motor.json")).unwrap();
    let truth = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), 109.0);
    let cycle = CycleConfig::paper_simulation();
    let data = CycleData::from_trajectory(&simulate_noisy_cycle(
        &truth,
        &cycle,
        Integrator::Euler,
        NoiseStd::default(),
        1,
        109,
    ));
    let health = [HealthParameter::TorqueConstant, HealthParameter::LoadTorque];

    for integrator in [Integrator::Euler, Integrator::Exact] {
        let filter = MotorFilter::<4>::new(spec.model, &health, 0.005, integrator);
        let mut settings = run_settings::<4>(&spec, 600, 0.005);
        settings.stop_at = 599;
        let mut group = c.benchmark_group(format!("motor_ekf_{}", integrator.as_str()));
        group.throughput(Throughput::Elements(600));
        group.bench_function("cycle_600_samples", |b| {
            b.iter(|| {
                run_cycle(
                    &filter,
                    black_box(&settings),
                    &data.voltage,
                    &data.speed,
                    &data.current,
                )
                .unwrap()
            })
        });
        // Several cycles of one motor side by side (`run_cycles`): 2 run as a pair, 4 and 8
        // in groups of four lanes.
        let one = CycleSamples {
            voltage: &data.voltage,
            speed: &data.speed,
            current: &data.current,
        };
        for n in [2usize, 4, 8] {
            let cycles = vec![one; n];
            group.throughput(Throughput::Elements(600 * n as u64));
            group.bench_function(format!("{n}_cycles_600_samples_side_by_side"), |b| {
                b.iter(|| run_cycles(&filter, black_box(&settings), black_box(&cycles)))
            });
        }
        group.throughput(Throughput::Elements(1));
        group.bench_function("single_step", |b| {
            // One persistent filter: each iteration is one predict + update, as in a cycle.
            let mut s = FilterState {
                x: [7.0, 0.06, 1.22, 0.07],
                p: settings.p0,
            };
            b.iter(|| {
                filter
                    .step(
                        &mut s,
                        Some(10.0),
                        black_box([7.1, 0.055]),
                        &settings.q,
                        &settings.r,
                        1,
                    )
                    .unwrap()
            })
        });
        group.finish();
    }

    let mut adaptive = spec.clone();
    adaptive.estimator.kind = motor_phm::core::spec::EstimatorKind::AdaptiveEkf;
    let mut group = c.benchmark_group("estimate_cycle");
    group.throughput(Throughput::Elements(1));
    group.bench_function("ekf_default_stop_at_1.5s", |b| {
        b.iter(|| estimate_cycle(&spec, black_box(&data)).unwrap())
    });
    group.bench_function("adaptive_ekf", |b| {
        b.iter(|| estimate_cycle(&adaptive, black_box(&data)).unwrap())
    });
    // A segment's worth of cycles (the CLI's `estimate`, a gRPC stream's batch): per cycle.
    let eight = vec![&data; 8];
    group.throughput(Throughput::Elements(8));
    group.bench_function("ekf_default_8_cycles_together", |b| {
        b.iter(|| estimate_cycles(&spec, black_box(&eight)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
