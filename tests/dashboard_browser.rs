//! The dashboard in a real headless browser (Debian's chromium; `.ci/run` installs it when
//! missing). A fleet is seeded through the real server (motors of the paper's three cases at
//! different ages, one without a prognosis, one with HTML in its name and labels); the test
//! loads `/` and checks that the motors are listed in risk order, loads each motor page and
//! checks that every chart rendered with a nonzero size, and keeps screenshots in
//! `target/artifacts/` (dashboard.png, motor.png).

mod service_common;

use motor_phm::core::estimate::CycleData;
use motor_phm::core::physics::simulate::{NoiseStd, paper_case, simulate_cycles};
use motor_phm::core::physics::{CycleConfig, Integrator, MotorParams};
use serde_json::json;
use service_common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn chromium() -> PathBuf {
    for c in ["chromium", "chromium-browser", "google-chrome"] {
        if let Ok(out) = Command::new("which").arg(c).output()
            && out.status.success()
        {
            return PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        }
    }
    panic!("no chromium on this machine: apt-get install -y chromium (.ci/run does this)");
}

/// Runs headless chromium on `url` with extra flags; returns stdout.
async fn browse(flags: Vec<String>, url: String) -> String {
    tokio::task::spawn_blocking(move || {
        let profile = tempfile::tempdir().unwrap();
        let out = Command::new(chromium())
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--disable-extensions",
                "--hide-scrollbars",
                "--virtual-time-budget=15000",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .args(&flags)
            .arg(&url)
            .output()
            .expect("chromium runs");
        assert!(
            out.status.success(),
            "chromium failed on {url}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    })
    .await
    .unwrap()
}

async fn dump_dom(url: String) -> String {
    browse(vec!["--dump-dom".into()], url).await
}

async fn screenshot(url: String, path: &Path, size: &str) {
    browse(
        vec![
            format!("--screenshot={}", path.display()),
            format!("--window-size={size}"),
        ],
        url,
    )
    .await;
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    assert!(
        len > 10_000,
        "screenshot {} has {len} bytes",
        path.display()
    );
}

/// Values of attribute `attr` of every element in `html` that has it, in document order.
fn attr_values(html: &str, attr: &str) -> Vec<String> {
    let key = format!("{attr}=\"");
    html.match_indices(&key)
        .map(|(i, _)| {
            let rest = &html[i + key.len()..];
            rest[..rest.find('"').unwrap()].to_owned()
        })
        .collect()
}

/// The opening tag of each `<img class="chart" ...>`.
fn chart_tags(html: &str) -> Vec<String> {
    html.match_indices("<img")
        .map(|(i, _)| {
            let rest = &html[i..];
            rest[..rest.find('>').unwrap() + 1].to_owned()
        })
        .filter(|t| t.contains("class=\"chart\""))
        .collect()
}

fn cycles_of(case: u8, n: u32, seed: u64) -> Vec<(u32, CycleData)> {
    simulate_cycles(
        &MotorParams::PAPER_SIMULATION,
        &paper_case(case),
        &CycleConfig::paper_simulation(),
        Integrator::Euler,
        NoiseStd::default(),
        seed,
        n,
    )
    .into_iter()
    .map(|c| (c.cycle, CycleData::from_trajectory(&c.data)))
    .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_lists_motors_in_risk_order_and_renders_every_chart() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let (s, _) = h
        .send(
            h.http
                .put(h.url("/v1/fleets/rig"))
                .json(&json!({"labels": {"site": "lab"}})),
        )
        .await;
    assert_eq!(s, 200);
    // (name, paper case, cycles uploaded, prognosis?) — the true EOLs are 682 (case 1),
    // 622 (case 2) and 364 (case 3), so the case-3 motor at cycle 279 has the least life.
    let seeds = [
        ("bearing+magnet old", 3u8, 280u32, true),
        ("magnet <b>&amp;</b> \"x\"", 1, 60, true),
        ("bearing+magnet young", 3, 120, true),
        ("bearing", 2, 60, true),
        ("new motor", 3, 10, false),
    ];
    let mut ids = Vec::new();
    for (i, (name, case, n, prognosis)) in seeds.iter().enumerate() {
        let id = h
            .create_motor(
                json!({"name": name, "fleet": "rig", "labels": {"bay": format!("{i}<x>")}}),
            )
            .await;
        let cycles = cycles_of(*case, *n, 10 + i as u64);
        for chunk in cycles.chunks(100) {
            let (s, b) = h.upload_csv(id, chunk).await;
            assert_eq!(s, 201, "{b}");
        }
        if *prognosis {
            let (s, job) = h
                .post(
                    &format!("/v1/motors/{id}/prognoses"),
                    &json!({"method": "skpf", "samples": 1000, "seed": 5}),
                )
                .await;
            assert_eq!(s, 202, "{job}");
            let job = h
                .wait_job(job["job_id"].as_i64().unwrap(), Duration::from_secs(600))
                .await;
            assert_eq!(job["status"], "succeeded", "{job}");
        }
        ids.push(id);
    }

    // The expected order from the REST API: remaining life at the lower bound (RUL lower
    // bound less the cycles since the prognosis), motors without a prognosis last.
    let mut expected: Vec<(u64, i64)> = Vec::new();
    for (id, seed) in ids.iter().zip(&seeds) {
        let (s, rul) = h.get(&format!("/v1/motors/{id}/rul")).await;
        if seed.3 {
            assert_eq!(s, 200, "{rul}");
            let lower = rul["system_rul"]["lower"].as_u64().unwrap_or(u64::MAX);
            let age = rul["age_cycles"].as_u64().unwrap();
            // Due (≤ 100 cycles left) sorts before healthy; both by remaining life.
            expected.push((lower.saturating_sub(age), *id));
        } else {
            // No prognosis yet: the motor exists, its RUL is not known (422 infeasible).
            assert_eq!(
                (s, rul["error"]["kind"].as_str()),
                (422, Some("infeasible")),
                "{rul}"
            );
            expected.push((u64::MAX, *id));
        }
    }
    expected.sort();
    let expected: Vec<String> = expected.iter().map(|(_, id)| id.to_string()).collect();
    assert_eq!(
        expected[0],
        ids[0].to_string(),
        "physics: the old case-3 motor is riskiest"
    );
    assert_eq!(expected[4], ids[4].to_string());

    let dom = dump_dom(h.url("/")).await;
    let listed = attr_values(&dom, "data-motor-id");
    assert_eq!(listed, expected, "fleet table order");
    let statuses = attr_values(&dom, "data-status");
    assert_eq!(statuses[0], "due", "{statuses:?}");
    assert_eq!(statuses[4], "no_prognosis", "{statuses:?}");
    assert!(
        statuses[1..4].iter().all(|s| s == "healthy"),
        "{statuses:?}"
    );
    // User text is escaped: it shows as text and injects no element.
    assert!(
        dom.contains("magnet &lt;b&gt;&amp;amp;&lt;/b&gt; \"x\""),
        "escaped name"
    );
    assert!(!dom.contains("<b>&amp;</b>"));
    assert!(dom.contains("bay=0&lt;x&gt;"));
    assert!(dom.contains("<th scope=\"col\">"), "table headers");

    // Every chart of every motor page renders with a nonzero size.
    for (id, seed) in ids.iter().zip(&seeds) {
        let dom = dump_dom(h.url(&format!("/motors/{id}"))).await;
        let charts = chart_tags(&dom);
        let want = if seed.3 { 6 } else { 3 }; // + rul, rul-history, decision (skpf)
        assert_eq!(charts.len(), want, "motor {id}: {charts:?}");
        for c in &charts {
            assert!(!c.contains("data-error"), "{c}");
            let w: u32 = attr_values(c, "data-rendered-width")[0].parse().unwrap();
            let hgt: u32 = attr_values(c, "data-rendered-height")[0].parse().unwrap();
            let nat: u32 = attr_values(c, "data-natural-width")[0].parse().unwrap();
            assert!(w > 100 && hgt > 100 && nat > 100, "{c}");
            assert!(!attr_values(c, "alt")[0].is_empty(), "{c}");
        }
        if seed.3 {
            assert!(dom.contains("id=\"what-if\""), "what-if table");
        }
    }

    let artifacts = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    screenshot(h.url("/"), &artifacts.join("dashboard.png"), "1400,760").await;
    screenshot(
        h.url(&format!("/motors/{}", ids[0])),
        &artifacts.join("motor.png"),
        "1000,2400",
    )
    .await;
    h.server.shutdown().await.unwrap();
}
