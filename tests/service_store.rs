//! The SQLite store against a migrated temporary file: WAL and foreign keys on, atomic job
//! claims under concurrency, crash recovery, all-or-nothing cycle batches.

use motor_phm::store::{
    CycleSamples, JobStatus, NewCycle, NewMotor, Store, StoreError, encode_f64s,
};
use serde_json::json;
use std::collections::BTreeSet;

async fn store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("s.db").display());
    (dir, Store::open(&url, 8).await.unwrap())
}

async fn motor(s: &Store) -> i64 {
    s.insert_motor(&NewMotor {
        tenant: "default".into(),
        fleet_id: Some("f".into()),
        name: "m".into(),
        spec: json!({}),
        labels: Default::default(),
        auto_prognosis: None,
    })
    .await
    .unwrap()
    .motor_id
}

fn cycle(c: u32, v: f64) -> NewCycle {
    NewCycle {
        samples: CycleSamples {
            cycle: c,
            dt: 0.005,
            voltage: encode_f64s(&[v, v]),
            current: encode_f64s(&[0.0, 0.1]),
            speed: encode_f64s(&[0.0, 1.0]),
        },
        performance: 1.0,
        estimate: json!({"health": {}, "performance": 1.0, "covariance": []}),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_claims_hand_each_job_to_exactly_one_worker() {
    let (_d, s) = store().await;
    let m = motor(&s).await;
    for _ in 0..40 {
        s.create_job(m, &json!({}), 100).await.unwrap();
    }
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let s = s.clone();
        tasks.push(tokio::spawn(async move {
            let mut got = Vec::new();
            while let Some(j) = s.claim_next_job().await.unwrap() {
                assert_eq!((j.status, j.attempts), (JobStatus::Running, 1));
                got.push(j.job_id);
            }
            got
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    let unique: BTreeSet<i64> = all.iter().copied().collect();
    assert_eq!((all.len(), unique.len()), (40, 40));
}

#[tokio::test]
async fn queue_capacity_recovery_and_finishing_once() {
    let (_d, s) = store().await;
    let m = motor(&s).await;
    let a = s.create_job(m, &json!({"n": 1}), 2).await.unwrap();
    s.create_job(m, &json!({"n": 2}), 2).await.unwrap();
    assert!(matches!(
        s.create_job(m, &json!({}), 2).await,
        Err(StoreError::QueueFull { capacity: 2 })
    ));
    let claimed = s.claim_next_job().await.unwrap().unwrap();
    assert_eq!(claimed.job_id, a.job_id);
    // A crash leaves it running; recovery re-queues it.
    assert_eq!(s.recover_jobs().await.unwrap(), 1);
    assert_eq!(
        s.get_job(a.job_id).await.unwrap().unwrap().status,
        JobStatus::Queued
    );
    let again = s.claim_next_job().await.unwrap().unwrap();
    assert_eq!((again.job_id, again.attempts), (a.job_id, 2));
    let report = json!({"current_cycle": 9, "system": {"eol": {"median": 20, "lower": 18, "upper": 22}, "rul": {"median": 11, "lower": 9, "upper": 13}}});
    assert!(
        s.succeed_job(&again, &report, &json!({"samples": []}), 9, 9.0)
            .await
            .unwrap()
    );
    // A second finish of the same job is refused (it is no longer running).
    assert!(
        !s.succeed_job(&again, &report, &json!({}), 9, 9.0)
            .await
            .unwrap()
    );
    assert_eq!(s.get_rul(m).await.unwrap().unwrap().job_id, Some(a.job_id));
    assert!(s.get_posterior(a.job_id).await.unwrap().is_some());
}

#[tokio::test]
async fn a_cycle_batch_is_all_or_nothing_and_foreign_keys_hold() {
    let (_d, s) = store().await;
    let m = motor(&s).await;
    s.insert_cycles(m, &[cycle(1, 10.0)]).await.unwrap();
    let err = s
        .insert_cycles(m, &[cycle(2, 10.0), cycle(1, 10.0)])
        .await
        .unwrap_err();
    assert!(matches!(err, StoreError::Duplicate("cycle")), "{err:?}");
    assert_eq!(
        s.last_cycle(m).await.unwrap(),
        Some(1),
        "cycle 2 was rolled back"
    );
    let existing = s.existing_cycles(m, &[1, 2]).await.unwrap();
    assert_eq!(existing.keys().copied().collect::<Vec<_>>(), vec![1]);
    assert_eq!(existing[&1].0.voltage, encode_f64s(&[10.0, 10.0]));
    // Unknown motor: the foreign key refuses the row.
    assert!(s.insert_cycles(999, &[cycle(1, 1.0)]).await.is_err());
}
