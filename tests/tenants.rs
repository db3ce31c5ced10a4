//! Cross-tenant isolation with two tenants on the real server (127.0.0.1 port 0, real reqwest
//! and tonic clients): another tenant's ids answer 404 on reads, writes, jobs and plans, lists
//! never include them, fleet ids are per tenant, and only an admin token may pick a tenant.

mod service_common;

use motor_phm::app::auth::{self, Role};
use motor_phm::grpc::pb;
use motor_phm::store::Store;
use serde_json::{Value, json};
use service_common::*;
use std::path::Path;
use std::time::Duration;
use tonic::Code;
use tonic::metadata::MetadataValue;

async fn token(db: &Path, tenant: &str, role: Role) -> String {
    let store = Store::open(&database_url(db), 1).await.unwrap();
    let t = auth::create_token(&store, tenant, role, None)
        .await
        .unwrap();
    store.close().await;
    t.token
}

struct Tenant {
    ingest: String,
    read: String,
    plan: String,
    admin: String,
}

async fn tenant(db: &Path, name: &str) -> Tenant {
    Tenant {
        ingest: token(db, name, Role::Ingest).await,
        read: token(db, name, Role::Read).await,
        plan: token(db, name, Role::Plan).await,
        admin: token(db, name, Role::Admin).await,
    }
}

impl Harness {
    async fn get_as(&self, t: &str, path: &str) -> (u16, Value) {
        self.send(self.http.get(self.url(path)).bearer_auth(t))
            .await
    }
    async fn post_as(&self, t: &str, path: &str, body: &Value) -> (u16, Value) {
        self.send(self.http.post(self.url(path)).bearer_auth(t).json(body))
            .await
    }
}

fn ids(list: &Value, key: &str) -> Vec<i64> {
    list["items"]
        .as_array()
        .unwrap_or_else(|| panic!("{list}"))
        .iter()
        .map(|x| x[key].as_i64().unwrap())
        .collect()
}

fn grpc_as(
    channel: tonic::transport::Channel,
    t: &str,
) -> pb::motor_phm_client::MotorPhmClient<
    tonic::service::interceptor::InterceptedService<
        tonic::transport::Channel,
        impl tonic::service::Interceptor,
    >,
> {
    let header = MetadataValue::try_from(format!("Bearer {t}")).unwrap();
    pb::motor_phm_client::MotorPhmClient::with_interceptor(
        channel,
        move |mut req: tonic::Request<()>| {
            req.metadata_mut().insert("authorization", header.clone());
            Ok(req)
        },
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_tenants_see_only_their_own_objects() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let mut args = args_for(&db);
    args.insecure_no_auth = false;
    args.rate_limit_per_second = 0;
    let h = Harness::start(args).await;
    let a = tenant(&db, "acme").await;
    let b = tenant(&db, "globex").await;

    // The same fleet id in both tenants: two fleets.
    let (s, ma) = h
        .post_as(
            &a.ingest,
            "/v1/motors",
            &motor_doc(json!({"fleet": "quad", "create_fleet": true, "labels": {"owner": "a"}})),
        )
        .await;
    assert_eq!(s, 201, "{ma}");
    let ma = ma["motor_id"].as_i64().unwrap();
    let (s, mb) = h
        .post_as(
            &b.ingest,
            "/v1/motors",
            &motor_doc(json!({"fleet": "quad", "create_fleet": true, "labels": {"owner": "b"}})),
        )
        .await;
    assert_eq!(s, 201, "{mb}");
    let mb = mb["motor_id"].as_i64().unwrap();
    let (s, f) = h
        .send(
            h.http
                .put(h.url("/v1/fleets/quad"))
                .bearer_auth(&b.ingest)
                .json(&json!({"labels": {"site": "b-lab"}})),
        )
        .await;
    assert_eq!(s, 200, "{f}");
    let (_, fa) = h.get_as(&a.read, "/v1/fleets/quad").await;
    assert_eq!(fa["motors"], 1, "{fa}");
    assert!(
        fa["labels"].get("site").is_none(),
        "B's labels on A's fleet: {fa}"
    );
    let (_, fb) = h.get_as(&b.read, "/v1/fleets/quad").await;
    assert_eq!(fb["labels"]["site"], "b-lab", "{fb}");
    let (_, fleets) = h.get_as(&b.read, "/v1/fleets").await;
    assert_eq!(fleets["items"].as_array().unwrap().len(), 1, "{fleets}");
    let (s, body) = h.get_as(&b.read, "/v1/fleets/only-a").await;
    assert_eq!(s, 404, "{body}");

    // Cycles for A's motor; B cannot write to it.
    let cycles = case3_cycles(60);
    let csv = motor_phm::codec::csv::write_cycles_csv(cycles.iter().map(|(c, d)| (*c, d)));
    let up = |t: &str, m: i64| {
        h.http
            .post(h.url(&format!("/v1/motors/{m}/cycles")))
            .bearer_auth(t)
            .header("content-type", "text/csv")
            .body(csv.clone())
    };
    let (s, body) = h.send(up(&a.ingest, ma)).await;
    assert_eq!(s, 201, "{body}");
    let (s, body) = h.send(up(&b.ingest, ma)).await;
    assert_error(s, &body, 404, "not_found", None);
    let (s, body) = h.send(up(&b.admin, ma)).await;
    assert_error(s, &body, 404, "not_found", None);

    // Reads of A's motor by B: 404 everywhere.
    for path in [
        format!("/v1/motors/{ma}"),
        format!("/v1/motors/{ma}/estimates"),
        format!("/v1/motors/{ma}/prognoses"),
        format!("/v1/motors/{ma}/rul"),
    ] {
        let (s, body) = h.get_as(&b.read, &path).await;
        assert_error(s, &body, 404, "not_found", None);
        let (s, body) = h.get_as(&b.admin, &path).await;
        assert_error(s, &body, 404, "not_found", None);
    }
    let (s, _) = h
        .get_as(&a.read, &format!("/v1/motors/{ma}/estimates"))
        .await;
    assert_eq!(s, 200);

    // Lists.
    let (_, la) = h.get_as(&a.read, "/v1/motors").await;
    assert_eq!(ids(&la, "motor_id"), vec![ma]);
    let (_, lb) = h.get_as(&b.read, "/v1/motors?include_retired=true").await;
    assert_eq!(ids(&lb, "motor_id"), vec![mb]);
    let (_, lb) = h.get_as(&b.read, "/v1/motors?fleet=quad").await;
    assert_eq!(ids(&lb, "motor_id"), vec![mb]);

    // Jobs: A's job is invisible to B.
    let (s, job) = h
        .post_as(
            &a.plan,
            &format!("/v1/motors/{ma}/prognoses"),
            &json!({"method": "mcmc", "samples": 1000, "seed": 3}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job_id = job["job_id"].as_i64().unwrap();
    for t in [&b.read, &b.admin] {
        let (s, body) = h.get_as(t, &format!("/v1/jobs/{job_id}")).await;
        assert_error(s, &body, 404, "not_found", None);
    }
    let (s, body) = h
        .post_as(&b.plan, &format!("/v1/jobs/{job_id}/cancel"), &json!({}))
        .await;
    assert_error(s, &body, 404, "not_found", None);
    let (s, body) = h
        .post_as(&b.plan, &format!("/v1/motors/{ma}/prognoses"), &json!({}))
        .await;
    assert_error(s, &body, 404, "not_found", None);

    // gRPC: the same.
    let channel = h.channel().await;
    let mut gb = grpc_as(channel.clone(), &b.admin);
    let e = gb
        .get_motor(pb::GetMotorRequest { motor_id: ma })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = gb.get_job(pb::GetJobRequest { job_id }).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = gb
        .watch_job(pb::WatchJobRequest { job_id })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = gb
        .retire_motor(pb::RetireMotorRequest { motor_id: ma })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = gb
        .upload_cycles(tokio_stream::iter(vec![upload_msg(ma, 100, &cycles[0].1)]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let listed = gb
        .list_motors(pb::ListMotorsRequest {
            include_retired: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        listed.motors.iter().map(|m| m.motor_id).collect::<Vec<_>>(),
        vec![mb]
    );
    let fleets = gb
        .list_fleets(pb::ListFleetsRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(fleets.fleets.len(), 1);
    assert_eq!(fleets.fleets[0].motors, 1);

    // After A's job: RUL lists, what-if and the maintenance plan stay per tenant.
    let done = {
        let start = std::time::Instant::now();
        loop {
            let (s, j) = h.get_as(&a.read, &format!("/v1/jobs/{job_id}")).await;
            assert_eq!(s, 200, "{j}");
            if ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap()) {
                break j;
            }
            assert!(start.elapsed() < Duration::from_secs(600), "{j}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    assert_eq!(done["status"], "succeeded", "{done}");
    let (_, ra) = h.get_as(&a.read, "/v1/rul").await;
    assert_eq!(ids(&ra, "motor_id"), vec![ma]);
    let (_, rb) = h.get_as(&b.read, "/v1/rul").await;
    // The summary view lists every motor of the tenant, with or without a prognosis.
    assert_eq!(ids(&rb, "motor_id"), vec![mb], "{rb}");
    let (_, rb) = h.get_as(&b.read, "/v1/fleets/quad/rul").await;
    // The summary view lists every motor of the tenant, with or without a prognosis.
    assert_eq!(ids(&rb, "motor_id"), vec![mb], "{rb}");
    let (s, body) = h
        .post_as(
            &b.plan,
            &format!("/v1/motors/{ma}/what-if"),
            &json!({"replace": ["load_torque"]}),
        )
        .await;
    assert_error(s, &body, 404, "not_found", None);
    let (s, wi) = h
        .post_as(
            &a.plan,
            &format!("/v1/motors/{ma}/what-if"),
            &json!({"replace": ["load_torque"]}),
        )
        .await;
    assert_eq!(s, 200, "{wi}");
    let plan_body = json!({"horizon": 400, "window": 100, "capacity": 1, "risk_tolerance": 0.05});
    let (s, pa) = h
        .post_as(&a.plan, "/v1/fleets/quad/maintenance-plan", &plan_body)
        .await;
    assert_eq!(s, 200, "{pa}");
    let planned: Vec<i64> = pa["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["motor_id"].as_i64().unwrap())
        .collect();
    assert_eq!(planned, vec![ma], "{pa}");
    let (s, pb_) = h
        .post_as(&b.plan, "/v1/fleets/quad/maintenance-plan", &plan_body)
        .await;
    assert_eq!(s, 200, "{pb_}");
    assert!(pb_["services"].as_array().unwrap().is_empty(), "{pb_}");
    assert_eq!(pb_["without_prognosis"], json!([mb]), "{pb_}");
    assert!(
        !pb_.to_string().contains(&format!("\"motor_id\":{ma}")),
        "{pb_}"
    );

    // Writes: B's admin cannot retire A's motor; A's motor is untouched.
    let (s, body) = h
        .post_as(&b.admin, &format!("/v1/motors/{ma}/retire"), &json!({}))
        .await;
    assert_error(s, &body, 404, "not_found", None);
    let (_, m) = h.get_as(&a.read, &format!("/v1/motors/{ma}")).await;
    assert!(m["retired_at"].is_null(), "{m}");

    // An admin token may act in another tenant (x-tenant); other roles may not.
    let (s, lb) = h
        .send(
            h.http
                .get(h.url("/v1/motors"))
                .bearer_auth(&a.admin)
                .header("x-tenant", "globex"),
        )
        .await;
    assert_eq!(s, 200, "{lb}");
    assert_eq!(ids(&lb, "motor_id"), vec![mb]);
    let (s, body) = h
        .send(
            h.http
                .get(h.url("/v1/motors"))
                .bearer_auth(&a.read)
                .header("x-tenant", "globex"),
        )
        .await;
    assert_error(s, &body, 403, "permission_denied", None);
    let (s, body) = h
        .send(
            h.http
                .get(h.url("/v1/motors"))
                .bearer_auth(&a.admin)
                .header("x-tenant", "no spaces"),
        )
        .await;
    assert_error(s, &body, 400, "invalid_input", Some("x-tenant"));
    let mut ga = grpc_as(channel.clone(), &a.admin);
    let mut req = tonic::Request::new(pb::GetMotorRequest { motor_id: mb });
    req.metadata_mut()
        .insert("x-tenant", MetadataValue::from_static("globex"));
    let m = ga.get_motor(req).await.unwrap().into_inner();
    assert_eq!(m.motor_id, mb);
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rows_from_before_tenants_belong_to_the_default_tenant() {
    // A database migrated only to the schema before tenants, with a fleet, a motor and a
    // cycle, then opened by the server: the rows move to tenant "default" and keep their
    // cycles (the rebuild must not cascade).
    if backend() == Backend::Postgres {
        eprintln!("skipped: a test of the SQLite migration history");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=rwc", db.display()))
            .await
            .unwrap();
        sqlx::raw_sql(include_str!("../migrations/0001_initial.sql"))
            .execute(&mut c)
            .await
            .unwrap();
        let spec: Value = serde_json::from_str(MOTOR_JSON).unwrap();
        sqlx::raw_sql("insert into fleet (fleet_id, labels) values ('old', '{\"site\":\"x\"}');")
            .execute(&mut c)
            .await
            .unwrap();
        sqlx::query("insert into motor (fleet_id, name, spec) values ('old', 'legacy', ?1)")
            .bind(spec.to_string())
            .execute(&mut c)
            .await
            .unwrap();
        sqlx::raw_sql(
            "insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
             values (1, 0, 0.005, 1, x'0000000000000000', x'0000000000000000', x'0000000000000000', 0.9, '{}');",
        )
        .execute(&mut c)
        .await
        .unwrap();
        c.close().await.unwrap();
    }
    // Then the tenants migration, as sqlx runs a `no-transaction` migration: as is.
    {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}", db.display()))
            .await
            .unwrap();
        sqlx::raw_sql("pragma foreign_keys = on;")
            .execute(&mut c)
            .await
            .unwrap();
        sqlx::raw_sql(include_str!("../migrations/0072_tenants.sql"))
            .execute(&mut c)
            .await
            .unwrap();
        let (tenant, fleet): (String, String) =
            sqlx::query_as("select tenant, fleet_id from motor where motor_id = 1")
                .fetch_one(&mut c)
                .await
                .unwrap();
        assert_eq!((tenant.as_str(), fleet.as_str()), ("default", "old"));
        let (t, labels): (String, String) =
            sqlx::query_as("select tenant, labels from fleet where fleet_id = 'old'")
                .fetch_one(&mut c)
                .await
                .unwrap();
        assert_eq!(
            (t.as_str(), labels.as_str()),
            ("default", "{\"site\":\"x\"}")
        );
        let (n,): (i64,) = sqlx::query_as("select count(*) from cycle where motor_id = 1")
            .fetch_one(&mut c)
            .await
            .unwrap();
        assert_eq!(n, 1, "the rebuild kept the motor's cycles");
        let (fk,): (i64,) = sqlx::query_as("select count(*) from pragma_foreign_key_check")
            .fetch_one(&mut c)
            .await
            .unwrap();
        assert_eq!(fk, 0);
        let (on,): (i64,) = sqlx::query_as("pragma foreign_keys")
            .fetch_one(&mut c)
            .await
            .unwrap();
        assert_eq!(on, 1, "foreign keys are back on");
        c.close().await.unwrap();
    }
}
