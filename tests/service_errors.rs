//! Every bad-input class of issue 4 gets a 4xx with a JSON body naming the field, nothing is
//! partially written, and every `ErrorKind` is reachable with its mapped status on both
//! transports (REST status + body kind, gRPC code + BadRequest details).

mod service_common;

use motor_phm::app::ErrorKind;
use motor_phm::grpc::pb;
use serde_json::{Value, json};
use service_common::*;
use tonic::Code;
use tonic_types::StatusExt;

#[test]
fn every_error_kind_has_one_http_status_and_one_grpc_code() {
    use motor_phm::grpc::error::code_of;
    use motor_phm::http::error::status_of;
    let table = [
        (ErrorKind::InvalidInput, 400, Code::InvalidArgument),
        (ErrorKind::NotFound, 404, Code::NotFound),
        (ErrorKind::Conflict, 409, Code::AlreadyExists),
        (ErrorKind::Infeasible, 422, Code::FailedPrecondition),
        (ErrorKind::Busy, 503, Code::Unavailable),
        (ErrorKind::TooLarge, 413, Code::ResourceExhausted),
        (ErrorKind::Unauthenticated, 401, Code::Unauthenticated),
        (ErrorKind::PermissionDenied, 403, Code::PermissionDenied),
        (ErrorKind::RateLimited, 429, Code::ResourceExhausted),
        (ErrorKind::MethodNotAllowed, 405, Code::Unimplemented),
        (ErrorKind::Timeout, 408, Code::DeadlineExceeded),
        (ErrorKind::Internal, 500, Code::Internal),
    ];
    assert_eq!(table.len(), ErrorKind::ALL.len());
    for (kind, http, grpc) in table {
        assert!(ErrorKind::ALL.contains(&kind));
        assert_eq!(status_of(kind).as_u16(), http, "{kind:?}");
        assert_eq!(code_of(kind), grpc, "{kind:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_bad_input_classes_name_the_field_and_store_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.body_limit = 256 * 1024;
    let h = Harness::start(args).await;
    let m = h.create_motor(json!({})).await;
    let cycles = case3_cycles(3);
    let (_, d) = &cycles[0];
    let path = format!("/v1/motors/{m}/cycles");

    // Malformed JSON, in the service's error format.
    let (s, b) = h
        .post_raw(&path, "application/json", "{\"cycle\": 0, \"dt\": ")
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("."));
    // A missing sample (null).
    let mut body = cycle_json(0, d);
    body["speed"][7] = Value::Null;
    let (s, b) = h.post(&path, &body).await;
    assert_error(s, &b, 400, "invalid_input", Some("speed[7]"));
    // A non-finite sample (JSON cannot say NaN; an overflowing literal is the closest).
    let text = cycle_json(0, d)
        .to_string()
        .replacen("\"current\":[", "\"current\":[1e999,", 1);
    let (s, b) = h.post_raw(&path, "application/json", text).await;
    assert_error(s, &b, 400, "invalid_input", Some("current[0]"));
    // A missing channel.
    let mut body = cycle_json(0, d);
    body.as_object_mut().unwrap().remove("speed");
    let (s, b) = h.post(&path, &body).await;
    assert_error(s, &b, 400, "invalid_input", Some("speed"));
    // Arrays of different lengths.
    let mut body = cycle_json(0, d);
    body["current"].as_array_mut().unwrap().pop();
    let (s, b) = h.post(&path, &body).await;
    assert_error(s, &b, 400, "invalid_input", Some("current"));
    assert!(
        b["error"]["message"]
            .as_str()
            .unwrap()
            .contains("same length"),
        "{b}"
    );
    // dt ≤ 0.
    for dt in [0.0, -0.005] {
        let mut body = cycle_json(0, d);
        body["dt"] = json!(dt);
        let (s, b) = h.post(&path, &body).await;
        assert_error(s, &b, 400, "invalid_input", Some("dt"));
    }
    // An unknown field.
    let mut body = cycle_json(0, d);
    body["colour"] = json!("red");
    let (s, b) = h.post(&path, &body).await;
    assert_error(s, &b, 400, "invalid_input", None);
    assert!(
        b["error"]["message"].as_str().unwrap().contains("colour"),
        "{b}"
    );
    // Unknown motor.
    let (s, b) = h.post("/v1/motors/424242/cycles", &cycle_json(0, d)).await;
    assert_error(s, &b, 404, "not_found", None);
    // Not an id.
    let (s, b) = h.post("/v1/motors/abc/cycles", &cycle_json(0, d)).await;
    assert_error(s, &b, 400, "invalid_input", Some("motor_id"));
    // Body over the limit: 413 in the same format.
    let big = (0..10).map(|c| cycle_json(c, d)).collect::<Vec<_>>();
    assert!(Value::Array(big.clone()).to_string().len() > 256 * 1024);
    let (s, b) = h.post(&path, &Value::Array(big)).await;
    assert_error(s, &b, 413, "too_large", None);
    // Wrong content type.
    let (s, b) = h.post_raw(&path, "application/xml", "<cycle/>").await;
    assert_error(s, &b, 400, "invalid_input", Some("content-type"));

    // CSV: bad header, bad row (line number), non-finite value.
    let (s, b) = h
        .post_raw(
            &path,
            "text/csv",
            "cycle,time,volts,current,speed\n0,0,10,0,0\n",
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("line 1"));
    let (s, b) = h
        .post_raw(
            &path,
            "text/csv",
            "cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,abc,0\n",
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("line 3"));
    let (s, b) = h
        .post_raw(
            &path,
            "text/csv",
            "cycle,time,voltage,current,speed\n0,0,10,0,0\n0,0.005,10,NaN,0\n",
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("line 3"));

    // Nothing partially written: a CSV whose last cycle is bad stores none of the good ones.
    let mut csv = motor_phm::codec::csv::write_cycles_csv(cycles[..2].iter().map(|(c, d)| (*c, d)));
    csv.push_str("2,0,10,0,0\n2,0.005,10,oops,0\n");
    let bad_line = csv.lines().count();
    let (s, b) = h.post_raw(&path, "text/csv", csv).await;
    assert_error(
        s,
        &b,
        400,
        "invalid_input",
        Some(&format!("line {bad_line}")),
    );
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!((s, b["items"].as_array().unwrap().len()), (200, 0), "{b}");
    // …and a JSON batch whose second cycle has dt = 0 neither.
    let mut second = cycle_json(1, &cycles[1].1);
    second["dt"] = json!(0);
    let (s, b) = h.post(&path, &json!([cycle_json(0, d), second])).await;
    assert_error(s, &b, 400, "invalid_input", Some("cycles[1].dt"));
    let (_, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(b["items"].as_array().unwrap().len(), 0, "{b}");

    // Same cycle, same content: a no-op returning the stored estimate; different: conflict.
    let (s1, first) = h.post(&path, &cycle_json(0, d)).await;
    assert_eq!(s1, 201, "{first}");
    assert_eq!(first["created"], true);
    let (s2, again) = h.post(&path, &cycle_json(0, d)).await;
    assert_eq!(s2, 200, "{again}");
    assert_eq!(again["created"], false);
    assert_eq!(again["health"], first["health"]);
    assert_eq!(again["performance"], first["performance"]);
    let (s, b) = h.post(&path, &cycle_json(0, &cycles[1].1)).await;
    assert_error(s, &b, 409, "conflict", Some("cycle"));
    // A batch with one conflicting cycle stores none of its new ones.
    let (s, b) = h
        .upload_csv(m, &[(2, cycles[2].1.clone()), (0, cycles[1].1.clone())])
        .await;
    assert_error(s, &b, 409, "conflict", Some("cycles[1].cycle"));
    let (_, b) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(b["items"].as_array().unwrap().len(), 1, "{b}");

    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn motor_and_request_bad_input_classes() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;

    // Unknown health parameter in the motor document.
    let doc = motor_doc(json!({"health_parameters": ["torque_constant", "magnet"]}));
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_error(s, &b, 400, "invalid_input", Some("health_parameters[1]"));
    // A bad model value names its path.
    let mut doc = motor_doc(json!({}));
    doc["model"]["resistance"] = json!(-1.0);
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_error(s, &b, 400, "invalid_input", Some("model.resistance"));
    // Service fields are checked too.
    let (s, b) = h
        .post("/v1/motors", &motor_doc(json!({"fleet": "no spaces"})))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("fleet"));
    let (s, b) = h
        .post(
            "/v1/motors",
            &motor_doc(json!({"auto_prognosis": {"method": "mcmc"}})),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("auto_prognosis.method"));
    let (s, b) = h
        .post("/v1/motors", &motor_doc(json!({"labels": {"site": 3}})))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("labels.site"));

    let m = h
        .create_motor(json!({"fleet": "rig", "create_fleet": true}))
        .await;
    // Unknown health parameter in a what-if.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["magnet"]}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("replace[0]"));
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["friction"]}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("replace[0]"));
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["load_torque"], "mode": "melted"}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("mode"));
    // Prognosis options.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "magic"}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("method"));
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"interval": 1.5}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("interval"));
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"samples": "many"}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("samples"));
    // Query parameters.
    let (s, b) = h.get("/v1/motors?limit=0").await;
    assert_error(s, &b, 400, "invalid_input", Some("limit"));
    let (s, b) = h.get("/v1/rul?label=nokey").await;
    assert_error(s, &b, 400, "invalid_input", Some("label"));
    let (s, b) = h.get("/v1/motors?colour=red").await;
    assert_error(s, &b, 400, "invalid_input", Some("colour"));
    // Planning parameters.
    let plan = "/v1/fleets/rig/maintenance-plan";
    let (s, b) = h
        .post(
            plan,
            &json!({"horizon": 100, "capacity": 1, "risk_tolerance": 1.5}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("risk_tolerance"));
    let (s, b) = h
        .post(
            plan,
            &json!({"horizon": 100, "capacity": 0, "risk_tolerance": 0.1}),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("capacity"));
    let (s, b) = h
        .post(plan, &json!({"capacity": 1, "risk_tolerance": 0.1}))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("horizon"));
    let (s, b) = h
        .post(
            "/v1/fleets/nowhere/maintenance-plan",
            &json!({"horizon": 100, "capacity": 1, "risk_tolerance": 0.1}),
        )
        .await;
    assert_error(s, &b, 404, "not_found", None);
    // Unknown route and unknown job.
    let (s, b) = h.get("/v1/nothing-here").await;
    assert_error(s, &b, 404, "not_found", None);
    let (s, b) = h.get("/v1/jobs/999").await;
    assert_error(s, &b, 404, "not_found", None);
    // Retiring twice is a conflict; a retired motor takes no cycles.
    let (s, _) = h.post(&format!("/v1/motors/{m}/retire"), &json!({})).await;
    assert_eq!(s, 200);
    let (s, b) = h.post(&format!("/v1/motors/{m}/retire"), &json!({})).await;
    assert_error(s, &b, 409, "conflict", None);
    let (_, d) = &case3_cycles(1)[0];
    let (s, b) = h
        .post(&format!("/v1/motors/{m}/cycles"), &cycle_json(0, d))
        .await;
    assert_error(s, &b, 409, "conflict", None);

    h.server.shutdown().await.unwrap();
}

/// A server where Busy and TooLarge are easy to reach: no queue, 3 cycles per upload.
fn tight_args(db: &std::path::Path) -> motor_phm::server::ServeArgs {
    let mut a = args_for(db);
    a.queue_capacity = 0;
    a.max_cycles_per_upload = 3;
    a.body_limit = 128 * 1024;
    a
}

/// Inserts a motor row whose stored spec is not JSON (a corrupt database): reading it is an
/// internal error.
async fn corrupt_motor(db: &std::path::Path) -> i64 {
    service_common::db_i64(
        db,
        "insert into motor (name, spec) values ('broken', 'corrupt-secret-text') returning motor_id",
        &[],
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_kind_over_rest() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let h = Harness::start(tight_args(&db)).await;
    let m = h.create_motor(json!({})).await;
    let cycles = case3_cycles(4);
    let path = format!("/v1/motors/{m}/cycles");

    let (s, b) = h.post_raw("/v1/motors", "application/json", "{").await;
    assert_error(s, &b, 400, "invalid_input", Some("."));
    let (s, b) = h.get("/v1/motors/777").await;
    assert_error(s, &b, 404, "not_found", None);
    // Infeasible: a prognosis with no cycles.
    let (s, b) = h
        .post(&format!("/v1/motors/{m}/prognoses"), &json!({}))
        .await;
    assert_error(s, &b, 422, "infeasible", None);
    let (s, _) = h.post(&path, &cycle_json(0, &cycles[0].1)).await;
    assert_eq!(s, 201);
    let (s, b) = h.post(&path, &cycle_json(0, &cycles[1].1)).await;
    assert_error(s, &b, 409, "conflict", Some("cycle"));
    // Busy: the queue holds 0 jobs; 503 with Retry-After.
    let resp = h
        .http
        .post(h.url(&format!("/v1/motors/{m}/prognoses")))
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 503);
    assert!(resp.headers().get("retry-after").is_some());
    let b: Value = resp.json().await.unwrap();
    assert_eq!(b["error"]["kind"], "busy", "{b}");
    // TooLarge: over the batch limit and over the body limit.
    let (s, b) = h.upload_csv(m, &cycles).await;
    assert_error(s, &b, 413, "too_large", None);
    let big: Vec<Value> = (0..12).map(|c| cycle_json(c, &cycles[0].1)).collect();
    let (s, b) = h.post(&path, &Value::Array(big)).await;
    assert_error(s, &b, 413, "too_large", None);
    // Internal: a corrupt row; the body does not leak the cause.
    let broken = corrupt_motor(&db).await;
    let (s, b) = h.get(&format!("/v1/motors/{broken}")).await;
    assert_error(s, &b, 500, "internal", None);
    assert_eq!(b["error"]["message"], "internal error");
    assert!(!b.to_string().contains("corrupt"), "{b}");

    h.server.shutdown().await.unwrap();
}

fn bad_request_field(status: &tonic::Status) -> String {
    let br = status
        .get_details_bad_request()
        .unwrap_or_else(|| panic!("no BadRequest details in {status:?}"));
    br.field_violations[0].field.clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_kind_over_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let h = Harness::start(tight_args(&db)).await;
    let mut c = h.grpc().await;
    let cycles = case3_cycles(4);

    // InvalidArgument with a BadRequest violation naming the field.
    let e = c
        .create_motor(pb::CreateMotorRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(bad_request_field(&e), "spec");
    let mut spec = case3_spec_pb();
    spec.health_parameters = vec![pb::HealthParameter::Unspecified as i32];
    let e = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(spec),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(bad_request_field(&e), "spec.health_parameters[0]");
    let mut spec = case3_spec_pb();
    spec.model.as_mut().unwrap().resistance = -1.0;
    let e = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(spec),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(bad_request_field(&e), "spec.model.resistance");
    let m = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            fleet: Some("g".into()),
            create_fleet: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .motor_id;
    let mut bad = upload_msg(m, 0, &cycles[0].1);
    bad.dt = 0.0;
    let e = c
        .upload_cycles(tokio_stream::iter(vec![
            upload_msg(m, 1, &cycles[1].1),
            bad,
        ]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(bad_request_field(&e), "cycles[1].dt");
    let mut bad = upload_msg(m, 0, &cycles[0].1);
    bad.speed.pop();
    let e = c
        .upload_cycles(tokio_stream::iter(vec![bad]))
        .await
        .unwrap_err();
    assert_eq!(bad_request_field(&e), "cycles[0].speed");
    let mut bad = upload_msg(m, 0, &cycles[0].1);
    bad.current[3] = f64::NAN;
    let e = c
        .upload_cycles(tokio_stream::iter(vec![bad]))
        .await
        .unwrap_err();
    assert_eq!(bad_request_field(&e), "cycles[0].current[3]");
    let e = c
        .what_if(pb::WhatIfRequest {
            motor_id: m,
            replace: vec![pb::HealthParameter::Unspecified as i32],
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(bad_request_field(&e), "replace[0]");
    // Nothing of the failed streams was stored.
    let page = c
        .list_estimates(pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 0,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(page.estimates.is_empty());

    // NotFound.
    let e = c
        .get_motor(pb::GetMotorRequest { motor_id: 777 })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = c
        .get_job(pb::GetJobRequest { job_id: 777 })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    // FailedPrecondition (Infeasible): no cycles to fit.
    let e = c
        .start_prognosis(pb::StartPrognosisRequest {
            motor_id: m,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    // AlreadyExists (Conflict).
    c.upload_cycles(tokio_stream::iter(vec![upload_msg(m, 0, &cycles[0].1)]))
        .await
        .unwrap();
    let e = c
        .upload_cycles(tokio_stream::iter(vec![upload_msg(m, 0, &cycles[1].1)]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists);
    // Unavailable (Busy).
    let e = c
        .start_prognosis(pb::StartPrognosisRequest {
            motor_id: m,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unavailable);
    // ResourceExhausted (TooLarge): a stream over the batch limit.
    let msgs: Vec<_> = cycles
        .iter()
        .map(|(k, d)| upload_msg(m, *k + 10, d))
        .collect();
    let e = c.upload_cycles(tokio_stream::iter(msgs)).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    // Internal, without the cause.
    let broken = corrupt_motor(&db).await;
    let e = c
        .get_motor(pb::GetMotorRequest { motor_id: broken })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Internal);
    assert_eq!(e.message(), "internal error");

    drop(c);
    h.server.shutdown().await.unwrap();
}
