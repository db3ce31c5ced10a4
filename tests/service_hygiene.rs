//! Issue 7, items 2 and 5: connection hygiene of the real server on 127.0.0.1. Idle and
//! slow-header connections (slowloris) are closed within the configured header-read timeout
//! while `/healthz` stays fast; a slow body gets 408 within the body-read timeout; open
//! connections are capped; every 4xx has the JSON error body (405, 408, extractor
//! rejections); echoed bad input is bounded; an oversize gRPC message is RESOURCE_EXHAUSTED;
//! a CSV with a UTF-8 byte-order mark is accepted.

mod service_common;

use serde_json::{Value, json};
use service_common::*;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Reads until the peer closes (or `limit` passes); returns when it closed, if it did.
async fn closed_within(mut s: TcpStream, limit: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout(limit.saturating_sub(start.elapsed()), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return Some(start.elapsed()),
            Ok(Ok(_)) => continue, // a 408 or similar before the close
            Err(_) => return None,
        }
    }
}

/// One raw HTTP/1.1 exchange; returns (status, body).
async fn raw_request(addr: SocketAddr, request: &[u8]) -> (u16, String) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(request).await.unwrap();
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut out)).await;
    let text = String::from_utf8_lossy(&out).to_string();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text.split("\r\n\r\n").nth(1).unwrap_or("").to_owned();
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_slow_header_connections_are_closed_while_healthz_stays_fast() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.header_read_timeout_secs = 1;
    let h = Harness::start(args).await;
    let addr = h.server.http_addr;

    const IDLE: usize = 60;
    const DRIP: usize = 60;
    let mut waits = Vec::new();
    let opened = Instant::now();
    for _ in 0..IDLE {
        let s = TcpStream::connect(addr).await.unwrap();
        waits.push(tokio::spawn(closed_within(s, Duration::from_secs(6))));
    }
    for i in 0..DRIP {
        let mut s = TcpStream::connect(addr).await.unwrap();
        waits.push(tokio::spawn(async move {
            // Slowloris: a header that never ends, one byte every 200 ms.
            s.write_all(format!("GET /healthz HTTP/1.1\r\nHost: x\r\nX-{i}: ").as_bytes())
                .await
                .unwrap();
            let start = Instant::now();
            let mut buf = [0u8; 1024];
            loop {
                if start.elapsed() > Duration::from_secs(6) {
                    return None;
                }
                if s.write_all(b"a").await.is_err() {
                    return Some(start.elapsed());
                }
                match tokio::time::timeout(Duration::from_millis(200), s.read(&mut buf)).await {
                    Ok(Ok(0)) | Ok(Err(_)) => return Some(start.elapsed()),
                    _ => {}
                }
            }
        }));
    }
    // Meanwhile /healthz answers quickly, over fresh connections.
    let mut worst = Duration::ZERO;
    for _ in 0..20 {
        let t = Instant::now();
        let client = reqwest::Client::new();
        let r = client.get(h.url("/healthz")).send().await.unwrap();
        assert_eq!(r.status(), 200);
        worst = worst.max(t.elapsed());
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut closed = 0;
    let mut latest = Duration::ZERO;
    for w in waits {
        if let Some(d) = w.await.unwrap() {
            closed += 1;
            latest = latest.max(d);
        }
    }
    eprintln!(
        "slowloris: {closed} of {} idle/slow-header connections closed, the last after {latest:?} \
         (header-read timeout 1 s); worst /healthz {worst:?}; total {:?}",
        IDLE + DRIP,
        opened.elapsed()
    );
    assert_eq!(closed, IDLE + DRIP, "every connection is closed");
    assert!(latest < Duration::from_secs(4), "closed after {latest:?}");
    assert!(
        worst < Duration::from_millis(500),
        "/healthz took {worst:?}"
    );
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_are_capped_and_a_slow_body_gets_a_json_408() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.header_read_timeout_secs = 2;
    args.body_read_timeout_secs = 1;
    args.max_connections = 4;
    let h = Harness::start(args).await;
    let addr = h.server.http_addr;

    // A body announced as 100 bytes of which 10 arrive: 408 with the JSON body after ~1 s.
    let mut s = TcpStream::connect(addr).await.unwrap();
    let t = Instant::now();
    s.write_all(
        b"POST /v1/motors HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"name\": ",
    )
    .await
    .unwrap();
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut out)).await;
    let text = String::from_utf8_lossy(&out);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    let body: Value = serde_json::from_str(text.split("\r\n\r\n").nth(1).unwrap()).unwrap();
    assert_eq!(body["error"]["kind"], "timeout", "{body}");
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());

    // Four idle connections take every slot; a fifth client waits until the header-read
    // timeout frees one, instead of the server holding unbounded sockets.
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(TcpStream::connect(addr).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let t = Instant::now();
    let r = reqwest::Client::new()
        .get(h.url("/healthz"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let waited = t.elapsed();
    eprintln!("connection cap 4: the fifth connection waited {waited:?}");
    assert!(
        waited > Duration::from_millis(1000) && waited < Duration::from_secs(5),
        "{waited:?}"
    );
    drop(idle);
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_4xx_has_a_json_body_and_bounded_echo() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let addr = h.server.http_addr;

    // A wrong method: 405 with the JSON body (TRACE too).
    for method in ["DELETE", "PATCH", "TRACE"] {
        let (s, b) = h
            .send(
                h.http
                    .request(method.parse().unwrap(), h.url("/v1/motors"))
                    .header("content-type", "application/json"),
            )
            .await;
        assert_error(s, &b, 405, "method_not_allowed", None);
    }
    // Invalid UTF-8 in a path id: axum's own rejection, rewritten to the JSON body.
    let (s, body) = raw_request(
        addr,
        b"GET /v1/motors/%FF%FE HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
    )
    .await;
    let b: Value = serde_json::from_str(&body).unwrap_or_else(|_| panic!("{s} {body:?}"));
    assert_error(s, &b, 400, "invalid_input", None);
    // Unknown route.
    let (s, b) = h.get("/v2/nothing").await;
    assert_error(s, &b, 404, "not_found", None);

    // A 1 MB unknown field name: the reply stays small.
    let name = "x".repeat(1 << 20);
    let mut doc = motor_doc(json!({}));
    doc[name.as_str()] = json!(1);
    let resp = h
        .http
        .post(h.url("/v1/motors"))
        .json(&doc)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 400);
    let text = resp.text().await.unwrap();
    eprintln!("1 MB unknown field: {} byte reply", text.len());
    assert!(text.len() < 2048, "{} bytes", text.len());
    let b: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(b["error"]["kind"], "invalid_input");

    // gRPC: the same bound on messages and BadRequest details.
    let mut c = h.grpc().await;
    let err = c
        .create_motor(motor_phm::grpc::pb::CreateMotorRequest {
            spec: Some(case3_spec_pb()),
            labels: [(name.clone(), "v".to_owned())].into(),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err:?}");
    assert!(err.message().len() < 2048, "{} bytes", err.message().len());

    // A CSV with a UTF-8 byte-order mark (spreadsheet export) is accepted.
    let m = h.create_motor(json!({})).await;
    let cycles = case3_cycles(2);
    let csv = motor_phm::codec::csv::write_cycles_csv(cycles.iter().map(|(c, d)| (*c, d)));
    let (s, b) = h
        .post_raw(
            &format!("/v1/motors/{m}/cycles"),
            "text/csv",
            format!("\u{feff}{csv}"),
        )
        .await;
    assert_eq!(s, 201, "{b}");
    h.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversize_grpc_message_is_resource_exhausted() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = args_for(&dir.path().join("phm.db"));
    args.grpc_max_message = 64 * 1024;
    let h = Harness::start(args).await;
    let m = h.create_motor(json!({})).await;
    let mut c = h.grpc().await;
    // Client streaming: one message of 3 × 20,000 f64 (480 kB).
    let d = motor_phm::core::estimate::CycleData {
        dt: 0.005,
        voltage: vec![10.0; 20_000],
        current: vec![0.0; 20_000],
        speed: vec![0.0; 20_000],
    };
    let err = c
        .upload_cycles(tokio_stream::iter(vec![upload_msg(m, 0, &d)]))
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::ResourceExhausted, "{err:?}");
    // Unary.
    let err = c
        .create_motor(motor_phm::grpc::pb::CreateMotorRequest {
            spec: Some(motor_phm::grpc::pb::MotorSpec {
                name: "x".repeat(100_000),
                ..case3_spec_pb()
            }),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::ResourceExhausted, "{err:?}");
    h.server.shutdown().await.unwrap();
}
