//! HTTP details a dashboard relies on, against a real server: ETag / If-None-Match / 304 and
//! Cache-Control on GETs, gzip, the job progress stream (server-sent events), the RUL
//! history, the chart route, and the log formats of the real binary (JSON lines with an
//! access line per request; plain text without ANSI colours when stdout is not a terminal).

mod service_common;

use serde_json::{Value, json};
use service_common::*;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn etag_gzip_events_history_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({"name": "m"})).await;
    let cycles = case3_cycles(40);
    assert_eq!(h.upload_csv(m, &cycles[..30]).await.0, 201);

    // ETag and 304.
    let url = h.url(&format!("/v1/motors/{m}/estimates"));
    let r = h.http.get(&url).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let tag = r.headers()["etag"].to_str().unwrap().to_owned();
    assert!(tag.starts_with("W/\""), "{tag}");
    assert_eq!(r.headers()["cache-control"], "no-cache");
    let r = h
        .http
        .get(&url)
        .header("if-none-match", &tag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 304);
    assert!(r.bytes().await.unwrap().is_empty());
    // New data, new tag: the old one no longer matches.
    assert_eq!(h.upload_csv(m, &cycles[30..]).await.0, 201);
    let r = h
        .http
        .get(&url)
        .header("if-none-match", &tag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_ne!(r.headers()["etag"].to_str().unwrap(), tag);

    // gzip when asked for, identical content.
    let plain = h.http.get(h.url("/v1/openapi.json")).send().await.unwrap();
    assert!(plain.headers().get("content-encoding").is_none());
    let plain = plain.bytes().await.unwrap();
    let gz = h
        .http
        .get(h.url("/v1/openapi.json"))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(gz.headers()["content-encoding"], "gzip");
    let packed = gz.bytes().await.unwrap();
    assert!(
        packed.len() * 3 < plain.len(),
        "{} vs {}",
        packed.len(),
        plain.len()
    );
    let mut unpacked = Vec::new();
    flate2::read::GzDecoder::new(&packed[..])
        .read_to_end(&mut unpacked)
        .unwrap();
    assert_eq!(unpacked, plain);

    // Job progress as server-sent events, to the end.
    let (s, b) = h.get("/v1/jobs/999/events").await;
    assert_error(s, &b, 404, "not_found", None);
    let (s, job) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "pf", "samples": 1000, "seed": 4, "current_cycle": 29}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job_id = job["job_id"].as_i64().unwrap();
    let mut resp = h
        .http
        .get(h.url(&format!("/v1/jobs/{job_id}/events")))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert!(
        resp.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    assert!(
        resp.headers().get("content-encoding").is_none(),
        "streams are not compressed"
    );
    let mut text = String::new();
    let start = Instant::now();
    while !text.contains("event: end") {
        assert!(start.elapsed() < Duration::from_secs(300), "{text}");
        match resp.chunk().await.unwrap() {
            Some(c) => text.push_str(std::str::from_utf8(&c).unwrap()),
            None => break,
        }
    }
    let jobs: Vec<Value> = text
        .split("\n\n")
        .filter(|e| e.contains("event: job"))
        .map(|e| {
            let data = e.lines().find_map(|l| l.strip_prefix("data: ")).unwrap();
            serde_json::from_str(data).unwrap()
        })
        .collect();
    assert!(!jobs.is_empty(), "{text}");
    let progress: Vec<f64> = jobs
        .iter()
        .map(|j| j["progress"].as_f64().unwrap())
        .collect();
    assert!(progress.windows(2).all(|w| w[0] <= w[1]), "{progress:?}");
    let last = jobs.last().unwrap();
    assert_eq!(last["status"], "succeeded", "{last}");
    assert_eq!(last["job_id"], job_id);
    assert!(
        text.trim_end().ends_with("data: {}"),
        "the end event closes the stream"
    );

    // A second prognosis at a later cycle: the history has both, ascending by cycle.
    let (_, job2) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "pf", "samples": 1000, "seed": 4}),
        )
        .await;
    let job2 = h
        .wait_job(job2["job_id"].as_i64().unwrap(), Duration::from_secs(300))
        .await;
    assert_eq!(job2["status"], "succeeded", "{job2}");
    let (s, hist) = h.get(&format!("/v1/motors/{m}/rul/history")).await;
    assert_eq!(s, 200, "{hist}");
    let items = hist["items"].as_array().unwrap();
    let cycles_at: Vec<u64> = items.iter().map(|i| i["cycle"].as_u64().unwrap()).collect();
    assert_eq!(cycles_at, vec![29, 39], "{hist}");
    for (i, want) in items.iter().zip([&last["result"], &job2["result"]]) {
        assert_eq!(i["source"], "job");
        assert_eq!(i["system_rul"], want["system"]["rul"], "{i}");
        assert!(i["computed_at"].as_str().unwrap().ends_with('Z'), "{i}");
    }
    // Time range on the wall-clock time of each entry: since inclusive, until exclusive.
    let (t1, t2) = (
        items[0]["computed_at"].as_str().unwrap().to_owned(),
        items[1]["computed_at"].as_str().unwrap().to_owned(),
    );
    assert!(t1 < t2, "{hist}");
    for (query, want) in [
        (format!("since={t2}"), vec![39]),
        (format!("until={t2}"), vec![29]),
        (format!("since={t1}&until={t2}"), vec![29]),
        (format!("since={t1}"), vec![29, 39]),
    ] {
        let (s, b) = h.get(&format!("/v1/motors/{m}/rul/history?{query}")).await;
        assert_eq!(s, 200, "{b}");
        let got: Vec<u64> = b["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["cycle"].as_u64().unwrap())
            .collect();
        assert_eq!(got, want, "{query}: {b}");
    }
    // gRPC ListRulHistory: the same entries and times, the same filter.
    let mut c = h.grpc().await;
    let t2_time = motor_phm::app::time::UtcTime::parse_rfc3339(&t2).unwrap();
    let ts2 = prost_types::Timestamp {
        seconds: t2_time.unix_seconds(),
        nanos: t2_time.subsec_nanos() as i32,
    };
    let grpc = c
        .list_rul_history(motor_phm::grpc::pb::ListRulHistoryRequest {
            motor_id: m,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(grpc.items.len(), 2);
    for (g, r) in grpc.items.iter().zip(items) {
        assert_eq!(u64::from(g.cycle), r["cycle"].as_u64().unwrap());
        assert_eq!(g.job_id, r["job_id"].as_i64());
        assert_eq!(
            g.system_rul.as_ref().unwrap().median.map(u64::from),
            r["system_rul"]["median"].as_u64()
        );
        let at = g.computed_at.as_ref().unwrap();
        let rest_at =
            motor_phm::app::time::UtcTime::parse_rfc3339(r["computed_at"].as_str().unwrap())
                .unwrap();
        assert_eq!(
            (at.seconds, at.nanos as u32),
            (rest_at.unix_seconds(), rest_at.subsec_nanos())
        );
    }
    let since = c
        .list_rul_history(motor_phm::grpc::pb::ListRulHistoryRequest {
            motor_id: m,
            since: Some(ts2),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        since.items.iter().map(|i| i.cycle).collect::<Vec<_>>(),
        vec![39]
    );
    let e = c
        .list_rul_history(motor_phm::grpc::pb::ListRulHistoryRequest {
            motor_id: m,
            since: Some(ts2),
            until: Some(ts2),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    for (query, field) in [
        ("since=last-week".to_owned(), "since"),
        (format!("since={t2}&until={t1}"), "until"),
        ("cycle=3".to_owned(), "cycle"),
    ] {
        let (s, b) = h.get(&format!("/v1/motors/{m}/rul/history?{query}")).await;
        assert_error(s, &b, 400, "invalid_input", Some(field));
    }
    let (s, b) = h.get("/v1/motors/999/rul/history").await;
    assert_error(s, &b, 404, "not_found", None);

    // Charts: SVG with an accessible root; a bad name and a missing SKPF decision are errors.
    let r = h
        .http
        .get(h.url(&format!("/v1/motors/{m}/plots/rul.svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.headers()["content-type"], "image/svg+xml");
    let svg = r.text().await.unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("<title id=\"chart-title\">RUL at cycle 39"));
    let (s, b) = h.get(&format!("/v1/motors/{m}/plots/nope.svg")).await;
    assert_error(s, &b, 400, "invalid_input", Some("file"));
    let (s, b) = h.get(&format!("/v1/motors/{m}/plots/decision.svg")).await;
    assert_error(s, &b, 422, "infeasible", None);
    let (s, b) = h
        .get(&format!("/v1/motors/{m}/plots/characteristic.svg"))
        .await;
    assert_error(s, &b, 422, "infeasible", None);

    // The characteristic applies to a torque_at_speed motor (the reaction wheel, Fig. 9a).
    let rw_text = include_str!("../examples/reaction_wheel_motor.json");
    let rw_doc: Value = serde_json::from_str(rw_text).unwrap();
    let (s, b) = h.post("/v1/motors", &rw_doc).await;
    assert_eq!(s, 201, "{b}");
    let rw = b["motor_id"].as_i64().unwrap();
    let spec = motor_phm::core::spec::MotorSpec::from_json(rw_text).unwrap();
    let sim = motor_phm::core::physics::simulate::simulate_cycles(
        &spec.model,
        &std::collections::BTreeMap::new(),
        &spec.cycle,
        spec.integrator,
        spec.measurement_noise_std,
        2,
        3,
    );
    let body: Vec<Value> = sim
        .iter()
        .map(|c| {
            cycle_json(
                c.cycle,
                &motor_phm::core::estimate::CycleData::from_trajectory(&c.data),
            )
        })
        .collect();
    let (s, b) = h
        .post(&format!("/v1/motors/{rw}/cycles"), &json!(body))
        .await;
    assert_eq!(s, 201, "{b}");
    let r = h
        .http
        .get(h.url(&format!("/v1/motors/{rw}/plots/characteristic.svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let svg = r.text().await.unwrap();
    roxmltree::Document::parse(&svg).unwrap();
    for want in [
        "output torque (N·m)",
        "operating speed ω*",
        "cycle 0 (model",
        "cycle 2 (model",
    ] {
        assert!(svg.contains(want), "{want}");
    }
    h.server.shutdown().await.unwrap();
}

struct Served(Child);

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts the real binary with `extra` flags; returns it, a channel of its stdout lines, and
/// the lines read until `found` accepted one (its result is returned too).
fn serve(
    db: &std::path::Path,
    extra: &[&str],
    found: impl Fn(&str) -> Option<String>,
) -> (Served, std::sync::mpsc::Receiver<String>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_motor-phm"))
        .env_remove("NO_COLOR")
        .env("RUST_LOG", "motor_phm=info,tower_http=info")
        .args([
            "serve",
            "--http-addr",
            "127.0.0.1:0",
            "--grpc-addr",
            "127.0.0.1:0",
            "--insecure-no-auth",
            "--database-url",
        ])
        .arg(service_common::database_url(db))
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let served = Served(child);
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
            .expect("the server logs its address");
        if let Some(v) = found(&line) {
            return (served, rx, v);
        }
    }
}

fn until(rx: &std::sync::mpsc::Receiver<String>, pred: impl Fn(&str) -> bool) -> String {
    let start = Instant::now();
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(20).saturating_sub(start.elapsed()))
            .expect("the expected log line");
        if pred(&line) {
            return line;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn log_formats_json_lines_and_plain_text() {
    let dir = tempfile::tempdir().unwrap();
    let http = reqwest::Client::new();

    // JSON: every line is one object; the access line carries method, path and status.
    let (srv, rx, addr) = serve(&dir.path().join("a.db"), &["--log-format", "json"], |l| {
        let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"));
        v["http_addr"].as_str().map(str::to_owned)
    });
    let r = http
        .get(format!("http://{addr}/healthz"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let line = until(&rx, |l| l.contains("/healthz"));
    let v: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["level"], "INFO", "{line}");
    assert_eq!(v["status"], 200, "{line}");
    assert_eq!(v["span"]["method"], "GET", "{line}");
    assert_eq!(v["span"]["uri"], "/healthz", "{line}");
    assert!(v["latency"].is_string(), "{line}");
    drop(srv);

    // Text to a pipe: no ANSI escapes, one access line per request.
    let (srv, rx, addr) = serve(&dir.path().join("b.db"), &[], |l| {
        assert!(!l.contains('\u{1b}'), "ANSI escape in {l:?}");
        l.split_whitespace()
            .find_map(|w| w.strip_prefix("http_addr="))
            .map(str::to_owned)
    });
    let r = http
        .get(format!("http://{addr}/v1/rul"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let line = until(&rx, |l| l.contains("finished processing request"));
    assert!(!line.contains('\u{1b}'), "{line:?}");
    assert!(
        line.contains("uri=/v1/rul") && line.contains("status=200"),
        "{line}"
    );
    drop(srv);
}
