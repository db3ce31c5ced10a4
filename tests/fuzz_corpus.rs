//! Replays the committed fuzz corpus (`fuzz/corpus/<target>/*`, minimized with `cargo fuzz
//! cmin`, plus the inputs of every finding as regression cases) through the same checks the
//! cargo-fuzz targets run (`fuzz/src/lib.rs`, included here), on stable: no input panics, every
//! refusal is a typed client error, and every accepted cycle's estimate is finite and reads
//! back from its stored form.

#[path = "../fuzz/src/lib.rs"]
mod fuzz_checks;

use fuzz_checks::Outcome;
use std::path::Path;

/// Runs every file of `fuzz/corpus/<target>` and returns (accepted, rejected).
fn replay(target: &str, check: fn(&[u8]) -> Outcome) -> (usize, usize) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let (mut accepted, mut rejected) = (0, 0);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let outcome = std::panic::catch_unwind(|| check(&bytes))
            .unwrap_or_else(|_| panic!("{target}: {} panicked", f.display()));
        match outcome {
            Outcome::Accepted(_) => accepted += 1,
            Outcome::Rejected(_) => rejected += 1,
        }
    }
    eprintln!(
        "{target}: {} files, {accepted} accepted, {rejected} rejected",
        files.len()
    );
    (accepted, rejected)
}

#[test]
fn cycles_csv_corpus() {
    let (accepted, rejected) = replay("cycles_csv", fuzz_checks::cycles_csv);
    assert!(accepted >= 1 && rejected >= 5, "{accepted} / {rejected}");
}

#[test]
fn cycle_json_corpus() {
    let (accepted, rejected) = replay("cycle_json", fuzz_checks::cycle_json);
    assert!(accepted >= 1 && rejected >= 5, "{accepted} / {rejected}");
}

#[test]
fn motor_document_corpus() {
    let (accepted, rejected) = replay("motor_document", fuzz_checks::motor_document);
    assert!(accepted >= 1 && rejected >= 5, "{accepted} / {rejected}");
}

/// The checks themselves can fail: a refusal that the service would answer with a 500 (an
/// `internal` error) is caught, as is a non-finite accepted estimate.
#[test]
fn the_checks_catch_what_they_claim_to() {
    // The poisoning cycle reaches the estimator on the motor that accepts other
    // rates and must be refused there (before the fix it was stored with `performance: null`).
    let n = 15001;
    let body = serde_json::json!({"cycle": 0, "dt": 1e-4, "voltage": vec![10.0; n],
        "current": vec![0.0; n], "speed": vec![0.0; n]})
    .to_string();
    assert!(matches!(
        fuzz_checks::cycle_json(body.as_bytes()),
        Outcome::Rejected(_)
    ));
    // An internal error is not an acceptable refusal.
    let internal = motor_phm::app::AppError::internal("boom");
    let r = std::panic::catch_unwind(|| fuzz_checks::typed(&internal));
    assert!(r.is_err(), "an internal error passed as a typed refusal");
}
