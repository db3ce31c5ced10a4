//! Access control against the real server on 127.0.0.1 port 0 (real reqwest and tonic
//! clients, a real SQLite file): the auth matrix (every REST route and every gRPC method × every
//! role, plus no token, a malformed, a forged and a revoked token), browser safety (CSRF and DNS
//! rebinding probes, CORS), the per-token rate limit, the first-start admin token of the real
//! binary, the token CLI, and that the database holds no plaintext token.

mod service_common;

use motor_phm::app::auth::{self, Operation, Role};
use motor_phm::grpc::pb;
use motor_phm::store::Store;
use prost::Message;
use serde_json::{Value, json};
use service_common::*;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tonic::Code;
use tonic::metadata::MetadataValue;

/// Server options with authentication on (the harness default is `--insecure-no-auth`).
fn secure_args(db: &Path) -> motor_phm::server::ServeArgs {
    let mut a = args_for(db);
    a.insecure_no_auth = false;
    a.rate_limit_per_second = 0; // the matrix sends hundreds of requests per token
    a
}

async fn token(db: &Path, tenant: &str, role: Role) -> String {
    let store = Store::open(&database_url(db), 1).await.unwrap();
    let t = auth::create_token(&store, tenant, role, Some("test"))
        .await
        .unwrap();
    store.close().await;
    t.token
}

/// The rule table as the issue states it, written out independently of `src/app/auth.rs`:
/// ingest creates motors (and fleets) and uploads cycles; read reads; plan reads and starts
/// prognoses, cancels them, what-if, maintenance plans; admin does everything.
fn spec_roles(op: Operation) -> Vec<Role> {
    use Operation as O;
    use Role::*;
    match op {
        O::Health => vec![], // open
        O::PutFleet | O::CreateMotor | O::UploadCycles => vec![Ingest, Admin],
        O::ListFleets
        | O::GetFleet
        | O::ListMotors
        | O::GetMotor
        | O::ListEstimates
        | O::ListJobs
        | O::GetJob
        | O::GetRul
        | O::ListRul => vec![Read, Plan, Admin],
        O::StartPrognosis | O::CancelJob | O::WhatIf | O::PlanMaintenance => vec![Plan, Admin],
        O::RetireMotor | O::ManageTokens => vec![Admin],
    }
}

#[test]
fn the_rule_table_is_the_specified_one() {
    for op in Operation::ALL {
        let allowed: Vec<Role> = Role::ALL
            .into_iter()
            .filter(|r| op.required_role().is_none_or(|need| r.grants(need)))
            .collect();
        let want = spec_roles(op);
        if want.is_empty() {
            assert_eq!(op.required_role(), None, "{op:?} is open");
        } else {
            assert_eq!(allowed, want, "{op:?}");
        }
    }
}

/// The callers of the matrix: each role, then no token, a malformed, a forged and a revoked one.
#[derive(Clone, Debug)]
enum Caller {
    Role(Role, String),
    Anonymous,
    Malformed,
    Forged(String),
    Revoked(String),
}

impl Caller {
    fn header(&self) -> Option<String> {
        match self {
            Self::Role(_, t) | Self::Forged(t) | Self::Revoked(t) => Some(format!("Bearer {t}")),
            Self::Anonymous => None,
            Self::Malformed => Some("Basic YWRtaW46YWRtaW4=".into()),
        }
    }
}

async fn callers(db: &Path, tenant: &str) -> Vec<Caller> {
    let mut out = Vec::new();
    for r in Role::ALL {
        out.push(Caller::Role(r, token(db, tenant, r).await));
    }
    out.push(Caller::Anonymous);
    out.push(Caller::Malformed);
    // A real token's id with another secret.
    let real = token(db, tenant, Role::Admin).await;
    let (head, _) = real.rsplit_once('_').unwrap();
    out.push(Caller::Forged(format!("{head}_{}", "0".repeat(64))));
    let revoked = token(db, tenant, Role::Admin).await;
    let id: i64 = revoked.split('_').nth(1).unwrap().parse().unwrap();
    let store = Store::open(&database_url(db), 1).await.unwrap();
    assert!(store.revoke_token(id).await.unwrap());
    store.close().await;
    out.push(Caller::Revoked(revoked));
    out
}

/// What the rule table says a caller gets for an operation: None = allowed, else the
/// (HTTP status, error kind) of the refusal.
fn expected(op: Operation, caller: &Caller) -> Option<(u16, &'static str)> {
    let need = op.required_role()?;
    match caller {
        Caller::Role(r, _) if r.grants(need) => None,
        Caller::Role(..) => Some((403, "permission_denied")),
        _ => Some((401, "unauthenticated")),
    }
}

fn grpc_code(http: u16) -> Code {
    match http {
        401 => Code::Unauthenticated,
        403 => Code::PermissionDenied,
        other => panic!("no refusal {other}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_matrix_every_route_and_method_by_every_caller() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let h = Harness::start(secure_args(&db)).await;
    let admin = h.server.first_admin_token.clone().expect("first start");
    let callers = callers(&db, "default").await;

    // One motor in fleet f1 to aim at (admin token).
    let (s, b) = h
        .send(
            h.http
                .post(h.url("/v1/motors"))
                .bearer_auth(&admin)
                .json(&motor_doc(json!({"fleet": "f1", "create_fleet": true}))),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    let m = b["motor_id"].as_i64().unwrap();

    // REST: every route of the router.
    let mut rest_cells = 0;
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for (method, path) in motor_phm::http::ROUTES {
        let op = motor_phm::http::auth::operation_of(&method.parse().unwrap(), path)
            .unwrap_or_else(|| panic!("{method} {path} has no operation"));
        let concrete = path
            .replace("{motor_id}", &m.to_string())
            .replace("{job_id}", "999")
            .replace("{fleet_id}", "f1")
            .replace("{file}", "rul.svg");
        for caller in &callers {
            let mut req = match *method {
                "get" => h.http.get(h.url(&concrete)),
                "post" => h.http.post(h.url(&concrete)),
                "put" => h.http.put(h.url(&concrete)),
                other => panic!("method {other}"),
            };
            if *method != "get" {
                req = req.header("content-type", "application/json").body("{}");
            }
            if let Some(v) = caller.header() {
                req = req.header("authorization", v);
            }
            // Allowed answers may be HTML (dashboard), SVG or an event stream: only
            // refusals are read as the JSON error body.
            let resp = req.send().await.unwrap();
            let status = resp.status().as_u16();
            let text = resp.text().await.unwrap();
            let body: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
            match expected(op, caller) {
                None => {
                    assert!(
                        status != 401 && status != 403,
                        "{method} {path} by {caller:?}: expected allowed, got {status} {text}"
                    );
                    *counts.entry("allowed").or_default() += 1;
                }
                Some((want, kind)) => {
                    assert_error(status, &body, want, kind, None);
                    *counts.entry(kind).or_default() += 1;
                }
            }
            rest_cells += 1;
        }
    }

    // gRPC: every method of the service descriptor.
    let set = prost_types::FileDescriptorSet::decode(pb::FILE_DESCRIPTOR_SET).unwrap();
    let methods: Vec<String> = set
        .file
        .iter()
        .flat_map(|f| &f.service)
        .filter(|s| s.name() == "MotorPhm")
        .flat_map(|s| &s.method)
        .map(|x| x.name().to_owned())
        .collect();
    let channel = h.channel().await;
    let mut grpc_cells = 0;
    for name in &methods {
        let op = motor_phm::grpc::auth::operation_of(&format!("/motor_phm.v1.MotorPhm/{name}"))
            .unwrap_or_else(|| panic!("{name} has no operation"));
        for caller in &callers {
            let header = caller.header();
            let mut client = pb::motor_phm_client::MotorPhmClient::with_interceptor(
                channel.clone(),
                move |mut req: tonic::Request<()>| {
                    if let Some(v) = &header {
                        req.metadata_mut().insert(
                            "authorization",
                            MetadataValue::try_from(v.as_str()).unwrap(),
                        );
                    }
                    Ok(req)
                },
            );
            let result = call_grpc(&mut client, name, m).await;
            match (expected(op, caller), result) {
                (None, Ok(())) => {}
                (None, Err(s)) => assert!(
                    !matches!(s.code(), Code::Unauthenticated | Code::PermissionDenied),
                    "{name} by {caller:?}: expected allowed, got {s:?}"
                ),
                (Some((want, _)), Err(s)) => {
                    assert_eq!(s.code(), grpc_code(want), "{name} by {caller:?}: {s:?}")
                }
                (Some(_), Ok(())) => panic!("{name} by {caller:?}: allowed, expected refused"),
            }
            grpc_cells += 1;
        }
    }
    let size = rest_cells + grpc_cells;
    println!(
        "auth matrix: {} REST routes x {} callers + {} gRPC methods x {} callers = {size} cells; REST {counts:?}",
        motor_phm::http::ROUTES.len(),
        callers.len(),
        methods.len(),
        callers.len()
    );
    assert_eq!(rest_cells, motor_phm::http::ROUTES.len() * callers.len());

    // Health stays open on both transports.
    let (s, _) = h.get("/healthz").await;
    assert_eq!(s, 200);
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    let r = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "motor_phm.v1.MotorPhm".into(),
        })
        .await
        .unwrap();
    assert_eq!(r.into_inner().status, 1);
    h.server.shutdown().await.unwrap();
}

/// Calls one method by name with a minimal request (a panic for a method this test does not
/// know, so a new RPC cannot slip past the matrix).
async fn call_grpc<F: tonic::service::Interceptor>(
    c: &mut pb::motor_phm_client::MotorPhmClient<
        tonic::service::interceptor::InterceptedService<tonic::transport::Channel, F>,
    >,
    name: &str,
    m: i64,
) -> Result<(), tonic::Status> {
    match name {
        "PutFleet" => c
            .put_fleet(pb::PutFleetRequest {
                fleet_id: "f1".into(),
                ..Default::default()
            })
            .await
            .map(drop),
        "GetFleet" => c
            .get_fleet(pb::GetFleetRequest {
                fleet_id: "f1".into(),
            })
            .await
            .map(drop),
        "ListFleets" => c.list_fleets(pb::ListFleetsRequest {}).await.map(drop),
        "CreateMotor" => c
            .create_motor(pb::CreateMotorRequest {
                spec: Some(pb::MotorSpec::default()),
                ..Default::default()
            })
            .await
            .map(drop),
        "GetMotor" => c
            .get_motor(pb::GetMotorRequest { motor_id: m })
            .await
            .map(drop),
        "ListMotors" => c
            .list_motors(pb::ListMotorsRequest::default())
            .await
            .map(drop),
        "RetireMotor" => c
            .retire_motor(pb::RetireMotorRequest { motor_id: 999 })
            .await
            .map(drop),
        "UploadCycles" => {
            let msg = pb::UploadCyclesRequest {
                motor_id: m,
                cycle: 0,
                dt: 0.005,
                voltage: vec![1.0],
                current: vec![0.0],
                speed: vec![0.0],
            };
            c.upload_cycles(tokio_stream::iter(vec![msg]))
                .await
                .map(drop)
        }
        "ListEstimates" => c
            .list_estimates(pb::ListEstimatesRequest {
                motor_id: m,
                ..Default::default()
            })
            .await
            .map(drop),
        "StartPrognosis" => c
            .start_prognosis(pb::StartPrognosisRequest {
                motor_id: m,
                ..Default::default()
            })
            .await
            .map(drop),
        "GetJob" => c.get_job(pb::GetJobRequest { job_id: 999 }).await.map(drop),
        "CancelJob" => c
            .cancel_job(pb::CancelJobRequest { job_id: 999 })
            .await
            .map(drop),
        "WatchJob" => c
            .watch_job(pb::WatchJobRequest { job_id: 999 })
            .await
            .map(drop),
        "ListRulHistory" => c
            .list_rul_history(pb::ListRulHistoryRequest {
                motor_id: m,
                ..Default::default()
            })
            .await
            .map(drop),
        "GetMotorRul" => c
            .get_motor_rul(pb::GetMotorRulRequest { motor_id: m })
            .await
            .map(drop),
        "ListRul" => c.list_rul(pb::ListRulRequest::default()).await.map(drop),
        "WhatIf" => c
            .what_if(pb::WhatIfRequest {
                motor_id: m,
                ..Default::default()
            })
            .await
            .map(drop),
        "PlanMaintenance" => c
            .plan_maintenance(pb::PlanMaintenanceRequest {
                fleet: "f1".into(),
                ..Default::default()
            })
            .await
            .map(drop),
        other => panic!("the matrix does not know RPC {other}: add it"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn csrf_and_dns_rebinding_probes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    // The worst case: no authentication at all, on loopback.
    let mut args = args_for(&db);
    args.cors_origins = vec!["http://dashboard.example:3000".into()];
    let h = Harness::start(args).await;
    let m = h.create_motor(json!({})).await;
    let retire = h.url(&format!("/v1/motors/{m}/retire"));
    let port = h.server.http_addr.port();

    // The probe: a cross-origin text/plain POST with a foreign Host.
    let (s, b) = h
        .send(
            h.http
                .post(&retire)
                .header("content-type", "text/plain")
                .header("origin", "http://evil.example")
                .header("host", format!("evil.example:{port}"))
                .body("{}"),
        )
        .await;
    assert_error(s, &b, 403, "permission_denied", None);
    // Each defence alone.
    let (s, b) = h
        .send(
            h.http
                .post(&retire)
                .header("content-type", "text/plain")
                .body("{}"),
        )
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("content-type"));
    let (s, b) = h.send(h.http.post(&retire)).await;
    assert_error(s, &b, 400, "invalid_input", Some("content-type"));
    for ct in [
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
    ] {
        let (s, b) = h
            .send(h.http.post(&retire).header("content-type", ct).body("a=b"))
            .await;
        assert_error(s, &b, 400, "invalid_input", Some("content-type"));
    }
    let (s, b) = h
        .send(
            h.http
                .post(&retire)
                .header("origin", "http://evil.example")
                .json(&json!({})),
        )
        .await;
    assert_error(s, &b, 403, "permission_denied", None);
    let (s, b) = h
        .send(
            h.http
                .post(&retire)
                .header("host", format!("evil.example:{port}"))
                .json(&json!({})),
        )
        .await;
    assert_error(s, &b, 403, "permission_denied", None);
    // A rebound name reading data is refused too.
    let (s, b) = h
        .send(
            h.http
                .get(h.url(&format!("/v1/motors/{m}")))
                .header("host", format!("evil.example:{port}")),
        )
        .await;
    assert_error(s, &b, 403, "permission_denied", None);
    // Nothing happened to the motor.
    let (s, b) = h.get(&format!("/v1/motors/{m}")).await;
    assert_eq!(s, 200);
    assert!(b["retired_at"].is_null(), "{b}");

    // localhost and same-origin pages (Swagger UI) work; so does the configured CORS origin,
    // whose preflight is answered with the CORS headers.
    let (s, _) = h
        .send(
            h.http
                .get(h.url("/v1/motors"))
                .header("host", format!("localhost:{port}"))
                .header("origin", format!("http://localhost:{port}")),
        )
        .await;
    assert_eq!(s, 200);
    let pre = h
        .http
        .request(reqwest::Method::OPTIONS, &retire)
        .header("origin", "http://dashboard.example:3000")
        .header("access-control-request-method", "POST")
        .header(
            "access-control-request-headers",
            "authorization, content-type",
        )
        .send()
        .await
        .unwrap();
    assert!(pre.status().is_success(), "{}", pre.status());
    assert_eq!(
        pre.headers()["access-control-allow-origin"],
        "http://dashboard.example:3000"
    );
    let (s, b) = h
        .send(
            h.http
                .post(&retire)
                .header("origin", "http://dashboard.example:3000")
                .json(&json!({})),
        )
        .await;
    assert_eq!(s, 200, "{b}");
    assert!(b["retired_at"].is_string(), "{b}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rate_limit_answers_429_with_retry_after_per_token() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let mut args = secure_args(&db);
    args.rate_limit_per_second = 1;
    args.rate_limit_burst = 3;
    let h = Harness::start(args).await;
    let a = token(&db, "default", Role::Read).await;
    let b = token(&db, "default", Role::Read).await;
    let get = |t: &str| h.http.get(h.url("/v1/motors")).bearer_auth(t);
    for _ in 0..3 {
        let (s, body) = h.send(get(&a)).await;
        assert_eq!(s, 200, "{body}");
    }
    let resp = get(&a).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 429);
    let retry: u64 = resp.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=2).contains(&retry), "Retry-After {retry}");
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["error"]["kind"], "rate_limited", "{body}");
    // Another token has its own budget; gRPC shares the token's budget.
    let (s, _) = h.send(get(&b)).await;
    assert_eq!(s, 200);
    let header = format!("Bearer {a}");
    let mut client = pb::motor_phm_client::MotorPhmClient::with_interceptor(
        h.channel().await,
        move |mut req: tonic::Request<()>| {
            req.metadata_mut().insert(
                "authorization",
                MetadataValue::try_from(header.as_str()).unwrap(),
            );
            Ok(req)
        },
    );
    let err = client
        .list_motors(pb::ListMotorsRequest::default())
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::ResourceExhausted, "{err:?}");
    // After the advertised wait the token is served again.
    tokio::time::sleep(Duration::from_secs(retry)).await;
    let (s, _) = h.send(get(&a)).await;
    assert_eq!(s, 200);
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn insecure_no_auth_is_refused_off_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.http_addr = "0.0.0.0:0".parse().unwrap();
    let err = motor_phm::server::spawn(args).await.err().expect("refused");
    assert!(err.to_string().contains("loopback"), "{err:#}");
}

// ------------------------------------------------------------------ the real binary

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motor-phm"));
    c.env("NO_COLOR", "1").env("RUST_LOG", "motor_phm=info");
    c
}

struct Served {
    child: Child,
    lines: Vec<String>,
    http: String,
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `motor-phm serve` on port 0 and reads its stdout until it logs its addresses.
// The child is waited for by `Served`'s Drop; on the panic path the test process ends anyway.
#[allow(clippy::zombie_processes)]
fn serve_binary(db: &Path) -> Served {
    let mut child = bin()
        .args([
            "serve",
            "--http-addr",
            "127.0.0.1:0",
            "--grpc-addr",
            "127.0.0.1:0",
            "--database-url",
        ])
        .arg(database_url(db))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    // From here on the child is killed and reaped by Served's Drop, whatever happens.
    let mut served = Served {
        child,
        lines: Vec::new(),
        http: String::new(),
    };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            if tx.send(line.unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(30).saturating_sub(start.elapsed()))
            .expect("the server logs its addresses within 30 s");
        let addr = line
            .split_whitespace()
            .find_map(|w| w.strip_prefix("http_addr="))
            .map(str::to_owned);
        served.lines.push(line);
        if let Some(a) = addr {
            served.http = format!("http://{a}");
            return served;
        }
    }
}

fn tokens_in(lines: &[String]) -> Vec<String> {
    lines
        .iter()
        .flat_map(|l| l.split_whitespace())
        .filter(|w| w.starts_with("mphm_"))
        .map(str::to_owned)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn first_start_prints_one_admin_token_once_and_the_cli_manages_tokens() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let http = reqwest::Client::new();

    let first = serve_binary(&db);
    let printed = tokens_in(&first.lines);
    assert_eq!(printed.len(), 1, "{:?}", first.lines);
    let admin = &printed[0];
    let r = http
        .get(format!("{}/v1/motors", first.http))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401);
    assert!(r.headers().contains_key("www-authenticate"));
    let r = http
        .get(format!("{}/v1/motors", first.http))
        .bearer_auth(admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    drop(first);

    // A restart prints no token; the first one still works.
    let second = serve_binary(&db);
    assert!(tokens_in(&second.lines).is_empty(), "{:?}", second.lines);
    let r = http
        .get(format!("{}/v1/motors", second.http))
        .bearer_auth(admin)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);

    // The CLI, on the same file while the server runs.
    let url = database_url(&db);
    let out = bin()
        .args([
            "token", "create", "--tenant", "acme", "--role", "read", "--label", "dash",
        ])
        .args(["--database-url", &url])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read = String::from_utf8(out.stdout).unwrap().trim().to_owned();
    assert!(read.starts_with("mphm_2_"), "{read}");
    let r = http
        .get(format!("{}/v1/motors", second.http))
        .bearer_auth(&read)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let r = http
        .post(format!("{}/v1/motors", second.http))
        .bearer_auth(&read)
        .json(&motor_doc(json!({})))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 403);
    let bad = bin()
        .args(["token", "create", "--tenant", "acme", "--role", "root"])
        .args(["--database-url", &url])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("role"));

    let list = bin()
        .args(["token", "list", "--database-url", &url])
        .output()
        .unwrap();
    let list = String::from_utf8(list.stdout).unwrap();
    assert!(list.contains("\tacme\tread\t"), "{list}");
    assert!(list.contains("\tdefault\tadmin\t"), "{list}");
    assert!(!list.contains("mphm_"), "list shows no token: {list}");

    let rev = bin()
        .args(["token", "revoke", "2", "--database-url", &url])
        .output()
        .unwrap();
    assert!(
        rev.status.success(),
        "{}",
        String::from_utf8_lossy(&rev.stderr)
    );
    let r = http
        .get(format!("{}/v1/motors", second.http))
        .bearer_auth(&read)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 401, "revoked from the next request on");
    let missing = bin()
        .args(["token", "revoke", "99", "--database-url", &url])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    drop(second);

    // The database (and its WAL) holds no plaintext token, only 32-byte hashes.
    let bytes = match backend() {
        Backend::Sqlite => {
            let mut bytes = std::fs::read(&db).unwrap();
            if let Ok(wal) = std::fs::read(dir.path().join("phm.db-wal")) {
                bytes.extend(wal);
            }
            bytes
        }
        // Every row of the token tables, as PostgreSQL prints them (bytea as hex).
        Backend::Postgres => db_texts(
            &db,
            "select t::text from token t union all select k::text from auth_key k",
        )
        .await
        .join("\n")
        .into_bytes(),
    };
    for t in [admin.as_str(), read.as_str()] {
        let secret = t.rsplit('_').next().unwrap();
        assert_eq!(secret.len(), 64);
        let raw = hex::decode(secret).unwrap();
        let hay = &bytes[..];
        assert!(!contains(hay, secret.as_bytes()), "hex secret stored");
        assert!(!contains(hay, &raw), "raw secret stored");
    }
    let store = Store::open(&url, 1).await.unwrap();
    for row in store.list_tokens().await.unwrap() {
        assert_eq!(row.hash.len(), 32);
    }
    store.close().await;
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}
