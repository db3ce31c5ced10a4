//! `motor-phm healthcheck` (the container HEALTHCHECK) against a real server on 127.0.0.1:
//! exit 0 while it serves, non-zero once it has shut down, and on a port nobody listens on.

mod service_common;

use service_common::*;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_motor-phm");

fn healthcheck(addr: &str) -> std::process::Output {
    Command::new(BIN)
        .args(["healthcheck", "--http-addr", addr, "--timeout-ms", "5000"])
        .env_remove("HTTP_ADDR")
        .output()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthcheck_exits_zero_while_serving_and_non_zero_after_shutdown() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let addr = h.server.http_addr.to_string();

    let a = addr.clone();
    let out = tokio::task::spawn_blocking(move || healthcheck(&a))
        .await
        .unwrap();
    assert!(
        out.status.success(),
        "{out:?} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "serving");

    // The listen form 0.0.0.0:PORT (what a container's HTTP_ADDR says) probes loopback.
    let unspecified = format!("0.0.0.0:{}", h.server.http_addr.port());
    let out = tokio::task::spawn_blocking(move || healthcheck(&unspecified))
        .await
        .unwrap();
    assert!(out.status.success(), "{out:?}");

    h.server.shutdown().await.unwrap();
    let out = tokio::task::spawn_blocking(move || healthcheck(&addr))
        .await
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("error: connecting to 127.0.0.1:"), "{err}");
}

#[test]
fn healthcheck_reads_http_addr_from_the_environment() {
    // Nothing listens on the port of a dropped listener: the env address is the one tried.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = Command::new(BIN)
        .args(["healthcheck", "--timeout-ms", "2000"])
        .env("HTTP_ADDR", format!("0.0.0.0:{port}"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("connecting to 127.0.0.1:{port}")),
        "{err}"
    );
}
