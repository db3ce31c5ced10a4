//! The REST API end to end on the paper's case 3: fleet and motor → upload cycles 0..109
//! (CSV batch, single JSON cycles out of order, an identical re-upload) → prognosis job →
//! poll to success → system EOL within ±6 of the true 364 → what-if → RUL lists → plan.

mod service_common;

use motor_phm::core::physics::simulate::{health_at, paper_case};
use motor_phm::core::physics::{HealthParameter, MotorParams};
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
    // Restart mode at a later cycle: a new bearing at cycle 200 that degrades again. The truth
    // is 481 (`tests/prognosis.rs::what_if_truths_come_from_the_simulator`, and
    // `tests/data/golden.py`); ±15 as for the other what-ifs of a 2000-sample posterior, and the
    // 95 % interval must contain it.
    let (s, wr) = h
        .post(
            &format!("/v1/motors/{m}/what-if"),
            &json!({"replace": ["load_torque"], "mode": "restart", "at_cycle": 200}),
        )
        .await;
    assert_eq!(s, 200, "{wr}");
    assert_eq!(
        (wr["mode"].as_str(), wr["at_cycle"].as_u64()),
        (Some("restart"), Some(200)),
        "{wr}"
    );
    let e = &wr["system_eol"];
    let (med, lo, hi) = (
        e["median"].as_f64().unwrap(),
        e["lower"].as_f64().unwrap(),
        e["upper"].as_f64().unwrap(),
    );
    assert!(
        (med - 481.0).abs() <= 15.0 && lo <= 481.0 && 481.0 <= hi,
        "restart of T_L at 200: {wr}"
    );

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
    h.create_motor(json!({"fleet": "wheels", "create_fleet": true}))
        .await;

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
    // Prognoses written before the summary table existed (no `rul_summary` rows): the fleet
    // view reads their full documents instead and answers the same.
    let without_age = |mut v: serde_json::Value| {
        for r in v["items"].as_array_mut().unwrap() {
            r.as_object_mut().unwrap().remove("age_seconds");
        }
        v
    };
    let deleted = db_execute(&dir.path().join("phm.db"), "delete from rul_summary", &[]).await;
    assert_eq!(deleted, 2, "one summary per motor with a prognosis");
    let (_, legacy) = h.get("/v1/rul").await;
    assert_eq!(without_age(legacy), without_age(all.clone()));
    let (_, full) = h.get("/v1/rul?view=full").await;
    assert_eq!(
        full["items"].as_array().unwrap().len(),
        2,
        "full: prognoses only"
    );
    assert!(full["items"][0]["result"]["system"].is_object(), "{full}");
    // `limit` bounds the full view too (the first rows of the same order), with or without a
    // label filter (matched after the query).
    let first = |v: &Value| {
        v["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["motor_id"].as_i64().unwrap())
            .collect::<Vec<_>>()
    };
    let (_, one) = h.get("/v1/rul?view=full&limit=1").await;
    assert_eq!(first(&one), first(&full)[..1].to_vec(), "{one}");
    let (_, right) = h
        .get("/v1/rul?view=full&limit=1&label=role%3Dfront-right")
        .await;
    assert_eq!(first(&right), vec![m2], "{right}");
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

/// What the live filter's state shows through the API: the posterior medians of the health
/// parameters and of S now, from the stored live prognosis (`GET /v1/motors/{id}/rul`).
fn live_medians(rul: &Value) -> Vec<f64> {
    let r = &rul["result"];
    let mut v: Vec<f64> = r["components"]
        .as_array()
        .unwrap_or_else(|| panic!("no components: {rul}"))
        .iter()
        .map(|c| c["current"].as_f64().unwrap())
        .collect();
    v.push(r["system"]["current"].as_f64().unwrap());
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_rul_advances_the_persisted_filter_on_every_upload() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h
        .create_motor(json!({"auto_prognosis": {"method": "rpf", "samples": 1000, "seed": 3}}))
        .await;
    let cycles = case3_cycles(110);
    // Cycles 0..=89 and 100..=109 in order: 90..=99 are left out, to be backfilled below.
    let order: Vec<usize> = (0..90).chain(100..110).collect();
    let mut latencies = Vec::new();
    let mut last: Option<Vec<f64>> = None;
    let (mut uploads, mut worst) = (3u32, 0.0f64);
    for &k in &order {
        let (c, d) = &cycles[k];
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
            let (_, stored) = h.get(&format!("/v1/motors/{m}/rul")).await;
            assert_eq!(stored["system_eol"], rul["system_eol"], "{stored}");
            // The filter stepped: every posterior median moved (a filter that is not stepped,
            // only relabelled with the new cycle, keeps its particles and so its medians).
            let now = live_medians(&stored);
            if let Some(prev) = &last {
                for (j, (a, b)) in prev.iter().zip(&now).enumerate() {
                    assert!(
                        a != b,
                        "cycle {c}: posterior median {j} did not move ({a}): the live filter was not stepped"
                    );
                }
            }
            last = Some(now);
            // ... and it follows the data: from 30 observations on, each posterior median is
            // nearer the true health of cycle c than half the way the motor has degraded since
            // cycle 0, |h(c) − h₀| / 2 (k_T: 8.7e-3 at cycle 30, 3.2e-2 at 109; T_L: 3.1e-3 and
            // 1.3e-2), i.e. it knows how far along its degradation the motor is. A filter that
            // stopped following the data is off by the whole way travelled since it stopped;
            // one that ignores its observations follows its prior instead. The bound is loose on
            // purpose: the live RPF (1000 particles) lags the trend, up to 10σ on k_T at cycle
            // 107 (σ = 0.0012, one cycle's EKF spread; a known gap, printed below).
            uploads += 1;
            let truth = health_at(
                &MotorParams::PAPER_SIMULATION,
                &paper_case(3),
                f64::from(*c),
            );
            for comp in stored["result"]["components"].as_array().unwrap() {
                let (p, sigma) = match comp["parameter"].as_str().unwrap() {
                    "torque_constant" => (HealthParameter::TorqueConstant, 0.0012),
                    "load_torque" => (HealthParameter::LoadTorque, 0.0006),
                    other => panic!("unexpected component {other}"),
                };
                let median = comp["current"].as_f64().unwrap();
                let err = (median - truth.get(p)).abs();
                if uploads >= 30 {
                    worst = worst.max(err / sigma);
                    let bound = 0.5 * (truth.get(p) - MotorParams::PAPER_SIMULATION.get(p)).abs();
                    assert!(
                        err <= bound,
                        "cycle {c}: live {p:?} median {median}, truth {}: off by {err:.2e} > {bound:.2e}; the live filter does not follow the data",
                        truth.get(p)
                    );
                }
            }
        } else {
            assert!(b.get("rul").is_none(), "{b}");
        }
    }
    eprintln!("live filter: worst tracking error from 30 observations on {worst:.1} σ");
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
    // The physics: the truth is 364 (`tests/data/golden.py`); the live filter sees 100 of the
    // 110 cycles and reports with 1000 particles, hence the wider ±40 than a job's ±6.
    let eol = rul["system_eol"]["median"].as_f64().unwrap();
    assert!((eol - 364.0).abs() <= 40.0, "live system EOL median {eol}");

    // Backfill: the older cycles 90..=99 are stored (and estimated) but not fed to the filter,
    // which moves forward only: its cycle, state and prognosis stay exactly as they were.
    for (c, d) in &cycles[90..100] {
        let (s, b) = h
            .post(&format!("/v1/motors/{m}/cycles"), &cycle_json(*c, d))
            .await;
        assert_eq!(s, 201, "{b}");
        assert_eq!(b["created"], json!(true), "{b}");
        assert!(b.get("rul").is_none(), "a backfill gives no fresh RUL: {b}");
    }
    let (_, after) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(after["computed_at_cycle"].as_u64(), Some(109), "{after}");
    assert_eq!(
        after["result"], rul["result"],
        "the backfill moved the live filter"
    );
    let (_, page) = h
        .get(&format!("/v1/motors/{m}/estimates?after=89&limit=10"))
        .await;
    let got: Vec<u64> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["cycle"].as_u64().unwrap())
        .collect();
    assert_eq!(
        got,
        (90..100).collect::<Vec<u64>>(),
        "backfilled cycles stored"
    );

    // A newer cycle after the gap steps the filter again.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(200, &cycles[0].1),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    assert_eq!(b["rul"]["computed_at_cycle"].as_u64(), Some(200), "{b}");
    let (_, rul_after) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(rul_after["computed_at_cycle"].as_u64(), Some(200));
    assert_ne!(live_medians(&rul_after), live_medians(&rul));

    // The server keeps the filter in memory between uploads and stores a checkpoint every
    // few dozen cycles with a journal of the cycles since. Its document is exactly the
    // one-call filter's over the same estimates in the same order; and a server started
    // afresh on the database (nothing in memory) replays checkpoint and journal and steps on
    // exactly as the one that never stopped.
    use motor_phm::app::numerics::{CycleEstimate, estimate_cycle, live_step};
    let spec = motor_phm::core::spec::MotorSpec::from_json(MOTOR_JSON).unwrap();
    let auto: motor_phm::app::AutoPrognosis =
        serde_json::from_value(json!({"method": "rpf", "samples": 1000, "seed": 3})).unwrap();
    let estimate = |d| estimate_cycle(&spec, d).unwrap();
    let mut folded: Vec<(u32, CycleEstimate)> = order
        .iter()
        .map(|&k| (cycles[k].0, estimate(&cycles[k].1)))
        .collect();
    folded.push((200, estimate(&cycles[0].1)));
    let one_call = |folded: &[(u32, CycleEstimate)]| {
        let (_, report) = live_step(&spec, &auto, None, &[], folded).unwrap().unwrap();
        serde_json::to_value(report.unwrap()).unwrap()
    };
    assert!(
        rul_after["result"] == one_call(&folded),
        "the live document is not the one-call filter's over the same cycles"
    );
    h.server.shutdown().await.unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(201, &cycles[1].1),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    folded.push((201, estimate(&cycles[1].1)));
    let (_, restarted) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(restarted["computed_at_cycle"].as_u64(), Some(201));
    assert!(
        restarted["result"] == one_call(&folded),
        "after a restart the live filter is not the one that never stopped"
    );

    // The server steps the filter while it stores the cycles, guessing they are all new. In a
    // batch with a stored cycle (201) beside a new one (202) the filter must fold 202 alone
    // (201 is not newer than its last cycle, so neither path folds it). An identical
    // re-upload (every cycle stored: the guessed step is dropped) folds nothing, and the next
    // new cycle steps on from the stored filter.
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &json!([cycle_json(201, &cycles[1].1), cycle_json(202, &cycles[2].1)]),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    assert_eq!(
        (b["created"].as_u64(), b["unchanged"].as_u64()),
        (Some(1), Some(1)),
        "{b}"
    );
    assert_eq!(b["rul"]["computed_at_cycle"].as_u64(), Some(202), "{b}");
    folded.push((202, estimate(&cycles[2].1)));
    let (_, guessed_wrong) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert!(
        guessed_wrong["result"] == one_call(&folded),
        "a batch with a stored cycle folded it into the live filter again"
    );
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(202, &cycles[2].1),
        )
        .await;
    assert_eq!(s, 200, "{b}");
    assert!(
        b.get("rul").is_none(),
        "an identical re-upload gives no fresh RUL: {b}"
    );
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/cycles"),
            &cycle_json(203, &cycles[3].1),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    folded.push((203, estimate(&cycles[3].1)));
    let (_, next) = h.get(&format!("/v1/motors/{m}/rul")).await;
    assert_eq!(next["computed_at_cycle"].as_u64(), Some(203));
    assert!(
        next["result"] == one_call(&folded),
        "after an identical re-upload the live filter is not the one over the new cycles"
    );

    // A second server on the same database steps the filter (204): the first one's cached
    // filter (at 203) is then stale, and its next upload (205) must step the stored one.
    let h2 = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    for (server, c, k) in [(&h2, 204, 4), (&h, 205, 5)] {
        let (s, b) = server
            .post(
                &format!("/v1/motors/{m}/cycles"),
                &cycle_json(c, &cycles[k].1),
            )
            .await;
        assert_eq!(s, 201, "{b}");
        folded.push((c, estimate(&cycles[k].1)));
        let (_, doc) = server.get(&format!("/v1/motors/{m}/rul")).await;
        assert_eq!(doc["computed_at_cycle"].as_u64(), Some(u64::from(c)));
        assert!(
            doc["result"] == one_call(&folded),
            "cycle {c}: the live filter is not the stored one stepped on"
        );
    }
    h2.server.shutdown().await.unwrap();
    h.server.shutdown().await.unwrap();
}
