//! The gRPC API end to end on the paper's case 3: create motor → client-streaming upload of
//! cycles 0..109 → StartPrognosis → WatchJob (progress, then the result) → system EOL within
//! ±6 of 364 → WhatIf → ListRul → PlanMaintenance; plus the health service and reflection.

mod service_common;

use motor_phm::grpc::pb;
use serde_json::json;
use service_common::*;
use tokio_stream::StreamExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn case3_over_grpc_with_streaming_upload_and_watch_job() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let mut c = h.grpc().await;

    let fleet = c
        .put_fleet(pb::PutFleetRequest {
            fleet_id: "sat-2".into(),
            labels: [("orbit".to_owned(), "leo".to_owned())].into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(fleet.labels["orbit"], "leo");
    let motor = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            fleet: Some("sat-2".into()),
            labels: [("axis".to_owned(), "x".to_owned())].into(),
            auto_prognosis: None,
            create_fleet: false,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (motor.name.as_str(), motor.fleet.as_deref()),
        ("sim-case3", Some("sat-2"))
    );
    let m = motor.motor_id;
    let got = c
        .get_motor(pb::GetMotorRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got, motor);

    // One stream of 110 cycles, sent as the rig produces them.
    let cycles = case3_cycles(110);
    let stream = tokio_stream::iter(
        cycles
            .iter()
            .map(|(k, d)| upload_msg(m, *k, d))
            .collect::<Vec<_>>(),
    );
    let up = c.upload_cycles(stream).await.unwrap().into_inner();
    assert_eq!(
        (up.created, up.unchanged, up.estimates.len()),
        (110, 0, 110)
    );
    let e0 = &up.estimates[0];
    assert!(
        (e0.health["torque_constant"].mean - 1.28).abs() < 0.01,
        "{e0:?}"
    );
    // The same stream again is a no-op with the stored estimates.
    let again = c
        .upload_cycles(tokio_stream::iter(vec![upload_msg(m, 0, &cycles[0].1)]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((again.created, again.unchanged), (0, 1));
    assert_eq!(again.estimates[0].health, e0.health);
    let page = c
        .list_estimates(pb::ListEstimatesRequest {
            motor_id: m,
            after: Some(99),
            limit: 5,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        page.estimates.iter().map(|e| e.cycle).collect::<Vec<_>>(),
        vec![100, 101, 102, 103, 104]
    );

    // Prognosis, watched to the end.
    let job = c
        .start_prognosis(pb::StartPrognosisRequest {
            motor_id: m,
            samples: Some(2000),
            seed: Some(1),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(job.status(), pb::JobStatus::Queued);
    let mut watch = c
        .watch_job(pb::WatchJobRequest { job_id: job.job_id })
        .await
        .unwrap()
        .into_inner();
    let mut updates = Vec::new();
    while let Some(u) = watch.next().await {
        updates.push(u.unwrap());
    }
    let last = updates.last().unwrap();
    assert_eq!(last.status(), pb::JobStatus::Succeeded, "{last:?}");
    assert!(
        updates.len() >= 2,
        "progress before the result: {}",
        updates.len()
    );
    assert!(
        updates.windows(2).all(|w| w[0].progress <= w[1].progress),
        "progress is monotone"
    );
    let result = last.result.as_ref().unwrap();
    let eol = result.system.as_ref().unwrap().eol.unwrap();
    let median = f64::from(eol.median.unwrap());
    // 364: the true case-3 EOL (the simulator's noise-free S below 0.7 S0; recomputed by
    // `tests/data/golden.py`). ±6 is about the 95 % interval's half-width at 2000 samples.
    assert!((median - 364.0).abs() <= 6.0, "system EOL {eol:?}");
    // The typed report carries the whole document: components, what-if, band, fit.
    assert_eq!(result.method(), pb::Method::Mcmc);
    assert_eq!(result.components.len(), 2);
    assert!(!result.what_if.is_empty() && !result.replacement_ranking.is_empty());
    assert!(!result.performance_band.as_ref().unwrap().points.is_empty());
    let fit = result.fit.as_ref().unwrap();
    assert_eq!((fit.method(), fit.samples), (pb::Method::Mcmc, 2000));
    assert!(fit.mcmc.is_some() && fit.trend_change.is_some(), "{fit:?}");
    assert_eq!(last.params.as_ref().unwrap().method(), pb::Method::Mcmc);
    assert!(last.created_at.is_some_and(|t| t.seconds > 1_700_000_000));
    let polled = c
        .get_job(pb::GetJobRequest { job_id: job.job_id })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(&polled, last);
    // A finished job cannot be cancelled.
    let e = c
        .cancel_job(pb::CancelJobRequest { job_id: job.job_id })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::AlreadyExists);

    // What-if, RUL, plan.
    let wi = c
        .what_if(pb::WhatIfRequest {
            motor_id: m,
            replace: vec![pb::HealthParameter::TorqueConstant as i32],
            mode: pb::ReplacementMode::Frozen as i32,
            at_cycle: None,
        })
        .await
        .unwrap()
        .into_inner();
    // Truth: with the magnet (k_T) new from cycle 109 on, the bearing alone fails the motor at
    // cycle 527 (`tests/prognosis.rs::what_if_truths_come_from_the_simulator`,
    // `tests/data/golden.py`). ±15, as the in-process what-if checks, and inside the interval.
    let check = |wi: &pb::WhatIfResult, truth: f64, what: &str| {
        let e = wi.system_eol.unwrap();
        let (med, lo, hi) = (
            f64::from(e.median.unwrap()),
            f64::from(e.lower.unwrap()),
            f64::from(e.upper.unwrap()),
        );
        assert!(
            (med - truth).abs() <= 15.0 && lo <= truth && truth <= hi,
            "{what}: truth {truth}, got {wi:?}"
        );
    };
    check(&wi, 527.0, "k_T replaced at 109 (frozen)");
    assert!(wi.system_eol.unwrap().median.unwrap() > eol.median.unwrap());
    // Restart mode at a later cycle through the gRPC request fields: a new bearing at cycle
    // 200 that degrades again; the truth is 481.
    let wr = c
        .what_if(pb::WhatIfRequest {
            motor_id: m,
            replace: vec![pb::HealthParameter::LoadTorque as i32],
            mode: pb::ReplacementMode::Restart as i32,
            at_cycle: Some(200),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (wr.mode(), wr.at_cycle),
        (pb::ReplacementMode::Restart, 200),
        "{wr:?}"
    );
    check(&wr, 481.0, "T_L replaced at 200 (restart)");
    let rul = c
        .get_motor_rul(pb::GetMotorRulRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (rul.source(), rul.computed_at_cycle, rul.age_cycles),
        (pb::RulSource::Job, 109, 0)
    );
    let list = c
        .list_rul(pb::ListRulRequest {
            fleet: Some("sat-2".into()),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        list.items.iter().map(|r| r.motor_id).collect::<Vec<_>>(),
        vec![m]
    );
    let none = c
        .list_rul(pb::ListRulRequest {
            label: vec!["axis=y".into()],
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(none.items.is_empty());
    let plan = c
        .plan_maintenance(pb::PlanMaintenanceRequest {
            fleet: "sat-2".into(),
            horizon: 400,
            window: Some(50),
            capacity: 1,
            risk_tolerance: 0.05,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(plan.services.len(), 1, "{plan:?}");
    let s = &plan.services[0];
    assert_eq!(
        (s.motor_id, s.replace.clone()),
        (m, vec![pb::HealthParameter::LoadTorque as i32])
    );
    assert!(
        s.risk_before_service <= 0.05 && s.window_end <= 400,
        "{s:?}"
    );

    // Retire over gRPC; it is listed no more.
    c.retire_motor(pb::RetireMotorRequest { motor_id: m })
        .await
        .unwrap();
    let motors = c
        .list_motors(pb::ListMotorsRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert!(motors.motors.is_empty());
    let motors = c
        .list_motors(pb::ListMotorsRequest {
            include_retired: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(motors.motors.len(), 1);

    drop(c);
    drop(watch);
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_work_without_the_proto() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let channel = h.channel().await;

    let mut health = HealthClient::new(channel.clone());
    let r = health
        .check(HealthCheckRequest {
            service: "motor_phm.v1.MotorPhm".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.status(), ServingStatus::Serving);
    let e = health
        .check(HealthCheckRequest {
            service: "no.such.Service".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);

    let mut refl = ServerReflectionClient::new(channel);
    let reqs = vec![
        ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        },
        ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::FileContainingSymbol(
                "motor_phm.v1.MotorPhm".into(),
            )),
        },
    ];
    let mut responses = refl
        .server_reflection_info(tokio_stream::iter(reqs))
        .await
        .unwrap()
        .into_inner();
    let first = responses.next().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = first.message_response else {
        panic!("{first:?}")
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&"motor_phm.v1.MotorPhm".to_owned()),
        "{names:?}"
    );
    assert!(
        names.contains(&"grpc.health.v1.Health".to_owned()),
        "{names:?}"
    );
    let second = responses.next().await.unwrap().unwrap();
    let Some(MessageResponse::FileDescriptorResponse(fds)) = second.message_response else {
        panic!("{second:?}")
    };
    assert!(!fds.file_descriptor_proto.is_empty());
    let bytes = &fds.file_descriptor_proto[0];
    assert!(
        bytes.windows(12).any(|w| w == b"UploadCycles"),
        "descriptor names the rpcs"
    );

    // REST health and docs.
    let (s, b) = h.get("/healthz").await;
    assert_eq!((s, b["status"].as_str()), (200, Some("serving")));
    let _ = json!({});
    h.server.shutdown().await.unwrap();
}
