//! `--durability full`: concurrent uploads share fsynced group commits, and each upload stays
//! all or nothing (a conflicting batch in a group fails alone).

mod service_common;

use motor_phm::store::Durability;
use serde_json::json;
use service_common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_durability_groups_concurrent_uploads_and_keeps_each_all_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let mut args = args_for(&db);
    args.durability = Durability::Full;
    let h = Harness::start(args).await;
    let motors: Vec<i64> = {
        let mut v = Vec::new();
        for _ in 0..4 {
            v.push(h.create_motor(json!({})).await);
        }
        v
    };
    let cycles = case3_cycles(20);
    // 8 clients upload concurrently: every motor gets its 20 cycles from two clients at once
    // (the same samples: one 201 and one 200 per cycle).
    let mut tasks = Vec::new();
    for client in 0..8usize {
        let m = motors[client % 4];
        let url = h.url(&format!("/v1/motors/{m}/cycles"));
        let http = h.http.clone();
        let cycles = cycles.clone();
        tasks.push(tokio::spawn(async move {
            let mut created = 0;
            for (c, d) in &cycles {
                let r = http
                    .post(&url)
                    .json(&cycle_json(*c, d))
                    .send()
                    .await
                    .unwrap();
                let s = r.status().as_u16();
                assert!(s == 201 || s == 200, "{s} {}", r.text().await.unwrap());
                created += usize::from(s == 201);
            }
            created
        }));
    }
    let mut created = 0;
    for t in tasks {
        created += t.await.unwrap();
    }
    assert_eq!(created, 4 * 20, "every cycle created exactly once");
    // A batch with one conflicting cycle fails whole, also inside a group.
    let mut bad = cycles[..3].to_vec();
    bad[2].1.speed[5] += 1.0;
    let extra = case3_cycles(23)[20..].to_vec();
    let (s, b) = h
        .upload_csv(motors[0], &[extra.clone(), bad].concat())
        .await;
    assert_error(s, &b, 409, "conflict", None);
    let (_, page) = h
        .get(&format!("/v1/motors/{}/estimates?limit=1000", motors[0]))
        .await;
    assert_eq!(
        page["items"].as_array().unwrap().len(),
        20,
        "nothing of the failed batch"
    );
    let (s, b) = h.upload_csv(motors[0], &extra).await;
    assert_eq!(s, 201, "{b}");
    h.server.shutdown().await.unwrap();

    // Everything acknowledged is there after a restart.
    let h = Harness::start(args_for(&db)).await;
    for (i, m) in motors.iter().enumerate() {
        let (_, page) = h.get(&format!("/v1/motors/{m}/estimates?limit=1000")).await;
        let want = if i == 0 { 23 } else { 20 };
        assert_eq!(page["items"].as_array().unwrap().len(), want);
    }
    h.server.shutdown().await.unwrap();
}
