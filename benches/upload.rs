//! Service load generator over loopback against the real server (600-sample cycles of the
//! paper's case 3). A plain `harness = false` main that prints its figures, in phases:
//!
//! - `http`: JSON cycle upload over HTTP, one cycle per request, `CONCURRENCY` clients over
//!   `MOTORS` motors (cycles/s, latency p50/p99);
//! - `size`: database size per stored cycle after the `http` phase, against the raw f64
//!   payload (3 channels × 600 samples × 8 B);
//! - `grpc`: client-streaming gRPC upload (`UploadCycles`), one stream of `GRPC_BATCH` cycles of
//!   one motor per call, `CONCURRENCY` streams in flight (cycles/s, per-stream p50/p99);
//! - `live`: upload → fresh live RUL of a motor with `auto_prognosis` (PF, 2,000 particles);
//! - `fleet`: `GET /v1/rul` (summary view, default limit 100, then limit 1000) over a fleet of
//!   `FLEET` motors with prognoses: the motors are created over HTTP, one real MCMC prognosis job
//!   (10⁴ samples) runs on a case-3 motor, and its `rul` row is copied to every other motor with
//!   one SQL statement (10⁴ real fits would take minutes; the query reads the same rows).
//!
//! ```text
//! cargo bench --bench upload
//! UPLOAD_BENCH_PHASES=http,size UPLOAD_BENCH_CYCLES=20000 cargo bench --bench upload
//! ```
//! Knobs (env): `UPLOAD_BENCH_PHASES` (default all), `UPLOAD_BENCH_CYCLES` (10⁴),
//! `UPLOAD_BENCH_CONCURRENCY` (8), `UPLOAD_BENCH_MOTORS` (16), `UPLOAD_BENCH_GRPC_BATCH` (50),
//! `UPLOAD_BENCH_LIVE_CYCLES` (200), `UPLOAD_BENCH_FLEET` (10⁴), `UPLOAD_BENCH_QUERIES` (200),
//! `UPLOAD_BENCH_DURABILITY=full` (fsync per group commit), `UPLOAD_BENCH_LATENCIES=path` (the
//! HTTP phase's requests as a TSV of when each was sent and how long it took, both in ms).
//!
//! Every upload is a new cycle (the EKF runs on each and the samples are stored); motors are
//! uploaded to in parallel, cycles of one motor are serialised by the server.

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use motor_phm::grpc::pb;
use motor_phm::server::{ServeArgs, spawn};
use serde_json::{Value, json};
use sqlx::Connection as _;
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

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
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

/// Bytes the database holds (pages in use, WAL included, as a reader sees it).
async fn db_bytes(url: &str) -> i64 {
    let mut c = sqlx::SqliteConnection::connect(url).await.unwrap();
    let pages: i64 = sqlx::query_scalar(
        "select page_count - freelist_count from pragma_page_count(), pragma_freelist_count()",
    )
    .fetch_one(&mut c)
    .await
    .unwrap();
    let size: i64 = sqlx::query_scalar("select page_size from pragma_page_size()")
        .fetch_one(&mut c)
        .await
        .unwrap();
    pages * size
}

fn main() {
    // `cargo bench` passes `--bench`; there is nothing to filter.
    let phases = std::env::var("UPLOAD_BENCH_PHASES")
        .unwrap_or_else(|_| "http,size,grpc,live,fleet".to_owned());
    let on = |p: &str| phases.split(',').any(|q| q.trim() == p);
    eprintln!("phases: {phases}");
    let total = env("UPLOAD_BENCH_CYCLES", 10_000);
    let concurrency = env("UPLOAD_BENCH_CONCURRENCY", 8);
    let motors = env("UPLOAD_BENCH_MOTORS", 16);
    let grpc_batch = env("UPLOAD_BENCH_GRPC_BATCH", 50).max(1);
    let live_cycles = env("UPLOAD_BENCH_LIVE_CYCLES", 200);
    let fleet = env("UPLOAD_BENCH_FLEET", 10_000);
    let queries = env("UPLOAD_BENCH_QUERIES", 200);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("bench.db").display());
        let mut args = ServeArgs::ephemeral(url.clone());
        args.db_max_connections = 8;
        args.insecure_no_auth = true; // measures the API, not the token check
        // UPLOAD_BENCH_DURABILITY=full measures fsync per (group) commit.
        if std::env::var("UPLOAD_BENCH_DURABILITY").is_ok_and(|v| v == "full") {
            args.durability = motor_phm::store::Durability::Full;
        }
        eprintln!("durability: {:?}", args.durability);
        let server = spawn(args).await.unwrap();
        let base = format!("http://{}", server.http_addr);
        let grpc_url = format!("http://{}", server.grpc_addr);
        let http = reqwest::Client::builder().pool_max_idle_per_host(concurrency).build().unwrap();
        let cores = std::thread::available_parallelism().map_or(0, |n| n.get());

        let sims: Vec<CycleData> = simulate_cycles(
            &MotorParams::PAPER_SIMULATION,
            &paper_case(3),
            &CycleConfig::paper_simulation(),
            Integrator::Euler,
            NoiseStd::default(),
            1,
            110,
        )
        .into_iter()
        .map(|c| CycleData::from_trajectory(&c.data))
        .collect();
        assert_eq!(sims[0].speed.len(), 600);

        if on("http") {
            let mut ids = Vec::new();
            for _ in 0..motors {
                ids.push(create_motor(&http, &base, json!({})).await);
            }
            let size_before = db_bytes(&url).await;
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
                        lat.push((t - start, t.elapsed()));
                    }
                    lat
                }));
            }
            let mut sent = Vec::new();
            for t in tasks {
                sent.extend(t.await.unwrap());
            }
            let elapsed = start.elapsed();
            if let Ok(path) = std::env::var("UPLOAD_BENCH_LATENCIES") {
                sent.sort();
                let rows: String = sent
                    .iter()
                    .map(|(at, took)| format!("{:.3}\t{:.3}\n", ms(*at), ms(*took)))
                    .collect();
                std::fs::write(&path, format!("sent_ms\tlatency_ms\n{rows}")).unwrap();
            }
            let mut lat: Vec<Duration> = sent.into_iter().map(|(_, took)| took).collect();
            lat.sort();
            println!(
                "upload: {total} cycles of 600 samples ({bytes} B JSON each) over loopback, {motors} motors, {concurrency} concurrent clients, {cores} cores"
            );
            println!(
                "upload: {:.0} cycles/s, latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                total as f64 / elapsed.as_secs_f64(),
                ms(percentile(&lat, 0.5)),
                ms(percentile(&lat, 0.99)),
                ms(*lat.last().unwrap())
            );
            if on("size") {
                let grown = db_bytes(&url).await - size_before;
                let raw = total as f64 * 600.0 * 3.0 * 8.0;
                println!(
                    "size: {total} cycles grew the database by {:.1} MB = {:.0} B per cycle; raw f64 payload {:.1} MB ({:.0} B per cycle): {:.3}x",
                    grown as f64 / 1e6,
                    grown as f64 / total as f64,
                    raw / 1e6,
                    raw / total as f64,
                    grown as f64 / raw
                );
            }
        }

        if on("grpc") {
            let mut ids = Vec::new();
            for _ in 0..motors {
                ids.push(create_motor(&http, &base, json!({})).await);
            }
            let channel = tonic::transport::Endpoint::from_shared(grpc_url.clone())
                .unwrap()
                .connect()
                .await
                .unwrap();
            // One message list per stream: `grpc_batch` consecutive cycles of one motor.
            let per_motor = total.div_ceil(motors);
            let mut streams: Vec<Vec<pb::UploadCyclesRequest>> = Vec::new();
            for (m, id) in ids.iter().enumerate() {
                let n = per_motor.min(total.saturating_sub(m * per_motor));
                for chunk_start in (0..n).step_by(grpc_batch) {
                    streams.push(
                        (chunk_start..(chunk_start + grpc_batch).min(n))
                            .map(|k| {
                                let d = &sims[k % sims.len()];
                                pb::UploadCyclesRequest {
                                    motor_id: *id,
                                    cycle: k as u32,
                                    dt: d.dt,
                                    voltage: d.voltage.clone(),
                                    current: d.current.clone(),
                                    speed: d.speed.clone(),
                                }
                            })
                            .collect(),
                    );
                }
            }
            // Streams of different motors interleaved, so the clients work on different motors.
            let n_streams = streams.len();
            let mut order: Vec<Vec<pb::UploadCyclesRequest>> = Vec::with_capacity(n_streams);
            let per = n_streams.div_ceil(motors);
            let mut by_motor: Vec<std::collections::VecDeque<_>> =
                (0..motors).map(|_| std::collections::VecDeque::new()).collect();
            for (i, s) in streams.into_iter().enumerate() {
                by_motor[(i / per).min(motors - 1)].push_back(s);
            }
            while order.len() < n_streams {
                for q in &mut by_motor {
                    if let Some(s) = q.pop_front() {
                        order.push(s);
                    }
                }
            }
            let sent: usize = order.iter().map(Vec::len).sum();
            let queue = Arc::new(std::sync::Mutex::new(order.into_iter()));
            let start = Instant::now();
            let mut tasks = Vec::new();
            for _ in 0..concurrency {
                let queue = queue.clone();
                let mut client = pb::motor_phm_client::MotorPhmClient::new(channel.clone())
                    .max_decoding_message_size(64 << 20)
                    .max_encoding_message_size(64 << 20);
                tasks.push(tokio::spawn(async move {
                    let mut lat = Vec::new();
                    loop {
                        let next = queue.lock().unwrap().next();
                        let Some(msgs) = next else { break };
                        let n = msgs.len();
                        let t = Instant::now();
                        let resp = client
                            .upload_cycles(tokio_stream::iter(msgs))
                            .await
                            .unwrap()
                            .into_inner();
                        assert_eq!(resp.created as usize, n);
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
                "grpc: {sent} cycles of 600 samples in {} client streams of {grpc_batch} cycles, {motors} motors, {concurrency} streams in flight, {cores} cores",
                lat.len()
            );
            println!(
                "grpc: {:.0} cycles/s, per-stream latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                sent as f64 / elapsed.as_secs_f64(),
                ms(percentile(&lat, 0.5)),
                ms(percentile(&lat, 0.99)),
                ms(*lat.last().unwrap())
            );
        }

        if on("live") {
            // Live RUL: one motor with a persisted particle filter, cycles uploaded in order.
            let live = create_motor(&http, &base, json!({"auto_prognosis": {"method": "pf", "samples": 2000}})).await;
            // Requests pre-serialised, as in the `http` phase: the figure is the server's, not
            // the client's JSON encoder (≈ 0.1-0.2 ms a request, README round 9).
            let bodies: Vec<Vec<u8>> =
                (0..live_cycles).map(|k| body(k as u32, &sims[k % sims.len()])).collect();
            let mut lat = Vec::new();
            for (k, b) in bodies.into_iter().enumerate() {
                let t = Instant::now();
                let resp = http.post(format!("{base}/v1/motors/{live}/cycles")).header("content-type", "application/json").body(b).send().await.unwrap();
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
                ms(percentile(&lat, 0.5)),
                ms(percentile(&lat, 0.99))
            );
        }

        if on("fleet") {
            // The source prognosis: a real MCMC job (10⁴ samples) on case 3, cycles 0..=109.
            let src = create_motor(&http, &base, json!({})).await;
            for (k, d) in sims.iter().enumerate() {
                let resp = http.post(format!("{base}/v1/motors/{src}/cycles")).header("content-type", "application/json").body(body(k as u32, d)).send().await.unwrap();
                assert_eq!(resp.status().as_u16(), 201);
            }
            let t = Instant::now();
            let resp = http.post(format!("{base}/v1/motors/{src}/prognoses")).json(&json!({"seed": 1})).send().await.unwrap();
            assert_eq!(resp.status().as_u16(), 202);
            let job_id = resp.json::<Value>().await.unwrap()["job_id"].as_i64().unwrap();
            loop {
                let job: Value = http.get(format!("{base}/v1/jobs/{job_id}")).send().await.unwrap().json().await.unwrap();
                match job["status"].as_str() {
                    Some("succeeded") => break,
                    Some("queued" | "running") => tokio::time::sleep(Duration::from_millis(20)).await,
                    other => panic!("job {other:?}: {job}"),
                }
            }
            let job_ms = ms(t.elapsed());
            // The fleet's motors, created over HTTP by `concurrency` clients.
            let t = Instant::now();
            let created = Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let mut tasks = Vec::new();
            for _ in 0..concurrency {
                let (http, base, created) = (http.clone(), base.clone(), created.clone());
                tasks.push(tokio::spawn(async move {
                    while created.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < fleet - 1 {
                        create_motor(&http, &base, json!({})).await;
                    }
                }));
            }
            for t in tasks {
                t.await.unwrap();
            }
            let create_s = t.elapsed().as_secs_f64();
            let mut c = sqlx::SqliteConnection::connect(&url).await.unwrap();
            let copied = sqlx::query(
                "insert or replace into rul (motor_id, source, job_id, current_cycle, system_rul_lower, result) \
                 select m.motor_id, r.source, r.job_id, r.current_cycle, r.system_rul_lower, r.result \
                 from motor m join rul r on r.motor_id = ?1 where m.motor_id > ?1",
            )
            .bind(src)
            .execute(&mut c)
            .await
            .unwrap()
            .rows_affected();
            // And its summary, which the fleet views read (`rul_summary`).
            sqlx::query(
                "insert or replace into rul_summary (motor_id, current_cycle, summary) \
                 select m.motor_id, s.current_cycle, s.summary \
                 from motor m join rul_summary s on s.motor_id = ?1 where m.motor_id > ?1",
            )
            .bind(src)
            .execute(&mut c)
            .await
            .unwrap();
            // And the numbers the ranking reads (`rul_rank`).
            sqlx::query(
                "insert or replace into rul_rank (motor_id, current_cycle, lower, s_current, s_threshold, eol_median) \
                 select m.motor_id, k.current_cycle, k.lower, k.s_current, k.s_threshold, k.eol_median \
                 from motor m join rul_rank k on k.motor_id = ?1 where m.motor_id > ?1",
            )
            .bind(src)
            .execute(&mut c)
            .await
            .unwrap();
            drop(c);
            let doc_bytes = http.get(format!("{base}/v1/motors/{src}/rul")).send().await.unwrap().bytes().await.unwrap().len();
            println!(
                "fleet: {} motors with a prognosis (one MCMC job {job_ms:.0} ms, {fleet} motors created over HTTP in {create_s:.1} s, the rul row ({doc_bytes} B as served) copied to {copied})",
                copied + 1
            );
            // Then the same queries with the summaries gone: every motor's prognosis read as a
            // row written before `rul_summary` existed, i.e. the full document parsed per motor
            // (what every fleet query did before the summary table), for the ratio in one run.
            for legacy in [false, true] {
                if legacy {
                    let mut c = sqlx::SqliteConnection::connect(&url).await.unwrap();
                    sqlx::query("delete from rul_summary").execute(&mut c).await.unwrap();
                    sqlx::query("delete from rul_rank").execute(&mut c).await.unwrap();
                }
                let what = if legacy { "full documents (no rul_summary or rul_rank rows)" } else { "summaries" };
                for limit in [100, 1000] {
                    let mut lat = Vec::new();
                    let n = if legacy { queries.min(20) } else { queries };
                    for _ in 0..n {
                        let t = Instant::now();
                        let resp = http.get(format!("{base}/v1/rul?limit={limit}")).send().await.unwrap();
                        assert_eq!(resp.status().as_u16(), 200);
                        let v: Value = resp.json().await.unwrap();
                        assert_eq!(v["items"].as_array().unwrap().len(), limit);
                        lat.push(t.elapsed());
                    }
                    lat.sort();
                    println!(
                        "fleet: GET /v1/rul?limit={limit} (summary view, first page), reading {what} x{n}: p50 {:.1} ms, p99 {:.1} ms",
                        ms(percentile(&lat, 0.5)),
                        ms(percentile(&lat, 0.99))
                    );
                }
                // Keyset paging: the pages after the first, following `next`.
                let mut lat = Vec::new();
                let mut link = Some("/v1/rul?limit=100".to_owned());
                let mut rows = 0;
                while let Some(l) = link.take() {
                    let t = Instant::now();
                    let v: Value = http.get(format!("{base}{l}")).send().await.unwrap().json().await.unwrap();
                    lat.push(t.elapsed());
                    rows += v["items"].as_array().unwrap().len();
                    link = v["next"].as_str().map(str::to_owned).filter(|_| lat.len() < if legacy { 5 } else { 100 });
                }
                lat.sort();
                println!(
                    "fleet: GET /v1/rul?limit=100 following `next` for {} pages ({rows} rows), reading {what}: p50 {:.1} ms, p99 {:.1} ms",
                    lat.len(),
                    ms(percentile(&lat, 0.5)),
                    ms(percentile(&lat, 0.99))
                );
            }
        }
        server.shutdown().await.unwrap();
    });
}
