//! The fuzzed entry points: the cycles CSV parser, the JSON cycle body and the motor document,
//! each run through the same functions the service calls (parse, validate, the checks of
//! `POST /v1/motors` and `POST /v1/motors/{id}/cycles`, the EKF, the stored-estimate reader).
//!
//! Shared by the cargo-fuzz targets (`fuzz_targets/*.rs`) and by the corpus replay on stable
//! (`tests/fuzz_corpus.rs` includes this file with `#[path]`), so a corpus file exercises
//! exactly the same code in `cargo test` as under libFuzzer. Each function panics on a broken
//! property (that is what the fuzzer looks for) and otherwise says whether the input was
//! accepted or with which error kind it was refused.
//!
//! Properties checked on every input:
//! - no panic anywhere (parsers, validators, EKF, performance model);
//! - a refusal is a typed client error (`invalid_input`, `infeasible` or `too_large`) with a
//!   field and a message, never `internal`;
//! - the upload handler's fast JSON cycle reader, wherever it accepts, reads the same values as
//!   the general parser, bit for bit (and never accepts what that parser refuses);
//! - the streaming and the in-memory CSV readers agree with the general line reader (the fast
//!   path for plain rows changes no value and no error), the segmented parallel parse answers
//!   only with the same cycles, and an accepted CSV written back by `write_cycles_csv` parses
//!   to the same cycles;
//! - an accepted cycle's estimate is finite and survives the store's JSON round trip through
//!   the stored-estimate reader (the poisoning bug of issue 7 was a `null` there);
//! - an accepted motor document has a sample count within the service limit and a finite S0
//!   and threshold, and its own noise-free cycle is either estimated finitely or refused with a
//!   typed error.

use motor_phm::app::numerics;
use motor_phm::app::{AppError, ErrorKind};
use motor_phm::codec::{csv, cycle_json, json};
use motor_phm::core::estimate::{CycleData, CycleEstimate};
use motor_phm::core::physics::{CycleConfig, simulate_cycle};
use motor_phm::core::spec::MotorSpec;
use motor_phm::http::views::CycleBody;
use serde_json::Value;

/// What happened to one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Accepted: this many cycles (or 1 motor) passed every check.
    Accepted(usize),
    /// Refused with a typed client error of this kind.
    Rejected(ErrorKind),
}

/// The service's default `--max-samples-per-cycle`.
pub const MAX_SAMPLES_PER_CYCLE: usize = 1_000_000;

/// Motor documents whose own cycle is longer than this are not simulated and estimated here
/// (the estimator's cost is linear in the samples; the fuzzer needs fast executions).
const MAX_SIMULATED_SAMPLES: usize = 20_000;

const CASE3_MOTOR: &str = include_str!("../../tests/data/case3_motor.json");

/// The paper's case-3 motor (fixed 5 ms rate), and the same motor accepting any rate, so
/// fuzzed sample periods reach the estimator.
fn case3_specs() -> [MotorSpec; 2] {
    let doc: Value = serde_json::from_str(CASE3_MOTOR).expect("case-3 motor parses");
    let fixed = MotorSpec::from_value(doc.clone()).expect("case-3 motor is valid");
    let mut any = doc;
    any["cycle"]["accept_other_rates"] = Value::Bool(true);
    let any = MotorSpec::from_value(any).expect("case-3 motor accepting other rates is valid");
    [fixed, any]
}

/// A refusal must be a client error with a message (and a field for `invalid_input`).
pub fn typed(e: &AppError) -> ErrorKind {
    let kind = e.kind();
    assert!(
        matches!(
            kind,
            ErrorKind::InvalidInput | ErrorKind::Infeasible | ErrorKind::TooLarge
        ),
        "a parse or validation failure must be a client error, got {kind:?}: {e:?}"
    );
    let msg = e.to_string();
    assert!(!msg.is_empty(), "{e:?}");
    if let AppError::InvalidInput { field, reason } = e {
        assert!(!field.is_empty() && !reason.is_empty(), "{e:?}");
    }
    kind
}

fn json_error(e: json::JsonError) -> AppError {
    AppError::invalid(e.field, e.reason)
}

/// The upload checks of one cycle against one motor, as `POST /v1/motors/{id}/cycles` runs
/// them: sample limit, validation, EKF; an accepted estimate must be finite and read back.
fn upload_cycle(spec: &MotorSpec, cycle: u32, data: &CycleData) -> Result<(), AppError> {
    if data.voltage.len() > MAX_SAMPLES_PER_CYCLE {
        return Err(AppError::invalid("voltage", "too many samples"));
    }
    numerics::validate_cycle(data)?;
    let est = numerics::estimate_cycle(spec, data)?;
    assert_eq!(est.non_finite(), None, "accepted estimate is not finite");
    assert!(
        est.performance.is_finite(),
        "accepted S is not finite: {est:?}"
    );
    // The store keeps the estimate as JSON; its reader (app::records::estimate) decodes it
    // and skips a row with a non-finite value: an accepted cycle's row must read back.
    let stored = serde_json::to_value(&est).expect("estimate serialises");
    let back: CycleEstimate = serde_json::from_value(stored).unwrap_or_else(|e| {
        panic!("stored estimate of accepted cycle {cycle} does not read back ({e}): {est:?}")
    });
    assert_eq!(back.non_finite(), None, "stored estimate of cycle {cycle}");
    assert_eq!(back.performance.to_bits(), est.performance.to_bits());
    Ok(())
}

/// Uploads `cycles` to both case-3 motors; the first refusal wins, as in one upload batch.
fn upload_all(cycles: &[(u32, CycleData)]) -> Outcome {
    let mut outcome = Outcome::Accepted(cycles.len());
    for spec in &case3_specs() {
        for (c, d) in cycles {
            if let Err(e) = upload_cycle(spec, *c, d) {
                let kind = typed(&e);
                if outcome == Outcome::Accepted(cycles.len()) {
                    outcome = Outcome::Rejected(kind);
                }
                break;
            }
        }
    }
    outcome
}

/// A cycles CSV (`text/csv` upload body, the CLI's `--cycles` file).
///
/// # Panics
/// When a property of the module documentation does not hold.
pub fn cycles_csv(bytes: &[u8]) -> Outcome {
    let streamed = csv::read_cycles_csv(bytes);
    // The one-pass reading of plain rows changes nothing: the same cycles bit for bit, or the
    // same error, as the general line reader alone.
    let general = csv::parse_cycles_bytes_general(bytes);
    assert_eq!(
        format!("{:?}", csv::parse_cycles_bytes(bytes)),
        format!("{general:?}"),
        "the fast path and the general reader disagree"
    );
    assert_eq!(
        format!("{streamed:?}"),
        format!("{general:?}"),
        "the streaming reader and the general reader disagree"
    );
    // The segmented parse on all cores answers only with the one reader's cycles.
    let copied = csv::map_cycles_csv_parallel(bytes, |cycles| {
        cycles.iter().map(|(_, d)| d.clone()).collect()
    })
    .expect("reads a slice");
    match (&copied, &general) {
        (None, _) => {}
        (Some(p), Ok(g)) => assert_eq!(
            format!("{p:?}"),
            format!("{g:?}"),
            "the parallel parse and the general reader disagree"
        ),
        (Some(p), Err(e)) => {
            panic!("the parallel parse accepts what the reader refuses ({e}): {p:?}")
        }
    }
    let parsed = match std::str::from_utf8(bytes) {
        // The service refuses a non-UTF-8 CSV body before parsing; the CLI streams bytes.
        Err(_) => {
            if let Err(e) = &streamed {
                assert!(e.line >= 1 && !e.reason.is_empty(), "{e:?}");
            }
            return Outcome::Rejected(ErrorKind::InvalidInput);
        }
        Ok(text) => {
            let in_memory = numerics::parse_cycles_csv(text);
            match (&in_memory, &streamed) {
                (Ok(a), Ok(b)) => assert_eq!(a, b, "the two CSV readers disagree"),
                (Err(e), Err(s)) => {
                    assert_eq!(
                        e.to_string(),
                        format!("line {}: {}", s.line, s.reason),
                        "the two CSV readers disagree on the error"
                    );
                }
                _ => panic!(
                    "one CSV reader accepts, the other refuses: {in_memory:?} / {streamed:?}"
                ),
            }
            match in_memory {
                Err(e) => return Outcome::Rejected(typed(&e)),
                Ok(c) => c,
            }
        }
    };
    for (c, d) in &parsed {
        assert!(
            d.voltage.len() >= 2,
            "cycle {c}: fewer than 2 samples accepted"
        );
        assert!(
            d.voltage.len() == d.current.len() && d.voltage.len() == d.speed.len(),
            "cycle {c}: channel lengths differ"
        );
        assert!(
            d.voltage
                .iter()
                .chain(&d.current)
                .chain(&d.speed)
                .all(|x| x.is_finite()),
            "cycle {c}: a non-finite sample was accepted"
        );
    }
    // Written back, an accepted file (with a sample period the service takes) reads the same.
    if parsed
        .iter()
        .all(|(_, d)| (CycleConfig::MIN_DT..=CycleConfig::MAX_DT).contains(&d.dt))
    {
        let text = csv::write_cycles_csv(parsed.iter().map(|(c, d)| (*c, d)));
        let again = csv::parse_cycles_csv(&text).expect("a written CSV parses");
        assert_eq!(again.len(), parsed.len());
        for ((c0, d0), (c1, d1)) in parsed.iter().zip(&again) {
            assert_eq!(c0, c1);
            assert_eq!(
                (&d0.voltage, &d0.current, &d0.speed),
                (&d1.voltage, &d1.current, &d1.speed)
            );
            assert!(
                (d0.dt - d1.dt).abs() <= 1e-9 * d0.dt,
                "dt {} read back as {}",
                d0.dt,
                d1.dt
            );
        }
    }
    upload_all(&parsed)
}

fn cycle_of(b: CycleBody) -> (u32, CycleData) {
    (
        b.cycle,
        CycleData {
            dt: b.dt,
            voltage: b.voltage,
            current: b.current,
            speed: b.speed,
        },
    )
}

/// A JSON upload body: one cycle object, or an array of them (the REST handler picks by the
/// first non-blank byte, as here).
///
/// # Panics
/// When a property of the module documentation does not hold.
pub fn cycle_json(bytes: &[u8]) -> Outcome {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace()).copied();
    let cycles = if first == Some(b'[') {
        json::parse::<Vec<CycleBody>>(bytes).map(|v| v.into_iter().map(cycle_of).collect())
    } else {
        json::parse::<CycleBody>(bytes).map(|b| vec![cycle_of(b)])
    };
    // The handler's fast reader, where it accepts, reads what the general parser reads, bit
    // for bit; where the general parser refuses, the fast reader declines.
    let fast = if first == Some(b'[') {
        cycle_json::batch(bytes)
    } else {
        cycle_json::one(bytes).map(|c| vec![c])
    };
    if let Some(fast) = &fast {
        let general = cycles
            .as_ref()
            .unwrap_or_else(|e| panic!("the fast reader accepts what the parser refuses: {e:?}"));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(fast.len(), general.len());
        for (f, (c, d)) in fast.iter().zip(general) {
            assert_eq!(f.cycle, *c);
            assert_eq!(f.dt.to_bits(), d.dt.to_bits());
            assert_eq!(bits(&f.voltage), bits(&d.voltage));
            assert_eq!(bits(&f.current), bits(&d.current));
            assert_eq!(bits(&f.speed), bits(&d.speed));
        }
    }
    let cycles: Vec<(u32, CycleData)> = match cycles.map_err(json_error) {
        Err(e) => return Outcome::Rejected(typed(&e)),
        Ok(c) => c,
    };
    if cycles.is_empty() {
        return Outcome::Rejected(ErrorKind::InvalidInput);
    }
    upload_all(&cycles)
}

/// A motor document (`POST /v1/motors`, gRPC `CreateMotor`, the CLI's `--motor`).
///
/// # Panics
/// When a property of the module documentation does not hold.
pub fn motor_document(bytes: &[u8]) -> Outcome {
    let doc: Value = match json::parse(bytes).map_err(json_error) {
        Err(e) => return Outcome::Rejected(typed(&e)),
        Ok(v) => v,
    };
    let spec = match MotorSpec::from_value(doc).map_err(AppError::from) {
        Err(e) => return Outcome::Rejected(typed(&e)),
        Ok(s) => s,
    };
    // The service's limits on a valid document (App::create_motor).
    let n = spec.cycle.samples();
    if n > MAX_SAMPLES_PER_CYCLE {
        return Outcome::Rejected(ErrorKind::InvalidInput);
    }
    assert!(
        spec.cycle.dt.is_finite() && spec.cycle.dt > 0.0,
        "accepted dt {}",
        spec.cycle.dt
    );
    let (s0, threshold) = spec.initial_performance_and_threshold();
    if !(s0.is_finite() && threshold.is_finite()) {
        return Outcome::Rejected(ErrorKind::Infeasible);
    }
    if n <= MAX_SIMULATED_SAMPLES {
        // The motor's own noise-free cycle, uploaded to it.
        let t = simulate_cycle(&spec.model, &spec.cycle, spec.integrator);
        let data = CycleData::from_trajectory(&t);
        if let Err(e) = upload_cycle(&spec, 0, &data) {
            return Outcome::Rejected(typed(&e));
        }
    }
    Outcome::Accepted(1)
}
