//! `motor-phm demo`: the paper's three studies through the real REST API, as a client would.
//!
//! The demo starts the service in process (REST and gRPC on 127.0.0.1 port 0, a temporary
//! SQLite file, `--insecure-no-auth` on loopback), then for each study simulates the data,
//! uploads it over HTTP, starts the prognosis job, waits for it and reads the results back:
//!
//! 1. **Sect. 3 motor** (case 1, 2 or 3, cycles 0..=109 by default): Table 2 per component
//!    (initial, current, threshold, HI, EOL, RUL), the system EOL with its interval, the
//!    what-ifs and the best repair;
//! 2. **reaction wheel** (`examples/reaction_wheel_*.json`, 600 cycles): the default (MCMC)
//!    prognosis with its trend-change refit, plus an SKPF job for the decision-function trace
//!    (`GET /v1/jobs/{id}/decision`) and the torque-speed characteristic of the last cycle;
//! 3. **quadcopter** (`examples/quadcopter_*.json`, flights 0..=39): per rotor FPT, healthy or
//!    EOL/RUL, and the vehicle EOL from the four rotors.
//!
//! Each study is printed next to the scenario's truth (`core::truth`, `core::vehicle`) with a
//! one-line verdict; progress goes to stderr. `--json` prints one JSON document instead
//! (`truth` and `prognosis` of the Sect. 3 study at the top level, then `reaction_wheel` and
//! `quadcopter`); `--out DIR` saves the service's charts of the motor studies.

use crate::core::estimate::CycleData;
use crate::core::physics::HealthParameter;
use crate::core::physics::simulate::{SimulatedCycle, paper_case, simulate_cycles};
use crate::core::prognosis::{
    ComponentPrognosis, CycleInterval, Method, ReplacementMode, SystemPrognosis, TrendChange,
    WhatIfResult,
};
use crate::core::spec::{MotorSpec, PAPER_SECT3_MOTOR, ScenarioSpec};
use crate::core::truth::{MotorTruth, motor_truth};
use crate::core::vehicle::{VehiclePrognosis, VehicleScenario, simulate_flight, vehicle_truth};
use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

const RW_MOTOR: &str = include_str!("../../examples/reaction_wheel_motor.json");
const RW_SCENARIO: &str = include_str!("../../examples/reaction_wheel_scenario.json");
const QUAD_SCENARIO: &str = include_str!("../../examples/quadcopter_scenario.json");

/// Which studies to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Study {
    /// All three.
    All,
    /// The paper's Sect. 3 motor.
    Sect3,
    /// The Table 3 reaction wheel with a trend change.
    ReactionWheel,
    /// The Parrot Mambo quadcopter.
    Quadcopter,
}

/// Arguments of `demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Studies to run.
    #[arg(long, value_enum, default_value_t = Study::All)]
    pub study: Study,
    /// Sect. 3 paper case: 1 magnet, 2 bearing, 3 both.
    #[arg(long, default_value_t = 3)]
    pub case: u8,
    /// Last observed cycle of the Sect. 3 study.
    #[arg(long, default_value_t = 109)]
    pub current_cycle: u32,
    /// Fitting method of the motor studies: mcmc, pf, rpf or skpf.
    #[arg(long, default_value = "mcmc", value_parser = |s: &str| Method::parse(s).ok_or_else(|| format!("unknown method {s:?}")))]
    pub method: Method,
    /// Posterior samples of the motor studies.
    #[arg(long, default_value_t = 10_000)]
    pub samples: usize,
    /// Seed of every scenario's measurement noise and of every fit.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON document instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Also save the service's charts of the motor studies (SVG) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs the demo.
///
/// # Errors
/// A case other than 1-3, the server failing to start, or a study failing.
pub fn run(args: &DemoArgs) -> Result<()> {
    // The in-process server's log, on request (`RUST_LOG=warn motor-phm demo`).
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .with_ansi(false)
            .try_init();
    }
    if !(1..=3).contains(&args.case) {
        bail!("--case must be 1, 2 or 3, got {}", args.case);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(run_async(args))
}

/// A temporary directory removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<Self> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let p = std::env::temp_dir().join(format!("motor-phm-demo-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        Ok(Self(p))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A REST client of the in-process server.
struct Client {
    http: reqwest::Client,
    base: String,
}

impl Client {
    async fn call(&self, req: reqwest::RequestBuilder, what: &str) -> Result<Value> {
        let resp = req.send().await.with_context(|| what.to_owned())?;
        let status = resp.status();
        let body: Value = resp
            .json()
            .await
            .with_context(|| format!("{what}: reading the answer"))?;
        if !status.is_success() {
            bail!("{what}: {status} {body}");
        }
        Ok(body)
    }

    async fn get(&self, path: &str) -> Result<Value> {
        self.call(self.http.get(format!("{}{path}", self.base)), path)
            .await
    }

    async fn post(&self, path: &str, body: &Value) -> Result<Value> {
        self.call(
            self.http.post(format!("{}{path}", self.base)).json(body),
            path,
        )
        .await
    }

    async fn post_csv(&self, path: &str, csv: String) -> Result<Value> {
        self.call(
            self.http
                .post(format!("{}{path}", self.base))
                .header("content-type", "text/csv")
                .body(csv),
            path,
        )
        .await
    }

    /// Polls a job (`/v1/jobs/{id}` or `/v1/vehicle-jobs/{id}`) until it has finished.
    async fn wait(&self, path: &str, label: &str) -> Result<Value> {
        let started = Instant::now();
        let mut last = -1.0;
        loop {
            let job = self.get(path).await?;
            match job["status"].as_str().unwrap_or("") {
                "succeeded" => return Ok(job),
                "failed" | "cancelled" => bail!("{label}: job {}: {}", job["status"], job["error"]),
                _ => {}
            }
            let p = job["progress"].as_f64().unwrap_or(0.0);
            if p >= last + 0.25 {
                progress(&format!(
                    "{label}: {:.0} % ({:.1} s)",
                    100.0 * p,
                    started.elapsed().as_secs_f64()
                ));
                last = p;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

fn progress(msg: &str) {
    eprintln!("  … {msg}");
}

fn csv_of(cycles: &[SimulatedCycle]) -> String {
    let data: Vec<(u32, CycleData)> = cycles
        .iter()
        .map(|c| (c.cycle, CycleData::from_trajectory(&c.data)))
        .collect();
    crate::codec::csv::write_cycles_csv(data.iter().map(|(c, d)| (*c, d)))
}

fn iv(i: &CycleInterval) -> String {
    let f = |x: Option<u32>| x.map_or_else(|| "∞".to_owned(), |v| v.to_string());
    format!("{} [{}, {}]", f(i.median), f(i.lower), f(i.upper))
}

fn opt(x: Option<u32>) -> String {
    x.map_or_else(|| "none".to_owned(), |v| v.to_string())
}

/// The parts of the prognosis document the demo prints, read as a client would. The ranking's
/// added lives may be `null` (a replacement that adds nothing measurable), which the core's
/// own report type does not read back.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct PrognosisReport {
    current_cycle: u32,
    interval: f64,
    method: Method,
    system: SystemPrognosis,
    components: Vec<ComponentPrognosis>,
    what_if: Vec<WhatIfResult>,
    replacement_ranking: Vec<Ranking>,
    fit: Fit,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Ranking {
    mode: ReplacementMode,
    ranked: Vec<HealthParameter>,
    added_life_median: Vec<Option<f64>>,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Fit {
    #[serde(default)]
    trend_change: Option<TrendChange>,
    #[serde(default)]
    warnings: Vec<String>,
}

/// What one motor study returns: the printed table, the verdict, the JSON.
struct Outcome {
    text: String,
    pass: bool,
    verdict: String,
    json: Value,
}

/// Creates the motor, uploads the cycles as CSV, runs a prognosis job and reads it back.
async fn motor_prognosis(
    c: &Client,
    doc: &Value,
    cycles: &[SimulatedCycle],
    job: &Value,
    label: &str,
) -> Result<(i64, i64, PrognosisReport)> {
    let m = c.post("/v1/motors", doc).await?;
    let id = m["motor_id"].as_i64().context("motor_id")?;
    progress(&format!(
        "{label}: motor {id}, uploading {} cycles (CSV)",
        cycles.len()
    ));
    let up = c
        .post_csv(&format!("/v1/motors/{id}/cycles"), csv_of(cycles))
        .await?;
    progress(&format!(
        "{label}: {} cycles estimated by the EKF on upload",
        up["created"]
    ));
    let j = c.post(&format!("/v1/motors/{id}/prognoses"), job).await?;
    let job_id = j["job_id"].as_i64().context("job_id")?;
    c.wait(&format!("/v1/jobs/{job_id}"), label).await?;
    let rul = c.get(&format!("/v1/motors/{id}/rul")).await?;
    let report: PrognosisReport =
        serde_json::from_value(rul["result"].clone()).context("the prognosis document")?;
    Ok((id, job_id, report))
}

/// The Table-2 style block of a motor prognosis next to the truth.
fn table2(report: &PrognosisReport, truth: &MotorTruth) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  {:<16} {:>10} {:>10} {:>10} {:>6}  {:<20} {:>6}  {:<20}",
        "component",
        "initial",
        "current",
        "threshold",
        "HI",
        "EOL [interval]",
        "truth",
        "RUL [interval]"
    );
    for comp in &report.components {
        let t = truth
            .components
            .iter()
            .find(|t| t.parameter == comp.parameter)
            .and_then(|t| t.eol);
        let _ = writeln!(
            s,
            "  {:<16} {:>10.4e} {:>10.4e} {:>10} {:>6} {:<21} {:>6}  {:<20}",
            comp.parameter.as_str(),
            comp.initial,
            comp.current,
            comp.threshold.map_or("-".into(), |v| format!("{v:.4e}")),
            comp.health_index.map_or("-".into(), |v| format!("{v:.3}")),
            comp.eol.as_ref().map_or("-".into(), iv),
            opt(t),
            comp.rul.as_ref().map_or("-".into(), iv),
        );
    }
    let sys = &report.system;
    let _ = writeln!(
        s,
        "  {:<16} {:>10.4} {:>10.4} {:>10.4} {:>6} {:<21} {:>6}  {:<20}",
        "system S",
        sys.initial,
        sys.current,
        sys.threshold,
        "",
        iv(&sys.eol),
        opt(truth.system_eol),
        iv(&sys.rul)
    );
    for w in report.what_if.iter().filter(|w| w.replace.len() == 1) {
        let _ = writeln!(
            s,
            "  what-if: replace {} ({:?}) at {} → system EOL {}",
            w.replace[0].as_str(),
            w.mode,
            w.at_cycle,
            iv(&w.system_eol)
        );
    }
    if let Some(r) = report.replacement_ranking.first()
        && let (Some(best), Some(Some(added))) = (r.ranked.first(), r.added_life_median.first())
    {
        let _ = writeln!(
            s,
            "  best repair ({:?}): {} (+{added:.0} cycles median)",
            r.mode,
            best.as_str()
        );
    }
    if let Some(tc) = &report.fit.trend_change {
        let _ = writeln!(
            s,
            "  trend check: z = {:+.2} on {}{}",
            tc.initial_check.z,
            tc.initial_check.parameter.as_str(),
            tc.change_cycle.map_or(String::new(), |c| format!(
                "; change located at cycle {c}, refit {}",
                if tc.refit_used { "used" } else { "not used" }
            ))
        );
    }
    for w in &report.fit.warnings {
        let _ = writeln!(s, "  warning: {w}");
    }
    s
}

fn verdict(label: &str, truth: Option<u32>, eol: &CycleInterval) -> (bool, String) {
    match truth {
        Some(t) if eol.contains(t) => (
            true,
            format!("{label}: PASS, true EOL {t} inside {}", iv(eol)),
        ),
        Some(t) => {
            let off = match (eol.lower, eol.upper) {
                (Some(l), _) if t < l => format!("{} cycles before the lower bound", l - t),
                (_, Some(u)) if t > u => format!("{} cycles after the upper bound", t - u),
                _ => String::new(),
            };
            (
                false,
                format!("{label}: MISS, true EOL {t} outside {} ({off})", iv(eol)),
            )
        }
        None => (
            eol.median.is_none(),
            format!(
                "{label}: no true failure within the horizon; predicted {}",
                iv(eol)
            ),
        ),
    }
}

async fn save_charts(c: &Client, motor_id: i64, dir: &std::path::Path, prefix: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for name in [
        "ekf-trace",
        "health",
        "performance",
        "rul",
        "rul-history",
        "decision",
        "characteristic",
    ] {
        let url = format!("{}/v1/motors/{motor_id}/plots/{name}.svg", c.base);
        let resp = c.http.get(&url).send().await?;
        if !resp.status().is_success() {
            continue; // a chart this motor has no data for (e.g. decision without SKPF)
        }
        let path = dir.join(format!("{prefix}{name}.svg"));
        std::fs::write(&path, resp.bytes().await?)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

async fn sect3(c: &Client, args: &DemoArgs) -> Result<Outcome> {
    let label = format!("Sect. 3 motor, case {}", args.case);
    eprintln!(
        "[Sect. 3] {label}: simulating cycles 0..={}",
        args.current_cycle
    );
    let spec = MotorSpec::from_json(PAPER_SECT3_MOTOR).context("embedded motor")?;
    let degradation = paper_case(args.case);
    let cycles = simulate_cycles(
        &spec.model,
        &degradation,
        &spec.cycle,
        spec.integrator,
        spec.measurement_noise_std,
        args.seed,
        args.current_cycle + 1,
    );
    let truth = motor_truth(&spec, &degradation, 100_000);
    let mut doc: Value = serde_json::from_str(PAPER_SECT3_MOTOR)?;
    doc["name"] = json!(format!("sect3-case{}", args.case));
    let job = json!({"method": args.method.as_str(), "samples": args.samples, "seed": args.seed,
                     "current_cycle": args.current_cycle});
    let (id, _, report) = motor_prognosis(c, &doc, &cycles, &job, "Sect. 3").await?;
    let mut text = format!(
        "== {label}: {} prognosis at cycle {} ({} samples, {:.0} % intervals) ==\n",
        report.method.as_str(),
        report.current_cycle,
        args.samples,
        100.0 * report.interval
    );
    text.push_str(&table2(&report, &truth));
    let (pass, verdict) = verdict("Sect. 3", truth.system_eol, &report.system.eol);
    if let Some(dir) = &args.out {
        save_charts(c, id, dir, "").await?;
    }
    Ok(Outcome {
        text,
        pass,
        verdict,
        json: json!({"truth": {"case": args.case, "eol": truth.system_eol,
                               "rul": truth.system_eol.map(|e| i64::from(e) - i64::from(args.current_cycle)),
                               "components": truth.components},
                     "prognosis": report}),
    })
}

async fn reaction_wheel(c: &Client, args: &DemoArgs) -> Result<Outcome> {
    let mut s = ScenarioSpec::from_json(RW_SCENARIO).context("embedded RW scenario")?;
    s.seed = args.seed;
    eprintln!(
        "[reaction wheel] simulating {} cycles of the Table 3 wheel",
        s.cycles
    );
    let cycles = simulate_cycles(
        &s.motor.model,
        &s.degradation,
        &s.motor.cycle,
        s.motor.integrator,
        s.motor.measurement_noise_std,
        s.seed,
        s.cycles,
    );
    let truth = motor_truth(&s.motor, &s.degradation, s.cycles.saturating_mul(20));
    let doc: Value = serde_json::from_str(RW_MOTOR)?;
    let current = s.cycles - 1;
    let job = json!({"method": args.method.as_str(), "samples": args.samples, "seed": args.seed});
    let (id, _, report) = motor_prognosis(c, &doc, &cycles, &job, "reaction wheel").await?;
    progress("reaction wheel: SKPF job for the decision-function trace");
    let j = c
        .post(
            &format!("/v1/motors/{id}/prognoses"),
            &json!({"method": "skpf", "samples": args.samples, "seed": args.seed}),
        )
        .await?;
    let skpf_job = j["job_id"].as_i64().context("job_id")?;
    c.wait(&format!("/v1/jobs/{skpf_job}"), "reaction wheel (skpf)")
        .await?;
    let decision = c.get(&format!("/v1/jobs/{skpf_job}/decision")).await?;
    let skpf: PrognosisReport =
        serde_json::from_value(c.get(&format!("/v1/jobs/{skpf_job}")).await?["result"].clone())?;
    let ch = c
        .get(&format!("/v1/motors/{id}/cycles/{current}/characteristic"))
        .await?;
    let mut text = format!(
        "== Reaction wheel (Table 3; friction exponential after cycle 430): {} prognosis at cycle {current} ==\n",
        report.method.as_str()
    );
    text.push_str(&table2(&report, &truth));
    let flagged: Vec<u64> = decision["flagged"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    let before = flagged.iter().filter(|c| **c < 430).count();
    let after = flagged.iter().filter(|c| **c >= 430).count();
    let _ = writeln!(
        text,
        "  SKPF decision function: {} cycles, first flag after 430 at {}, {before} flags before 430 and {after} after; SKPF EOL {}",
        decision["points"].as_array().map_or(0, Vec::len),
        flagged
            .iter()
            .find(|c| **c >= 430)
            .map_or("none".into(), u64::to_string),
        iv(&skpf.system.eol)
    );
    let measured = ch["measured"].as_array().map_or(0, Vec::len);
    let _ = writeln!(
        text,
        "  torque-speed characteristic of cycle {current}: {measured} measured points, model curve at b = {:.3e}",
        ch["estimate"]["health"]["friction"]["mean"]
            .as_f64()
            .unwrap_or(f64::NAN)
    );
    let (pass, verdict) = verdict("reaction wheel", truth.system_eol, &report.system.eol);
    let skpf_pass = truth
        .system_eol
        .is_some_and(|t| skpf.system.eol.contains(t));
    let verdict = format!(
        "{verdict}; SKPF {} {}",
        if skpf_pass { "inside" } else { "outside" },
        iv(&skpf.system.eol)
    );
    if let Some(dir) = &args.out {
        save_charts(c, id, dir, "rw-").await?;
    }
    Ok(Outcome {
        text,
        pass,
        verdict,
        json: json!({"truth": truth, "prognosis": report, "skpf": skpf.system,
                     "decision": {"flagged": flagged, "first_flagged": decision["first_flagged"]}}),
    })
}

async fn quadcopter(c: &Client, args: &DemoArgs) -> Result<Outcome> {
    let mut s =
        VehicleScenario::from_json(QUAD_SCENARIO).context("embedded quadcopter scenario")?;
    s.seed = args.seed;
    let current = 39u32.min(s.flights.saturating_sub(1));
    eprintln!("[quadcopter] simulating hover flights 0..={current}");
    let flights: Vec<_> = (0..=current).map(|t| simulate_flight(&s, t)).collect();
    let truth = vehicle_truth(&s, s.flights.saturating_mul(20).max(1000));
    let v = c
        .post("/v1/vehicles", &serde_json::to_value(&s.vehicle)?)
        .await?;
    let id = v["vehicle_id"].as_i64().context("vehicle_id")?;
    progress(&format!(
        "quadcopter: vehicle {id}, uploading {} flights (CSV)",
        flights.len()
    ));
    // Ten flights (≈ 5.5 MB of CSV) per request, under the 16 MiB default body limit.
    for batch in flights.chunks(10) {
        c.post_csv(
            &format!("/v1/vehicles/{id}/flights"),
            crate::codec::flights::write_flights_csv(batch),
        )
        .await?;
    }
    let j = c
        .post(
            &format!("/v1/vehicles/{id}/prognoses"),
            &json!({"current_flight": current, "seed": args.seed}),
        )
        .await?;
    let job_id = j["job_id"].as_i64().context("job_id")?;
    c.wait(&format!("/v1/vehicle-jobs/{job_id}"), "quadcopter")
        .await?;
    let rul = c.get(&format!("/v1/vehicles/{id}/rul")).await?;
    let p: VehiclePrognosis = serde_json::from_value(rul["prognosis"].clone())?;
    let mut text = format!(
        "== Quadcopter (Parrot Mambo; rotor 4 wearing after flight 30): RPF at flight {current}, {:.0} % intervals ==\n",
        100.0 * p.interval
    );
    let _ = writeln!(
        text,
        "  {:<8} {:>6} {:>8} {:>10} {:>10} {:>6}  {:<18} {:>6}",
        "rotor", "FPT", "healthy", "thrust N", "threshold", "HI", "EOL [interval]", "truth"
    );
    let mut pass = true;
    for r in &p.rotors {
        let t = truth.rotor_eol[r.rotor - 1];
        let ok = if r.healthy {
            t.is_none_or(|e| e > current + 20)
        } else {
            t.is_some_and(|e| r.eol.contains(e))
        };
        pass &= ok;
        let _ = writeln!(
            text,
            "  {:<8} {:>6} {:>8} {:>10.4} {:>10.4} {:>6.3}  {:<18} {:>6}",
            r.rotor,
            opt(r.first_prediction_time),
            r.healthy,
            r.current,
            r.threshold,
            r.health_index,
            if r.healthy {
                "healthy".into()
            } else {
                iv(&r.eol)
            },
            opt(t)
        );
    }
    let veh = &p.vehicle;
    let _ = writeln!(
        text,
        "  vehicle (Σ max thrust < F_hov = {:.4} N): EOL {}  truth {}  RUL {}",
        p.hover_requirement,
        iv(&veh.eol),
        opt(truth.vehicle_eol),
        iv(&veh.rul)
    );
    for w in &veh.what_if {
        let _ = writeln!(
            text,
            "  what-if: replace {} → vehicle EOL {} (+{:.0} flights median)",
            w.replace,
            iv(&w.system_eol),
            w.added_life_median
        );
    }
    let _ = writeln!(
        text,
        "  critical rotor: {}",
        veh.critical_member.as_deref().unwrap_or("none")
    );
    let (vpass, vtext) = verdict("quadcopter vehicle", truth.vehicle_eol, &veh.eol);
    pass &= vpass;
    let verdict = format!(
        "{vtext}; rotors {}",
        if pass {
            "as the truth (worn rotor's EOL inside, others healthy)"
        } else {
            "NOT all as the truth"
        }
    );
    Ok(Outcome {
        text,
        pass,
        verdict,
        json: json!({"truth": truth, "prognosis": p}),
    })
}

async fn run_async(args: &DemoArgs) -> Result<()> {
    let started = Instant::now();
    let dir = TempDir::new()?;
    let mut serve = crate::server::ServeArgs::ephemeral(format!(
        "sqlite://{}",
        dir.0.join("demo.db").display()
    ));
    serve.insecure_no_auth = true;
    let server = crate::server::spawn(serve)
        .await
        .context("starting the server")?;
    let c = Client {
        http: reqwest::Client::new(),
        base: format!("http://{}", server.http_addr),
    };
    eprintln!(
        "demo: server on http://{} (gRPC {}), database {}",
        server.http_addr,
        server.grpc_addr,
        dir.0.join("demo.db").display()
    );
    let want = |s: Study| args.study == Study::All || args.study == s;
    let mut outcomes: Vec<(&str, Outcome)> = Vec::new();
    let result: Result<()> = async {
        if want(Study::Sect3) {
            outcomes.push(("sect3", sect3(&c, args).await?));
        }
        if want(Study::ReactionWheel) {
            outcomes.push(("reaction_wheel", reaction_wheel(&c, args).await?));
        }
        if want(Study::Quadcopter) {
            outcomes.push(("quadcopter", quadcopter(&c, args).await?));
        }
        Ok(())
    }
    .await;
    server.shutdown().await?;
    result?;
    let elapsed = started.elapsed().as_secs_f64();
    if args.json {
        let mut doc = serde_json::Map::new();
        for (name, o) in &outcomes {
            if *name == "sect3" {
                if let Value::Object(m) = &o.json {
                    doc.extend(m.clone());
                }
            } else {
                doc.insert((*name).to_owned(), o.json.clone());
            }
        }
        doc.insert(
            "verdicts".into(),
            json!(
                outcomes
                    .iter()
                    .map(|(n, o)| json!({"study": n, "pass": o.pass, "verdict": o.verdict}))
                    .collect::<Vec<_>>()
            ),
        );
        println!("{}", serde_json::to_string_pretty(&Value::Object(doc))?);
    } else {
        for (_, o) in &outcomes {
            println!("{}", o.text);
        }
        println!("verdicts:");
        for (_, o) in &outcomes {
            println!("  {}", o.verdict);
        }
    }
    eprintln!("demo: {} studies in {elapsed:.1} s", outcomes.len());
    Ok(())
}
