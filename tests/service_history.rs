//! What a dashboard and a test rig need from the history and motor APIs (issue 11), on both
//! transports against a real server: the wall-clock `received_at` of every stored cycle (the
//! upload answer and the estimates list; an identical re-upload answers the first upload's
//! time), `since`/`until` filters on the estimates list (inclusive / exclusive, any RFC 3339
//! offset, bad values answered 400 / INVALID_ARGUMENT naming the parameter), a motor in a
//! fleet that does not exist refused as not found unless the request says `create_fleet`, and
//! the unknown-field error of the motor document listing every accepted field.

mod service_common;

use motor_phm::app::time::UtcTime;
use motor_phm::grpc::pb;
use serde_json::{Value, json};
use service_common::*;
use std::collections::BTreeSet;
use std::time::Duration;
use tonic::Code;
use tonic_types::StatusExt;

/// The RFC 3339 text of a REST answer as a time.
fn time(v: &Value) -> UtcTime {
    let s = v.as_str().unwrap_or_else(|| panic!("not a string: {v}"));
    UtcTime::parse_rfc3339(s).unwrap_or_else(|| panic!("not RFC 3339: {s}"))
}

/// A gRPC Timestamp as a time.
fn ts_time(t: &Option<prost_types::Timestamp>) -> UtcTime {
    let t = t.as_ref().expect("timestamp set");
    UtcTime::from_unix(t.seconds, t.nanos).expect("a valid timestamp")
}

fn ts(t: UtcTime) -> prost_types::Timestamp {
    prost_types::Timestamp {
        seconds: t.unix_seconds(),
        nanos: i32::try_from(t.subsec_nanos()).unwrap(),
    }
}

/// The same instant written with a +02:00 offset and a nanosecond fraction.
fn with_offset(t: UtcTime) -> String {
    let shifted = UtcTime::from_unix(t.unix_seconds() + 7200, 0).unwrap();
    let text = shifted.to_rfc3339();
    format!("{}.{:09}+02:00", &text[..19], t.subsec_nanos())
}

fn bad_request_field(status: &tonic::Status) -> String {
    let br = status
        .get_details_bad_request()
        .unwrap_or_else(|| panic!("no BadRequest details in {status:?}"));
    br.field_violations[0].field.clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn received_at_and_time_ranges_on_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({})).await;
    let cycles = case3_cycles(9);
    let path = format!("/v1/motors/{m}/cycles");

    // Batch 1: cycles 0-2 as CSV. Batch 2: cycle 3 alone (JSON), later. Batch 3: cycles 4-5
    // over gRPC, later still. The gaps are far above the millisecond resolution.
    let before = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    let (s, b1) = h.upload_csv(m, &cycles[..3]).await;
    assert_eq!(s, 201, "{b1}");
    let rx1: Vec<UtcTime> = b1["cycles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| time(&c["received_at"]))
        .collect();
    assert_eq!(rx1.len(), 3);
    // The server's clock is this machine's: the time is now, not the epoch or a constant.
    let before = i64::try_from(before.as_secs()).unwrap();
    assert!(
        (before - 1..=before + 60).contains(&rx1[0].unix_seconds()),
        "{b1}"
    );
    assert!(
        rx1.windows(2).all(|w| w[0] <= w[1]),
        "in insert order: {b1}"
    );
    tokio::time::sleep(Duration::from_millis(30)).await;
    let (s, b2) = h.post(&path, &cycle_json(3, &cycles[3].1)).await;
    assert_eq!(s, 201, "{b2}");
    let rx3 = time(&b2["received_at"]);
    assert!(rx3 > rx1[2], "{b2}");
    tokio::time::sleep(Duration::from_millis(30)).await;
    let mut c = h.grpc().await;
    let up = c
        .upload_cycles(tokio_stream::iter(
            cycles[4..6]
                .iter()
                .map(|(i, d)| upload_msg(m, *i, d))
                .collect::<Vec<_>>(),
        ))
        .await
        .unwrap()
        .into_inner();
    let rx45: Vec<UtcTime> = up
        .estimates
        .iter()
        .map(|e| ts_time(&e.received_at))
        .collect();
    assert!(rx45[0] > rx3, "{up:?}");

    // An identical re-upload answers the stored time (the first upload's), on both
    // transports; it is not "now".
    tokio::time::sleep(Duration::from_millis(30)).await;
    let (s, again) = h.post(&path, &cycle_json(3, &cycles[3].1)).await;
    assert_eq!(s, 200, "{again}");
    assert_eq!(again["created"], false);
    assert_eq!(again["received_at"], b2["received_at"], "{again}");
    let again = c
        .upload_cycles(tokio_stream::iter(vec![upload_msg(m, 1, &cycles[1].1)]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ts_time(&again.estimates[0].received_at), rx1[1]);

    // The estimates list carries the same times, REST text and gRPC Timestamp alike.
    let all = [rx1.clone(), vec![rx3], rx45.clone()].concat();
    let (s, page) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(s, 200, "{page}");
    let listed: Vec<UtcTime> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| time(&e["received_at"]))
        .collect();
    assert_eq!(listed, all, "{page}");
    assert!(
        page["items"][0]["received_at"]
            .as_str()
            .unwrap()
            .ends_with('Z')
    );
    let grpc_page = c
        .list_estimates(pb::ListEstimatesRequest {
            motor_id: m,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let grpc_listed: Vec<UtcTime> = grpc_page
        .estimates
        .iter()
        .map(|e| ts_time(&e.received_at))
        .collect();
    assert_eq!(grpc_listed, all);

    // since (inclusive) and until (exclusive), on both transports, with the cycle cursor.
    let rest_cycles = |query: String| {
        let h = &h;
        async move {
            let (s, page) = h.get(&format!("/v1/motors/{m}/estimates?{query}")).await;
            assert_eq!(s, 200, "{query}: {page}");
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["cycle"].as_u64().unwrap())
                .collect::<Vec<_>>()
        }
    };
    let text = |t: UtcTime| t.to_rfc3339();
    assert_eq!(rest_cycles(format!("since={}", text(rx3))).await, [3, 4, 5]);
    assert_eq!(rest_cycles(format!("until={}", text(rx3))).await, [0, 1, 2]);
    assert_eq!(
        rest_cycles(format!("since={}&until={}", text(rx3), text(rx45[0]))).await,
        [3]
    );
    assert_eq!(
        rest_cycles(format!("since={}&after=3&limit=1", text(rx1[0]))).await,
        [4]
    );
    // Another offset and a nanosecond fraction name the same instant ('+' sent as %2B).
    let offset = with_offset(rx3).replace('+', "%2B");
    assert_eq!(rest_cycles(format!("since={offset}")).await, [3, 4, 5]);
    // Just after a cycle's millisecond leaves it out (the bound is not truncated).
    let just_after = UtcTime::from_unix(rx3.unix_seconds(), rx3.subsec_nanos() as i32 + 1).unwrap();
    let ja = with_offset(just_after).replace('+', "%2B");
    assert_eq!(rest_cycles(format!("since={ja}")).await, [4, 5]);
    assert_eq!(rest_cycles(format!("until={ja}")).await, [0, 1, 2, 3]);

    let grpc_cycles = |since: Option<UtcTime>, until: Option<UtcTime>| {
        let mut c = c.clone();
        async move {
            c.list_estimates(pb::ListEstimatesRequest {
                motor_id: m,
                since: since.map(ts),
                until: until.map(ts),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner()
            .estimates
            .iter()
            .map(|e| u64::from(e.cycle))
            .collect::<Vec<_>>()
        }
    };
    assert_eq!(grpc_cycles(Some(rx3), None).await, [3, 4, 5]);
    assert_eq!(grpc_cycles(None, Some(rx3)).await, [0, 1, 2]);
    assert_eq!(grpc_cycles(Some(rx3), Some(rx45[0])).await, [3]);
    assert_eq!(grpc_cycles(Some(just_after), None).await, [4, 5]);

    // Bad values: 400 naming the parameter (and nothing else changes).
    for (query, field) in [
        ("since=yesterday", "since"),
        ("until=2026-13-01T00:00:00Z", "until"),
        ("since=2026-01-02", "since"),
        // An unencoded '+' decodes to a space: refused with the hint.
        ("since=2026-01-02T03:04:05+02:00", "since"),
    ] {
        let (s, b) = h.get(&format!("/v1/motors/{m}/estimates?{query}")).await;
        assert_error(s, &b, 400, "invalid_input", Some(field));
        if query.contains('+') {
            let msg = b["error"]["message"].as_str().unwrap();
            assert!(msg.contains("%2B"), "{b}");
        }
    }
    let (s, b) = h
        .get(&format!(
            "/v1/motors/{m}/estimates?since={}&until={}",
            text(rx3),
            text(rx3)
        ))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("until"));
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates?from=x")).await;
    assert_error(s, &b, 400, "invalid_input", Some("from"));
    assert!(
        b["error"]["message"].as_str().unwrap().contains("since"),
        "{b}"
    );
    let bad = |since: prost_types::Timestamp, until: Option<prost_types::Timestamp>| {
        let mut c = c.clone();
        async move {
            c.list_estimates(pb::ListEstimatesRequest {
                motor_id: m,
                since: Some(since),
                until,
                ..Default::default()
            })
            .await
            .unwrap_err()
        }
    };
    let e = bad(
        prost_types::Timestamp {
            seconds: 0,
            nanos: -1,
        },
        None,
    )
    .await;
    assert_eq!(
        (e.code(), bad_request_field(&e).as_str()),
        (Code::InvalidArgument, "since")
    );
    let e = bad(ts(rx3), Some(ts(rx1[0]))).await;
    assert_eq!(
        (e.code(), bad_request_field(&e).as_str()),
        (Code::InvalidArgument, "until")
    );
    let e = bad(
        ts(rx3),
        Some(prost_types::Timestamp {
            seconds: i64::MAX,
            nanos: 0,
        }),
    )
    .await;
    assert_eq!(bad_request_field(&e), "until");
    let (_, page) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(page["items"].as_array().unwrap().len(), 6);
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_motor_in_a_missing_fleet_is_not_found_unless_create_fleet_on_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let mut c = h.grpc().await;

    // REST: 404 naming the fleet and the fix; nothing is created.
    let (s, b) = h
        .post("/v1/motors", &motor_doc(json!({"fleet": "north"})))
        .await;
    assert_error(s, &b, 404, "not_found", None);
    let msg = b["error"]["message"].as_str().unwrap();
    for part in ["fleet north", "PUT /v1/fleets/north", "create_fleet"] {
        assert!(msg.contains(part), "{part:?} missing: {b}");
    }
    let (s, b) = h.get("/v1/fleets/north").await;
    assert_error(s, &b, 404, "not_found", None);
    let (_, motors) = h.get("/v1/motors").await;
    assert_eq!(motors["items"], json!([]), "{motors}");
    // `create_fleet: false` is the default, said out loud.
    let (s, _) = h
        .post(
            "/v1/motors",
            &motor_doc(json!({"fleet": "north", "create_fleet": false})),
        )
        .await;
    assert_eq!(s, 404);
    // Not a boolean: 400 on the field.
    let (s, b) = h
        .post(
            "/v1/motors",
            &motor_doc(json!({"fleet": "north", "create_fleet": "yes"})),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("create_fleet"));
    // Asked to: the fleet is created with the motor.
    let (s, b) = h
        .post(
            "/v1/motors",
            &motor_doc(json!({"fleet": "north", "create_fleet": true})),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    assert_eq!(b["fleet"], "north");
    let (s, f) = h.get("/v1/fleets/north").await;
    assert_eq!((s, &f["motors"]), (200, &json!(1)), "{f}");
    // An existing fleet needs no flag (made with PUT, with labels that stay).
    h.put_fleet("south", json!({"site": "lab"})).await;
    let m = h.create_motor(json!({"fleet": "south"})).await;
    let (_, f) = h.get("/v1/fleets/south").await;
    assert_eq!(
        (&f["motors"], &f["labels"]),
        (&json!(1), &json!({"site": "lab"}))
    );
    // A motor without a fleet needs none either.
    h.create_motor(json!({})).await;

    // gRPC: NOT_FOUND with the same message; create_fleet creates it.
    let e = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            fleet: Some("east".into()),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    for part in ["fleet east", "create_fleet"] {
        assert!(e.message().contains(part), "{part:?} missing: {e:?}");
    }
    let e = c
        .get_fleet(pb::GetFleetRequest {
            fleet_id: "east".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let made = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            fleet: Some("east".into()),
            create_fleet: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(made.fleet.as_deref(), Some("east"));
    let f = c
        .get_fleet(pb::GetFleetRequest {
            fleet_id: "east".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(f.motors, 1);
    let in_south = c
        .create_motor(pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            fleet: Some("south".into()),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(in_south.motor_id > m);
    let (_, motors) = h.get("/v1/motors").await;
    assert_eq!(motors["items"].as_array().unwrap().len(), 5, "{motors}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_unknown_field_error_lists_every_accepted_field() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let (s, b) = h
        .post("/v1/motors", &motor_doc(json!({"colour": "red"})))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("colour"));
    let msg = b["error"]["message"].as_str().unwrap().to_owned();
    assert!(
        msg.starts_with("unknown field `colour`, expected one of "),
        "{msg}"
    );
    let listed: BTreeSet<String> = msg
        .split('`')
        .skip(3)
        .step_by(2)
        .map(str::to_owned)
        .collect();

    // Every field of the motor document (the OpenAPI schema of MotorSpec, generated from
    // the type by utoipa, independently of serde) and every service field is listed...
    let (_, api) = h.get("/v1/openapi.json").await;
    let spec_props: BTreeSet<String> = api["components"]["schemas"]["MotorSpec"]["properties"]
        .as_object()
        .expect("MotorSpec schema")
        .keys()
        .cloned()
        .collect();
    assert!(spec_props.contains("health_parameters"), "{spec_props:?}");
    let service: BTreeSet<String> = ["fleet", "labels", "auto_prognosis", "create_fleet"]
        .map(str::to_owned)
        .into();
    let want: BTreeSet<String> = spec_props.union(&service).cloned().collect();
    // (The same document types the time filters and the receive time as date-times.)
    for path in [
        "/v1/motors/{motor_id}/estimates",
        "/v1/motors/{motor_id}/rul/history",
    ] {
        let params = api["paths"][path]["get"]["parameters"].as_array().unwrap();
        for name in ["since", "until"] {
            let p = params.iter().find(|p| p["name"] == name).expect(name);
            assert_eq!(
                (&p["in"], &p["schema"]["format"]),
                (&json!("query"), &json!("date-time")),
                "{path} {p}"
            );
        }
    }
    assert_eq!(
        api["components"]["schemas"]["EstimateView"]["properties"]["received_at"]["format"],
        "date-time"
    );
    assert_eq!(listed, want, "{msg}");
    assert_eq!(
        motor_phm::app::motors::NewMotorInput::accepted_fields().len(),
        want.len()
    );

    // ... and each listed field really is accepted: a document with it is not refused as
    // unknown (the defaults of the case-3 document, and valid service values).
    let defaults = json!({"fleet": "f", "create_fleet": true, "labels": {"k": "v"},
        "auto_prognosis": {"method": "pf", "samples": 200, "report_samples": 100},
        "integrator": "euler", "measurement_noise_std": {"speed": 0.1, "current": 0.01},
        "estimator": {}});
    h.put_fleet("f", json!({})).await;
    for f in &listed {
        let mut doc = motor_doc(json!({}));
        if let Some(v) = defaults.get(f.as_str()) {
            doc[f.as_str()] = v.clone();
        }
        assert!(doc.get(f.as_str()).is_some(), "no value for {f}");
        let (s, b) = h.post("/v1/motors", &doc).await;
        assert_eq!(s, 201, "{f}: {b}");
    }

    // A long unknown name is cut in the message, so the list survives the length limit.
    let long = "z".repeat(5000);
    let mut doc = motor_doc(json!({}));
    doc[long.as_str()] = json!(1);
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_eq!(s, 400, "{b}");
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.len() < 400 && msg.ends_with("`create_fleet`"), "{msg}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_csv_in_milliseconds_and_half_rate_data_are_rejected_naming_both_periods() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({})).await;
    let cycles = case3_cycles(2);
    let d = &cycles[0].1;

    // The same samples with the time column in milliseconds: dt reads 5 (s), not 0.005.
    let mut in_ms = d.clone();
    in_ms.dt = 5.0;
    let (s, b) = h.upload_csv(m, &[(0, in_ms)]).await;
    assert_error(s, &b, 400, "invalid_input", Some("cycles[0].dt"));
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(msg.contains("period 5 s") && msg.contains("0.005 s"), "{b}");

    // Half-rate data: every second sample, dt 0.01.
    let half = motor_phm::core::estimate::CycleData {
        dt: 0.01,
        voltage: d.voltage.iter().step_by(2).copied().collect(),
        current: d.current.iter().step_by(2).copied().collect(),
        speed: d.speed.iter().step_by(2).copied().collect(),
    };
    let path = format!("/v1/motors/{m}/cycles");
    let (s, b) = h.post(&path, &cycle_json(0, &half)).await;
    assert_error(s, &b, 400, "invalid_input", Some("dt"));
    let msg = b["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("period 0.01 s") && msg.contains("0.005 s"),
        "{b}"
    );
    // Nothing was stored by either.
    let (_, page) = h.get(&format!("/v1/motors/{m}/estimates")).await;
    assert_eq!(page["items"], json!([]), "{page}");

    // A motor that declares other rates takes the half-rate cycle with its own dt: the
    // estimate is the motor's health, not a rate artefact.
    let mut doc = motor_doc(json!({}));
    doc["cycle"]["accept_other_rates"] = json!(true);
    let (s, b) = h.post("/v1/motors", &doc).await;
    assert_eq!(s, 201, "{b}");
    let any_rate = b["motor_id"].as_i64().unwrap();
    let (s, b) = h
        .post(
            &format!("/v1/motors/{any_rate}/cycles"),
            &cycle_json(0, &half),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    let kt = b["health"]["torque_constant"]["mean"].as_f64().unwrap();
    assert!((kt - 1.28).abs() < 0.1, "K_t from half-rate data: {b}");
    h.server.shutdown().await.unwrap();
}
