//! Issue 7, items 3 and 5: motor documents outside physically meaningful ranges or with more
//! samples per cycle than the configured limit are refused; job work is bounded by
//! configuration (sample-steps per job, wall time); a cancel answered 200 always ends
//! `cancelled`, a late one answers 409.

mod service_common;

use motor_phm::store::{JobStatus, NewMotor, RulDoc, Store};
use serde_json::json;
use service_common::*;
use std::time::Duration;

/// A test document as its own summary (a full report decodes into its summary too).
fn rul_doc(v: &serde_json::Value, lower: f64) -> RulDoc<'_> {
    RulDoc {
        result: v,
        summary: v,
        lower,
        current: 1.0,
        threshold: 0.0,
        eol_median: None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn motor_documents_outside_physical_ranges_or_sample_limits_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let model = |k: &str, v: f64| {
        let mut m: serde_json::Value = motor_doc(json!({}))["model"].clone();
        m[k] = json!(v);
        json!({ "model": m })
    };
    for (k, v) in [
        ("inductance", 4.9e-324),
        ("inductance", 1e300),
        ("resistance", 1e-300),
        ("inertia", 1e200),
        ("torque_constant", 1e12),
        ("load_torque", -1.0),
    ] {
        let (s, b) = h.post("/v1/motors", &motor_doc(model(k, v))).await;
        let field = format!("model.{k}");
        assert_error(s, &b, 400, "invalid_input", Some(&field));
        assert!(
            b["error"]["message"].as_str().unwrap().contains('['),
            "the range is named: {b}"
        );
    }
    // dt outside [1e-7, 100] s.
    for dt in [1e-300, 1e300] {
        let doc = motor_doc(json!({"cycle": {"dt": dt, "duration": 3.0,
            "voltage": {"kind": "constant", "level": 10.0}}}));
        let (s, b) = h.post("/v1/motors", &doc).await;
        assert_error(s, &b, 400, "invalid_input", Some("cycle.dt"));
    }
    // The CPU-exhaustion motor: 10^7 samples per cycle against the 10^6 limit.
    let doc = motor_doc(json!({"cycle": {"dt": 1e-6, "duration": 10.0,
        "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}}, "integrator": "exact"}));
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_error(s, &b, 400, "invalid_input", Some("cycle.duration"));
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.contains("10000000") && msg.contains("1000000"), "{msg}");
    // Absurd voltage.
    let doc = motor_doc(json!({"cycle": {"dt": 0.005, "duration": 3.0,
        "voltage": {"kind": "constant", "level": 1e300}}}));
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_error(s, &b, 400, "invalid_input", Some("cycle.voltage"));
    // Nothing was created.
    let (s, b) = h.get("/v1/motors").await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(b["items"].as_array().unwrap().len(), 0, "{b}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_work_and_wall_time_are_bounded_by_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.max_job_work = 600 * 100_000;
    args.job_timeout_secs = 0.05;
    args.max_samples_per_cycle = 1000;
    let h = Harness::start(args).await;
    // The cycle limit is the configured one.
    let doc = motor_doc(json!({"cycle": {"dt": 0.001, "duration": 3.0,
        "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}}}));
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_error(s, &b, 400, "invalid_input", Some("cycle.duration"));
    // A live filter whose step exceeds the work limit (10^5 particles × 1000 samples).
    let long_cycle = json!({"dt": 0.005, "duration": 5.0,
        "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}});
    let (s, b) = h
        .post(
            "/v1/motors",
            &motor_doc(
                json!({"cycle": long_cycle, "auto_prognosis": {"method": "pf", "samples": 100000}}),
            ),
        )
        .await;
    assert_error(s, &b, 413, "too_large", None);
    // A prognosis whose work exceeds the limit: 10^5 samples × 1000 samples per cycle.
    let long = h.create_motor(json!({"cycle": long_cycle})).await;
    let (s, b) = h
        .post(
            &format!("/v1/motors/{long}/prognoses"),
            &json!({"samples": 100000}),
        )
        .await;
    assert_error(s, &b, 413, "too_large", None);
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("100000") && msg.contains("1000 samples per cycle"),
        "{msg}"
    );

    let m = h.create_motor(json!({})).await;
    let (s, b) = h.upload_csv(m, &case3_cycles(300)).await;
    assert_eq!(s, 201, "{b}");
    let path = format!("/v1/motors/{m}/prognoses");
    // Within the work limit but not within 50 ms of wall time: 10⁵ MCMC draws over 300 cycles
    // (the likelihood is linear in the cycles) take about a second in a debug build.
    let (s, b) = h
        .post(
            &path,
            &json!({"samples": 100000, "method": "mcmc", "seed": 3}),
        )
        .await;
    assert_eq!(s, 202, "{b}");
    let job = h
        .wait_job(b["job_id"].as_i64().unwrap(), Duration::from_secs(60))
        .await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(
        job["error"]
            .as_str()
            .unwrap()
            .contains("wall-time limit of 0.05 s"),
        "{job}"
    );
    h.server.shutdown().await.unwrap();
}

#[tokio::test]
async fn an_accepted_cancel_always_ends_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let s = Store::open(&service_common::database_url(&dir.path().join("s.db")), 4)
        .await
        .unwrap();
    let m = s
        .insert_motor(&NewMotor {
            tenant: "default".into(),
            fleet_id: None,
            create_fleet: false,
            name: "m".into(),
            spec: json!({}),
            labels: Default::default(),
            auto_prognosis: None,
        })
        .await
        .unwrap()
        .motor_id;
    let report = json!({"current_cycle": 9, "system": {"eol": {"median": 20, "lower": 18, "upper": 22}, "rul": {"median": 11, "lower": 9, "upper": 13}}});

    // Cancel while running, then the fit finishes: the result is refused, the job is cancelled.
    s.create_job(m, &json!({}), 10).await.unwrap();
    let job = s.claim_next_job().await.unwrap().unwrap();
    let after_cancel = s.cancel_job(job.job_id).await.unwrap().unwrap();
    assert!(after_cancel.cancel_requested);
    assert!(
        !s.succeed_job(&job, &json!({}), 9, rul_doc(&report, 9.0))
            .await
            .unwrap()
    );
    s.finish_job(
        job.job_id,
        JobStatus::Cancelled,
        Some("cancelled by request"),
    )
    .await
    .unwrap();
    assert_eq!(
        s.get_job(job.job_id).await.unwrap().unwrap().status,
        JobStatus::Cancelled
    );
    assert!(s.get_rul(m).await.unwrap().is_none(), "no result published");

    // Cancel while running, then the fit fails: cancelled as well.
    s.create_job(m, &json!({}), 10).await.unwrap();
    let job = s.claim_next_job().await.unwrap().unwrap();
    s.cancel_job(job.job_id).await.unwrap();
    s.finish_job(job.job_id, JobStatus::Failed, Some("boom"))
        .await
        .unwrap();
    let j = s.get_job(job.job_id).await.unwrap().unwrap();
    assert_eq!(j.status, JobStatus::Cancelled, "{j:?}");

    // A cancel after the finish changes nothing (the app answers 409).
    s.create_job(m, &json!({}), 10).await.unwrap();
    let job = s.claim_next_job().await.unwrap().unwrap();
    assert!(
        s.succeed_job(&job, &json!({}), 9, rul_doc(&report, 9.0))
            .await
            .unwrap()
    );
    let j = s.cancel_job(job.job_id).await.unwrap().unwrap();
    assert_eq!(j.status, JobStatus::Succeeded);
    assert!(!j.cancel_requested, "a late cancel leaves no flag behind");

    // A job that keeps dying with its process fails after the attempt limit.
    let doomed = s.create_job(m, &json!({}), 10).await.unwrap();
    for attempt in 1..=3 {
        let j = s.claim_next_job().await.unwrap().unwrap();
        assert_eq!((j.job_id, j.attempts), (doomed.job_id, attempt));
        // The process dies here; the next start recovers.
        s.recover_jobs(3).await.unwrap();
    }
    let j = s.get_job(doomed.job_id).await.unwrap().unwrap();
    assert_eq!(j.status, JobStatus::Failed, "{j:?}");
    assert!(j.error.as_deref().unwrap().contains("3 times"), "{j:?}");
    // Graceful shutdowns' re-queues are not interruptions.
    let j2 = s.create_job(m, &json!({}), 10).await.unwrap();
    for _ in 0..5 {
        s.claim_next_job().await.unwrap().unwrap();
        s.requeue_job(j2.job_id).await.unwrap();
    }
    s.claim_next_job().await.unwrap().unwrap();
    s.recover_jobs(3).await.unwrap();
    let j = s.get_job(j2.job_id).await.unwrap().unwrap();
    assert_eq!((j.status, j.attempts), (JobStatus::Queued, 6), "{j:?}");
}
