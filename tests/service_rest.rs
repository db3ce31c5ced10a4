//! The REST API end to end on the paper's case 3: fleet and motor → upload cycles 0..109
//! (CSV batch, single JSON cycles out of order, an identical re-upload) → prognosis job →
//! poll to success → system EOL within ±6 of the true 364 → what-if → RUL lists → plan.

mod service_common;

use serde_json::{Value, json};
use service_common::*;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn case3_over_rest_from_upload_to_maintenance_plan() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;

    let (s, fleet) = h
        .send(
            h.http
                .put(h.url("/v1/fleets/quad-7"))
                .json(&json!({"labels": {"site": "lab"}})),
        )
        .await;
    assert_eq!(s, 200, "{fleet}");
    let m = h
        .create_motor(json!({"fleet": "quad-7", "labels": {"role": "front-left"}}))
        .await;
    let (s, motor) = h.get(&format!("/v1/motors/{m}")).await;
    assert_eq!(
        (s, motor["fleet"].as_str(), motor["name"].as_str()),
        (200, Some("quad-7"), Some("sim-case3")),
        "{motor}"
    );

    // Cycles 0..49 in one CSV batch, 109 down to 50 one by one (backfill order), then an
    // identical re-upload of cycle 5.
    let cycles = case3_cycles(110);
    let (s, batch) = h.upload_csv(m, &cycles[..50]).await;
    assert_eq!(s, 201, "{batch}");
    assert_eq!(
        (batch["created"].as_u64(), batch["unchanged"].as_u64()),
        (Some(50), Some(0))
    );
    let first = &batch["cycles"][0];
    assert!(
        (first["health"]["torque_constant"]["mean"].as_f64().unwrap() - 1.28).abs() < 0.01,
        "{first}"
    );
    assert!(
        (first["health"]["load_torque"]["mean"].as_f64().unwrap() - 0.05).abs() < 0.005,
        "{first}"
    );
    assert!(first["performance"].as_f64().is_some());
    for (c, d) in cycles[50..].iter().rev() {
        let (s, b) = h
            .post(&format!("/v1/motors/{m}/cycles"), &cycle_json(*c, d))
            .await;
        assert_eq!(s, 201, "{b}");
        assert_eq!(b["cycle"].as_u64(), Some(u64::from(*c)));
    }
    let (s, again) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(5, &cycles[5].1),
        )
        .await;
    assert_eq!((s, &again["created"]), (200, &json!(false)), "{again}");
    assert_eq!(again["health"], batch["cycles"][5]["health"]);

    // Health history, paged.
    let (_, page) = h.get(&format!("/v1/motors/{m}/estimates?limit=100")).await;
    assert_eq!(page["items"].as_array().unwrap().len(), 100);
    let next = page["next_after"].as_u64().unwrap();
    assert_eq!(next, 99);
    let (_, rest) = h
        .get(&format!("/v1/motors/{m}/estimates?after={next}&limit=100"))
        .await;
    assert_eq!(rest["items"].as_array().unwrap().len(), 10);
    assert!(rest["next_after"].is_null());

    // Prognosis job.
    let (s, created) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"samples": 2000, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{created}");
    let job_id = created["job_id"].as_i64().unwrap();
    let job = h.wait_job(job_id, Duration::from_secs(600)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"].as_f64(), Some(1.0));
    assert_eq!(job["attempts"].as_i64(), Some(1));
    let result = &job["result"];
    assert_eq!(result["current_cycle"].as_u64(), Some(109));
    let eol = result["system"]["eol"]["median"].as_f64().unwrap();
    assert!(
        (eol - 364.0).abs() <= 6.0,
        "system EOL median {eol}, truth 364"
    );

    // Latest RUL of the motor, age 0 cycles.
    let (s, rul) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(s, 200, "{rul}");
    assert_eq!(
        (
            rul["source"].as_str(),
            rul["job_id"].as_i64(),
            rul["age_cycles"].as_u64()
        ),
        (Some("job"), Some(job_id), Some(0))
    );
    assert_eq!(rul["system_eol"], result["system"]["eol"]);

    // Health indices appear in the history once a prognosis exists.
    let (_, page) = h.get(&format!("/v1/motors/{m}/estimates?after=108")).await;
    let hi = &page["items"][0]["health_index"];
    assert!(
        hi["torque_constant"]
            .as_f64()
            .is_some_and(|v| v > 0.05 && v < 0.4),
        "{page}"
    );

    // What-if from the stored posterior: replacing the bearing (load torque) moves the system
    // EOL out to where the magnet (k_T) fails, about 682.
    let (s, wi) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["load_torque"], "mode": "frozen"}),
        )
        .await;
    assert_eq!(s, 200, "{wi}");
    let wi_eol = wi["system_eol"]["median"].as_f64().unwrap();
    assert!((wi_eol - 682.0).abs() <= 20.0, "what-if EOL {wi_eol}: {wi}");
    let (s, wi2) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["load_torque"], "mode": "frozen"}),
        )
        .await;
    assert_eq!((s, &wi2), (200, &wi), "what-if is deterministic");

    // A second motor of the fleet, prognosed from cycle 59: more life left, so it sorts after.
    let m2 = h
        .create_motor(json!({"fleet": "quad-7", "labels": {"role": "front-right"}}))
        .await;
    let (s, b) = h.upload_csv(m2, &cycles[..60]).await;
    assert_eq!(s, 201, "{b}");
    let (_, c2) = h
        .post(
            &format!("/v1/motors/{m2}/prognoses"),
            &json!({"samples": 2000, "seed": 2}),
        )
        .await;
    let job2 = h
        .wait_job(c2["job_id"].as_i64().unwrap(), Duration::from_secs(600))
        .await;
    assert_eq!(job2["status"], "succeeded", "{job2}");
    // A third motor elsewhere, without a prognosis.
    h.create_motor(json!({"fleet": "wheels"})).await;

    let (s, list) = h.get("/v1/fleets/quad-7/rul").await;
    assert_eq!(s, 200, "{list}");
    let ids: Vec<i64> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["motor_id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, vec![m, m2], "{list}");
    let lowers: Vec<f64> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["system_rul"]["lower"].as_f64().unwrap())
        .collect();
    assert!(lowers[0] <= lowers[1], "{lowers:?}");
    let (_, all) = h.get("/v1/rul").await;
    let rows = all["items"].as_array().unwrap();
    assert_eq!(
        rows.len(),
        3,
        "every motor, with or without a prognosis: {all}"
    );
    assert_eq!(rows[2]["status"], "no_prognosis", "{all}");
    assert!(rows[2]["system_rul"].is_null(), "{all}");
    let (_, full) = h.get("/v1/rul?view=full").await;
    assert_eq!(
        full["items"].as_array().unwrap().len(),
        2,
        "full: prognoses only"
    );
    assert!(full["items"][0]["result"]["system"].is_object(), "{full}");
    // Keyset paging: one row per page, following `next`, gives the same order.
    let mut paged = Vec::new();
    let mut link = Some("/v1/rul?limit=1".to_owned());
    while let Some(l) = link {
        let (s, page) = h.get(&l).await;
        assert_eq!(s, 200, "{page}");
        assert!(page["items"].as_array().unwrap().len() <= 1);
        paged.extend(
            page["items"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r["motor_id"].clone()),
        );
        link = page["next"].as_str().map(str::to_owned);
    }
    let ids_all: Vec<Value> = rows.iter().map(|r| r["motor_id"].clone()).collect();
    assert_eq!(paged, ids_all);
    let (s, b) = h.get("/v1/rul?after=nonsense").await;
    assert_error(s, &b, 400, "invalid_input", Some("after"));
    let (_, by_label) = h.get("/v1/rul?label=role%3Dfront-right").await;
    let ids: Vec<i64> = by_label["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["motor_id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, vec![m2]);
    let (_, by_fleet_label) = h.get("/v1/rul?label=site=lab").await;
    assert_eq!(
        by_fleet_label["items"].as_array().unwrap().len(),
        2,
        "fleet labels match too"
    );
    let (s, b) = h.get("/v1/fleets/nowhere/rul").await;
    assert_error(s, &b, 404, "not_found", None);

    // Maintenance plan: one replacement per 100-cycle window over 400 cycles, 5% tolerance.
    let (s, plan) = h
        .post(
            "/v1/fleets/quad-7/maintenance-plan",
            &json!({"horizon": 400, "window": 100, "capacity": 1, "risk_tolerance": 0.05}),
        )
        .await;
    assert_eq!(s, 200, "{plan}");
    let services = plan["services"].as_array().unwrap();
    assert_eq!(services.len(), 2, "{plan}");
    assert_eq!(
        services[0]["motor_id"].as_i64(),
        Some(m),
        "most at risk first: {plan}"
    );
    assert_eq!(services[0]["replace"], json!(["load_torque"]), "{plan}");
    let w0 = services[0]["window"].as_u64().unwrap();
    let w1 = services[1]["window"].as_u64().unwrap();
    assert_ne!(w0, w1, "capacity 1 per window: {plan}");
    for s in services {
        assert!(s["risk_before_service"].as_f64().unwrap() <= 0.05, "{plan}");
        assert!(
            s["risk_after_service"].as_f64().unwrap() < s["risk_without_service"].as_f64().unwrap(),
            "{plan}"
        );
    }

    // Jobs of a motor.
    let (_, jobs) = h.get(&format!("/v1/motors/{m}/prognoses")).await;
    assert_eq!(jobs["items"][0]["job_id"].as_i64(), Some(job_id));

    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_rul_advances_the_persisted_filter_on_every_upload() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h
        .create_motor(json!({"auto_prognosis": {"method": "rpf", "samples": 1000, "seed": 3}}))
        .await;
    let cycles = case3_cycles(110);
    let mut latencies = Vec::new();
    let mut last: Option<Value> = None;
    for (c, d) in &cycles {
        let t = std::time::Instant::now();
        let (s, b) = h
            .post(&format!("/v1/motors/{m}/cycles"), &cycle_json(*c, d))
            .await;
        latencies.push(t.elapsed());
        assert_eq!(s, 201, "{b}");
        if *c >= 3 {
            let rul = &b["rul"];
            assert_eq!(
                rul["computed_at_cycle"].as_u64(),
                Some(u64::from(*c)),
                "{b}"
            );
            if let Some(prev) = &last {
                assert_ne!(prev, rul, "the RUL is refreshed on every upload");
            }
            last = Some(rul.clone());
        } else {
            assert!(b.get("rul").is_none(), "{b}");
        }
    }
    latencies.sort();
    eprintln!(
        "upload → fresh live RUL: p50 {:?}, max {:?} (debug build)",
        latencies[latencies.len() / 2],
        latencies.last().unwrap()
    );
    let (s, rul) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(s, 200, "{rul}");
    assert_eq!(
        (
            rul["source"].as_str(),
            rul["computed_at_cycle"].as_u64(),
            rul["age_cycles"].as_u64()
        ),
        (Some("live"), Some(109), Some(0))
    );
    let eol = rul["system_eol"]["median"].as_f64().unwrap();
    assert!((eol - 364.0).abs() <= 40.0, "live system EOL median {eol}");

    // A backfilled (older) cycle is stored but does not move the filter backwards.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(200, &cycles[0].1),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    let (_, rul_after) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(rul_after["computed_at_cycle"].as_u64(), Some(200));
    h.server.shutdown().await.unwrap();
}
