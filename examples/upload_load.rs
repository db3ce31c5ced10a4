//! Upload load generator for `N` server replicas on one database (README "Scaling out").
//!
//! Starts `--replicas N` processes of a release `motor-phm` binary (`--bin`, e.g. the static
//! one `.ci/run` builds) on one database, each on its own 127.0.0.1 ports, then uploads
//! `--cycles` new 600-sample cycles of the paper's case 3 (REST JSON, pre-serialised) from
//! `--concurrency` clients spread round robin over the replicas, to `--motors` motors, and
//! prints cycles/s and latency percentiles. Every request is a new cycle: the EKF runs and
//! the samples are stored. A first `--warmup` cycles (same clients, same motors) is not
//! timed. While the timed phase runs, the 1-minute load average (`/proc/loadavg`, what
//! `uptime` prints) is sampled twice a second; its largest value is reported.
//!
//! Two modes:
//! - `--database-url URL [--replicas N]`: one configuration (`sqlite:PATH` for one server, a
//!   PostgreSQL URL for one or several replicas);
//! - `--compare-postgres ADMIN_URL`: the README table in one run, same client settings for
//!   every row: SQLite with 1 server (a fresh file in a temporary directory), then PostgreSQL
//!   with 1 replica and with 3 replicas, each on a fresh database created (and dropped at the
//!   end) through the admin URL.
//!
//! ```text
//! cargo run --example upload_load -- --bin target/x86_64-unknown-linux-gnu/release/motor-phm \
//!     --compare-postgres postgres://postgres@127.0.0.1:5432/postgres
//! ```

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn num(name: &str, default: usize) -> usize {
    arg(name).map_or(default, |v| {
        v.parse()
            .unwrap_or_else(|_| panic!("{name} takes a number, got {v:?}"))
    })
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
fn start(bin: &str, db: &str, i: usize, pool: usize) -> (Replica, String) {
    let http = free_port();
    let mut child = Command::new(bin)
        .args(["serve", "--insecure-no-auth", "--database-url", db])
        .args(["--http-addr", &format!("127.0.0.1:{http}")])
        .args(["--grpc-addr", &format!("127.0.0.1:{}", free_port())])
        .args(["--replica-id", &format!("load-{i}")])
        .args(["--rate-limit-per-second", "0"])
        .args(["--db-max-connections", &pool.to_string()])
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
    let mut serving = false;
    for line in lines.by_ref() {
        let line = line.unwrap_or_default();
        if line.contains("motor-phm serving") {
            serving = true;
            break;
        }
        assert!(Instant::now() < deadline, "replica {i} did not start");
    }
    assert!(serving, "replica {i} exited before serving");
    std::thread::spawn(move || for _ in lines {});
    (Replica(child), format!("http://127.0.0.1:{http}"))
}

/// Client settings shared by every configuration of a run.
#[derive(Clone, Copy)]
struct Load {
    cycles: usize,
    warmup: usize,
    concurrency: usize,
    motors: usize,
}

struct Outcome {
    cycles_per_s: f64,
    p50_ms: f64,
    p99_ms: f64,
    load_max: f64,
}

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The simulated case-3 cycles every request body is made from.
fn sims() -> Vec<CycleData> {
    simulate_cycles(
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
    .collect()
}

/// Sends `requests` from `concurrency` clients (client `i` talks to `bases[i % n]`); returns
/// the wall time and every latency.
async fn drive(
    http: &reqwest::Client,
    bases: &[String],
    requests: Vec<(i64, Vec<u8>)>,
    concurrency: usize,
) -> (Duration, Vec<Duration>) {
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
                let status = r.status().as_u16();
                let text = r.text().await.unwrap();
                assert_eq!(status, 201, "{base} motor {motor}: {text}");
                lat.push(t.elapsed());
            }
            lat
        }));
    }
    let mut lat = Vec::new();
    for t in tasks {
        lat.extend(t.await.unwrap());
    }
    (start.elapsed(), lat)
}

/// One configuration: `replicas` servers on `db`, the load through all of them.
fn measure(
    rt: &tokio::runtime::Runtime,
    bin: &str,
    db: &str,
    replicas: usize,
    load: Load,
) -> Outcome {
    let started: Vec<(Replica, String)> = (0..replicas).map(|i| start(bin, db, i, 8)).collect();
    let bases: Vec<String> = started.iter().map(|(_, b)| b.clone()).collect();
    let sims = sims();
    let outcome = rt.block_on(async {
        let http = reqwest::Client::builder()
            .pool_max_idle_per_host(load.concurrency)
            .build()
            .unwrap();
        let doc: Value =
            serde_json::from_str(include_str!("../tests/data/case3_motor.json")).unwrap();
        let mut ids = Vec::new();
        for _ in 0..load.motors {
            let r = http
                .post(format!("{}/v1/motors", bases[0]))
                .json(&doc)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), 201);
            ids.push(
                r.json::<Value>().await.unwrap()["motor_id"]
                    .as_i64()
                    .unwrap(),
            );
        }
        let mut requests: Vec<(i64, Vec<u8>)> = (0..load.warmup + load.cycles)
            .map(|k| {
                let cycle = (k / load.motors) as u32;
                let d = &sims[cycle as usize % sims.len()];
                let body = json!({"cycle": cycle, "dt": d.dt, "voltage": d.voltage,
                                  "current": d.current, "speed": d.speed});
                (ids[k % load.motors], serde_json::to_vec(&body).unwrap())
            })
            .collect();
        let timed = requests.split_off(load.warmup);
        drive(&http, &bases, requests, load.concurrency).await;
        let stop = Arc::new(AtomicBool::new(false));
        let sampler = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut max = loadavg();
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(500));
                    max = max.max(loadavg());
                }
                max
            })
        };
        let (elapsed, mut lat) = drive(&http, &bases, timed, load.concurrency).await;
        stop.store(true, Ordering::Relaxed);
        let load_max = sampler.join().unwrap();
        lat.sort();
        let p = |q: f64| lat[((lat.len() as f64 - 1.0) * q).round() as usize].as_secs_f64() * 1e3;
        Outcome {
            cycles_per_s: load.cycles as f64 / elapsed.as_secs_f64(),
            p50_ms: p(0.5),
            p99_ms: p(0.99),
            load_max,
        }
    });
    drop(started);
    outcome
}

/// Creates (or drops, with `drop = true`) database `name` through the admin URL.
fn pg_admin(rt: &tokio::runtime::Runtime, admin: &str, name: &str, drop: bool) {
    use sqlx::Connection;
    rt.block_on(async {
        let mut c = sqlx::PgConnection::connect(admin)
            .await
            .unwrap_or_else(|e| panic!("connecting to {admin}: {e}"));
        let sql = if drop {
            format!("drop database if exists \"{name}\" with (force)")
        } else {
            format!("create database \"{name}\"")
        };
        sqlx::query(sqlx::AssertSqlSafe(sql))
            .execute(&mut c)
            .await
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        c.close().await.unwrap();
    });
}

fn main() {
    let bin = arg("--bin").expect("--bin PATH of a release motor-phm");
    let load = Load {
        cycles: num("--cycles", 6000),
        warmup: num("--warmup", 600),
        concurrency: num("--concurrency", 12),
        motors: num("--motors", 24),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let settings = format!(
        "{} timed cycles (after {} untimed), {} motors, {} clients",
        load.cycles, load.warmup, load.motors, load.concurrency
    );
    let row = |what: &str, o: &Outcome| {
        println!(
            "| {what} | {:.0} | {:.2} | {:.2} | {:.2} |",
            o.cycles_per_s, o.p50_ms, o.p99_ms, o.load_max
        );
    };
    let header = || {
        println!("{settings}; load = largest 1-minute load average during the timed phase");
        println!("| configuration | cycles/s | p50 ms | p99 ms | load |");
        println!("|---|---|---|---|---|");
    };
    if let Some(admin) = arg("--compare-postgres") {
        let dir = tempfile::tempdir().unwrap();
        let sqlite = format!("sqlite:{}", dir.path().join("load.db").display());
        let base = match admin.rsplit_once('/') {
            Some((base, _)) => base.to_owned(),
            None => panic!("--compare-postgres {admin:?} has no database path"),
        };
        let names: Vec<String> = (1..=2)
            .map(|k| format!("upload_load_{}_{k}", std::process::id()))
            .collect();
        for n in &names {
            pg_admin(&rt, &admin, n, false);
        }
        let one = measure(&rt, &bin, &sqlite, 1, load);
        let pg1 = measure(&rt, &bin, &format!("{base}/{}", names[0]), 1, load);
        let pg3 = measure(&rt, &bin, &format!("{base}/{}", names[1]), 3, load);
        for n in &names {
            pg_admin(&rt, &admin, n, true);
        }
        header();
        row("SQLite, 1 server", &one);
        row("PostgreSQL, 1 replica", &pg1);
        row("PostgreSQL, 3 replicas", &pg3);
    } else {
        let db = arg("--database-url").expect("--database-url URL or --compare-postgres ADMIN_URL");
        let replicas = num("--replicas", 1);
        let o = measure(&rt, &bin, &db, replicas, load);
        header();
        let backend = db.split(':').next().unwrap_or("?");
        row(&format!("{backend}, {replicas} replica(s)"), &o);
    }
}
