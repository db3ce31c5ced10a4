//! Shared harness of the service tests: a real server on 127.0.0.1 port 0 over a temporary
//! SQLite file, real reqwest and tonic clients, and the paper's case-3 cycles.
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

/// Server options for a test database file.
pub fn args_for(db: &Path) -> ServeArgs {
    let mut a = ServeArgs::ephemeral(format!("sqlite://{}", db.display()));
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

    /// Creates a motor and returns its id.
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
