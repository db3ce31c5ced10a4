//! `GET /metrics` scraped from a real server and parsed line by line against the Prometheus
//! text exposition format; the values are checked against what the REST API says and what
//! the test did (cycles uploaded, uploads made, jobs run).

mod service_common;

use service_common::*;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

/// One sample line: name, labels, value.
#[derive(Debug)]
struct Sample {
    name: String,
    labels: BTreeMap<String, String>,
    value: f64,
}

/// A strict parser of the text format 0.0.4: every line is a `# HELP`, a `# TYPE` or a
/// sample `name{k="v",...} value`, names match `[a-zA-Z_:][a-zA-Z0-9_:]*`, each family has
/// HELP and TYPE before its samples.
fn parse(text: &str) -> (BTreeMap<String, String>, Vec<Sample>) {
    let valid_name = |n: &str| {
        !n.is_empty()
            && n.chars().enumerate().all(|(i, c)| {
                c.is_ascii_alphabetic() || c == '_' || c == ':' || (i > 0 && c.is_ascii_digit())
            })
    };
    let mut types = BTreeMap::new();
    let mut helps = BTreeSet::new();
    let mut samples = Vec::new();
    for line in text.lines().filter(|l| !l.is_empty()) {
        if let Some(rest) = line.strip_prefix("# HELP ") {
            let (name, help) = rest.split_once(' ').expect("HELP has text");
            assert!(valid_name(name) && !help.is_empty(), "{line}");
            helps.insert(name.to_owned());
        } else if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (name, t) = rest.split_once(' ').expect("TYPE has a type");
            assert!(valid_name(name), "{line}");
            assert!(
                ["counter", "gauge", "histogram", "summary", "untyped"].contains(&t),
                "{line}"
            );
            assert!(helps.contains(name), "HELP before TYPE: {line}");
            types.insert(name.to_owned(), t.to_owned());
        } else {
            assert!(!line.starts_with('#'), "unknown comment {line}");
            let (series, value) = line.rsplit_once(' ').expect("sample has a value");
            let value: f64 = match value {
                "+Inf" => f64::INFINITY,
                "-Inf" => f64::NEG_INFINITY,
                v => v.parse().unwrap_or_else(|_| panic!("bad value in {line}")),
            };
            let (name, labels) = match series.split_once('{') {
                None => (series.to_owned(), BTreeMap::new()),
                Some((name, rest)) => {
                    let body = rest.strip_suffix('}').expect("labels close");
                    let mut labels = BTreeMap::new();
                    for pair in body.split(',').filter(|p| !p.is_empty()) {
                        let (k, v) = pair.split_once('=').expect("label k=v");
                        let v = v
                            .strip_prefix('"')
                            .and_then(|v| v.strip_suffix('"'))
                            .expect("quoted label value");
                        assert!(valid_name(k), "{line}");
                        labels.insert(k.to_owned(), v.to_owned());
                    }
                    (name.to_owned(), labels)
                }
            };
            assert!(valid_name(&name), "{line}");
            let family = ["_bucket", "_sum", "_count"]
                .iter()
                .find_map(|s| {
                    name.strip_suffix(s)
                        .filter(|f| types.get(*f).is_some_and(|t| t == "histogram"))
                })
                .unwrap_or(&name);
            assert!(types.contains_key(family), "sample before its TYPE: {line}");
            samples.push(Sample {
                name,
                labels,
                value,
            });
        }
    }
    (types, samples)
}

fn value(samples: &[Sample], name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    samples
        .iter()
        .find(|s| {
            s.name == name
                && s.labels.len() == labels.len()
                && labels
                    .iter()
                    .all(|(k, v)| s.labels.get(*k).map(String::as_str) == Some(*v))
        })
        .map(|s| s.value)
}

/// A sample of `tenant`: `labels` plus `tenant="..."`.
fn tv(samples: &[Sample], tenant: &str, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    let mut all = vec![("tenant", tenant)];
    all.extend_from_slice(labels);
    value(samples, name, &all)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_scrape_parses_and_matches_the_api() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let with = h
        .create_motor(serde_json::json!({"name": "with prognosis"}))
        .await;
    let without = h
        .create_motor(serde_json::json!({"name": "no prognosis"}))
        .await;
    let cycles = case3_cycles(30);
    // Three uploads for the first motor (one an identical re-upload), one for the second.
    assert_eq!(h.upload_csv(with, &cycles[..20]).await.0, 201);
    assert_eq!(h.upload_csv(with, &cycles[20..]).await.0, 201);
    assert_eq!(h.upload_csv(with, &cycles[20..]).await.0, 200);
    assert_eq!(h.upload_csv(without, &cycles[..5]).await.0, 201);
    let (s, job) = h
        .post(
            &format!("/v1/motors/{with}/prognoses"),
            &serde_json::json!({"method": "pf", "samples": 1000, "seed": 3}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job = h
        .wait_job(job["job_id"].as_i64().unwrap(), Duration::from_secs(300))
        .await;
    assert_eq!(job["status"], "succeeded", "{job}");

    let resp = h.http.get(h.url("/metrics")).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let ct = resp.headers()["content-type"].to_str().unwrap().to_owned();
    assert!(ct.starts_with("text/plain; version=0.0.4"), "{ct}");
    let text = resp.text().await.unwrap();
    let (types, samples) = parse(&text);

    // Naming: prefix, `_total` exactly on counters, units on durations; bounded labels.
    for (name, t) in &types {
        assert!(name.starts_with("motor_phm_"), "{name}");
        assert_eq!(t == "counter", name.ends_with("_total"), "{name}: {t}");
        if name.contains("duration") {
            assert!(name.ends_with("_seconds"), "{name}");
        }
    }
    for s in &samples {
        for k in s.labels.keys() {
            assert!(
                ["tenant", "motor", "component", "status", "le"].contains(&k.as_str()),
                "label {k} on {}",
                s.name
            );
        }
    }

    // Service metrics against what the test did.
    assert_eq!(
        tv(&samples, "default", "motor_phm_cycles_ingested_total", &[]),
        Some(35.0),
        "30 + 5 new cycles; the identical re-upload is not counted"
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_upload_duration_seconds_count",
            &[]
        ),
        Some(4.0)
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_estimate_duration_seconds_count",
            &[]
        ),
        Some(45.0),
        "the EKF runs on every uploaded cycle, re-uploads included"
    );
    let est_sum = tv(
        &samples,
        "default",
        "motor_phm_estimate_duration_seconds_sum",
        &[],
    )
    .unwrap();
    assert!(est_sum > 0.0 && est_sum < 45.0, "{est_sum}");
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_job_duration_seconds_count",
            &[("status", "succeeded")]
        ),
        Some(1.0)
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_jobs",
            &[("status", "succeeded")]
        ),
        Some(1.0)
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_jobs",
            &[("status", "queued")]
        ),
        Some(0.0)
    );
    assert_eq!(value(&samples, "motor_phm_job_queue_depth", &[]), Some(0.0));
    assert_eq!(tv(&samples, "default", "motor_phm_motors", &[]), Some(2.0));
    // Histogram buckets are cumulative and end at +Inf with the count.
    let buckets: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.name == "motor_phm_upload_duration_seconds_bucket")
        .collect();
    assert!(buckets.windows(2).all(|w| w[0].value <= w[1].value));
    assert_eq!(buckets.last().unwrap().labels["le"], "+Inf");
    assert_eq!(buckets.last().unwrap().value, 4.0);

    // Per-motor gauges against the REST API's view of the same prognosis.
    let (s, rul) = h.get(&format!("/v1/motors/{with}/rul")).await;
    assert_eq!(s, 200, "{rul}");
    let id = with.to_string();
    let m = [("motor", id.as_str())];
    let as_f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::INFINITY);
    assert_eq!(
        tv(&samples, "default", "motor_phm_motor_rul_median_cycles", &m),
        Some(as_f(&rul["system_rul"]["median"]))
    );
    assert_eq!(
        tv(&samples, "default", "motor_phm_motor_rul_lower_cycles", &m),
        Some(as_f(&rul["system_rul"]["lower"]))
    );
    assert_eq!(
        tv(&samples, "default", "motor_phm_motor_last_cycle", &m),
        Some(29.0)
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_motor_prognosis_age_cycles",
            &m
        ),
        Some(0.0)
    );
    let age = tv(
        &samples,
        "default",
        "motor_phm_motor_prognosis_age_seconds",
        &m,
    )
    .unwrap();
    assert!((0.0..300.0).contains(&age), "{age}");
    for c in rul["result"]["components"].as_array().unwrap() {
        let p = c["parameter"].as_str().unwrap();
        assert_eq!(
            tv(
                &samples,
                "default",
                "motor_phm_motor_health_index_ratio",
                &[("motor", id.as_str()), ("component", p)]
            ),
            c["health_index"].as_f64(),
            "{p}"
        );
    }
    let status = |motor: &str, st: &str| {
        tv(
            &samples,
            "default",
            "motor_phm_motor_status",
            &[("motor", motor), ("status", st)],
        )
    };
    let healthy_or_due = status(&id, "healthy").or(status(&id, "due"));
    assert_eq!(healthy_or_due, Some(1.0));
    let other = without.to_string();
    assert_eq!(status(&other, "no_prognosis"), Some(1.0));
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_motor_last_cycle",
            &[("motor", &other)]
        ),
        Some(4.0)
    );
    assert_eq!(
        tv(
            &samples,
            "default",
            "motor_phm_motor_rul_median_cycles",
            &[("motor", &other)]
        ),
        None,
        "no RUL gauge without a prognosis"
    );

    // A retired motor leaves the per-motor gauges.
    let (s, _) = h
        .post(
            &format!("/v1/motors/{without}/retire"),
            &serde_json::json!({}),
        )
        .await;
    assert_eq!(s, 200);
    let text = h
        .http
        .get(h.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let (_, samples) = parse(&text);
    assert!(
        !samples
            .iter()
            .any(|s| s.labels.get("motor") == Some(&other)),
        "retired motor still scraped"
    );
    assert_eq!(tv(&samples, "default", "motor_phm_motors", &[]), Some(1.0));
    h.server.shutdown().await.unwrap();
}

async fn token(db: &std::path::Path, tenant: &str, role: motor_phm::app::auth::Role) -> String {
    let store = motor_phm::store::Store::open(&database_url(db), 1)
        .await
        .unwrap();
    let t = motor_phm::app::auth::create_token(&store, tenant, role, None)
        .await
        .unwrap();
    store.close().await;
    t.token
}

/// Scrapes `/metrics` with a token (and optionally `x-tenant`).
async fn scrape(h: &Harness, token: &str, tenant: Option<&str>) -> Vec<Sample> {
    let mut req = h.http.get(h.url("/metrics")).bearer_auth(token);
    if let Some(t) = tenant {
        req = req.header("x-tenant", t);
    }
    let resp = req.send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    parse(&resp.text().await.unwrap()).1
}

/// Jobs by status, uploads and cycles per tenant: each tenant's scrape counts its own work,
/// never shows a series of the other tenant, and an admin token reads another tenant's with
/// `x-tenant`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_are_per_tenant() {
    use motor_phm::app::auth::Role;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let mut args = args_for(&db);
    args.insecure_no_auth = false;
    // Tokens before the server starts (a first start with none would print an admin token).
    let a_admin = token(&db, "acme", Role::Admin).await;
    let a_read = token(&db, "acme", Role::Read).await;
    let b_plan = token(&db, "globex", Role::Plan).await;
    let b_ingest = token(&db, "globex", Role::Ingest).await;
    let b_read = token(&db, "globex", Role::Read).await;
    let h = Harness::start(args).await;
    let send = |t: &str, path: &str, body: serde_json::Value| {
        h.send(h.http.post(h.url(path)).bearer_auth(t).json(&body))
    };

    let (s, a) = send(
        &a_admin,
        "/v1/motors",
        motor_doc(serde_json::json!({"name": "a"})),
    )
    .await;
    assert_eq!(s, 201, "{a}");
    let a = a["motor_id"].as_i64().unwrap();
    let (s, b) = send(
        &b_ingest,
        "/v1/motors",
        motor_doc(serde_json::json!({"name": "b"})),
    )
    .await;
    assert_eq!(s, 201, "{b}");
    let b = b["motor_id"].as_i64().unwrap();
    let cycles = case3_cycles(12);
    let csv = |c: &[(u32, motor_phm::core::estimate::CycleData)]| {
        motor_phm::codec::csv::write_cycles_csv(c.iter().map(|(i, d)| (*i, d)))
    };
    let upload = |t: &str, m: i64, body: String| {
        h.send(
            h.http
                .post(h.url(&format!("/v1/motors/{m}/cycles")))
                .bearer_auth(t)
                .header("content-type", "text/csv")
                .body(body),
        )
    };
    assert_eq!(upload(&a_admin, a, csv(&cycles)).await.0, 201);
    assert_eq!(upload(&b_ingest, b, csv(&cycles[..5])).await.0, 201);
    assert_eq!(upload(&b_ingest, b, csv(&cycles[5..8])).await.0, 201);

    // acme: one succeeded job. globex: one succeeded, one cancelled.
    let pf = serde_json::json!({"method": "pf", "samples": 300, "seed": 2});
    let hr = &h;
    let wait = |t: String, job: i64| async move {
        loop {
            let (s, j) = hr
                .send(
                    hr.http
                        .get(hr.url(&format!("/v1/jobs/{job}")))
                        .bearer_auth(&t),
                )
                .await;
            assert_eq!(s, 200, "{j}");
            if ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap()) {
                return j["status"].as_str().unwrap().to_owned();
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    let (s, j) = send(&a_admin, &format!("/v1/motors/{a}/prognoses"), pf.clone()).await;
    assert_eq!(s, 202, "{j}");
    assert_eq!(
        wait(a_admin.clone(), j["job_id"].as_i64().unwrap()).await,
        "succeeded"
    );
    let (s, j) = send(&b_plan, &format!("/v1/motors/{b}/prognoses"), pf).await;
    assert_eq!(s, 202, "{j}");
    assert_eq!(
        wait(b_plan.clone(), j["job_id"].as_i64().unwrap()).await,
        "succeeded"
    );
    // A long fit, cancelled at once (queued or running, a 200 cancel always ends `cancelled`).
    let (s, j) = send(
        &b_plan,
        &format!("/v1/motors/{b}/prognoses"),
        serde_json::json!({"method": "mcmc", "samples": 100000, "seed": 2}),
    )
    .await;
    assert_eq!(s, 202, "{j}");
    let job = j["job_id"].as_i64().unwrap();
    let (s, c) = send(
        &b_plan,
        &format!("/v1/jobs/{job}/cancel"),
        serde_json::json!({}),
    )
    .await;
    assert_eq!(s, 200, "{c}");
    assert_eq!(wait(b_plan.clone(), job).await, "cancelled");

    let a_id = a.to_string();
    let b_id = b.to_string();
    let only = |samples: &[Sample], tenant: &str, foreign_motor: &str| {
        for s in samples {
            if let Some(t) = s.labels.get("tenant") {
                assert_eq!(t, tenant, "foreign series {s:?}");
            }
            assert_ne!(
                s.labels.get("motor").map(String::as_str),
                Some(foreign_motor),
                "foreign motor {s:?}"
            );
        }
    };
    let jobs = |samples: &[Sample], tenant: &str, status: &str| {
        tv(samples, tenant, "motor_phm_jobs", &[("status", status)])
    };

    let sa = scrape(&h, &a_read, None).await;
    only(&sa, "acme", &b_id);
    assert_eq!(jobs(&sa, "acme", "succeeded"), Some(1.0));
    assert_eq!(jobs(&sa, "acme", "cancelled"), Some(0.0));
    assert_eq!(jobs(&sa, "acme", "queued"), Some(0.0));
    assert_eq!(
        tv(&sa, "acme", "motor_phm_cycles_ingested_total", &[]),
        Some(12.0)
    );
    assert_eq!(
        tv(&sa, "acme", "motor_phm_upload_duration_seconds_count", &[]),
        Some(1.0)
    );
    assert_eq!(
        tv(
            &sa,
            "acme",
            "motor_phm_job_duration_seconds_count",
            &[("status", "succeeded")]
        ),
        Some(1.0)
    );
    assert_eq!(tv(&sa, "acme", "motor_phm_motors", &[]), Some(1.0));
    assert_eq!(
        tv(
            &sa,
            "acme",
            "motor_phm_motor_last_cycle",
            &[("motor", &a_id)]
        ),
        Some(11.0)
    );

    let sb = scrape(&h, &b_read, None).await;
    only(&sb, "globex", &a_id);
    assert_eq!(jobs(&sb, "globex", "succeeded"), Some(1.0));
    assert_eq!(jobs(&sb, "globex", "cancelled"), Some(1.0));
    assert_eq!(jobs(&sb, "globex", "failed"), Some(0.0));
    assert_eq!(
        tv(&sb, "globex", "motor_phm_cycles_ingested_total", &[]),
        Some(8.0)
    );
    assert_eq!(
        tv(
            &sb,
            "globex",
            "motor_phm_upload_duration_seconds_count",
            &[]
        ),
        Some(2.0)
    );
    assert_eq!(
        tv(
            &sb,
            "globex",
            "motor_phm_motor_last_cycle",
            &[("motor", &b_id)]
        ),
        Some(7.0)
    );
    // The shared worker pool's queue has no tenant label and is in both scrapes.
    assert_eq!(value(&sb, "motor_phm_job_queue_depth", &[]), Some(0.0));

    // An admin token chooses the tenant; a read token may not.
    let sx = scrape(&h, &a_admin, Some("globex")).await;
    only(&sx, "globex", &a_id);
    assert_eq!(jobs(&sx, "globex", "cancelled"), Some(1.0));
    let resp = h
        .http
        .get(h.url("/metrics"))
        .bearer_auth(&a_read)
        .header("x-tenant", "globex")
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 403);
    // A tenant with no work yet: zeros, not absent series, and nothing of the others.
    let c_read = token(&db, "initech", Role::Read).await;
    let sc = scrape(&h, &c_read, None).await;
    only(&sc, "initech", &a_id);
    only(&sc, "initech", &b_id);
    assert_eq!(jobs(&sc, "initech", "succeeded"), Some(0.0));
    assert_eq!(
        tv(&sc, "initech", "motor_phm_cycles_ingested_total", &[]),
        Some(0.0)
    );
    assert_eq!(tv(&sc, "initech", "motor_phm_motors", &[]), Some(0.0));
    h.server.shutdown().await.unwrap();
}
