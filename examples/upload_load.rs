//! Upload load generator for `N` server replicas on one database (README "Scaling out").
//!
//! Starts `--replicas N` processes of a release `motor-phm` binary (`--bin`, e.g. the static
//! one `.ci/run` builds) on one database (`--database-url`: a PostgreSQL URL for several
//! replicas, or `sqlite:PATH` for one), each on its own 127.0.0.1 ports, then uploads
//! `--cycles` new 600-sample cycles of the paper's case 3 (REST JSON, pre-serialised) from
//! `--concurrency` clients spread round robin over the replicas, to `--motors` motors, and
//! prints cycles/s and latency percentiles. Every request is a new cycle: the EKF runs and
//! the samples are stored.
//!
//! ```text
//! cargo run --example upload_load -- --bin target/x86_64-unknown-linux-gnu/release/motor-phm \
//!     --database-url postgres://postgres@127.0.0.1:5432/load --replicas 3
//! ```

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn num(name: &str, default: usize) -> usize {
    arg(name).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Replica(Child);

impl Drop for Replica {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts one replica and waits until it logs that it serves.
fn start(bin: &str, db: &str, i: usize, workers: usize) -> (Replica, String) {
    let http = free_port();
    let mut child = Command::new(bin)
        .args(["serve", "--insecure-no-auth", "--database-url", db])
        .args(["--http-addr", &format!("127.0.0.1:{http}")])
        .args(["--grpc-addr", &format!("127.0.0.1:{}", free_port())])
        .args(["--replica-id", &format!("load-{i}")])
        .args(["--rate-limit-per-second", "0"])
        .args(["--db-max-connections", &workers.to_string()])
        .env("RUST_LOG", "motor_phm=warn,motor_phm::server=info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the motor-phm binary starts");
    // Log lines go to stdout; stderr is drained.
    let err = child.stderr.take().unwrap();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || for _ in BufReader::new(err).lines() {});
    let mut lines = BufReader::new(out).lines();
    let deadline = Instant::now() + Duration::from_secs(60);
    for line in lines.by_ref() {
        let line = line.unwrap_or_default();
        if line.contains("motor-phm serving") {
            break;
        }
        assert!(Instant::now() < deadline, "replica {i} did not start");
    }
    std::thread::spawn(move || for _ in lines {});
    (Replica(child), format!("http://127.0.0.1:{http}"))
}

fn main() {
    let bin = arg("--bin").expect("--bin PATH of a release motor-phm");
    let db = arg("--database-url").expect("--database-url URL");
    let replicas = num("--replicas", 1);
    let total = num("--cycles", 5000);
    let concurrency = num("--concurrency", 16);
    let motors = num("--motors", 16);
    let started: Vec<(Replica, String)> = (0..replicas).map(|i| start(&bin, &db, i, 8)).collect();
    let bases: Vec<String> = started.iter().map(|(_, b)| b.clone()).collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let http = reqwest::Client::builder()
            .pool_max_idle_per_host(concurrency)
            .build()
            .unwrap();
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
        let doc: Value = serde_json::from_str(include_str!("../tests/data/case3_motor.json")).unwrap();
        let mut ids = Vec::new();
        for _ in 0..motors {
            let r = http.post(format!("{}/v1/motors", bases[0])).json(&doc).send().await.unwrap();
            assert_eq!(r.status().as_u16(), 201);
            ids.push(r.json::<Value>().await.unwrap()["motor_id"].as_i64().unwrap());
        }
        let requests: Vec<(i64, Vec<u8>)> = (0..total)
            .map(|k| {
                let cycle = (k / motors) as u32;
                let d = &sims[cycle as usize % sims.len()];
                let body = json!({"cycle": cycle, "dt": d.dt, "voltage": d.voltage, "current": d.current, "speed": d.speed});
                (ids[k % motors], serde_json::to_vec(&body).unwrap())
            })
            .collect();
        let queue = Arc::new(std::sync::Mutex::new(requests.into_iter()));
        let start = Instant::now();
        let mut tasks = Vec::new();
        for client in 0..concurrency {
            let (queue, http) = (queue.clone(), http.clone());
            let base = bases[client % bases.len()].clone();
            tasks.push(tokio::spawn(async move {
                let mut lat = Vec::new();
                loop {
                    let next = queue.lock().unwrap().next();
                    let Some((motor, body)) = next else { break };
                    let t = Instant::now();
                    let r = http
                        .post(format!("{base}/v1/motors/{motor}/cycles"))
                        .header("content-type", "application/json")
                        .body(body)
                        .send()
                        .await
                        .unwrap();
                    assert_eq!(r.status().as_u16(), 201);
                    let _ = r.bytes().await.unwrap();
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
        let p = |q: f64| lat[((lat.len() as f64 - 1.0) * q).round() as usize].as_secs_f64() * 1e3;
        println!(
            "{} replica(s) on {}: {total} cycles, {motors} motors, {concurrency} clients: {:.0} cycles/s, p50 {:.2} ms, p99 {:.2} ms",
            replicas,
            db.split("://").next().unwrap_or("?"),
            total as f64 / elapsed.as_secs_f64(),
            p(0.5),
            p(0.99)
        );
    });
    drop(started);
}
