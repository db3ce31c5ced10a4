//! The `FROM scratch` image (docker/Dockerfile.scratch) in a real Docker engine: build it from
//! the prebuilt static binary (`MOTOR_PHM_STATIC_BIN`), run it on the host network (REST and
//! gRPC on 127.0.0.1 only) with a named volume, wait for its HEALTHCHECK (`motor-phm
//! healthcheck`), take the admin token a first start prints, run the paper's Sect. 3 round
//! trip over REST and gRPC from the host, restart the container and find everything (token
//! included) still there, then stop it with SIGTERM mid-job and check
//! the graceful drain: exit code 0, the drain in the log, the interrupted fit re-run once at
//! the next start. Skipped (with the reason printed) without an engine or the binary, unless
//! `MOTOR_PHM_REQUIRE_DOCKER=1` (see tests/docker_common).

mod docker_common;
mod service_common;

use docker_common::*;
use motor_phm::grpc::pb;
use serde_json::{Value, json};
use service_common::{MOTOR_JSON, case3_cycles, upload_msg};
use std::time::{Duration, Instant};
use tokio_stream::StreamExt;

async fn send(req: reqwest::RequestBuilder) -> (u16, Value) {
    let resp = req.send().await.expect("request sent");
    let status = resp.status().as_u16();
    let text = resp.text().await.unwrap();
    let body = serde_json::from_str(&text)
        .unwrap_or_else(|_| panic!("status {status}: body is not JSON: {text:?}"));
    (status, body)
}

async fn wait_job(http: &reqwest::Client, s: &Server, job_id: i64, timeout: Duration) -> Value {
    let start = Instant::now();
    loop {
        let (status, job) = send(http.get(s.http(&format!("/v1/jobs/{job_id}")))).await;
        assert_eq!(status, 200, "{job}");
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
            return job;
        }
        assert!(start.elapsed() < timeout, "job {job_id} not done: {job}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Adds `authorization: Bearer <token>` to every gRPC call.
#[derive(Clone)]
struct Bearer(tonic::metadata::MetadataValue<tonic::metadata::Ascii>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut r: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        r.metadata_mut().insert("authorization", self.0.clone());
        Ok(r)
    }
}

type Client = pb::motor_phm_client::MotorPhmClient<
    tonic::service::interceptor::InterceptedService<tonic::transport::Channel, Bearer>,
>;

async fn grpc(s: &Server, token: &str) -> Client {
    let channel = tonic::transport::Endpoint::from_shared(s.grpc_url())
        .unwrap()
        .connect()
        .await
        .expect("gRPC connects");
    let bearer = Bearer(format!("Bearer {token}").parse().unwrap());
    pb::motor_phm_client::MotorPhmClient::with_interceptor(channel, bearer)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20)
}

/// A REST client that sends the bearer token.
fn rest(token: &str) -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {token}").parse().unwrap(),
    );
    reqwest::Client::builder()
        .default_headers(headers)
        .build()
        .unwrap()
}

fn first_admin_token(logs: &str) -> String {
    let mut lines = logs.lines();
    lines
        .find(|l| l.starts_with("First start: created admin token"))
        .and_then(|_| lines.next())
        .map(|t| t.trim().to_owned())
        .filter(|t| t.starts_with("mphm_"))
        .unwrap_or_else(|| panic!("no first admin token in the logs:\n{logs}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scratch_image_round_trip_survives_restart_and_drains_on_sigterm() {
    let Some(bin) = gate("docker::scratch_image_round_trip") else {
        return;
    };
    let (scope, image) = Scope::with_image(&bin, "motor-phm-it");
    let volume = scope.volume("motor-phm-it-data");
    let s = Server::run(
        &scope,
        &image,
        "motor-phm-it",
        Some(&volume),
        &["MAX_CONCURRENT_JOBS=1", "SHUTDOWN_GRACE_SECS=20"],
    );
    s.wait_healthy(Duration::from_secs(60));
    let logs = s.logs();
    assert!(
        logs.contains(&format!("127.0.0.1:{}", s.http_port)) && logs.contains("motor-phm serving"),
        "{logs}"
    );

    // A first start creates the admin token and prints it once (the line after this one).
    let token = first_admin_token(&logs);
    let (st, denied) = send(reqwest::Client::new().get(s.http("/v1/motors"))).await;
    assert_eq!(
        (st, denied["error"]["kind"].as_str()),
        (401, Some("unauthenticated")),
        "{denied}"
    );
    let http = rest(&token);
    let cycles = case3_cycles(110);

    // Sect. 3 round trip. The motor document over REST...
    let (st, created) = send(
        http.post(s.http("/v1/motors"))
            .header("content-type", "application/json")
            .body(MOTOR_JSON),
    )
    .await;
    assert_eq!(st, 201, "{created}");
    let m = created["motor_id"].as_i64().unwrap();
    // ...cycles 0..54 as one REST CSV batch, 55..109 as one gRPC client stream.
    let csv = motor_phm::codec::csv::write_cycles_csv(cycles[..55].iter().map(|(c, d)| (*c, d)));
    let (st, batch) = send(
        http.post(s.http(&format!("/v1/motors/{m}/cycles")))
            .header("content-type", "text/csv")
            .body(csv),
    )
    .await;
    assert_eq!((st, batch["created"].as_u64()), (201, Some(55)), "{batch}");
    let mut c = grpc(&s, &token).await;
    let msgs: Vec<_> = cycles[55..]
        .iter()
        .map(|(k, d)| upload_msg(m, *k, d))
        .collect();
    let up = c
        .upload_cycles(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((up.created, up.unchanged), (55, 0));
    let motor = c
        .get_motor(pb::GetMotorRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(motor.name, "sim-case3");

    // Prognosis job started over REST, watched to the end over gRPC.
    let (st, started) = send(
        http.post(s.http(&format!("/v1/motors/{m}/prognoses")))
            .json(&json!({"samples": 2000, "seed": 1})),
    )
    .await;
    assert_eq!(st, 202, "{started}");
    let job_id = started["job_id"].as_i64().unwrap();
    let mut watch = c
        .watch_job(pb::WatchJobRequest { job_id })
        .await
        .unwrap()
        .into_inner();
    let mut last = None;
    while let Some(u) = watch.next().await {
        last = Some(u.unwrap());
    }
    let last = last.expect("WatchJob sent updates");
    assert_eq!(last.status(), pb::JobStatus::Succeeded, "{last:?}");
    let eol = last
        .result
        .as_ref()
        .unwrap()
        .system
        .as_ref()
        .unwrap()
        .eol
        .unwrap();
    let median = f64::from(eol.median.unwrap());
    assert!((median - 364.0).abs() <= 6.0, "system EOL {eol:?}");

    // RUL over both transports: the job's result, age 0.
    let (st, rul) = send(http.get(s.http(&format!("/v1/motors/{m}/rul")))).await;
    assert_eq!(st, 200, "{rul}");
    assert_eq!(
        (
            rul["source"].as_str(),
            rul["job_id"].as_i64(),
            rul["age_cycles"].as_u64()
        ),
        (Some("job"), Some(job_id), Some(0)),
        "{rul}"
    );
    let grpc_rul = c
        .get_motor_rul(pb::GetMotorRulRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(grpc_rul.job_id, Some(job_id));
    assert_eq!(
        rul["system_eol"]["median"].as_u64(),
        grpc_rul.system_eol.unwrap().median.map(u64::from)
    );
    assert_eq!(
        rul["system_rul"]["lower"].as_u64(),
        grpc_rul.system_rul.unwrap().lower.map(u64::from)
    );
    let (_, job_before) = send(http.get(s.http(&format!("/v1/jobs/{job_id}")))).await;
    drop(c);

    // Restart the container: the volume keeps the database.
    docker_ok(&["restart", "--time", "30", &s.name]);
    s.wait_healthy(Duration::from_secs(60));
    let (st, page) = send(http.get(s.http(&format!("/v1/motors/{m}/estimates?limit=1000")))).await;
    assert_eq!(st, 200, "{page}");
    let items = page["items"].as_array().unwrap();
    assert_eq!(items.len(), 110);
    assert!(
        items
            .iter()
            .enumerate()
            .all(|(i, e)| e["cycle"].as_u64() == Some(i as u64))
    );
    assert_eq!(
        s.logs().matches("First start: created admin token").count(),
        1,
        "the token survived in the volume: no new one on restart"
    );
    let (_, job_after) = send(http.get(s.http(&format!("/v1/jobs/{job_id}")))).await;
    assert_eq!(job_after, job_before, "the job and its result survived");
    let (_, rul_after) = send(http.get(s.http(&format!("/v1/motors/{m}/rul")))).await;
    assert_eq!(rul_after, rul, "the RUL survived");
    let mut c = grpc(&s, &token).await;
    let again = c
        .get_motor(pb::GetMotorRequest { motor_id: m })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again, motor);

    // Graceful drain: SIGTERM while a long fit runs (one worker; the others wait queued). On a
    // fast machine one 10⁵-sample fit takes a few tenths of a second, about as long as `docker
    // stop` takes to deliver the signal, so a drill queues three and sends SIGTERM once one
    // runs. Which fit the signal stopped is read afterwards from the attempts: the stopped fit
    // runs again at the next start (2), every other fit runs once (1). A drill whose signal
    // fell between two fits stops none; it is repeated, at most three times.
    drop(c);
    let mut interrupted = None;
    for drill in 0..3u64 {
        let mut jobs = Vec::new();
        for k in 0..3 {
            let (st, b) = send(
                http.post(s.http(&format!("/v1/motors/{m}/prognoses")))
                    .json(&json!({"samples": 100000, "seed": 2 + 3 * drill + k})),
            )
            .await;
            assert_eq!(st, 202, "{b}");
            jobs.push(b["job_id"].as_i64().unwrap());
        }
        let start = Instant::now();
        'running: loop {
            for &j in &jobs {
                let (_, job) = send(http.get(s.http(&format!("/v1/jobs/{j}")))).await;
                if job["status"] == "running" && job["progress"].as_f64().unwrap() > 0.0 {
                    break 'running;
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "no fit of {jobs:?} runs"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let stopping = Instant::now();
        // `docker stop` sends the image's STOPSIGNAL (SIGTERM) and would SIGKILL after 30 s.
        docker_ok(&["stop", "--time", "30", &s.name]);
        let took = stopping.elapsed();
        assert_eq!(
            s.wait_exit(),
            0,
            "exit code after SIGTERM; logs:\n{}",
            s.logs()
        );
        assert_eq!(s.state("OOMKilled"), "false");
        assert!(took < Duration::from_secs(25), "drain took {took:?}");
        let logs = s.logs();
        assert!(
            logs.contains("shutdown signal received; draining") && logs.contains("server stopped"),
            "{logs}"
        );

        // The next start re-runs the stopped fit once; the queued ones run once.
        docker_ok(&["start", &s.name]);
        s.wait_healthy(Duration::from_secs(60));
        let mut twice = Vec::new();
        for &j in &jobs {
            let job = wait_job(&http, &s, j, Duration::from_secs(600)).await;
            assert_eq!(job["status"].as_str(), Some("succeeded"), "{job}");
            let eol = job["result"]["system"]["eol"]["median"].as_f64().unwrap();
            assert!((eol - 364.0).abs() <= 6.0, "system EOL {eol}");
            match job["attempts"].as_i64() {
                Some(1) => {}
                Some(2) => twice.push(j),
                other => panic!("job {j} ran {other:?} times: {job}"),
            }
        }
        assert!(
            twice.len() <= 1,
            "one worker stops at most one fit: {twice:?}"
        );
        if let Some(&j) = twice.first() {
            eprintln!("drill {drill}: SIGTERM stopped job {j} of {jobs:?}");
            interrupted = Some(j);
            break;
        }
        eprintln!("drill {drill}: SIGTERM stopped none of {jobs:?}");
    }
    assert!(
        interrupted.is_some(),
        "in three drills SIGTERM never stopped a running fit (or a stopped fit was not counted)"
    );
    docker_ok(&["stop", "--time", "30", &s.name]);
    assert_eq!(s.wait_exit(), 0);
    drop(scope);
    assert!(
        !docker_ok(&["volume", "ls", "--quiet"])
            .lines()
            .any(|v| v == volume),
        "the volume was removed"
    );
}
