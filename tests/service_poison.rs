//! Issue 7, item 1: one accepted cycle must never break its motor. The poisoning cycle
//! (dt 1e-4, 15001 samples of 10 V with zero current and speed on the case-3 motor), extreme
//! sample periods and a cycle too short to reach the estimate time are rejected before
//! anything is stored, on REST and gRPC; a stored row that cannot be read (from an older
//! version, or a damaged file) is skipped by the estimates reader instead of failing the page.

mod service_common;

use serde_json::{Value, json};
use service_common::*;
use std::time::Duration;
use tonic::Code;

/// The poisoning cycle.
fn poison_body(dt: f64, n: usize) -> Value {
    json!({"cycle": 0, "dt": dt, "voltage": vec![10.0; n], "current": vec![0.0; n], "speed": vec![0.0; n]})
}

fn poison_msg(motor_id: i64, dt: f64, n: usize) -> motor_phm::grpc::pb::UploadCyclesRequest {
    motor_phm::grpc::pb::UploadCyclesRequest {
        motor_id,
        cycle: 0,
        dt,
        voltage: vec![10.0; n],
        current: vec![0.0; n],
        speed: vec![0.0; n],
    }
}

/// After the bad uploads the motor still works: estimates page, re-upload, prognosis.
async fn motor_still_works(h: &Harness, m: i64) {
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(s, 200, "{b}");
    let cycles = case3_cycles(12);
    let (s, b) = h.upload_csv(m, &cycles).await;
    assert!(s == 201 || s == 200, "{s} {b}");
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(b["items"].as_array().unwrap().len(), 12, "{b}");
    for it in b["items"].as_array().unwrap() {
        assert!(
            it["performance"].as_f64().is_some_and(f64::is_finite),
            "{it}"
        );
    }
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "pf", "samples": 200, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{b}");
    let job = h
        .wait_job(b["job_id"].as_i64().unwrap(), Duration::from_secs(120))
        .await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let mut c = h.grpc().await;
    let page = c
        .list_estimates(motor_phm::grpc::pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 100,
            ..Default::default()
        })
        .await
        .expect("gRPC ListEstimates answers");
    assert_eq!(page.into_inner().estimates.len(), 12);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_poisoning_cycle_is_rejected_and_the_motor_keeps_working() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({})).await;
    let path = format!("/v1/motors/{m}/cycles");

    // The motor samples at 5 ms: a 0.1 ms cycle is a different rate, named with both values.
    let (s, b) = h.post(&path, &poison_body(1e-4, 15001)).await;
    assert_error(s, &b, 400, "invalid_input", Some("dt"));
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.contains("0.0001") && msg.contains("0.005"), "{msg}");
    // Twice: nothing was stored, so the second answer is the same rejection, not a 500.
    let (s, b) = h.post(&path, &poison_body(1e-4, 15001)).await;
    assert_error(s, &b, 400, "invalid_input", Some("dt"));

    // gRPC: the same rule, from the same app layer.
    let mut c = h.grpc().await;
    let err = c
        .upload_cycles(tokio_stream::iter(vec![poison_msg(m, 1e-4, 15001)]))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument, "{err:?}");
    assert!(err.message().contains("0.005"), "{err:?}");

    motor_still_works(&h, m).await;
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cycle_with_a_non_finite_estimate_is_infeasible_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    // A motor that accepts other rates: the poisoning cycle then reaches the estimator.
    let cycle: Value = json!({"dt": 0.005, "duration": 3.0, "accept_other_rates": true,
        "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}});
    let m = h.create_motor(json!({"cycle": cycle})).await;
    let path = format!("/v1/motors/{m}/cycles");

    let (s, b) = h.post(&path, &poison_body(1e-4, 15001)).await;
    assert_error(s, &b, 422, "infeasible", None);
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.contains("not finite"), "{msg}");
    let (s, b) = h.post(&path, &poison_body(1e-4, 15001)).await;
    assert_error(s, &b, 422, "infeasible", None);

    let mut c = h.grpc().await;
    let err = c
        .upload_cycles(tokio_stream::iter(vec![poison_msg(m, 1e-4, 15001)]))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition, "{err:?}");

    // Extreme sample periods, even on a motor that accepts other rates.
    for dt in [1e-300, 1e300] {
        let (s, b) = h.post(&path, &poison_body(dt, 2)).await;
        assert_error(s, &b, 400, "invalid_input", Some("dt"));
        let err = c
            .upload_cycles(tokio_stream::iter(vec![poison_msg(m, dt, 2)]))
            .await
            .unwrap_err();
        assert_eq!(err.code(), Code::InvalidArgument, "dt {dt}: {err:?}");
    }

    motor_still_works(&h, m).await;
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cycle_too_short_to_reach_the_estimate_time_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({})).await;
    let path = format!("/v1/motors/{m}/cycles");
    // 2 samples at 5 ms end at 5 ms; the estimate is taken at 1.5 s.
    let (s, b) = h.post(&path, &poison_body(0.005, 2)).await;
    assert_error(s, &b, 400, "invalid_input", Some("voltage"));
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.contains("1.5") && msg.contains("0.005"), "{msg}");
    let mut c = h.grpc().await;
    let err = c
        .upload_cycles(tokio_stream::iter(vec![poison_msg(m, 0.005, 2)]))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument, "{err:?}");
    assert!(err.message().contains("1.5"), "{err:?}");
    // 301 samples reach t = 1.5 s exactly: accepted.
    let d = &case3_cycles(1)[0].1;
    let short = json!({"cycle": 0, "dt": d.dt, "voltage": d.voltage[..301], "current": d.current[..301], "speed": d.speed[..301]});
    let (s, b) = h.post(&path, &short).await;
    assert_eq!(s, 201, "{b}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unreadable_stored_estimate_is_skipped_not_a_failed_page() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let h = Harness::start(args_for(&db)).await;
    let m = h.create_motor(json!({})).await;
    let (s, b) = h.upload_csv(m, &case3_cycles(5)).await;
    assert_eq!(s, 201, "{b}");
    h.server.shutdown().await.unwrap();

    // What an older version stored for the poisoning cycle: performance null.
    {
        use service_common::{Backend, Bind, backend, db_execute};
        let set_null = match backend() {
            Backend::Sqlite => "json_set(estimate, '$.performance', json('null'))",
            Backend::Postgres => "jsonb_set(estimate::jsonb, '{performance}', 'null')::text",
        };
        let n = db_execute(
            &db,
            &format!("update cycle set estimate = {set_null} where motor_id = $1 and cycle = 2"),
            &[Bind::I(m)],
        )
        .await;
        assert_eq!(n, 1);
    }

    let h = Harness::start(args_for(&db)).await;
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates?limit=3")).await;
    assert_eq!(s, 200, "{b}");
    let cycles: Vec<u64> = b["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["cycle"].as_u64().unwrap())
        .collect();
    assert_eq!(cycles, vec![0, 1], "{b}");
    // The cursor still moves past the bad row.
    assert_eq!(b["next_after"], 2, "{b}");
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates?after=2")).await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(b["items"].as_array().unwrap().len(), 2, "{b}");
    let mut c = h.grpc().await;
    let page = c
        .list_estimates(motor_phm::grpc::pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 100,
            ..Default::default()
        })
        .await
        .expect("gRPC ListEstimates answers")
        .into_inner();
    assert_eq!(page.estimates.len(), 4);
    // Re-uploading the damaged cycle answers with a fresh estimate, not a 500.
    let (s, b) = h.upload_csv(m, &case3_cycles(3)[2..]).await;
    assert_eq!(s, 200, "{b}");
    // A prognosis over the remaining cycles still runs.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "pf", "samples": 200, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{b}");
    let job = h
        .wait_job(b["job_id"].as_i64().unwrap(), Duration::from_secs(120))
        .await;
    assert_eq!(job["status"], "succeeded", "{job}");
    // A stored prognosis this version cannot read (an older one wrote null for a non-finite
    // number): the estimates are served without their health index instead of failing.
    let (_, before) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert!(before["items"][0]["health_index"].is_object(), "{before}");
    {
        use service_common::{Backend, Bind, backend, db_execute};
        let set_null = match backend() {
            Backend::Sqlite => "json_set(result, '$.system.current', json('null'))",
            Backend::Postgres => "jsonb_set(result::jsonb, '{system,current}', 'null')::text",
        };
        let n = db_execute(
            &db,
            &format!("update rul set result = {set_null} where motor_id = $1"),
            &[Bind::I(m)],
        )
        .await;
        assert_eq!(n, 1);
    }
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(b["items"].as_array().unwrap().len(), 4, "{b}");
    assert!(b["items"][0]["health_index"].is_null(), "{b}");
    let page = c
        .list_estimates(motor_phm::grpc::pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 100,
            ..Default::default()
        })
        .await
        .expect("gRPC ListEstimates answers")
        .into_inner();
    assert_eq!(page.estimates.len(), 4);
    h.server.shutdown().await.unwrap();
}
