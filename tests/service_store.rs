//! The store against a real database of the test backend (a migrated temporary SQLite file,
//! or a fresh PostgreSQL database with `MOTOR_PHM_TEST_BACKEND=postgres`): atomic job claims
//! under concurrency, crash recovery, all-or-nothing cycle batches through the upload write
//! path `store_cycles`. Then several replicas on one PostgreSQL database (whenever a test
//! cluster is available, whatever the backend): claims exactly once across replicas, a dead
//! replica's job re-queued after its lease and finished once elsewhere, concurrent uploads of
//! one motor through different replicas, live state that never goes backwards, and three
//! real servers sharing one database.

mod service_common;

use motor_phm::store::{
    CycleSamples, JobStatus, LiveRecord, LiveVersion, NewCycle, NewMotor, ReceivedRange, RulDoc,
    Store, StoreError, StoreOptions, encode_f64s,
};
use serde_json::json;
use service_common::{
    Backend, Harness, backend, case3_cycles, database_url, db_execute, fresh_postgres,
};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

/// A test document as its own summary (a full report decodes into its summary too).
fn rul_doc(v: &serde_json::Value, lower: f64) -> RulDoc<'_> {
    RulDoc {
        result: v,
        summary: v,
        lower,
        current: 1.0,
        threshold: 0.0,
        eol_median: None,
    }
}

async fn store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    let url = database_url(&dir.path().join("s.db"));
    (dir, Store::open(&url, 8).await.unwrap())
}

async fn motor(s: &Store) -> i64 {
    s.insert_motor(&NewMotor {
        tenant: "default".into(),
        fleet_id: Some("f".into()),
        create_fleet: true,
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
        s.succeed_job(&again, &json!({"samples": []}), 9, rul_doc(&report, 9.0))
            .await
            .unwrap()
    );
    // A second finish of the same job is refused (it is no longer running).
    assert!(
        !s.succeed_job(&again, &json!({}), 9, rul_doc(&report, 9.0))
            .await
            .unwrap()
    );
    assert_eq!(s.get_rul(m).await.unwrap().unwrap().job_id, Some(a.job_id));
    assert!(s.get_posterior(a.job_id).await.unwrap().is_some());
}

/// The cycles stored for the motor, read back through the service's read paths (the
/// estimates page and the samples of each cycle): cycle → (voltage samples, estimate).
#[tokio::test]
async fn fleet_reads_the_summary_and_falls_back_to_the_document_of_an_older_row() {
    // SQLite whatever the suite's backend: the older row is made with SQL below.
    let d = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", d.path().join("store.db").display());
    let s = Store::open(&url, 8).await.unwrap();
    let m = motor(&s).await;
    let doc = json!({"current_cycle": 5, "system": {"current": 1.0}});
    let summary = json!({"current_cycle": 5});
    let rul = RulDoc {
        result: &doc,
        summary: &summary,
        lower: 3.0,
        current: 1.0,
        threshold: 0.0,
        eol_median: None,
    };
    s.put_live(m, 5, b"state", Some(rul)).await.unwrap();
    let filter = motor_phm::store::MotorFilter {
        tenant: "default".into(),
        ..Default::default()
    };
    let read = |rows: Vec<motor_phm::store::overview::OverviewRow>| {
        let r = rows.into_iter().next().unwrap().rul.unwrap();
        (r.summary, r.result)
    };
    assert_eq!(
        read(s.overview(&filter).await.unwrap()),
        (summary.clone(), None)
    );
    let one = s.overview_motor("default", m).await.unwrap().unwrap();
    assert_eq!(read(vec![one]), (summary, Some(doc.clone())));
    // A prognosis written before the summary table (no row there): the fleet query reads the
    // full document in its place, which the app decodes into the same summary.
    let mut c = <sqlx::SqliteConnection as sqlx::Connection>::connect(&url)
        .await
        .unwrap();
    sqlx::query("delete from rul_summary")
        .execute(&mut c)
        .await
        .unwrap();
    assert_eq!(read(s.overview(&filter).await.unwrap()), (doc, None));
}

/// A prognosis summary (a [`motor_phm::app::overview::PrognosisSummary`] document) for the
/// ranking test, with its numbers.
#[tokio::test]
async fn the_live_journal_grows_forwards_after_a_checkpoint_and_a_checkpoint_takes_it_in() {
    let (_d, s) = store().await;
    let m = motor(&s).await;
    let entry = |c: u32| (c, format!("entry {c}").into_bytes());
    // Without a checkpoint there is no journal.
    assert!(!s.put_live_folds(m, &[entry(3)], None).await.unwrap());
    assert_eq!(s.live_version(m).await.unwrap(), None);
    assert_eq!(s.get_live(m).await.unwrap(), None);
    assert!(s.put_live(m, 5, b"at 5", None).await.unwrap());
    let version = |checkpoint_cycle, last_cycle, journal| {
        Some(LiveVersion {
            checkpoint_cycle,
            last_cycle,
            journal,
        })
    };
    assert_eq!(s.live_version(m).await.unwrap(), version(5, 5, 0));
    // Appended after the checkpoint, with the RUL at the newest cycle.
    let doc = json!({"current_cycle": 7});
    assert!(
        s.put_live_folds(m, &[entry(6), entry(7)], Some(rul_doc(&doc, 3.0)))
            .await
            .unwrap()
    );
    assert_eq!(s.get_rul(m).await.unwrap().unwrap().current_cycle, 7);
    // Not after the newest folded cycle: nothing is written, the RUL neither.
    let late = json!({"current_cycle": 8});
    for folds in [vec![entry(7), entry(8)], vec![entry(4)], vec![]] {
        assert!(
            !s.put_live_folds(m, &folds, Some(rul_doc(&late, 1.0)))
                .await
                .unwrap()
        );
    }
    assert_eq!(s.get_rul(m).await.unwrap().unwrap().current_cycle, 7);
    let rec = s.get_live(m).await.unwrap().unwrap();
    assert_eq!(
        rec,
        LiveRecord {
            checkpoint_cycle: 5,
            state: b"at 5".to_vec(),
            journal: vec![entry(6), entry(7)],
        }
    );
    assert_eq!(s.live_version(m).await.unwrap(), Some(rec.version()));
    assert_eq!(rec.version(), version(5, 7, 2).unwrap());
    // A checkpoint not newer than the stored one changes nothing; a newer one takes in the
    // entries it covers and keeps the later ones.
    assert!(!s.put_live(m, 5, b"again at 5", None).await.unwrap());
    assert!(s.put_live_folds(m, &[entry(9)], None).await.unwrap());
    assert!(s.put_live(m, 8, b"at 8", None).await.unwrap());
    assert_eq!(
        s.get_live(m).await.unwrap().unwrap(),
        LiveRecord {
            checkpoint_cycle: 8,
            state: b"at 8".to_vec(),
            journal: vec![entry(9)],
        }
    );
    assert_eq!(s.live_version(m).await.unwrap(), version(8, 9, 1));
    assert!(!s.put_live_folds(m, &[entry(9)], None).await.unwrap());
    assert!(s.put_live_folds(m, &[entry(10)], None).await.unwrap());
    assert_eq!(s.live_version(m).await.unwrap(), version(8, 10, 2));

    // One entry with its RUL (an upload's hot path): the entry, the RUL, its summary and the
    // rank key are written together, or not at all. Its median EOL at the current cycle ranks
    // the motor as failed (status 0), which a parameter left unbound (NULL) would not.
    let at11 = json!({"current_cycle": 11});
    let failed = RulDoc {
        eol_median: Some(11),
        ..rul_doc(&at11, 40.0)
    };
    assert!(
        s.put_live_folds(m, &[entry(11)], Some(failed))
            .await
            .unwrap()
    );
    assert_eq!(
        live_rul_of(&s, m).await,
        (11, "live".into(), at11.clone(), 0, 40)
    );
    let stale = json!({"current_cycle": 12});
    for folds in [entry(11), entry(10)] {
        assert!(
            !s.put_live_folds(m, &[folds], Some(rul_doc(&stale, 1.0)))
                .await
                .unwrap()
        );
    }
    assert_eq!(live_rul_of(&s, m).await, (11, "live".into(), at11, 0, 40));
    assert_eq!(s.live_version(m).await.unwrap(), version(8, 11, 3));
    // A job's prognosis at a later cycle stays: the entry is written, the live RUL (its
    // document, summary and rank key alike) is not.
    s.create_job(m, &json!({}), 10).await.unwrap();
    let job = s.claim_next_job().await.unwrap().unwrap();
    let at30 = json!({"current_cycle": 30});
    assert!(
        s.succeed_job(&job, &json!({}), 30, rul_doc(&at30, 70.0))
            .await
            .unwrap()
    );
    let at12 = json!({"current_cycle": 12});
    assert!(
        s.put_live_folds(m, &[entry(12)], Some(rul_doc(&at12, 2.0)))
            .await
            .unwrap()
    );
    assert_eq!(live_rul_of(&s, m).await, (30, "job".into(), at30, 2, 70));
    assert_eq!(s.live_version(m).await.unwrap(), version(8, 12, 4));
}

/// A motor's latest prognosis as three readers see it: its cycle and source (`rul`), its
/// summary (`rul_summary`, through the overview) and its rank key's status and remaining life
/// (`rul_rank`; the motor has no cycles, so the remaining life is the stored lower bound).
async fn live_rul_of(s: &Store, m: i64) -> (u32, String, serde_json::Value, i64, i64) {
    let r = s.get_rul(m).await.unwrap().unwrap();
    let summary = s
        .overview_motor("default", m)
        .await
        .unwrap()
        .unwrap()
        .rul
        .unwrap()
        .summary;
    let filter = motor_phm::store::MotorFilter {
        tenant: "default".into(),
        ..Default::default()
    };
    let page = motor_phm::store::RiskQuery {
        limit: 100,
        ..Default::default()
    };
    let rows = s.rul_page(&filter, &page).await.unwrap();
    let key = rows.iter().find(|(k, _)| k.motor_id == m).unwrap().0;
    (
        r.current_cycle,
        r.source,
        summary,
        key.status,
        key.remaining,
    )
}

fn ranked_summary(
    cc: u32,
    current: f64,
    lower: Option<u32>,
    eol: Option<u32>,
) -> serde_json::Value {
    json!({
        "current_cycle": cc,
        "interval": 0.95,
        "system": {
            "current": current,
            "threshold": 1.0,
            "eol": {"median": eol, "lower": eol.map(|e| e.saturating_sub(3)), "upper": eol.map(|e| e + 3)},
            "rul": {"median": lower.map(|l| l + 5), "lower": lower, "upper": lower.map(|l| l + 9)},
        },
        "components": [{"parameter": "torque_constant", "health_index": 0.5, "eol": null}],
        "critical_component": "torque_constant",
    })
}

/// The database ranks the fleet list (`Store::rul_page` through `App::fleet_page`) exactly as
/// the app's rule orders it (`App::fleet_overview`): over motors failed by S or by their median
/// EOL, due by their lower bound less the cycles uploaded since, healthy, beyond the horizon,
/// without cycles or without a prognosis; paged at several sizes, with fleet and label filters,
/// and for rows written before the ranking columns (their keys computed from their documents).
#[tokio::test]
async fn the_database_ranks_the_fleet_list_as_the_apps_rule_does() {
    use motor_phm::app::{App, AppConfig, Principal};
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("rank.db");
    let s = Store::open(&database_url(&db), 8).await.unwrap();
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = |n: u64| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed % n
    };
    let mut ids = Vec::new();
    for i in 0..90u32 {
        let fleet = if i % 3 == 0 { "a" } else { "b" };
        let mut labels = BTreeMap::new();
        if i % 4 == 0 {
            labels.insert("site".to_owned(), "north".to_owned());
        }
        let m = s
            .insert_motor(&NewMotor {
                tenant: "default".into(),
                fleet_id: Some(fleet.into()),
                create_fleet: true,
                name: format!("m{i}"),
                spec: json!({}),
                labels,
                auto_prognosis: None,
            })
            .await
            .unwrap()
            .motor_id;
        ids.push(m);
        // Cycles uploaded: none, or up to a last cycle (only the last one matters to the rank).
        let cc = 50 + next(100) as u32;
        let last = match next(3) {
            0 => None,
            1 => Some(cc),
            _ => Some(cc + next(250) as u32),
        };
        if let Some(l) = last {
            s.store_cycles(m, &[cycle(l, 1.0)]).await.unwrap();
        }
        if next(8) == 0 {
            continue; // no prognosis
        }
        let lower = (next(5) != 0).then(|| next(300) as u32);
        let eol = match next(4) {
            0 => None,
            _ => Some(cc + lower.unwrap_or(400) + next(40) as u32),
        };
        let current = if next(10) == 0 { 0.9 } else { 1.5 };
        let summary = ranked_summary(cc, current, lower, eol);
        let rul = RulDoc {
            result: &summary,
            summary: &summary,
            lower: lower.map_or(f64::INFINITY, f64::from),
            current,
            threshold: 1.0,
            eol_median: eol,
        };
        s.put_live(m, cc, b"state", Some(rul)).await.unwrap();
    }
    let app = App::new(s.clone(), AppConfig::default());
    let caller = Principal::insecure();
    let check = |label: &'static str| {
        let app = app.clone();
        let caller = caller.clone();
        async move {
            for filter in [
                motor_phm::store::MotorFilter::default(),
                motor_phm::store::MotorFilter {
                    fleet_id: Some("a".into()),
                    ..Default::default()
                },
                motor_phm::store::MotorFilter {
                    labels: [("site".to_owned(), "north".to_owned())].into(),
                    ..Default::default()
                },
            ] {
                let all = app.fleet_overview(&caller, &filter).await.unwrap();
                assert!(all.len() > 20, "{label}: {}", all.len());
                let statuses: BTreeSet<_> = all.iter().map(|m| m.status).collect();
                if filter.fleet_id.is_none() && filter.labels.is_empty() {
                    assert_eq!(all.len(), 90, "{label}: every motor decodes");
                    assert_eq!(
                        statuses.len(),
                        4,
                        "{label}: every status occurs: {statuses:?}"
                    );
                }
                let want: Vec<_> = all.iter().map(|m| m.cursor()).collect();
                for limit in [1u32, 7, 1000] {
                    let mut got = Vec::new();
                    let mut after = None;
                    loop {
                        let page = app
                            .fleet_page(&caller, &filter, after, limit)
                            .await
                            .unwrap();
                        assert!(page.motors.len() <= limit as usize);
                        got.extend(page.motors.iter().map(|m| m.cursor()));
                        if !page.more {
                            break;
                        }
                        after = got.last().copied();
                    }
                    assert_eq!(got, want, "{label}, limit {limit}, {filter:?}");
                }
            }
        }
    };
    check("ranking columns").await;
    // Prognoses written before the ranking table (no `rul_rank` row), and before the summary
    // table too (neither row): their keys come from their documents and rank the same.
    let every = |step: usize| {
        ids.iter()
            .step_by(step)
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let sql = format!("delete from rul_rank where motor_id in ({})", every(2));
    let n = db_execute(&db, &sql, &[]).await;
    assert!(n > 20, "{n}");
    let sql = format!("delete from rul_summary where motor_id in ({})", every(4));
    let n = db_execute(&db, &sql, &[]).await;
    assert!(n > 10, "{n}");
    // Their stored keys are what migration 0093 computed for them, from their documents: wipe
    // every motor's key, then run its backfill (the same rule, `motor_risk`) again.
    db_execute(
        &db,
        "update motor set rank_class = 0, rank_remaining = 0",
        &[],
    )
    .await;
    let backfill = match backend() {
        Backend::Sqlite => {
            "update motor set (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining \
             from motor_risk v where v.motor_id = motor.motor_id)"
        }
        Backend::Postgres => {
            "update motor set (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining \
             from motor_risk(motor.motor_id, motor.last_cycle) v)"
        }
    };
    assert!(db_execute(&db, backfill, &[]).await >= ids.len() as u64);
    check("older rows").await;
}

async fn stored(s: &Store, m: i64) -> Vec<(u32, Vec<f64>, serde_json::Value)> {
    let mut out = Vec::new();
    for e in s
        .list_estimates(m, None, &ReceivedRange::default(), 1000)
        .await
        .unwrap()
    {
        let (c, data) = s.cycle_data(m, Some(e.cycle)).await.unwrap().unwrap();
        assert_eq!(c, e.cycle);
        out.push((c, data.voltage, e.estimate));
    }
    out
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
    assert!(out.iter().all(|w| w.existing.is_none()), "{out:?}");
    let first_received: Vec<String> = out.iter().map(|w| w.received_at.clone()).collect();
    let rows = stored(&s, m).await;
    assert_eq!(
        rows.iter().map(|r| (r.0, r.1.clone())).collect::<Vec<_>>(),
        vec![
            (1, vec![10.0, 10.0]),
            (2, vec![11.0, 11.0]),
            (3, vec![12.0, 12.0])
        ]
    );
    assert_eq!(rows[0].2, cycle(1, 10.0).estimate);

    // Re-sending a stored cycle with identical samples is no conflict: the stored estimate
    // comes back (`Some`), and the new cycle of the same batch is stored.
    let mut again = cycle(2, 11.0);
    again.estimate = json!({"recomputed": true});
    tokio::time::sleep(Duration::from_millis(20)).await;
    let out = s.store_cycles(m, &[again, cycle(4, 13.0)]).await.unwrap();
    assert_eq!(
        out.iter().map(|w| w.existing.clone()).collect::<Vec<_>>(),
        vec![Some(cycle(2, 11.0).estimate), None]
    );
    // The re-upload answers the first upload's receive time; the new cycle its own, later.
    assert_eq!(out[0].received_at, first_received[1]);
    assert!(out[1].received_at > first_received[2], "{out:?}");
    received_ranges_filter_the_estimates(&s, m, &first_received, &out[1].received_at).await;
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

/// A cycle of `n` samples, its voltage `v` throughout.
fn long_cycle(c: u32, v: f64, n: usize) -> NewCycle {
    let mut x = cycle(c, v);
    x.samples.voltage = encode_f64s(&vec![v; n]);
    x.samples.current = encode_f64s(&vec![0.1; n]);
    x.samples.speed = encode_f64s(&(0..n).map(|k| k as f64).collect::<Vec<_>>());
    x
}

#[tokio::test]
async fn store_cycles_takes_a_batch_of_several_insert_statements_whole() {
    // SQLite inserts a batch 64 rows per statement: 150 cycles are three statements, and a
    // conflict in the third leaves nothing of the first two; the cycles stored already come
    // back as stored, in upload order, wherever they fall.
    let (_d, s) = store().await;
    let m = motor(&s).await;
    let stored_before: Vec<NewCycle> = [3, 70, 140].map(|c| cycle(c, 5.0)).into();
    s.store_cycles(m, &stored_before).await.unwrap();
    let before = stored(&s, m).await;
    let mut batch: Vec<NewCycle> = (0..150).map(|c| cycle(c, 5.0)).collect();
    batch[140] = cycle(140, 6.0);
    let err = s.store_cycles(m, &batch).await.unwrap_err();
    assert!(
        matches!(
            err,
            StoreError::CycleConflict {
                index: 140,
                cycle: 140
            }
        ),
        "{err:?}"
    );
    assert_eq!(
        stored(&s, m).await,
        before,
        "the conflicting batch left no row"
    );

    // Out of order, and the stored three identical: all stored, three answered as stored.
    let mut batch: Vec<NewCycle> = (0..150).rev().map(|c| cycle(c, 5.0)).collect();
    batch[10].estimate = json!({"recomputed": true});
    let out = s.store_cycles(m, &batch).await.unwrap();
    assert_eq!(out.len(), 150);
    let existing: Vec<u32> = batch
        .iter()
        .zip(&out)
        .filter(|(_, w)| w.existing.is_some())
        .map(|(c, _)| c.samples.cycle)
        .collect();
    assert_eq!(existing, vec![140, 70, 3]);
    assert!(out.iter().all(|w| !w.received_at.is_empty()));
    let rows = stored(&s, m).await;
    assert_eq!(rows.len(), 150);
    assert!(
        rows.iter()
            .enumerate()
            .all(|(k, r)| r.0 == k as u32 && r.1 == vec![5.0, 5.0])
    );
    // Cycle 139 (batch[10]) was new: its own estimate is the one stored.
    assert_eq!(rows[139].2, json!({"recomputed": true}));
    assert_eq!(rows[140].2, cycle(140, 5.0).estimate);
}

#[tokio::test]
async fn sqlite_copies_the_wal_into_the_database_beside_the_writer() {
    // In WAL mode only a checkpoint writes the database file. 300 cycles of 600 samples are
    // about 5 MiB of WAL, below the 16 MiB at which the writer checkpoints by itself, so the
    // file grows only if the background checkpointer runs.
    if backend() != Backend::Sqlite {
        return;
    }
    let (d, s) = store().await;
    let m = motor(&s).await;
    let db = d.path().join("s.db");
    let size = || std::fs::metadata(&db).unwrap().len();
    let before = size();
    for c in 0..300 {
        s.store_cycles(m, &[long_cycle(c, 10.0, 600)])
            .await
            .unwrap();
    }
    let payload = 300 * 3 * 600 * 8;
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while size() < before + payload {
        assert!(
            std::time::Instant::now() < deadline,
            "the database file grew by {} B of the {payload} B written",
            size() - before
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Everything reads back after the copy.
    assert_eq!(s.last_cycle(m).await.unwrap(), Some(299));
}

/// `list_estimates` with receive-time bounds (`since` inclusive, `until` exclusive, compared
/// as the stored text): cycles 1-3 were received at `first`, cycle 4 at `fourth` (later).
async fn received_ranges_filter_the_estimates(s: &Store, m: i64, first: &[String], fourth: &str) {
    let cycles = |since: Option<&str>, until: Option<&str>| {
        let range = ReceivedRange {
            since: since.map(str::to_owned),
            until: until.map(str::to_owned),
        };
        async move {
            let page = s.list_estimates(m, None, &range, 1000).await.unwrap();
            for e in &page {
                assert_eq!(
                    e.received_at.len(),
                    "2026-01-02T03:04:05.678Z".len(),
                    "{e:?}"
                );
            }
            page.iter().map(|e| e.cycle).collect::<Vec<_>>()
        }
    };
    assert_eq!(cycles(None, None).await, vec![1, 2, 3, 4]);
    assert_eq!(cycles(Some(fourth), None).await, vec![4]);
    assert_eq!(cycles(None, Some(fourth)).await, vec![1, 2, 3]);
    assert_eq!(cycles(Some(&first[0]), Some(fourth)).await, vec![1, 2, 3]);
    // Within one batch the times may share a millisecond: the inclusive bound keeps them all.
    let from_third: Vec<u32> = (1..=3u32)
        .filter(|c| first[*c as usize - 1] >= first[2])
        .chain([4])
        .collect();
    assert_eq!(cycles(Some(&first[2]), None).await, from_third);
    assert_eq!(cycles(Some(fourth), Some(fourth)).await, Vec::<u32>::new());
    // With the cycle cursor too.
    let range = ReceivedRange {
        since: Some(first[0].clone()),
        until: None,
    };
    let page = s.list_estimates(m, Some(2), &range, 1).await.unwrap();
    assert_eq!(page.iter().map(|e| e.cycle).collect::<Vec<_>>(), vec![3]);
}

#[tokio::test]
async fn a_motor_in_a_missing_fleet_is_refused_unless_the_fleet_is_to_be_created() {
    let (_d, s) = store().await;
    let new = |fleet: &str, create_fleet: bool| NewMotor {
        tenant: "default".into(),
        fleet_id: Some(fleet.into()),
        create_fleet,
        name: "m".into(),
        spec: json!({}),
        labels: Default::default(),
        auto_prognosis: None,
    };
    let err = s.insert_motor(&new("north", false)).await.unwrap_err();
    assert!(
        matches!(&err, StoreError::MissingFleet(f) if f == "north"),
        "{err:?}"
    );
    assert!(s.get_fleet("default", "north").await.unwrap().is_none());
    assert!(
        s.list_motors(
            &motor_phm::store::MotorFilter {
                tenant: "default".into(),
                ..Default::default()
            },
            0,
            10
        )
        .await
        .unwrap()
        .is_empty(),
        "nothing was inserted"
    );
    // Asked to: the fleet is created with the motor.
    let m = s.insert_motor(&new("north", true)).await.unwrap();
    assert_eq!(m.fleet_id.as_deref(), Some("north"));
    assert!(s.get_fleet("default", "north").await.unwrap().is_some());
    // An existing fleet needs no flag; another tenant's fleet of the same id is not it.
    s.put_fleet("default", "south", &Default::default())
        .await
        .unwrap();
    assert!(s.insert_motor(&new("south", false)).await.is_ok());
    let mut other = new("south", false);
    other.tenant = "b".into();
    assert!(matches!(
        s.insert_motor(&other).await,
        Err(StoreError::MissingFleet(_))
    ));
}

// ------------------------------------------------------------------ several replicas

/// A replica's store on the shared PostgreSQL database `url`.
async fn replica(url: &str, name: &str, lease: Duration) -> Store {
    Store::connect(
        url,
        &StoreOptions {
            max_connections: 8,
            replica_id: Some(name.to_owned()),
            job_lease: lease,
            ..StoreOptions::default()
        },
    )
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn replicas_claim_each_job_exactly_once() {
    let Some(url) = fresh_postgres("claims") else {
        eprintln!("skipped: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    let replicas = [
        replica(&url, "r1", Duration::from_secs(30)).await,
        replica(&url, "r2", Duration::from_secs(30)).await,
        replica(&url, "r3", Duration::from_secs(30)).await,
    ];
    let m = motor(&replicas[0]).await;
    for _ in 0..60 {
        replicas[0].create_job(m, &json!({}), 100).await.unwrap();
    }
    let mut tasks = Vec::new();
    for s in &replicas {
        for _ in 0..4 {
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
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    let unique: BTreeSet<i64> = all.iter().copied().collect();
    assert_eq!((all.len(), unique.len()), (60, 60), "each job claimed once");
    // The queue capacity holds across replicas too.
    let tasks: Vec<_> = replicas
        .iter()
        .flat_map(|s| (0..10).map(move |_| s.clone()))
        .map(|s| tokio::spawn(async move { s.create_job(m, &json!({}), 7).await.is_ok() }))
        .collect();
    let mut accepted = 0;
    for t in tasks {
        accepted += usize::from(t.await.unwrap());
    }
    assert_eq!(accepted, 7, "30 concurrent creations, capacity 7");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_dead_replicas_job_is_requeued_after_its_lease_and_finishes_once_elsewhere() {
    let Some(url) = fresh_postgres("lease") else {
        eprintln!("skipped: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    let lease = Duration::from_millis(1500);
    let a = replica(&url, "a", lease).await;
    let b = replica(&url, "b", lease).await;
    let m = motor(&a).await;
    let job = a.create_job(m, &json!({"n": 1}), 10).await.unwrap();
    let on_a = a.claim_next_job().await.unwrap().unwrap();
    assert_eq!(on_a.job_id, job.job_id);

    // While A renews its lease, B never takes the job, however long the fit runs.
    for _ in 0..5 {
        assert_eq!(a.renew_job_lease(job.job_id).await.unwrap(), Some(false));
        assert!(b.claim_next_job().await.unwrap().is_none());
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    // A cancel-free restart of B does not touch A's live claim either.
    assert_eq!(b.recover_jobs(5).await.unwrap(), 0);

    // A dies (no more renewals). Before the lease expires the job stays A's ...
    assert!(b.claim_next_job().await.unwrap().is_none());
    tokio::time::sleep(lease + Duration::from_millis(300)).await;
    // ... after, B's next claim re-queues it (one interruption) and takes it.
    let on_b = b.claim_next_job().await.unwrap().unwrap();
    assert_eq!((on_b.job_id, on_b.attempts), (job.job_id, 2));
    assert_eq!(
        a.renew_job_lease(job.job_id).await.unwrap(),
        None,
        "A lost it"
    );

    // A comes back from its pause and tries to finish: every write of A is fenced off.
    let report = |n: u32| json!({"current_cycle": n, "system": {"rul": {"lower": 1.0}}});
    assert!(
        !a.succeed_job(&on_a, &json!({"from": "a"}), 1, rul_doc(&report(1), 1.0))
            .await
            .unwrap()
    );
    a.finish_job(job.job_id, JobStatus::Failed, Some("late"))
        .await
        .unwrap();
    a.requeue_job(job.job_id).await.unwrap();
    a.set_job_progress(job.job_id, 0.9).await.unwrap();
    let j = b.get_job(job.job_id).await.unwrap().unwrap();
    assert_eq!((j.status, j.progress), (JobStatus::Running, 0.0), "{j:?}");

    // B finishes it, once.
    assert!(
        b.succeed_job(&on_b, &json!({"from": "b"}), 2, rul_doc(&report(2), 2.0))
            .await
            .unwrap()
    );
    assert!(
        !b.succeed_job(&on_b, &json!({}), 3, rul_doc(&report(3), 3.0))
            .await
            .unwrap()
    );
    let j = a.get_job(job.job_id).await.unwrap().unwrap();
    assert_eq!((j.status, j.attempts), (JobStatus::Succeeded, 2), "{j:?}");
    assert_eq!(j.result, Some(report(2)));
    assert_eq!(
        a.get_posterior(job.job_id).await.unwrap(),
        Some(json!({"from": "b"}))
    );
    let rul = a.get_rul(m).await.unwrap().unwrap();
    assert_eq!((rul.job_id, rul.current_cycle), (Some(job.job_id), 2));
    assert!(b.claim_next_job().await.unwrap().is_none(), "nothing left");

    // A cancel accepted through one replica reaches the replica running the job through
    // its lease renewal.
    let job = a.create_job(m, &json!({"n": 2}), 10).await.unwrap();
    let running = b.claim_next_job().await.unwrap().unwrap();
    assert_eq!(running.job_id, job.job_id);
    assert!(
        a.cancel_job(job.job_id)
            .await
            .unwrap()
            .unwrap()
            .cancel_requested
    );
    assert_eq!(b.renew_job_lease(job.job_id).await.unwrap(), Some(true));
    assert!(
        !b.succeed_job(&running, &json!({}), 4, rul_doc(&report(4), 4.0))
            .await
            .unwrap()
    );

    // A job whose replicas keep dying fails after the attempt limit, counted once per death
    // even when several replicas recover at once.
    let doomed = a.create_job(m, &json!({"n": 3}), 10).await.unwrap();
    a.recover_jobs(2).await.unwrap();
    b.recover_jobs(2).await.unwrap();
    let first = a.claim_next_job().await.unwrap().unwrap();
    assert_eq!(first.job_id, doomed.job_id);
    tokio::time::sleep(lease + Duration::from_millis(300)).await;
    let (x, y) = tokio::join!(a.claim_next_job(), b.claim_next_job());
    let second: Vec<_> = [x.unwrap(), y.unwrap()].into_iter().flatten().collect();
    assert_eq!(second.len(), 1, "{second:?}");
    assert_eq!((second[0].job_id, second[0].attempts), (doomed.job_id, 2));
    tokio::time::sleep(lease + Duration::from_millis(300)).await;
    assert!(b.claim_next_job().await.unwrap().is_none());
    let j = b.get_job(doomed.job_id).await.unwrap().unwrap();
    assert_eq!(j.status, JobStatus::Failed, "{j:?}");
    assert!(j.error.as_deref().unwrap().contains("2 times"), "{j:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_uploads_of_one_motor_through_replicas_store_each_cycle_once() {
    let Some(url) = fresh_postgres("uploads") else {
        eprintln!("skipped: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    let replicas = [
        replica(&url, "r1", Duration::from_secs(30)).await,
        replica(&url, "r2", Duration::from_secs(30)).await,
        replica(&url, "r3", Duration::from_secs(30)).await,
    ];
    let m = motor(&replicas[0]).await;
    // Every replica uploads cycles 0..60 (identical samples), in its own order and batching:
    // forwards one by one, backwards in batches of 7, interleaved batches of 3.
    let orders: [Vec<Vec<u32>>; 3] = [
        (0..60).map(|c| vec![c]).collect(),
        (0..60)
            .rev()
            .collect::<Vec<_>>()
            .chunks(7)
            .map(<[u32]>::to_vec)
            .collect(),
        (0..60)
            .map(|c| (c * 17) % 60)
            .collect::<Vec<_>>()
            .chunks(3)
            .map(<[u32]>::to_vec)
            .collect(),
    ];
    let mut tasks = Vec::new();
    for (s, batches) in replicas.iter().zip(orders) {
        let s = s.clone();
        tasks.push(tokio::spawn(async move {
            let mut created = Vec::new();
            for batch in batches {
                let rows: Vec<NewCycle> = batch.iter().map(|&c| cycle(c, f64::from(c))).collect();
                let out = s.store_cycles(m, &rows).await.unwrap();
                for (c, o) in batch.iter().zip(out) {
                    match o.existing {
                        None => created.push(*c),
                        Some(e) => assert_eq!(e, cycle(*c, 0.0).estimate),
                    }
                }
            }
            created
        }));
    }
    let mut created = Vec::new();
    for t in tasks {
        created.extend(t.await.unwrap());
    }
    created.sort_unstable();
    assert_eq!(
        created,
        (0..60).collect::<Vec<_>>(),
        "each cycle created once"
    );
    let rows = stored(&replicas[1], m).await;
    assert_eq!(rows.len(), 60);
    for (c, voltage, _) in &rows {
        assert_eq!(voltage, &vec![f64::from(*c); 2], "cycle {c}");
    }
    // A conflicting re-upload through another replica is refused and writes nothing.
    assert!(matches!(
        replicas[2]
            .store_cycles(m, &[cycle(60, 1.0), cycle(5, 99.0)])
            .await,
        Err(StoreError::CycleConflict { index: 1, cycle: 5 })
    ));
    assert_eq!(replicas[0].last_cycle(m).await.unwrap(), Some(59));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn live_state_and_rul_never_go_backwards_across_replicas() {
    let Some(url) = fresh_postgres("live") else {
        eprintln!("skipped: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    let a = replica(&url, "a", Duration::from_secs(30)).await;
    let b = replica(&url, "b", Duration::from_secs(30)).await;
    let m = motor(&a).await;
    let report = |n: u32| json!({"current_cycle": n});
    // Many concurrent writers, in random order, through both replicas: the survivor is the
    // newest cycle's state and RUL.
    let mut tasks = Vec::new();
    for i in 0..40u32 {
        let s = if i % 2 == 0 { a.clone() } else { b.clone() };
        let c = (i * 23) % 40;
        tasks.push(tokio::spawn(async move {
            let state = c.to_le_bytes().to_vec();
            let (doc, summary) = (report(c), json!({"summary_of": c}));
            let rul = RulDoc {
                result: &doc,
                summary: &summary,
                lower: f64::from(c),
                current: 1.0,
                threshold: 0.0,
                eol_median: None,
            };
            s.put_live(m, c, &state, Some(rul)).await.unwrap();
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    assert_eq!(
        b.get_live(m)
            .await
            .unwrap()
            .map(|r| (r.checkpoint_cycle, r.state)),
        Some((39, 39u32.to_le_bytes().to_vec()))
    );
    let rul = a.get_rul(m).await.unwrap().unwrap();
    assert_eq!((rul.current_cycle, rul.result), (39, report(39)));
    // A late writer with an older state changes nothing, neither state nor RUL.
    a.put_live(m, 12, b"old", Some(rul_doc(&report(12), 12.0)))
        .await
        .unwrap();
    assert_eq!(b.get_live(m).await.unwrap().unwrap().checkpoint_cycle, 39);
    assert_eq!(b.get_rul(m).await.unwrap().unwrap().current_cycle, 39);
    // The summary the fleet views read is the newest one too, and the fleet query reads it
    // alone (no full document); the one-motor read has both.
    let filter = motor_phm::store::MotorFilter {
        tenant: "default".into(),
        ..Default::default()
    };
    let fleet = b.overview(&filter).await.unwrap();
    let row = fleet.iter().find(|r| r.motor_id == m).unwrap();
    let r = row.rul.as_ref().unwrap();
    assert_eq!((&r.summary, &r.result), (&json!({"summary_of": 39}), &None));
    let one = a.overview_motor("default", m).await.unwrap().unwrap();
    let r = one.rul.unwrap();
    assert_eq!(
        (r.summary, r.result),
        (json!({"summary_of": 39}), Some(report(39)))
    );
    assert!(a.overview_motor("other", m).await.unwrap().is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_servers_on_one_database_share_uploads_jobs_and_answers() {
    let Some(url) = fresh_postgres("servers") else {
        eprintln!("skipped: no test PostgreSQL (MOTOR_PHM_TEST_POSTGRES)");
        return;
    };
    let mut servers = Vec::new();
    for i in 0..3 {
        let mut a = motor_phm::server::ServeArgs::ephemeral(url.clone());
        a.insecure_no_auth = true;
        a.replica_id = Some(format!("server-{i}"));
        a.job_lease_secs = 3.0;
        a.workers = 1;
        servers.push(Harness::start(a).await);
    }
    let m = servers[0].create_motor(json!({})).await;
    // Uploads of the same cycles through all three at once (each server uploads every
    // cycle, in its own order): every cycle stored once, every answer 201 or 200.
    let cycles = case3_cycles(60);
    let mut tasks = Vec::new();
    for (i, h) in servers.iter().enumerate() {
        let http = h.http.clone();
        let base = h.url(&format!("/v1/motors/{m}/cycles"));
        let mut mine = cycles.clone();
        mine.rotate_left(i * 20);
        tasks.push(tokio::spawn(async move {
            let mut created = Vec::new();
            for (c, d) in mine {
                let r = http
                    .post(&base)
                    .json(&service_common::cycle_json(c, &d))
                    .send()
                    .await
                    .unwrap();
                let status = r.status().as_u16();
                assert!(status == 201 || status == 200, "cycle {c}: {status}");
                if status == 201 {
                    created.push(c);
                }
            }
            created
        }));
    }
    let mut created = Vec::new();
    for t in tasks {
        created.extend(t.await.unwrap());
    }
    created.sort_unstable();
    assert_eq!(
        created,
        (0..60).collect::<Vec<_>>(),
        "each cycle created once"
    );
    for h in &servers {
        let (s, page) = h.get(&format!("/v1/motors/{m}/estimates?limit=1000")).await;
        assert_eq!(s, 200, "{page}");
        assert_eq!(page["items"].as_array().unwrap().len(), 60);
    }
    // Jobs queued through each server run once, somewhere, and every server reports the
    // same result and the same RUL.
    let mut jobs = Vec::new();
    for (i, h) in servers.iter().enumerate() {
        let (s, job) = h
            .post(
                &format!("/v1/motors/{m}/prognoses"),
                &json!({"method": "pf", "samples": 300, "seed": 7 + i}),
            )
            .await;
        assert_eq!(s, 202, "{job}");
        jobs.push(job["job_id"].as_i64().unwrap());
    }
    let mut results = BTreeMap::new();
    for &j in &jobs {
        let job = servers[0].wait_job(j, Duration::from_secs(300)).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1, "{job}");
        results.insert(j, job["result"].clone());
    }
    for h in &servers {
        for &j in &jobs {
            let (_, job) = h.get(&format!("/v1/jobs/{j}")).await;
            assert_eq!(job["result"], results[&j]);
        }
    }
    let (_, first) = servers[0].get(&format!("/v1/motors/{m}/rul")).await;
    for h in &servers[1..] {
        let (s, rul) = h.get(&format!("/v1/motors/{m}/rul")).await;
        assert_eq!(s, 200, "{rul}");
        assert_eq!(rul, first);
    }
    for h in servers {
        h.server.shutdown().await.unwrap();
    }
}
