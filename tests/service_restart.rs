//! Durability of jobs: a server restarted on the same database mid-job finishes the job,
//! exactly once, with nothing lost; a job left `running` by a crash is re-queued at startup.

mod service_common;

use serde_json::json;
use service_common::*;
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_mid_job_finishes_the_job_without_loss() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let cycles = case3_cycles(110);

    let mut a = Harness::start(args_for(&db)).await;
    let m = a
        .create_motor(json!({"fleet": "rig", "create_fleet": true}))
        .await;
    let (s, b) = a.upload_csv(m, &cycles).await;
    assert_eq!(s, 201, "{b}");
    // Graceful shutdown while fits run: a stopped fit goes back to the queue and runs again,
    // once, at the next start. A fit can end between the moment it is seen running and the
    // moment the shutdown reaches it (a 60,000-sample fit takes a few tenths of a second on a
    // fast machine), so a drill queues three (two workers) and reads afterwards which were
    // stopped: `queued` with one attempt. A drill that stopped none is repeated, at most three
    // times.
    let mut stopped_job = None;
    let mut drill_jobs = Vec::new();
    for drill in 0..3i64 {
        let mut jobs = Vec::new();
        for k in 0..3 {
            let (s, created) = a
                .post(
                    &format!("/v1/motors/{m}/prognoses"),
                    &json!({"samples": 60000, "seed": 1 + 3 * drill + k}),
                )
                .await;
            assert_eq!(s, 202, "{created}");
            jobs.push(created["job_id"].as_i64().unwrap());
        }
        let start = Instant::now();
        'running: loop {
            for &j in &jobs {
                let (_, job) = a.get(&format!("/v1/jobs/{j}")).await;
                if job["status"] == "running" && job["progress"].as_f64().unwrap() > 0.0 {
                    break 'running;
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "no fit of {jobs:?} runs"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        a.server.shutdown().await.unwrap();

        let mut stopped = Vec::new();
        for &j in &jobs {
            let (status, attempts) = service_common::db_text_i64(
                &db,
                "select status, attempts from job where job_id = $1",
                &[service_common::Bind::I(j)],
            )
            .await;
            match (status.as_str(), attempts) {
                ("queued", 1) => stopped.push(j),
                ("succeeded", 1) | ("queued", 0) => {}
                other => panic!("job {j} after the shutdown: {other:?}"),
            }
        }

        a = Harness::start(args_for(&db)).await;
        for &j in &jobs {
            let job = a.wait_job(j, Duration::from_secs(900)).await;
            assert_eq!(job["status"], "succeeded", "{job}");
            let want = if stopped.contains(&j) { 2 } else { 1 };
            assert_eq!(
                job["attempts"].as_i64(),
                Some(want),
                "a stopped fit reruns once, the others run once: {job}"
            );
            let eol = job["result"]["system"]["eol"]["median"].as_f64().unwrap();
            assert!((eol - 364.0).abs() <= 6.0, "system EOL {eol}");
        }
        drill_jobs.extend(jobs);
        if let Some(&j) = stopped.first() {
            stopped_job = Some(j);
            break;
        }
    }
    let job_id = stopped_job.expect("in three drills the shutdown never stopped a running fit");
    // Nothing lost: every cycle and estimate is still there, the motor too.
    let (_, page) = a.get(&format!("/v1/motors/{m}/estimates?limit=1000")).await;
    assert_eq!(page["items"].as_array().unwrap().len(), 110);
    let (s, rul) = a.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(s, 200, "{rul}");
    let rul_job = rul["job_id"].as_i64().unwrap();
    assert!(drill_jobs.contains(&rul_job), "{rul}");
    // And the job is not run again by a third start.
    a.server.shutdown().await.unwrap();
    let c = Harness::start(args_for(&db)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, job) = c.get(&format!("/v1/jobs/{job_id}")).await;
    assert_eq!(
        (job["status"].as_str(), job["attempts"].as_i64()),
        (Some("succeeded"), Some(2))
    );
    c.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_left_running_by_a_crash_is_requeued_and_cancel_survives_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let cycles = case3_cycles(40);
    let a = Harness::start(args_for(&db)).await;
    let m = a.create_motor(json!({})).await;
    a.upload_csv(m, &cycles).await;
    a.server.shutdown().await.unwrap();

    // Simulate a crash: two rows claimed by a process that died, one of them with a cancel
    // request that the dead worker never saw.
    let params = r#"{"method":"pf","samples":500,"seed":4,"interval":0.95,"current_cycle":null}"#;
    let crashed = db_i64(
        &db,
        "insert into job (motor_id, kind, status, params, attempts, started_at) values ($1, 'prognosis', 'running', $2, 1, 'x') returning job_id",
        &[Bind::I(m), Bind::S(params)],
    )
    .await;
    let cancelled = db_i64(
        &db,
        "insert into job (motor_id, kind, status, params, attempts, cancel_requested) values ($1, 'prognosis', 'running', $2, 1, true) returning job_id",
        &[Bind::I(m), Bind::S(params)],
    )
    .await;

    let b = Harness::start(args_for(&db)).await;
    let job = b.wait_job(crashed, Duration::from_secs(300)).await;
    assert_eq!(
        (job["status"].as_str(), job["attempts"].as_i64()),
        (Some("succeeded"), Some(2)),
        "{job}"
    );
    let (_, job) = b.get(&format!("/v1/jobs/{cancelled}")).await;
    assert_eq!(job["status"], "cancelled", "{job}");

    // Cancelling a queued or running job over REST.
    let (_, created) = b
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"samples": 50000}),
        )
        .await;
    let id = created["job_id"].as_i64().unwrap();
    let (s, j) = b.post(&format!("/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!(s, 200, "{j}");
    let job = b.wait_job(id, Duration::from_secs(120)).await;
    assert_eq!(job["status"], "cancelled", "{job}");
    let (s, e) = b.post(&format!("/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_error(s, &e, 409, "conflict", None);
    b.server.shutdown().await.unwrap();
}
