//! Crash test (issue 7): the real binary, 4 concurrent uploading clients, 20 seeded SIGKILLs at
//! random points, a restart on the same database each time. Afterwards every acknowledged
//! cycle is present once with an identical estimate, no batch is partly stored, the prognosis
//! job killed mid-run finished exactly once, and a job that keeps crashing its worker (the
//! debug-build fault hook `MOTOR_PHM_FAULT_ABORT_IN_JOB`, see `src/app/jobs.rs`) fails with a
//! reason after `--job-max-attempts`.

mod service_common;

use serde_json::{Value, json};
use service_common::*;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const KILLS: usize = 20;

struct Served {
    child: Child,
    http: String,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn serve(db: &Path, max_attempts: &str, extra_env: &[(&str, &str)]) -> Served {
    try_serve(db, max_attempts, extra_env).expect("the server logs its address within 30 s")
}

/// `None` when the process died before it logged its address.
fn try_serve(db: &Path, max_attempts: &str, extra_env: &[(&str, &str)]) -> Option<Served> {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motor-phm"));
    c.env("NO_COLOR", "1")
        .env("RUST_LOG", "motor_phm=info")
        .args([
            "serve",
            "--insecure-no-auth",
            "--http-addr",
            "127.0.0.1:0",
            "--grpc-addr",
            "127.0.0.1:0",
            "--job-max-attempts",
            max_attempts,
            "--database-url",
        ])
        .arg(format!("sqlite://{}", db.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    for (k, v) in extra_env {
        c.env(k, v);
    }
    let mut child = c.spawn().unwrap();
    let out = child.stdout.take().unwrap();
    let mut served = Served {
        child,
        http: String::new(),
    };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            if tx.send(line.unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(30).saturating_sub(start.elapsed()))
            .ok()?;
        if let Some(a) = line
            .split_whitespace()
            .find_map(|w| w.strip_prefix("http_addr="))
        {
            served.http = format!("http://{a}");
            return Some(served);
        }
    }
}

/// SplitMix64: the seeded schedule of batches and kill times.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

#[derive(Clone, Default)]
struct Ledger {
    /// (motor, cycle) → acknowledged estimate (health and performance).
    acked: BTreeMap<(i64, u64), Value>,
    /// Batches sent whose answer never came (killed mid-request): all or nothing.
    unknown: Vec<(i64, Vec<u64>)>,
}

fn essence(item: &Value) -> Value {
    json!({"health": item["health"], "performance": item["performance"]})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn twenty_sigkills_during_uploads_lose_nothing_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let cycles = Arc::new(case3_cycles(400));
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(20))
        .build()
        .unwrap();
    let ledger = Arc::new(Mutex::new(Ledger::default()));
    let mut rng = Rng(7);

    let mut motors = Vec::new();
    let mut job_id = None;
    let mut next_cycle = [0u64; 4];
    for kill in 0..KILLS {
        let s = serve(&db, "1000", &[]);
        if motors.is_empty() {
            for _ in 0..4 {
                let r = http
                    .post(format!("{}/v1/motors", s.http))
                    .json(&motor_doc(json!({})))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status(), 201);
                motors.push(
                    r.json::<Value>().await.unwrap()["motor_id"]
                        .as_i64()
                        .unwrap(),
                );
            }
        }
        // The prognosis is started once enough cycles exist; kills then hit it mid-run.
        if job_id.is_none() && kill == 3 {
            let r = http
                .post(format!("{}/v1/motors/{}/prognoses", s.http, motors[0]))
                .json(&json!({"method": "mcmc", "samples": 100000, "seed": 5}))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 202);
            job_id = r.json::<Value>().await.unwrap()["job_id"].as_i64();
        }
        let mut clients = Vec::new();
        for (k, &m) in motors.iter().enumerate() {
            let base = s.http.clone();
            let http = http.clone();
            let cycles = cycles.clone();
            let ledger = ledger.clone();
            let start_cycle = next_cycle[k];
            let batch_sizes: Vec<u64> = (0..40).map(|_| 1 + rng.below(3)).collect();
            clients.push(tokio::spawn(async move {
                let mut c = start_cycle;
                for n in batch_sizes {
                    let batch: Vec<u64> = (c..c + n).filter(|x| *x < 400).collect();
                    if batch.is_empty() {
                        break;
                    }
                    let body: Vec<Value> = batch
                        .iter()
                        .map(|x| {
                            let (cy, d) = &cycles[*x as usize];
                            cycle_json(*cy, d)
                        })
                        .collect();
                    let r = http
                        .post(format!("{base}/v1/motors/{m}/cycles"))
                        .json(&Value::Array(body))
                        .send()
                        .await;
                    let answer = match r {
                        Ok(r) if r.status().is_success() => r.json::<Value>().await.ok(),
                        Ok(r) => panic!("upload answered {}", r.status()),
                        Err(_) => None,
                    };
                    let mut l = ledger.lock().unwrap();
                    match answer {
                        Some(v) => {
                            for item in v["cycles"].as_array().expect("batch answer") {
                                let cy = item["cycle"].as_u64().unwrap();
                                let e = essence(item);
                                if let Some(old) = l.acked.get(&(m, cy)) {
                                    assert_eq!(old, &e, "re-upload answers the stored estimate");
                                }
                                l.acked.insert((m, cy), e);
                            }
                        }
                        None => {
                            l.unknown.push((m, batch.clone()));
                            return c; // the server is gone
                        }
                    }
                    c += n;
                }
                c
            }));
        }
        // SIGKILL at a seeded random point.
        tokio::time::sleep(Duration::from_millis(50 + rng.below(400))).await;
        drop(s);
        for (k, c) in clients.into_iter().enumerate() {
            // Resume from the first cycle not acknowledged (re-sending what may have landed).
            next_cycle[k] = c.await.unwrap().min(399);
        }
    }

    // Restart and check.
    let s = serve(&db, "1000", &[]);
    let l = ledger.lock().unwrap().clone();
    let mut stored: BTreeMap<(i64, u64), Value> = BTreeMap::new();
    for &m in &motors {
        let r: Value = http
            .get(format!("{}/v1/motors/{m}/estimates?limit=1000", s.http))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let items = r["items"].as_array().unwrap();
        let unique: BTreeSet<u64> = items.iter().map(|i| i["cycle"].as_u64().unwrap()).collect();
        assert_eq!(unique.len(), items.len(), "a cycle stored twice");
        for i in items {
            stored.insert((m, i["cycle"].as_u64().unwrap()), essence(i));
        }
    }
    let mut lost = 0;
    for (k, e) in &l.acked {
        match stored.get(k) {
            Some(s) => assert_eq!(s, e, "cycle {k:?}: the stored estimate differs"),
            None => lost += 1,
        }
    }
    for (m, batch) in &l.unknown {
        let present = batch
            .iter()
            .filter(|c| stored.contains_key(&(*m, **c)))
            .count();
        let acked = batch
            .iter()
            .filter(|c| l.acked.contains_key(&(*m, **c)))
            .count();
        assert!(
            present == 0 || present == batch.len() || acked > 0,
            "motor {m}: batch {batch:?} partly stored ({present} of {})",
            batch.len()
        );
    }
    eprintln!(
        "crash test: {KILLS} SIGKILLs, {} acknowledged cycles, {lost} lost, {} batches in flight at a kill",
        l.acked.len(),
        l.unknown.len()
    );
    assert_eq!(lost, 0);
    assert!(
        l.acked.len() > 100,
        "the test uploaded too little to prove anything"
    );

    // The job killed mid-run finishes exactly once.
    let job_id = job_id.unwrap();
    let start = Instant::now();
    let job = loop {
        let j: Value = http
            .get(format!("{}/v1/jobs/{job_id}", s.http))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap()) {
            break j;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "{j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    eprintln!(
        "crash test: prognosis job {} after {} attempts",
        job["status"], job["attempts"]
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    let jobs: Value = http
        .get(format!("{}/v1/motors/{}/prognoses", s.http, motors[0]))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(jobs["items"].as_array().map(Vec::len), Some(1), "{jobs}");
    drop(s);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_keeps_crashing_the_worker_fails_with_a_reason() {
    if !cfg!(debug_assertions) {
        eprintln!("the fault hook exists in debug builds only");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let http = reqwest::Client::new();
    let s = serve(&db, "3", &[]);
    let r = http
        .post(format!("{}/v1/motors", s.http))
        .json(&motor_doc(json!({"name": "crash-me"})))
        .send()
        .await
        .unwrap();
    let m = r.json::<Value>().await.unwrap()["motor_id"]
        .as_i64()
        .unwrap();
    let csv = motor_phm::codec::csv::write_cycles_csv(case3_cycles(5).iter().map(|(c, d)| (*c, d)));
    let r = http
        .post(format!("{}/v1/motors/{m}/cycles", s.http))
        .header("content-type", "text/csv")
        .body(csv)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    drop(s);
    let mut starts = 0;
    let mut job_id = None;
    loop {
        starts += 1;
        assert!(starts < 10, "the job never gave up");
        let Some(mut s) = try_serve(&db, "3", &[("MOTOR_PHM_FAULT_ABORT_IN_JOB", "crash-me")])
        else {
            continue; // the recovered job was claimed and aborted the process at startup
        };
        if job_id.is_none() {
            let r = http
                .post(format!("{}/v1/motors/{m}/prognoses", s.http))
                .json(&json!({"method": "pf", "samples": 200}))
                .send()
                .await
                .unwrap();
            job_id = r.json::<Value>().await.unwrap()["job_id"].as_i64();
        }
        let id = job_id.unwrap();
        // Either the worker aborts the process, or the job is already failed.
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(status) = s.child.try_wait().unwrap() {
                assert!(!status.success(), "the fault hook aborts");
                break;
            }
            if let Ok(r) = http.get(format!("{}/v1/jobs/{id}", s.http)).send().await
                && let Ok(j) = r.json::<Value>().await
                && j["status"] == "failed"
            {
                let err = j["error"].as_str().unwrap();
                eprintln!("crash loop: failed after {starts} starts: {err}");
                assert!(err.contains("3 times"), "{j}");
                return;
            }
            assert!(Instant::now() < deadline, "neither aborted nor failed");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
