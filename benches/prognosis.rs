//! Prognosis cost on the paper's case 3 (cycles 0..=109, synthetic EKF-like estimates):
//! the full `prognose_observations` with 10⁴ samples (MCMC fit + report), the report alone
//! from a stored 10⁴-sample posterior, the system-EOL search per sample, one particle-filter
//! step with 10⁴ particles (the service's per-upload cost) and one S evaluation.
//!
//! Run: `cargo bench --bench prognosis`.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use motor_phm::core::degradation::Observation;
use motor_phm::core::degradation::particle::{ParticleOptions, PfKind};
use motor_phm::core::physics::MotorParams;
use motor_phm::core::physics::simulate::{health_at, paper_case};
use motor_phm::core::prognosis::{
    Method, PrognosisOptions, particle_filter_for, prognose_observations, report_from_posterior,
};
use motor_phm::core::spec::MotorSpec;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::BTreeMap;
use std::hint::black_box;

fn observations() -> Vec<Observation> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..=109u32)
        .map(|k| {
            let h = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), f64::from(k));
            let (a, b): (f64, f64) = (
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            Observation {
                cycle: k,
                values: vec![h.torque_constant + 0.0012 * a, h.load_torque + 0.0006 * b],
                covariance: None,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let spec = MotorSpec::from_json(include_str!("../tests/data/case3_motor.json")).unwrap();
    let data = observations();
    let opts = PrognosisOptions::default();
    let out = prognose_observations(&spec, &data, &opts, &|_| true).unwrap();
    let fit = out.report.fit.clone();

    let mut group = c.benchmark_group("prognosis_case3");
    group.sample_size(10);
    group.throughput(Throughput::Elements(opts.samples as u64));
    group.bench_function("full_mcmc_10k_samples", |b| {
        b.iter(|| prognose_observations(&spec, black_box(&data), &opts, &|_| true).unwrap())
    });
    group.bench_function("report_from_stored_10k_posterior", |b| {
        b.iter(|| {
            report_from_posterior(
                &spec,
                black_box(&out.posterior),
                &opts,
                fit.clone(),
                &|_| true,
            )
            .unwrap()
        })
    });
    // The system-EOL search alone: no what-if, a one-sample band.
    let eol_only = PrognosisOptions {
        what_if_samples: 1,
        band_samples: 1,
        band_points: 2,
        ..opts.clone()
    };
    group.bench_function("system_eol_search_10k_samples", |b| {
        b.iter(|| {
            report_from_posterior(
                &spec,
                black_box(&out.posterior),
                &eol_only,
                fit.clone(),
                &|_| true,
            )
            .unwrap()
        })
    });
    let rpf = PrognosisOptions {
        method: Method::Rpf,
        ..opts.clone()
    };
    group.bench_function("full_rpf_10k_particles", |b| {
        b.iter(|| prognose_observations(&spec, black_box(&data), &rpf, &|_| true).unwrap())
    });
    group.finish();

    let mut group = c.benchmark_group("incremental");
    let mut pf = particle_filter_for(
        &spec,
        PfKind::Regularized,
        &BTreeMap::new(),
        ParticleOptions::default(),
    )
    .unwrap();
    for o in &data[..109] {
        pf.step(o).unwrap();
    }
    let last = data[109].clone();
    group.throughput(Throughput::Elements(1));
    group.bench_function("rpf_step_10k_particles", |b| {
        b.iter_batched(
            || pf.clone(),
            |mut f| f.step(black_box(&last)).unwrap(),
            BatchSize::LargeInput,
        )
    });
    let skpf = {
        let mut f = particle_filter_for(
            &spec,
            PfKind::ShiftingKernel,
            &BTreeMap::new(),
            ParticleOptions::default(),
        )
        .unwrap();
        for o in &data[..109] {
            f.step(o).unwrap();
        }
        f
    };
    group.bench_function("skpf_step_10k_particles", |b| {
        b.iter_batched(
            || skpf.clone(),
            |mut f| f.step(black_box(&last)).unwrap(),
            BatchSize::LargeInput,
        )
    });
    let perf = spec.performance_model();
    let h = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), 200.0);
    group.bench_function("performance_evaluate", |b| {
        b.iter(|| perf.evaluate(black_box(&h)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
