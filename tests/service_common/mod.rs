//! Shared harness of the service tests: a real server on 127.0.0.1 port 0 over a real
//! database, real reqwest and tonic clients, and the paper's case-3 cycles.
//!
//! Two backends: a temporary SQLite file (the default), or, with
//! `MOTOR_PHM_TEST_BACKEND=postgres`, one fresh PostgreSQL database per test, created on the
//! cluster whose admin URL is `MOTOR_PHM_TEST_POSTGRES` (`.ci/postgres.sh` starts one and
//! exports it; `.ci/run` runs the service suite once per backend). A test names its database
//! by a path in its temporary directory either way ([`database_url`]): the same path gives
//! the same database, so restart tests reopen what they wrote.
//!
//! Fixture provenance: cycles are simulated by `core::physics::simulate::simulate_cycles`
//! (paper case 3, Euler, noise std 0.1 rad/s / 0.01 A, seed 1), the same generator the core's
//! tests use; nothing is stored on disk.
#![allow(dead_code)]

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use motor_phm::grpc::pb;
use motor_phm::server::{RunningServer, ServeArgs, spawn};
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The case-3 MOTOR.json of the CLI contract.
pub const MOTOR_JSON: &str = include_str!("../data/case3_motor.json");

/// The MOTOR.json document as a value, with extra fields merged in.
pub fn motor_doc(extra: Value) -> Value {
    let mut doc: Value = serde_json::from_str(MOTOR_JSON).unwrap();
    if let (Some(obj), Some(more)) = (doc.as_object_mut(), extra.as_object()) {
        for (k, v) in more {
            obj.insert(k.clone(), v.clone());
        }
    }
    doc
}

/// A MOTOR.json document as the typed gRPC message.
pub fn spec_pb(doc: &str) -> pb::MotorSpec {
    motor_phm::grpc::convert::spec_pb(&motor_phm::core::spec::MotorSpec::from_json(doc).unwrap())
}

/// The case-3 motor as the typed gRPC message.
pub fn case3_spec_pb() -> pb::MotorSpec {
    spec_pb(MOTOR_JSON)
}

/// Cycles 0..n of the paper's case 3 (seed 1).
pub fn case3_cycles(n: u32) -> Vec<(u32, CycleData)> {
    simulate_cycles(
        &MotorParams::PAPER_SIMULATION,
        &paper_case(3),
        &CycleConfig::paper_simulation(),
        Integrator::Euler,
        NoiseStd::default(),
        1,
        n,
    )
    .into_iter()
    .map(|c| (c.cycle, CycleData::from_trajectory(&c.data)))
    .collect()
}

/// The JSON body of a single-cycle upload.
pub fn cycle_json(cycle: u32, d: &CycleData) -> Value {
    json!({"cycle": cycle, "dt": d.dt, "voltage": d.voltage, "current": d.current, "speed": d.speed})
}

/// The gRPC message of one streamed cycle upload.
pub fn upload_msg(motor_id: i64, cycle: u32, d: &CycleData) -> pb::UploadCyclesRequest {
    pb::UploadCyclesRequest {
        motor_id,
        cycle,
        dt: d.dt,
        voltage: d.voltage.clone(),
        current: d.current.clone(),
        speed: d.speed.clone(),
    }
}

/// Server options for a test database (see [`database_url`]).
pub fn args_for(db: &Path) -> ServeArgs {
    let mut a = ServeArgs::ephemeral(database_url(db));
    a.shutdown_grace_secs = 20;
    // These tests are about the API, not its access control (tests/auth.rs is).
    a.insecure_no_auth = true;
    a
}

/// A started server plus clients.
pub struct Harness {
    pub server: RunningServer,
    pub http: reqwest::Client,
}

impl Harness {
    pub async fn start(args: ServeArgs) -> Self {
        let server = spawn(args).await.expect("server starts");
        Self {
            server,
            http: reqwest::Client::new(),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.server.http_addr, path)
    }

    pub async fn grpc(&self) -> pb::motor_phm_client::MotorPhmClient<tonic::transport::Channel> {
        pb::motor_phm_client::MotorPhmClient::connect(format!("http://{}", self.server.grpc_addr))
            .await
            .expect("gRPC connects")
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20)
    }

    pub async fn channel(&self) -> tonic::transport::Channel {
        tonic::transport::Endpoint::from_shared(format!("http://{}", self.server.grpc_addr))
            .unwrap()
            .connect()
            .await
            .unwrap()
    }

    /// Sends a request and returns (status, JSON body).
    pub async fn send(&self, req: reqwest::RequestBuilder) -> (u16, Value) {
        let resp = req.send().await.expect("request sent");
        let status = resp.status().as_u16();
        let text = resp.text().await.unwrap();
        let body = serde_json::from_str(&text)
            .unwrap_or_else(|_| panic!("status {status}: body is not JSON: {text:?}"));
        (status, body)
    }

    pub async fn get(&self, path: &str) -> (u16, Value) {
        self.send(self.http.get(self.url(path))).await
    }

    pub async fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        self.send(self.http.post(self.url(path)).json(body)).await
    }

    pub async fn post_raw(
        &self,
        path: &str,
        content_type: &str,
        body: impl Into<reqwest::Body>,
    ) -> (u16, Value) {
        self.send(
            self.http
                .post(self.url(path))
                .header("content-type", content_type)
                .body(body),
        )
        .await
    }

    /// Creates (or relabels) a fleet; motors can then name it without `create_fleet`.
    pub async fn put_fleet(&self, fleet_id: &str, labels: Value) -> Value {
        let (status, body) = self
            .send(
                self.http
                    .put(self.url(&format!("/v1/fleets/{fleet_id}")))
                    .json(&json!({ "labels": labels })),
            )
            .await;
        assert_eq!(status, 200, "{body}");
        body
    }

    /// Creates a motor and returns its id. `extra` adds service fields to the case-3
    /// document: a `fleet` must exist (see [`Self::put_fleet`]) unless `extra` also says
    /// `"create_fleet": true`.
    pub async fn create_motor(&self, extra: Value) -> i64 {
        let (status, body) = self.post("/v1/motors", &motor_doc(extra)).await;
        assert_eq!(status, 201, "{body}");
        body["motor_id"].as_i64().unwrap()
    }

    /// Uploads cycles as one CSV batch.
    pub async fn upload_csv(&self, motor_id: i64, cycles: &[(u32, CycleData)]) -> (u16, Value) {
        let csv = motor_phm::codec::csv::write_cycles_csv(cycles.iter().map(|(c, d)| (*c, d)));
        self.post_raw(&format!("/v1/motors/{motor_id}/cycles"), "text/csv", csv)
            .await
    }

    /// Polls a job until it is terminal (or panics after `timeout`).
    pub async fn wait_job(&self, job_id: i64, timeout: Duration) -> Value {
        let start = Instant::now();
        loop {
            let (status, job) = self.get(&format!("/v1/jobs/{job_id}")).await;
            assert_eq!(status, 200, "{job}");
            if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
                return job;
            }
            assert!(
                start.elapsed() < timeout,
                "job {job_id} not finished after {timeout:?}: {job}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

/// Asserts an error body: `{"error": {"kind": kind, "message": ..., "field": field}}`.
pub fn assert_error(status: u16, body: &Value, want_status: u16, kind: &str, field: Option<&str>) {
    assert_eq!(status, want_status, "{body}");
    assert_eq!(body["error"]["kind"], kind, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()),
        "{body}"
    );
    if let Some(f) = field {
        assert_eq!(body["error"]["field"], f, "{body}");
    }
}

// ------------------------------------------------------------------ backends

/// The backend the service tests run against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// `MOTOR_PHM_TEST_BACKEND`: `postgres`, or `sqlite` (the default).
pub fn backend() -> Backend {
    match std::env::var("MOTOR_PHM_TEST_BACKEND").as_deref() {
        Ok("postgres") => Backend::Postgres,
        Ok("sqlite") | Ok("") | Err(_) => Backend::Sqlite,
        Ok(other) => panic!("MOTOR_PHM_TEST_BACKEND={other:?}: expected sqlite or postgres"),
    }
}

/// The admin URL of the test PostgreSQL cluster, if there is one. Without one, tests that
/// need PostgreSQL skip, except where `MOTOR_PHM_REQUIRE_POSTGRES=1` (CI) or the postgres
/// backend was asked for: then a missing cluster is a failure.
pub fn postgres_admin_url() -> Option<String> {
    let url = std::env::var("MOTOR_PHM_TEST_POSTGRES")
        .ok()
        .filter(|u| !u.is_empty());
    if url.is_none()
        && (std::env::var("MOTOR_PHM_REQUIRE_POSTGRES").is_ok_and(|v| v == "1")
            || backend() == Backend::Postgres)
    {
        panic!(
            "MOTOR_PHM_TEST_POSTGRES is unset but PostgreSQL is required \
             (MOTOR_PHM_REQUIRE_POSTGRES=1 or MOTOR_PHM_TEST_BACKEND=postgres): \
             run `source .ci/postgres.sh && start_postgres` first"
        );
    }
    url
}

/// The database URL a test uses for `db` (a path in its temporary directory): that SQLite
/// file, or on the postgres backend a database of the test cluster named after the path
/// (created on first use, so a restart test reopens the same one).
pub fn database_url(db: &Path) -> String {
    match backend() {
        Backend::Sqlite => format!("sqlite://{}", db.display()),
        Backend::Postgres => {
            let admin = postgres_admin_url().expect("checked by postgres_admin_url");
            postgres_database(&admin, &postgres_name(db))
        }
    }
}

/// A database name derived from the path (stable within one test run).
fn postgres_name(db: &Path) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    db.hash(&mut h);
    format!("mphm_t{}_{:016x}", std::process::id(), h.finish())
}

/// Creates database `name` on the cluster of `admin` unless it exists; returns its URL.
/// Runs on its own thread and runtime, so sync code and async tests can both call it.
pub fn postgres_database(admin: &str, name: &str) -> String {
    static CREATED: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let url = match admin.rsplit_once('/') {
        Some((base, _)) => format!("{base}/{name}"),
        None => panic!("MOTOR_PHM_TEST_POSTGRES={admin:?} has no database path"),
    };
    let mut created = CREATED.lock().unwrap_or_else(|p| p.into_inner());
    if created.iter().any(|n| n == name) {
        return url;
    }
    let (admin, quoted) = (admin.to_owned(), format!("\"{name}\""));
    std::thread::spawn(move || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
            .block_on(async move {
                use sqlx::Connection;
                let mut c = sqlx::PgConnection::connect(&admin)
                    .await
                    .unwrap_or_else(|e| panic!("connecting to the test PostgreSQL {admin}: {e}"));
                match sqlx::query(sqlx::AssertSqlSafe(format!("create database {quoted}")))
                    .execute(&mut c)
                    .await
                {
                    Ok(_) => {}
                    Err(sqlx::Error::Database(d)) if d.code().as_deref() == Some("42P04") => {}
                    Err(e) => panic!("create database {quoted}: {e}"),
                }
                c.close().await.unwrap();
            })
    })
    .join()
    .expect("creating the test database");
    created.push(name.to_owned());
    url
}

/// A fresh PostgreSQL database of its own for a test (`None`: no cluster here, the test
/// skips; see [`postgres_admin_url`]).
pub fn fresh_postgres(tag: &str) -> Option<String> {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let admin = postgres_admin_url()?;
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    Some(postgres_database(
        &admin,
        &format!("mphm_{tag}_{}_{n}_{nanos}", std::process::id()),
    ))
}

/// A parameter of [`db_execute`] and friends.
#[derive(Clone, Copy, Debug)]
pub enum Bind<'a> {
    I(i64),
    S(&'a str),
}

/// Runs one statement directly against the test database of `db` (what a test does to
/// fake a crash or a corrupt row) and returns the affected rows. Write `$1`-style
/// placeholders and `true`/`false`: both backends accept them.
pub async fn db_execute(db: &Path, sql: &str, binds: &[Bind<'_>]) -> u64 {
    db_fetch(db, sql, binds, |_| ()).await.0
}

/// The first column (an integer) of the first row of a query against the test database.
pub async fn db_i64(db: &Path, sql: &str, binds: &[Bind<'_>]) -> i64 {
    db_fetch(db, sql, binds, |r| r.int(0))
        .await
        .1
        .into_iter()
        .next()
        .expect("one row")
}

/// The first column (text) of every row.
pub async fn db_texts(db: &Path, sql: &str) -> Vec<String> {
    db_fetch(db, sql, &[], |r| r.text(0)).await.1
}

/// A text and an integer column (0 and 1) of the first row.
pub async fn db_text_i64(db: &Path, sql: &str, binds: &[Bind<'_>]) -> (String, i64) {
    db_fetch(db, sql, binds, |r| (r.text(0), r.int(1)))
        .await
        .1
        .into_iter()
        .next()
        .expect("one row")
}

/// A row of either backend.
pub enum AnyRow {
    Sqlite(sqlx::sqlite::SqliteRow),
    Postgres(sqlx::postgres::PgRow),
}

impl AnyRow {
    pub fn int(&self, i: usize) -> i64 {
        use sqlx::Row;
        match self {
            Self::Sqlite(r) => r.get(i),
            Self::Postgres(r) => r.get(i),
        }
    }
    pub fn text(&self, i: usize) -> String {
        use sqlx::Row;
        match self {
            Self::Sqlite(r) => r.get(i),
            Self::Postgres(r) => r.get(i),
        }
    }
}

async fn db_fetch<T>(
    db: &Path,
    sql: &str,
    binds: &[Bind<'_>],
    map: impl Fn(&AnyRow) -> T,
) -> (u64, Vec<T>) {
    use sqlx::Connection;
    let url = database_url(db);
    let returns_rows = {
        let l = sql.trim_start().to_ascii_lowercase();
        l.starts_with("select") || l.contains(" returning ")
    };
    macro_rules! run {
        ($conn:ty, $wrap:path) => {{
            let mut c = <$conn>::connect(&url).await.unwrap();
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql.to_owned()));
            for b in binds {
                q = match *b {
                    Bind::I(v) => q.bind(v),
                    Bind::S(s) => q.bind(s.to_owned()),
                };
            }
            let out = if returns_rows {
                let rows = q.fetch_all(&mut c).await.unwrap();
                (
                    rows.len() as u64,
                    rows.into_iter().map(|r| map(&$wrap(r))).collect(),
                )
            } else {
                (q.execute(&mut c).await.unwrap().rows_affected(), Vec::new())
            };
            c.close().await.unwrap();
            out
        }};
    }
    match backend() {
        Backend::Sqlite => run!(sqlx::SqliteConnection, AnyRow::Sqlite),
        Backend::Postgres => run!(sqlx::PgConnection, AnyRow::Postgres),
    }
}
