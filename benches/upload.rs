//! Upload throughput over loopback against the real server (REST, JSON, 600-sample cycles of
//! the paper's case 3), and the upload → fresh live RUL latency of a motor with
//! `auto_prognosis`. A plain `harness = false` main that prints its figures:
//!
//! ```text
//! cargo bench --bench upload
//! UPLOAD_BENCH_CYCLES=20000 UPLOAD_BENCH_CONCURRENCY=16 UPLOAD_BENCH_MOTORS=16 cargo bench --bench upload
//! ```
//!
//! Every request is a new cycle (the EKF runs on each and the samples are stored); motors are
//! uploaded to in parallel, cycles of one motor are serialised by the server.

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use motor_phm::server::{ServeArgs, spawn};
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn body(cycle: u32, d: &CycleData) -> Vec<u8> {
    serde_json::to_vec(&json!({"cycle": cycle, "dt": d.dt, "voltage": d.voltage, "current": d.current, "speed": d.speed})).unwrap()
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

async fn create_motor(http: &reqwest::Client, base: &str, extra: Value) -> i64 {
    let mut doc: Value =
        serde_json::from_str(include_str!("../tests/data/case3_motor.json")).unwrap();
    for (k, v) in extra.as_object().unwrap() {
        doc[k] = v.clone();
    }
    let resp = http
        .post(format!("{base}/v1/motors"))
        .json(&doc)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 201);
    resp.json::<Value>().await.unwrap()["motor_id"]
        .as_i64()
        .unwrap()
}

fn main() {
    // `cargo bench` passes `--bench`; there is nothing to filter.
    let total = env("UPLOAD_BENCH_CYCLES", 10_000);
    let concurrency = env("UPLOAD_BENCH_CONCURRENCY", 8);
    let motors = env("UPLOAD_BENCH_MOTORS", 16);
    let live_cycles = env("UPLOAD_BENCH_LIVE_CYCLES", 200);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let dir = tempfile::tempdir().unwrap();
        let mut args = ServeArgs::ephemeral(format!("sqlite://{}", dir.path().join("bench.db").display()));
        args.db_max_connections = 8;
        args.insecure_no_auth = true; // measures the API, not the token check
        let server = spawn(args).await.unwrap();
        let base = format!("http://{}", server.http_addr);
        let http = reqwest::Client::builder().pool_max_idle_per_host(concurrency).build().unwrap();

        let sims: Vec<CycleData> = simulate_cycles(
            &MotorParams::PAPER_SIMULATION,
            &paper_case(3),
            &CycleConfig::paper_simulation(),
            Integrator::Euler,
            NoiseStd::default(),
            1,
            100,
        )
        .into_iter()
        .map(|c| CycleData::from_trajectory(&c.data))
        .collect();
        assert_eq!(sims[0].speed.len(), 600);
        let mut ids = Vec::new();
        for _ in 0..motors {
            ids.push(create_motor(&http, &base, json!({})).await);
        }
        // Requests pre-serialised: the figure is the server's, not the client's JSON encoder.
        let requests: Vec<(i64, Vec<u8>)> = (0..total)
            .map(|k| {
                let motor = ids[k % motors];
                let cycle = (k / motors) as u32;
                (motor, body(cycle, &sims[cycle as usize % sims.len()]))
            })
            .collect();
        let bytes = requests[0].1.len();
        let queue = Arc::new(std::sync::Mutex::new(requests.into_iter()));

        let start = Instant::now();
        let mut tasks = Vec::new();
        for _ in 0..concurrency {
            let queue = queue.clone();
            let http = http.clone();
            let base = base.clone();
            tasks.push(tokio::spawn(async move {
                let mut lat = Vec::new();
                loop {
                    let next = queue.lock().unwrap().next();
                    let Some((motor, body)) = next else { break };
                    let t = Instant::now();
                    let resp = http
                        .post(format!("{base}/v1/motors/{motor}/cycles"))
                        .header("content-type", "application/json")
                        .body(body)
                        .send()
                        .await
                        .unwrap();
                    assert_eq!(resp.status().as_u16(), 201);
                    let _ = resp.bytes().await.unwrap();
                    lat.push(t.elapsed());
                }
                lat
            }));
        }
        let mut lat = Vec::new();
        for t in tasks {
            lat.extend(t.await.unwrap());
        }
        let elapsed = start.elapsed();
        lat.sort();
        println!(
            "upload: {total} cycles of 600 samples ({bytes} B JSON each) over loopback, {motors} motors, {concurrency} concurrent clients, {} cores",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        );
        println!(
            "upload: {:.0} cycles/s, latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            total as f64 / elapsed.as_secs_f64(),
            percentile(&lat, 0.5).as_secs_f64() * 1e3,
            percentile(&lat, 0.99).as_secs_f64() * 1e3,
            lat.last().unwrap().as_secs_f64() * 1e3
        );

        // Live RUL: one motor with a persisted particle filter, cycles uploaded in order.
        let live = create_motor(&http, &base, json!({"auto_prognosis": {"method": "pf", "samples": 2000}})).await;
        let mut lat = Vec::new();
        for k in 0..live_cycles {
            let d = &sims[k % sims.len()];
            let t = Instant::now();
            let resp = http.post(format!("{base}/v1/motors/{live}/cycles")).json(&serde_json::from_slice::<Value>(&body(k as u32, d)).unwrap()).send().await.unwrap();
            assert_eq!(resp.status().as_u16(), 201);
            let v: Value = resp.json().await.unwrap();
            if k >= 3 {
                assert!(v["rul"]["computed_at_cycle"].as_u64() == Some(k as u64));
                lat.push(t.elapsed());
            }
        }
        lat.sort();
        println!(
            "live RUL: upload -> fresh RUL (PF, 2000 particles, {} uploads): p50 {:.2} ms, p99 {:.2} ms",
            lat.len(),
            percentile(&lat, 0.5).as_secs_f64() * 1e3,
            percentile(&lat, 0.99).as_secs_f64() * 1e3
        );
        server.shutdown().await.unwrap();
    });
}
