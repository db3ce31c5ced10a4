//! Coverage of the studies over seeds: predicted EOL and interval against the scenario's
//! truth, for the reaction-wheel trend-change and ALT scenarios and the quadcopter.
//!
//! ```text
//! cargo run --example coverage -- [SEEDS=10]
//! ```

use motor_phm::core::estimate::CycleData;
use motor_phm::core::estimate::estimate_cycle;
use motor_phm::core::physics::simulate::simulate_cycles;
use motor_phm::core::prognosis::{Method, PrognosisOptions, prognose};
use motor_phm::core::spec::ScenarioSpec;
use motor_phm::core::truth::motor_truth;
use motor_phm::core::vehicle::{
    VehiclePrognosisOptions, VehicleScenario, estimate_flight, simulate_flight, vehicle_prognosis,
    vehicle_truth,
};

fn motor_study(name: &str, file: &str, methods: &[Method], seeds: u64) {
    let text = std::fs::read_to_string(file).unwrap();
    for &method in methods {
        let mut covered = 0;
        let mut abs_err = 0.0;
        let mut rows = Vec::new();
        for seed in 1..=seeds {
            let mut s = ScenarioSpec::from_json(&text).unwrap();
            s.seed = seed;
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
            let est: Vec<_> = cycles
                .iter()
                .map(|c| {
                    (
                        c.cycle,
                        estimate_cycle(m, &CycleData::from_trajectory(&c.data)).unwrap(),
                    )
                })
                .collect();
            let truth = motor_truth(m, &s.degradation, 20 * s.cycles)
                .system_eol
                .unwrap();
            let opts = PrognosisOptions {
                method,
                seed,
                ..PrognosisOptions::default()
            };
            let r = prognose(m, &est, &opts, &|_| true).unwrap().report;
            let e = r.system.eol;
            let ok = e.contains(truth);
            covered += usize::from(ok);
            abs_err += (f64::from(e.median.unwrap_or(u32::MAX)) - f64::from(truth)).abs();
            rows.push(format!(
                "{}:{} [{}, {}] vs {truth}{}",
                seed,
                e.median.map_or("-".into(), |v| v.to_string()),
                e.lower.map_or("-".into(), |v| v.to_string()),
                e.upper.map_or("-".into(), |v| v.to_string()),
                if ok { "" } else { " MISS" }
            ));
        }
        println!(
            "{name} {} ({} %): {covered}/{seeds} covered, mean |median − truth| {:.1} cycles",
            method.as_str(),
            95,
            abs_err / seeds as f64
        );
        for r in rows {
            println!("    {r}");
        }
    }
}

fn quad_study(seeds: u64) {
    let text = std::fs::read_to_string("examples/quadcopter_scenario.json").unwrap();
    let mut covered = 0;
    let mut healthy_ok = 0;
    let mut vehicle_cov = 0;
    for seed in 1..=seeds {
        let mut s = VehicleScenario::from_json(&text).unwrap();
        s.seed = seed;
        let truth = vehicle_truth(&s, 1000);
        let est: Vec<_> = (0..=39)
            .map(|t| estimate_flight(&s.vehicle, &simulate_flight(&s, t)).unwrap())
            .collect();
        let p = vehicle_prognosis(
            &s.vehicle,
            &est,
            &VehiclePrognosisOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let r4 = &p.rotors[3];
        let t4 = truth.rotor_eol[3].unwrap();
        let ok = r4.eol.contains(t4);
        covered += usize::from(ok);
        let h = p.rotors[..3].iter().all(|r| r.healthy);
        healthy_ok += usize::from(h);
        let v_ok = truth.vehicle_eol.is_some_and(|t| p.vehicle.eol.contains(t));
        vehicle_cov += usize::from(v_ok);
        println!(
            "    {seed}: rotor 4 FPT {:?} EOL {:?} [{:?}, {:?}] vs {t4}{}; rotors 1-3 healthy {h}; vehicle {:?} [{:?}, {:?}] vs {:?}",
            r4.first_prediction_time,
            r4.eol.median,
            r4.eol.lower,
            r4.eol.upper,
            if ok { "" } else { " MISS" },
            p.vehicle.eol.median,
            p.vehicle.eol.lower,
            p.vehicle.eol.upper,
            truth.vehicle_eol
        );
    }
    println!(
        "quadcopter at flight 39 (90 %): rotor 4 {covered}/{seeds} covered, rotors 1-3 healthy {healthy_ok}/{seeds}, vehicle {vehicle_cov}/{seeds} covered"
    );
}

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let t = std::time::Instant::now();
    motor_study(
        "reaction wheel, trend change at 430, at 599",
        "examples/reaction_wheel_scenario.json",
        &[Method::Mcmc, Method::Skpf],
        seeds,
    );
    motor_study(
        "reaction wheel ALT, change at 500, at 657",
        "examples/reaction_wheel_alt_scenario.json",
        &[Method::Skpf, Method::Mcmc],
        seeds,
    );
    quad_study(seeds);
    println!("wall time {:.1} s", t.elapsed().as_secs_f64());
}
