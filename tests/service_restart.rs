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

    let a = Harness::start(args_for(&db)).await;
    let m = a
        .create_motor(json!({"fleet": "rig", "create_fleet": true}))
        .await;
    let (s, b) = a.upload_csv(m, &cycles).await;
    assert_eq!(s, 201, "{b}");
    // Enough samples that the fit is still running when the server stops.
    let (s, created) = a
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"samples": 60000, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{created}");
    let job_id = created["job_id"].as_i64().unwrap();
    let start = Instant::now();
    loop {
        let (_, job) = a.get(&format!("/v1/jobs/{job_id}")).await;
        if job["status"] == "running" && job["progress"].as_f64().unwrap() > 0.0 {
            break;
        }
        assert_ne!(
            job["status"], "succeeded",
            "the fit finished before the restart; the test proves nothing"
        );
        assert!(start.elapsed() < Duration::from_secs(120), "{job}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Graceful shutdown: the running fit is stopped and put back in the queue.
    a.server.shutdown().await.unwrap();

    {
        let (status, attempts) = service_common::db_text_i64(
            &db,
            "select status, attempts from job where job_id = $1",
            &[service_common::Bind::I(job_id)],
        )
        .await;
        assert_eq!((status.as_str(), attempts), ("queued", 1));
    }

    let b = Harness::start(args_for(&db)).await;
    let job = b.wait_job(job_id, Duration::from_secs(900)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["attempts"].as_i64(),
        Some(2),
        "rerun once after the restart: {job}"
    );
    let eol = job["result"]["system"]["eol"]["median"].as_f64().unwrap();
    assert!((eol - 364.0).abs() <= 6.0, "system EOL {eol}");
    // Nothing lost: every cycle and estimate is still there, the motor too.
    let (_, page) = b.get(&format!("/v1/motors/{m}/estimates?limit=1000")).await;
    assert_eq!(page["items"].as_array().unwrap().len(), 110);
    let (s, rul) = b.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!((s, rul["job_id"].as_i64()), (200, Some(job_id)), "{rul}");
    // And the job is not run again by a third start.
    b.server.shutdown().await.unwrap();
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
