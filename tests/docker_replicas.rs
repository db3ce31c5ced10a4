//! Three replicas from the `FROM scratch` image on one PostgreSQL database (the test cluster
//! on 127.0.0.1, every container on the host network with its listeners on 127.0.0.1). A
//! client uploads through all three while one replica is `docker kill`ed in the middle of a
//! prognosis job and later restarted. Afterwards every acknowledged cycle is stored once,
//! every job finished once (the killed replica's job re-queued after its lease expired and
//! finished elsewhere), and the three replicas give the same RUL answer.
//!
//! Gated like `tests/docker.rs` (a Docker engine and `MOTOR_PHM_STATIC_BIN`; required when
//! `MOTOR_PHM_REQUIRE_DOCKER=1`), and it needs the test PostgreSQL (`MOTOR_PHM_TEST_POSTGRES`,
//! required when `MOTOR_PHM_REQUIRE_DOCKER=1` or `MOTOR_PHM_REQUIRE_POSTGRES=1`): `.ci/run`
//! provides both, so it runs wherever `tests/docker.rs` runs.

mod docker_common;
mod service_common;

use docker_common::{Scope, Server, docker_ok, gate};
use serde_json::{Value, json};
use service_common::{MOTOR_JSON, case3_cycles, cycle_json, fresh_postgres};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

const LEASE_SECS: u64 = 3;

async fn send(req: reqwest::RequestBuilder) -> Result<(u16, Value), reqwest::Error> {
    let r = req.send().await?;
    let status = r.status().as_u16();
    let text = r.text().await?;
    Ok((status, serde_json::from_str(&text).unwrap_or(Value::Null)))
}

/// The job's row as the database holds it: (status, claimed_by, attempts).
async fn job_row(db: &str, job_id: i64) -> (String, Option<String>, i64) {
    use sqlx::Connection;
    let mut c = sqlx::PgConnection::connect(db).await.unwrap();
    let row = sqlx::query_as("select status, claimed_by, attempts from job where job_id = $1")
        .bind(job_id)
        .fetch_one(&mut c)
        .await
        .unwrap();
    c.close().await.unwrap();
    row
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_replicas_survive_a_killed_replica_mid_job() {
    let Some(bin) = gate("docker_replicas::three_replicas") else {
        return;
    };
    let Some(db) = fresh_postgres("docker") else {
        // Where the container tests are required, so is this one: no silent skip for want of
        // the cluster (`source .ci/postgres.sh && start_postgres` provides it).
        assert!(
            std::env::var("MOTOR_PHM_REQUIRE_DOCKER").as_deref() != Ok("1"),
            "docker_replicas: MOTOR_PHM_REQUIRE_DOCKER=1 but there is no test PostgreSQL \
             (MOTOR_PHM_TEST_POSTGRES)"
        );
        eprintln!("SKIPPED docker_replicas: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    assert!(
        db.contains("@127.0.0.1:"),
        "PostgreSQL must be on loopback: {db}"
    );
    let (scope, image) = Scope::with_image(&bin, "motor-phm-replicas");
    let database = format!("DATABASE_URL={db}");
    let lease = format!("JOB_LEASE_SECS={LEASE_SECS}");
    let replicas: Vec<Server> = (0..3)
        .map(|i| {
            let id = format!("REPLICA_ID=replica-{i}");
            Server::run(
                &scope,
                &image,
                &format!("motor-phm-replica{i}"),
                None,
                &[
                    &database,
                    &id,
                    &lease,
                    "INSECURE_NO_AUTH=true",
                    "MAX_CONCURRENT_JOBS=1",
                    "SHUTDOWN_GRACE_SECS=5",
                ],
            )
        })
        .collect();
    for r in &replicas {
        r.wait_healthy(Duration::from_secs(60));
    }
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap();
    let (st, created) = send(
        http.post(replicas[0].http("/v1/motors"))
            .header("content-type", "application/json")
            .body(MOTOR_JSON),
    )
    .await
    .unwrap();
    assert_eq!(st, 201, "{created}");
    let m = created["motor_id"].as_i64().unwrap();

    // Uploader: cycles 0..110 one at a time, round robin over the replicas; a cycle whose
    // upload was not acknowledged (the replica is down) is retried on the next replica.
    let cycles = case3_cycles(110);
    let urls: Vec<String> = replicas
        .iter()
        .map(|r| r.http(&format!("/v1/motors/{m}/cycles")))
        .collect();
    let uploader = {
        let http = http.clone();
        let cycles = cycles.clone();
        tokio::spawn(async move {
            let mut acked: BTreeMap<u32, usize> = BTreeMap::new();
            let mut next = 0usize;
            for (c, d) in &cycles[..100] {
                let body = cycle_json(*c, d);
                loop {
                    let replica = next % 3;
                    next += 1;
                    match send(http.post(&urls[replica]).json(&body)).await {
                        Ok((201 | 200, _)) => {
                            *acked.entry(*c).or_default() += 1;
                            break;
                        }
                        Ok((st, b)) => panic!("cycle {c} on replica {replica}: {st} {b}"),
                        Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                    }
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            acked
        })
    };

    // Wait for some history, then queue jobs through replica 1 until one runs there.
    let start = Instant::now();
    loop {
        let (_, page) =
            send(http.get(replicas[0].http(&format!("/v1/motors/{m}/estimates?limit=1000"))))
                .await
                .unwrap();
        if page["items"].as_array().is_some_and(|a| a.len() >= 40) {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "uploads stalled"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let mut jobs = Vec::new();
    let victim = loop {
        let (st, job) = send(
            http.post(replicas[1].http(&format!("/v1/motors/{m}/prognoses")))
                .json(
                    &json!({"method": "mcmc", "samples": 100000, "seed": 11, "current_cycle": 39}),
                ),
        )
        .await
        .unwrap();
        assert_eq!(st, 202, "{job}");
        let id = job["job_id"].as_i64().unwrap();
        jobs.push(id);
        let seen = Instant::now();
        let mut on_1 = false;
        while seen.elapsed() < Duration::from_secs(10) {
            let (status, by, _) = job_row(&db, id).await;
            if status == "running" && by.as_deref() == Some("replica-1") {
                on_1 = true;
                break;
            }
            if status != "queued" && status != "running" {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        if on_1 {
            break id;
        }
        assert!(jobs.len() < 10, "no job ran on replica 1: {jobs:?}");
    };
    docker_ok(&["kill", &replicas[1].name]);
    let killed_at = Instant::now();
    // More jobs while replica 1 is down, through the survivors.
    for (i, r) in [&replicas[0], &replicas[2]].into_iter().enumerate() {
        let (st, job) = send(
            http.post(r.http(&format!("/v1/motors/{m}/prognoses")))
                .json(
                    &json!({"method": "pf", "samples": 2000, "seed": 20 + i, "current_cycle": 39}),
                ),
        )
        .await
        .unwrap();
        assert_eq!(st, 202, "{job}");
        jobs.push(job["job_id"].as_i64().unwrap());
    }

    // The killed replica's job is taken over once its lease expired.
    let takeover = Instant::now();
    loop {
        let (status, by, attempts) = job_row(&db, victim).await;
        if attempts >= 2 {
            eprintln!(
                "job {victim}: replica-1 killed, taken over by {by:?} ({status}) {:?} later",
                killed_at.elapsed()
            );
            assert!(
                by.as_deref() != Some("replica-1") || status != "running",
                "{status} {by:?}"
            );
            break;
        }
        assert!(
            takeover.elapsed() < Duration::from_secs(60),
            "job {victim} not taken over: {status} {by:?} {attempts}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        killed_at.elapsed() >= Duration::from_secs(LEASE_SECS) * 2 / 3 - Duration::from_millis(200),
        "taken over before its lease expired"
    );

    // Replica 1 comes back (same REPLICA_ID) while uploads go on.
    docker_ok(&["start", &replicas[1].name]);
    replicas[1].wait_healthy(Duration::from_secs(60));
    let acked = uploader.await.unwrap();
    assert_eq!(acked.len(), 100);
    assert!(acked.values().all(|&n| n == 1));
    // The last cycles through the restarted replica.
    for (c, d) in &cycles[100..] {
        let (st, b) = send(
            http.post(replicas[1].http(&format!("/v1/motors/{m}/cycles")))
                .json(&cycle_json(*c, d)),
        )
        .await
        .unwrap();
        assert_eq!(st, 201, "{b}");
    }

    // Every job finishes, once: the victim on its second attempt, the others on their first.
    let mut results = BTreeMap::new();
    for &j in &jobs {
        let start = Instant::now();
        let job = loop {
            let (_, job) = send(http.get(replicas[2].http(&format!("/v1/jobs/{j}"))))
                .await
                .unwrap();
            if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap_or(""))
            {
                break job;
            }
            assert!(start.elapsed() < Duration::from_secs(600), "job {j}: {job}");
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        assert_eq!(job["status"], "succeeded", "{job}");
        // Replica 1 runs one job at a time (MAX_CONCURRENT_JOBS=1), so the victim is the only
        // job the kill interrupted.
        let want_attempts = if j == victim { 2 } else { 1 };
        assert_eq!(job["attempts"], want_attempts, "{job}");
        results.insert(j, job["result"].clone());
    }

    // Every acknowledged cycle is stored once, and all replicas answer the same.
    let mut rul_answers = BTreeSet::new();
    for r in &replicas {
        let (st, page) = send(http.get(r.http(&format!("/v1/motors/{m}/estimates?limit=1000"))))
            .await
            .unwrap();
        assert_eq!(st, 200, "{page}");
        let stored: Vec<u64> = page["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["cycle"].as_u64().unwrap())
            .collect();
        assert_eq!(
            stored,
            (0..110).collect::<Vec<u64>>(),
            "each cycle once, in order"
        );
        for (&j, result) in &results {
            let (_, job) = send(http.get(r.http(&format!("/v1/jobs/{j}"))))
                .await
                .unwrap();
            assert_eq!(&job["result"], result, "job {j} on {}", r.name);
        }
        let (st, rul) = send(http.get(r.http(&format!("/v1/motors/{m}/rul"))))
            .await
            .unwrap();
        assert_eq!(st, 200, "{rul}");
        rul_answers.insert(rul.to_string());
    }
    assert_eq!(rul_answers.len(), 1, "replicas disagree: {rul_answers:?}");
    eprintln!(
        "{} cycles acknowledged once each, {} jobs succeeded once, one RUL answer ({:?} after the first 40 cycles)",
        acked.len() + 10,
        jobs.len(),
        start.elapsed()
    );
    drop(scope);
}
