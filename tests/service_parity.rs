//! Drift tests: the same case over REST and gRPC, the answers compared. Each of these drifted
//! once (issue 8): the health index of ListEstimates (always empty over gRPC), fleet label
//! validation (REST accepted keys gRPC refused), a `null` EOL (+inf over gRPC) and the error
//! kinds. Both transports map one typed app value, so they must agree field by field.

mod service_common;

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use motor_phm::grpc::pb;
use serde_json::{Value, json};
use service_common::*;
use std::collections::BTreeMap;
use std::time::Duration;
use tonic::Code;

/// The REST kind of each gRPC code the service answers.
fn kind_of(code: Code) -> &'static str {
    match code {
        Code::InvalidArgument => "invalid_input",
        Code::NotFound => "not_found",
        Code::AlreadyExists => "conflict",
        Code::FailedPrecondition => "infeasible",
        Code::Unavailable => "busy",
        Code::ResourceExhausted => "too_large",
        other => panic!("unexpected code {other:?}"),
    }
}

fn field_of(status: &tonic::Status) -> Option<String> {
    use tonic_types::StatusExt;
    status
        .get_details_bad_request()
        .map(|b| b.field_violations[0].field.clone())
}

/// Asserts that a REST error answer and a gRPC status are the same error.
fn same_error(what: &str, rest: (u16, &Value), grpc: &tonic::Status) {
    let (status, body) = rest;
    assert!(status >= 400, "{what}: REST answered {status} {body}");
    assert_eq!(
        body["error"]["kind"].as_str(),
        Some(kind_of(grpc.code())),
        "{what}: REST {body} vs gRPC {grpc:?}"
    );
    assert_eq!(
        body["error"]["field"].as_str().map(str::to_owned),
        field_of(grpc),
        "{what}: REST {body} vs gRPC {grpc:?}"
    );
}

/// A REST interval `{median, lower, upper}` (null = beyond the horizon) as options.
fn rest_interval(v: &Value) -> [Option<u64>; 3] {
    ["median", "lower", "upper"].map(|k| {
        assert!(v[k].is_null() || v[k].is_u64(), "{v}");
        v[k].as_u64()
    })
}

fn grpc_interval(c: Option<pb::CycleInterval>) -> [Option<u64>; 3] {
    let c = c.expect("interval present");
    [c.median, c.lower, c.upper].map(|x| x.map(u64::from))
}

/// Cycles of a motor that does not degrade (the case-3 motor, constant parameters).
fn healthy_cycles(n: u32) -> Vec<(u32, CycleData)> {
    simulate_cycles(
        &MotorParams::PAPER_SIMULATION,
        &BTreeMap::new(),
        &CycleConfig::paper_simulation(),
        Integrator::Euler,
        NoiseStd::default(),
        5,
        n,
    )
    .into_iter()
    .map(|c| (c.cycle, CycleData::from_trajectory(&c.data)))
    .collect()
}

async fn run_job(h: &Harness, motor_id: i64, body: Value) -> Value {
    let (s, job) = h
        .post(&format!("/v1/motors/{motor_id}/prognoses"), &body)
        .await;
    assert_eq!(s, 202, "{job}");
    let job = h
        .wait_job(job["job_id"].as_i64().unwrap(), Duration::from_secs(240))
        .await;
    assert_eq!(job["status"], "succeeded", "{job}");
    job
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_and_grpc_give_the_same_answers() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let mut c = h.grpc().await;

    // ---- the motor document: REST's JSON and gRPC's message are the same spec.
    let m = h.create_motor(json!({})).await;
    let (s, rest_motor) = h.get(&format!("/v1/motors/{m}")).await;
    assert_eq!(s, 200, "{rest_motor}");
    let grpc_motor = c
        .get_motor(pb::GetMotorRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    let from_rest: motor_phm::core::spec::MotorSpec =
        serde_json::from_value(rest_motor["spec"].clone()).unwrap();
    let from_grpc = motor_phm::grpc::convert::spec_of("spec", grpc_motor.spec.unwrap()).unwrap();
    assert_eq!(from_rest, from_grpc);
    assert_eq!(
        from_rest,
        motor_phm::core::spec::MotorSpec::from_json(MOTOR_JSON).unwrap()
    );
    let created = grpc_motor.created_at.unwrap();
    assert!(
        rest_motor["created_at"].as_str().unwrap().starts_with("20")
            && created.seconds > 1_700_000_000,
        "{rest_motor} {created:?}"
    );

    // ---- health index on the estimates list, after a prognosis.
    let cycles = case3_cycles(60);
    let (s, up) = h.upload_csv(m, &cycles).await;
    assert_eq!(s, 201, "{up}");
    let before = h.get(&format!("/v1/motors/{m}/estimates?limit=3")).await.1;
    assert!(before["items"][0].get("health_index").is_none(), "{before}");
    let job = run_job(&h, m, json!({"method": "pf", "samples": 1000, "seed": 2})).await;
    let (s, rest_page) = h.get(&format!("/v1/motors/{m}/estimates?limit=100")).await;
    assert_eq!(s, 200, "{rest_page}");
    let grpc_page = c
        .list_estimates(pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 100,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let rest_items = rest_page["items"].as_array().unwrap();
    assert_eq!(rest_items.len(), 60);
    assert_eq!(grpc_page.estimates.len(), 60);
    for (r, g) in rest_items.iter().zip(&grpc_page.estimates) {
        assert_eq!(r["cycle"].as_u64(), Some(u64::from(g.cycle)));
        let hi = r["health_index"].as_object().expect("REST health index");
        assert_eq!(hi.len(), 2, "{r}");
        assert_eq!(g.health_index.len(), 2, "{g:?}");
        for (k, v) in hi {
            assert_eq!(v.as_f64(), g.health_index.get(k).copied(), "{k} at {r}");
        }
        for (k, v) in r["health"].as_object().unwrap() {
            assert_eq!(v["mean"].as_f64(), Some(g.health[k].mean));
            assert_eq!(v["std"].as_f64(), Some(g.health[k].std));
        }
        assert_eq!(r["performance"].as_f64(), Some(g.performance));
    }
    // The index is the report's formula at each cycle: at the prognosis cycle it matches
    // the report's own health index of each component closely.
    let last = rest_items.last().unwrap();
    for comp in job["result"]["components"].as_array().unwrap() {
        let p = comp["parameter"].as_str().unwrap();
        let mine = last["health_index"][p].as_f64().unwrap();
        let report = comp["health_index"].as_f64().unwrap();
        assert!((mine - report).abs() < 0.2, "{p}: {mine} vs {report}");
    }

    // ---- the job and its report: the same numbers over both.
    let job_id = job["job_id"].as_i64().unwrap();
    let grpc_job = c
        .get_job(pb::GetJobRequest { job_id })
        .await
        .unwrap()
        .into_inner();
    let report = grpc_job.result.as_ref().unwrap();
    let system = report.system.as_ref().unwrap();
    assert_eq!(
        rest_interval(&job["result"]["system"]["eol"]),
        grpc_interval(system.eol)
    );
    assert_eq!(
        rest_interval(&job["result"]["system"]["rul"]),
        grpc_interval(system.rul)
    );
    assert_eq!(job["params"]["method"], "pf");
    assert_eq!(grpc_job.params.unwrap().method(), pb::Method::Pf);
    assert_eq!(
        job["result"]["what_if"].as_array().unwrap().len(),
        report.what_if.len()
    );
    for (r, g) in job["result"]["what_if"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&report.what_if)
    {
        assert_eq!(rest_interval(&r["system_eol"]), grpc_interval(g.system_eol));
    }
    assert_eq!(
        job["result"]["fit"]["warnings"].as_array().unwrap().len(),
        report.fit.as_ref().unwrap().warnings.len()
    );

    // ---- fleet labels: one rule on both transports, on fleets as on motors.
    let long = "k".repeat(65);
    for (key, want_field) in [("", "labels."), (long.as_str(), &*format!("labels.{long}"))] {
        let rest = h
            .send(
                h.http
                    .put(h.url("/v1/fleets/f1"))
                    .json(&json!({"labels": {key: "v"}})),
            )
            .await;
        let grpc = c
            .put_fleet(pb::PutFleetRequest {
                fleet_id: "f1".into(),
                labels: [(key.to_owned(), "v".to_owned())].into(),
            })
            .await
            .unwrap_err();
        same_error("fleet label key", (rest.0, &rest.1), &grpc);
        assert_eq!(rest.1["error"]["field"], want_field);
        // And the same key on a motor.
        let rest = h
            .post("/v1/motors", &motor_doc(json!({"labels": {key: "v"}})))
            .await;
        let grpc = c
            .create_motor(pb::CreateMotorRequest {
                spec: Some(case3_spec_pb()),
                labels: [(key.to_owned(), "v".to_owned())].into(),
                ..Default::default()
            })
            .await
            .unwrap_err();
        same_error("motor label key", (rest.0, &rest.1), &grpc);
    }
    // A valid fleet reads the same.
    let (s, f) = h
        .send(
            h.http
                .put(h.url("/v1/fleets/f1"))
                .json(&json!({"labels": {"site": "north"}})),
        )
        .await;
    assert_eq!(s, 200, "{f}");
    let g = c
        .get_fleet(pb::GetFleetRequest {
            fleet_id: "f1".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(f["labels"]["site"], g.labels["site"]);

    // ---- a null EOL: a motor that does not degrade never fails within the horizon.
    let healthy = h.create_motor(json!({"name": "healthy"})).await;
    let (s, up) = h.upload_csv(healthy, &healthy_cycles(30)).await;
    assert_eq!(s, 201, "{up}");
    let job = run_job(
        &h,
        healthy,
        json!({"method": "pf", "samples": 500, "seed": 3}),
    )
    .await;
    let (s, rest_rul) = h.get(&format!("/v1/motors/{healthy}/rul")).await;
    assert_eq!(s, 200, "{rest_rul}");
    let grpc_rul = c
        .get_motor_rul(pb::GetMotorRulRequest { motor_id: healthy })
        .await
        .unwrap()
        .into_inner();
    let rest_eol = rest_interval(&rest_rul["system_eol"]);
    assert_eq!(rest_eol, grpc_interval(grpc_rul.system_eol));
    assert_eq!(
        rest_interval(&rest_rul["system_rul"]),
        grpc_interval(grpc_rul.system_rul)
    );
    assert_eq!(
        rest_eol[2], None,
        "the upper EOL bound of a healthy motor is beyond the horizon: {rest_rul}"
    );
    assert_eq!(rest_rul["result"], job["result"]);
    // No +inf anywhere: gRPC leaves the bound unset, REST writes null.
    let g = grpc_rul.system_eol.unwrap();
    assert!(g.upper.is_none(), "{g:?}");
    assert_eq!(rest_rul["source"], "job");
    assert_eq!(grpc_rul.source(), pb::RulSource::Job);

    // ---- error kinds (and the field they name) for the same bad requests.
    let rest = h.get("/v1/motors/9999").await;
    let grpc = c
        .get_motor(pb::GetMotorRequest { motor_id: 9999 })
        .await
        .unwrap_err();
    same_error("unknown motor", (rest.0, &rest.1), &grpc);
    let rest = h.get(&format!("/v1/motors/{m}/estimates?limit=5000")).await;
    let grpc = c
        .list_estimates(pb::ListEstimatesRequest {
            motor_id: m,
            after: None,
            limit: 5000,
            ..Default::default()
        })
        .await
        .unwrap_err();
    same_error("limit", (rest.0, &rest.1), &grpc);
    let fresh = h.create_motor(json!({"name": "fresh"})).await;
    let rest = h
        .post(
            &format!("/v1/motors/{fresh}/what-if"),
            &json!({"replace": ["load_torque"]}),
        )
        .await;
    let grpc = c
        .what_if(pb::WhatIfRequest {
            motor_id: fresh,
            replace: vec![pb::HealthParameter::LoadTorque as i32],
            ..Default::default()
        })
        .await
        .unwrap_err();
    same_error("what-if without a fit", (rest.0, &rest.1), &grpc);
    let rest = h
        .post(&format!("/v1/motors/{fresh}/prognoses"), &json!({}))
        .await;
    let grpc = c
        .start_prognosis(pb::StartPrognosisRequest {
            motor_id: fresh,
            ..Default::default()
        })
        .await
        .unwrap_err();
    same_error("prognosis without cycles", (rest.0, &rest.1), &grpc);
    let rest = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["friction"]}),
        )
        .await;
    let grpc = c
        .what_if(pb::WhatIfRequest {
            motor_id: m,
            replace: vec![pb::HealthParameter::Friction as i32],
            ..Default::default()
        })
        .await
        .unwrap_err();
    same_error(
        "not a health parameter of this motor",
        (rest.0, &rest.1),
        &grpc,
    );
    let rest = h
        .post(
            "/v1/fleets/nowhere/maintenance-plan",
            &json!({"horizon": 100, "capacity": 1, "risk_tolerance": 0.1}),
        )
        .await;
    let grpc = c
        .plan_maintenance(pb::PlanMaintenanceRequest {
            fleet: "nowhere".into(),
            horizon: 100,
            capacity: 1,
            risk_tolerance: 0.1,
            window: None,
        })
        .await
        .unwrap_err();
    same_error("unknown fleet", (rest.0, &rest.1), &grpc);
    let rest = h
        .post(
            "/v1/fleets/f1/maintenance-plan",
            &json!({"horizon": 100, "capacity": 0, "risk_tolerance": 0.1}),
        )
        .await;
    let grpc = c
        .plan_maintenance(pb::PlanMaintenanceRequest {
            fleet: "f1".into(),
            horizon: 100,
            capacity: 0,
            risk_tolerance: 0.1,
            window: None,
        })
        .await
        .unwrap_err();
    same_error("zero capacity", (rest.0, &rest.1), &grpc);
    let (s, _) = h
        .post(&format!("/v1/motors/{fresh}/retire"), &json!({}))
        .await;
    assert_eq!(s, 200);
    let rest = h
        .post(&format!("/v1/motors/{fresh}/retire"), &json!({}))
        .await;
    let grpc = c
        .retire_motor(pb::RetireMotorRequest { motor_id: fresh })
        .await
        .unwrap_err();
    same_error("retired twice", (rest.0, &rest.1), &grpc);
    let rest = h
        .post(
            "/v1/motors",
            &motor_doc(json!({"auto_prognosis": {"method": "mcmc"}})),
        )
        .await;
    let grpc = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            auto_prognosis: Some(pb::AutoPrognosis {
                method: pb::Method::Mcmc as i32,
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap_err();
    same_error("live RUL with MCMC", (rest.0, &rest.1), &grpc);

    drop(c);
    h.server.shutdown().await.unwrap();
}
