//! Property test of the REST upload and motor-document paths (issue 7, "tests that stay"):
//! over generated cycle bodies (JSON and CSV: arbitrary lengths, values and sample periods,
//! including non-finite, huge and tiny numbers, wrong types, missing and unknown fields) and
//! generated motor documents, every answer is 2xx or a 4xx with the one JSON error body whose
//! `kind` matches the status, and after any sequence the motor's estimates page answers 200
//! with finite values only, and a prognosis still succeeds.
//!
//! A real server on 127.0.0.1 port 0 over a temporary SQLite file (the shared harness); one
//! server for all cases, so state accumulates across the sequence as it would in production.
//! Cases: `PROPTEST_CASES` (default 64; each case is 1-4 requests).

mod service_common;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use serde_json::{Value, json};
use service_common::*;
use std::time::Duration;

/// A number as JSON text: ordinary, extreme, non-finite spellings and wrong types.
fn json_num() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-50.0f64..50.0).prop_map(|x| format!("{x}")),
        2 => any::<f64>().prop_map(|x| if x.is_finite() { format!("{x:e}") } else { "1e999".to_owned() }),
        2 => prop::sample::select(vec![
            "0", "-0", "1e308", "-1e308", "1.7976931348623157e308", "2.2250738585072014e-308",
            "5e-324", "1e-300", "1e300", "1e999", "-1e999", "NaN", "Infinity", "-Infinity",
            "null", "\"1\"", "true", "[]", "{}", "1e", "0x10", "--1", "18446744073709551616",
        ])
        .prop_map(str::to_owned),
    ]
}

/// A number as CSV text, with the same extremes and a few non-numbers.
fn csv_num() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-50.0f64..50.0).prop_map(|x| format!("{x}")),
        2 => any::<f64>().prop_map(|x| format!("{x:e}")),
        2 => prop::sample::select(vec![
            "0", "-0", "1e308", "5e-324", "1e-300", "1e300", "1e999", "nan", "NaN", "inf",
            "-inf", "infinity", "", " ", "abc", "1e", "0x10", "+", "-", "1_0", "١",
        ])
        .prop_map(str::to_owned),
    ]
}

/// A sample period as text: the motor's 5 ms, near misses, the range bounds and garbage.
fn dt_token() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => Just("0.005".to_owned()),
        1 => prop::sample::select(vec![
            "0.0050000000001", "0.00500001", "1e-7", "9.9e-8", "100", "100.1", "0", "-0.005",
            "1e-300", "1e300", "5e-324",
        ])
        .prop_map(str::to_owned),
        1 => json_num(),
    ]
}

/// A sample count: empty, tiny, around the case-3 estimate index (300 at 1.5 s), one cycle.
fn sample_count() -> impl Strategy<Value = usize> {
    prop_oneof![0usize..4, 298usize..303, Just(600usize)]
}

/// How generated channels are filled.
#[derive(Clone, Debug)]
enum Fill {
    /// A real case-3 cycle, one channel scaled by a factor, one sample replaced by a token.
    Real {
        index: usize,
        channel: usize,
        scale: f64,
        poke: Option<(usize, String)>,
    },
    /// Every sample a generated token.
    Random(Vec<String>, Vec<String>, Vec<String>),
}

#[derive(Clone, Debug)]
struct CycleGen {
    cycle: String,
    dt: String,
    n: usize,
    /// Extra samples on one channel (a length mismatch) when not 0.
    skew: (usize, usize),
    fill: Fill,
    /// Drop one of the five fields, or add an unknown one.
    drop_field: Option<usize>,
    unknown_field: bool,
}

fn cycle_gen(json: bool) -> impl Strategy<Value = CycleGen> {
    let num = move || -> BoxedStrategy<String> {
        if json {
            json_num().boxed()
        } else {
            csv_num().boxed()
        }
    };
    let cycle = prop_oneof![
        6 => (12u32..40).prop_map(|c| c.to_string()),
        1 => (0u32..12).prop_map(|c| c.to_string()),
        1 => prop::sample::select(vec!["-1", "1.5", "4294967296", "\"3\"", "null", "1e2"]).prop_map(str::to_owned),
    ];
    let fill = prop_oneof![
        3 => (0usize..40, 0usize..3,
              prop::sample::select(vec![1.0, 1.0, -1.0, 0.0, 1e-6, 1e6, 1e150, 1e-150]),
              prop::option::of((0usize..600, num()))).prop_map(|(index, channel, scale, poke)| Fill::Real { index, channel, scale, poke }),
        1 => (prop::collection::vec(num(), 0..8), prop::collection::vec(num(), 0..8), prop::collection::vec(num(), 0..8))
              .prop_map(|(a, b, c)| Fill::Random(a, b, c)),
    ];
    (
        cycle,
        dt_token(),
        sample_count(),
        prop_oneof![8 => Just((0usize, 0usize)), 1 => (0usize..3, 1usize..3)],
        fill,
        prop::option::weighted(0.1, 0usize..5),
        prop::bool::weighted(0.05),
    )
        .prop_map(
            |(cycle, dt, n, skew, fill, drop_field, unknown_field)| CycleGen {
                cycle,
                dt,
                n,
                skew,
                fill,
                drop_field,
                unknown_field,
            },
        )
}

/// The three channels of a generated cycle, as text tokens.
fn channels(
    g: &CycleGen,
    real: &[(u32, motor_phm::core::estimate::CycleData)],
) -> [Vec<String>; 3] {
    let mut out: [Vec<String>; 3] = Default::default();
    match &g.fill {
        Fill::Real {
            index,
            channel,
            scale,
            poke,
        } => {
            let d = &real[index % real.len()].1;
            let src = [&d.voltage, &d.current, &d.speed];
            for (j, ch) in out.iter_mut().enumerate() {
                let k = if j == *channel { *scale } else { 1.0 };
                *ch = (0..g.n)
                    .map(|i| format!("{}", src[j][i % src[j].len()] * k))
                    .collect();
            }
            if let Some((at, tok)) = poke
                && g.n > 0
            {
                out[*channel][at % g.n] = tok.clone();
            }
        }
        Fill::Random(a, b, c) => {
            for (ch, toks) in out.iter_mut().zip([a, b, c]) {
                *ch = (0..g.n)
                    .map(|i| {
                        toks.get(i % toks.len().max(1))
                            .cloned()
                            .unwrap_or("0".into())
                    })
                    .collect();
            }
        }
    }
    let (ch, extra) = g.skew;
    if extra > 0 {
        for _ in 0..extra {
            let last = out[ch].last().cloned().unwrap_or("0".into());
            out[ch].push(last);
        }
    }
    out
}

fn json_body(g: &CycleGen, real: &[(u32, motor_phm::core::estimate::CycleData)]) -> String {
    let [v, i, w] = channels(g, real);
    let arr = |x: &[String]| format!("[{}]", x.join(","));
    let mut fields = vec![
        format!("\"cycle\":{}", g.cycle),
        format!("\"dt\":{}", g.dt),
        format!("\"voltage\":{}", arr(&v)),
        format!("\"current\":{}", arr(&i)),
        format!("\"speed\":{}", arr(&w)),
    ];
    if let Some(d) = g.drop_field {
        fields.remove(d);
    }
    if g.unknown_field {
        fields.push("\"temperature\":[1,2]".to_owned());
    }
    format!("{{{}}}", fields.join(","))
}

fn csv_body(
    g: &CycleGen,
    header: usize,
    real: &[(u32, motor_phm::core::estimate::CycleData)],
) -> String {
    let [v, i, w] = channels(g, real);
    let header = [
        "cycle,time,voltage,current,speed",
        "\u{feff}cycle,time,voltage,current,speed",
        "speed,current,voltage,time,cycle",
        "cycle,time,voltage,current,speed,temperature",
        "cycle,time,voltage,current",
        "cycle,time,voltage,current,speed,speed",
    ][header % 6];
    let reversed = header.starts_with("speed");
    let extra = header.ends_with("temperature");
    let dt: f64 = g.dt.parse().unwrap_or(0.005);
    let cycle = g.cycle.trim_matches('"');
    let n = v.len().max(i.len()).max(w.len());
    let mut s = format!("{header}\n");
    for k in 0..n {
        let t = format!("{}", k as f64 * dt);
        let get = |c: &[String]| c.get(k).cloned().unwrap_or_default();
        let row = if reversed {
            format!("{},{},{},{t},{cycle}", get(&w), get(&i), get(&v))
        } else {
            format!("{cycle},{t},{},{},{}", get(&v), get(&i), get(&w))
        };
        s.push_str(&row);
        if extra {
            s.push_str(",20");
        }
        s.push('\n');
    }
    s
}

/// A motor document: the case-3 document with one value replaced by a raw token.
#[derive(Clone, Debug)]
struct MotorGen {
    path: &'static [&'static str],
    token: String,
}

fn motor_gen() -> impl Strategy<Value = MotorGen> {
    const PATHS: &[&[&str]] = &[
        &["model", "resistance"],
        &["model", "inductance"],
        &["model", "inertia"],
        &["model", "friction"],
        &["model", "torque_constant"],
        &["model", "load_torque"],
        &["cycle", "dt"],
        &["cycle", "duration"],
        &["cycle", "voltage", "level"],
        &["cycle", "voltage", "on_until"],
        &["failure", "fraction_of_initial"],
        &["measurement_noise_std", "speed"],
        &["measurement_noise_std", "current"],
        &["health_parameters"],
        &["integrator"],
        &["performance"],
        &["name"],
        &["unknown"],
    ];
    let token = prop_oneof![
        4 => json_num(),
        1 => prop::sample::select(vec![
            "\"exact\"", "\"rk4\"", "[\"friction\"]", "[]", "[\"bogus\"]",
            "{\"kind\": \"torque_at_speed\", \"speed\": 1e300}", "{\"kind\": \"max_thrust\", \"thrust_coefficient\": 1e-300, \"max_voltage\": 1e300}",
            "{\"below\": 1e300}", "\"\"", "\"x\"", "10", "1e-6", "1e-8",
        ])
        .prop_map(str::to_owned),
    ];
    (prop::sample::select(PATHS), token).prop_map(|(path, token)| MotorGen { path, token })
}

fn motor_body(g: &MotorGen) -> String {
    let mut doc = motor_doc(json!({}));
    let mut at = &mut doc;
    for (depth, key) in g.path.iter().enumerate() {
        if depth + 1 == g.path.len() {
            at[*key] = Value::String("__TOKEN__".into());
        } else {
            at = &mut at[*key];
        }
    }
    doc.to_string().replace("\"__TOKEN__\"", &g.token)
}

#[derive(Clone, Debug)]
enum Op {
    Json(CycleGen),
    JsonArray(Vec<CycleGen>),
    Csv(CycleGen, usize),
    Motor(MotorGen),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => cycle_gen(true).prop_map(Op::Json),
        1 => prop::collection::vec(cycle_gen(true), 0..3).prop_map(Op::JsonArray),
        3 => (cycle_gen(false), 0usize..6).prop_map(|(g, h)| Op::Csv(g, h)),
        2 => motor_gen().prop_map(Op::Motor),
    ]
}

/// The HTTP status of each error kind (README, Service).
fn status_of(kind: &str) -> Option<u16> {
    Some(match kind {
        "invalid_input" => 400,
        "not_found" => 404,
        "conflict" => 409,
        "infeasible" => 422,
        "too_large" => 413,
        "busy" => 503,
        "unauthenticated" => 401,
        "permission_denied" => 403,
        "rate_limited" => 429,
        "method_not_allowed" => 405,
        "timeout" => 408,
        _ => return None,
    })
}

/// Sends one request; the answer must be 2xx, or 4xx with the error body of its kind.
async fn send(
    h: &Harness,
    path: &str,
    ct: &str,
    body: String,
) -> Result<(u16, Value), TestCaseError> {
    let resp = h
        .http
        .post(h.url(path))
        .header("content-type", ct)
        .body(body)
        .send()
        .await
        .map_err(|e| TestCaseError::fail(format!("request failed: {e}")))?;
    let status = resp.status().as_u16();
    let text = resp.text().await.unwrap_or_default();
    let v: Value = serde_json::from_str(&text)
        .map_err(|_| TestCaseError::fail(format!("{status}: body is not JSON: {text:.300}")))?;
    prop_assert!(
        (200..300).contains(&status) || (400..500).contains(&status),
        "status {status}: {text:.500}"
    );
    if status >= 400 {
        let e = &v["error"];
        let kind = e["kind"].as_str().unwrap_or_default();
        prop_assert_eq!(
            status_of(kind),
            Some(status),
            "kind {} on {}: {:.300}",
            kind,
            status,
            text
        );
        prop_assert!(
            e["message"].as_str().is_some_and(|m| !m.is_empty()),
            "no message: {text:.300}"
        );
        prop_assert!(
            e["field"].is_null() || e["field"].is_string(),
            "field: {text:.300}"
        );
        prop_assert!(text.len() < 4096, "error body of {} bytes", text.len());
    }
    Ok((status, v))
}

/// The motor still works: its estimates page answers 200 with finite values only.
async fn estimates_ok(h: &Harness, m: i64) -> Result<(), TestCaseError> {
    let (s, b) = h.get(&format!("/v1/motors/{m}/estimates?limit=1000")).await;
    prop_assert_eq!(s, 200, "{}", b);
    for it in b["items"].as_array().into_iter().flatten() {
        prop_assert!(
            it["performance"].as_f64().is_some_and(f64::is_finite),
            "{}",
            it
        );
        for (_, ms) in it["health"].as_object().into_iter().flatten() {
            prop_assert!(ms["mean"].as_f64().is_some_and(f64::is_finite), "{}", it);
            prop_assert!(ms["std"].as_f64().is_some_and(f64::is_finite), "{}", it);
        }
    }
    Ok(())
}

/// A prognosis of the motor is accepted and succeeds.
async fn prognosis_ok(h: &Harness, m: i64) -> Result<(), TestCaseError> {
    let (s, b) = h
        .post(
            &format!("/v1/motors/{m}/prognoses"),
            &json!({"method": "pf", "samples": 200, "seed": 1}),
        )
        .await;
    prop_assert_eq!(s, 202, "{}", b);
    let job = h
        .wait_job(b["job_id"].as_i64().unwrap(), Duration::from_secs(120))
        .await;
    prop_assert_eq!(&job["status"], "succeeded", "{}", job);
    Ok(())
}

#[test]
fn every_answer_is_2xx_or_a_json_4xx_and_the_motor_keeps_working() {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let h = rt.block_on(Harness::start(args_for(&dir.path().join("phm.db"))));
    let real = case3_cycles(40);
    let m = rt.block_on(async {
        let m = h.create_motor(json!({})).await;
        assert_eq!(h.upload_csv(m, &real[..12]).await.0, 201);
        m
    });
    let path = format!("/v1/motors/{m}/cycles");
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        // Shrinking replays against the same server; keep it short.
        max_shrink_iters: 200,
        ..Config::default()
    });
    let statuses = std::sync::Mutex::new(std::collections::BTreeMap::<u16, u32>::new());
    let case = std::sync::atomic::AtomicU32::new(0);
    let result = runner.run(&prop::collection::vec(op(), 1..5), |ops| {
        rt.block_on(async {
            let case = case.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            let mut motors = vec![m];
            for op in &ops {
                let (s, b) = match op {
                    Op::Json(g) => send(&h, &path, "application/json", json_body(g, &real)).await?,
                    Op::JsonArray(gs) => {
                        let body = format!(
                            "[{}]",
                            gs.iter()
                                .map(|g| json_body(g, &real))
                                .collect::<Vec<_>>()
                                .join(",")
                        );
                        send(&h, &path, "application/json", body).await?
                    }
                    Op::Csv(g, header) => {
                        send(&h, &path, "text/csv", csv_body(g, *header, &real)).await?
                    }
                    Op::Motor(g) => {
                        send(&h, "/v1/motors", "application/json", motor_body(g)).await?
                    }
                };
                *statuses.lock().unwrap().entry(s).or_default() += 1;
                if let (Op::Motor(_), 201) = (op, s) {
                    motors.push(b["motor_id"].as_i64().unwrap());
                }
            }
            for id in &motors {
                estimates_ok(&h, *id).await?;
            }
            // A prognosis every 16 cases (a fit costs far more than a request).
            if case.is_multiple_of(16) {
                prognosis_ok(&h, m).await?;
            }
            Ok(())
        })
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    rt.block_on(async {
        estimates_ok(&h, m).await.unwrap();
        prognosis_ok(&h, m).await.unwrap();
    });
    let statuses = statuses.into_inner().unwrap();
    eprintln!("{cases} cases, answers by status: {statuses:?}");
    // The generators reach both sides: accepted uploads and refusals.
    assert!(
        statuses.keys().any(|s| (200..300).contains(s)),
        "{statuses:?}"
    );
    assert!(statuses.contains_key(&400), "{statuses:?}");
    rt.block_on(h.server.shutdown()).unwrap();
}

/// Found by schemathesis (`unsupported_method`): a method no route takes, sent without a
/// content type, answered 400 (the browser guard's content-type rule ran before routing);
/// it is 405 now, and a real route still requires the content type.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsupported_method_without_a_content_type_is_405() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let m = h.create_motor(json!({})).await;
    for (method, path) in [
        ("PUT", format!("/v1/motors/{m}/retire")),
        ("PUT", "/v1/jobs/1".to_owned()),
        ("PATCH", "/v1/motors".to_owned()),
        ("PUT", "/healthz".to_owned()),
    ] {
        let (s, b) = h
            .send(h.http.request(method.parse().unwrap(), h.url(&path)))
            .await;
        assert_error(s, &b, 405, "method_not_allowed", None);
    }
    let (s, b) = h
        .send(h.http.post(h.url(&format!("/v1/motors/{m}/retire"))))
        .await;
    assert_error(s, &b, 400, "invalid_input", Some("content-type"));
    let (s, b) = h.send(h.http.put(h.url("/v1/fleets/f1"))).await;
    assert_error(s, &b, 400, "invalid_input", Some("content-type"));
    h.server.shutdown().await.unwrap();
}
