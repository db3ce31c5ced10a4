//! The SQLite store against a migrated temporary file: WAL and foreign keys on, atomic job
//! claims under concurrency, crash recovery, all-or-nothing cycle batches through the upload
//! write path `store_cycles`.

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
    assert_eq!(s.recover_jobs(5).await.unwrap(), 1);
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

/// The cycles stored for the motor: cycle → (voltage bytes, estimate).
async fn stored(s: &Store, m: i64) -> Vec<(u32, Vec<u8>, serde_json::Value)> {
    let all: Vec<u32> = (0..20).collect();
    s.existing_cycles(m, &all)
        .await
        .unwrap()
        .into_iter()
        .map(|(c, (samples, estimate))| (c, samples.voltage, estimate))
        .collect()
}

#[tokio::test]
async fn store_cycles_stores_a_good_batch_whole_and_a_conflicting_batch_not_at_all() {
    // `store_cycles` is the write path of every upload (REST JSON and CSV, gRPC stream).
    let (_d, s) = store().await;
    let m = motor(&s).await;
    // A good batch: every row is new and stored, with its samples and estimate.
    let out = s
        .store_cycles(m, &[cycle(1, 10.0), cycle(2, 11.0), cycle(3, 12.0)])
        .await
        .unwrap();
    assert_eq!(out, vec![None, None, None]);
    let rows = stored(&s, m).await;
    assert_eq!(
        rows.iter().map(|r| (r.0, r.1.clone())).collect::<Vec<_>>(),
        vec![
            (1, encode_f64s(&[10.0, 10.0])),
            (2, encode_f64s(&[11.0, 11.0])),
            (3, encode_f64s(&[12.0, 12.0])),
        ]
    );
    assert_eq!(rows[0].2, cycle(1, 10.0).estimate);

    // Re-sending a stored cycle with identical samples is no conflict: the stored estimate
    // comes back (`Some`), and the new cycle of the same batch is stored.
    let mut again = cycle(2, 11.0);
    again.estimate = json!({"recomputed": true});
    let out = s.store_cycles(m, &[again, cycle(4, 13.0)]).await.unwrap();
    assert_eq!(out, vec![Some(cycle(2, 11.0).estimate), None]);
    assert_eq!(s.last_cycle(m).await.unwrap(), Some(4));
    let before = stored(&s, m).await;

    // One conflict (cycle 2 with other samples) in the middle of a batch: nothing of the
    // batch is written, neither the new cycles before it nor those after it.
    let err = s
        .store_cycles(
            m,
            &[cycle(5, 1.0), cycle(6, 1.0), cycle(2, 99.0), cycle(7, 1.0)],
        )
        .await
        .unwrap_err();
    assert!(
        matches!(err, StoreError::CycleConflict { index: 2, cycle: 2 }),
        "{err:?}"
    );
    assert_eq!(
        stored(&s, m).await,
        before,
        "the conflicting batch left no row"
    );
    // A conflict on the single-cycle path (autocommit) changes nothing either.
    let err = s.store_cycles(m, &[cycle(3, 0.5)]).await.unwrap_err();
    assert!(
        matches!(err, StoreError::CycleConflict { index: 0, cycle: 3 }),
        "{err:?}"
    );
    // A different dt is a different cycle too, even with the same sample values.
    let mut other_dt = cycle(4, 13.0);
    other_dt.samples.dt = 0.01;
    assert!(matches!(
        s.store_cycles(m, &[cycle(8, 1.0), other_dt]).await,
        Err(StoreError::CycleConflict { index: 1, cycle: 4 })
    ));
    assert_eq!(stored(&s, m).await, before);
    assert_eq!(s.last_cycle(m).await.unwrap(), Some(4));

    // Unknown motor: the foreign key refuses the rows, on both paths.
    assert!(s.store_cycles(999, &[cycle(1, 1.0)]).await.is_err());
    assert!(
        s.store_cycles(999, &[cycle(1, 1.0), cycle(2, 1.0)])
            .await
            .is_err()
    );
    assert!(stored(&s, 999).await.is_empty());
}
