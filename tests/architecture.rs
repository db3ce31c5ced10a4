//! Layering: the numerics core (`src/core`) must not reach for transport, storage, async or I/O;
//! the text codecs (`src/codec`) sit below `app` and the transports and import none of them;
//! the app layer (`src/app`) knows neither the CLI nor a transport; the two transports
//! (`src/http`, `src/grpc`) do not import each other; and only the app's record decoding
//! (`src/app/records.rs`) sees the store's untyped documents.

use std::path::Path;

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn core_has_no_transport_storage_async_or_io() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/core");
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    assert!(
        files.len() >= 5,
        "expected the core sources under {}",
        root.display()
    );
    let forbidden = [
        "tokio",
        "sqlx",
        "axum",
        "tonic",
        "reqwest",
        "hyper",
        "std::fs",
        "std::net",
        "std::process",
        "crate::store",
        "crate::app",
        "crate::http",
        "crate::grpc",
        "crate::cli",
    ];
    let mut hits = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in forbidden {
                if code.contains(word) {
                    hits.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        hits.is_empty(),
        "src/core must stay pure numerics:\n{}",
        hits.join("\n")
    );
}

#[test]
fn codec_sits_below_app_and_the_transports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/codec");
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    assert!(
        files.len() >= 2,
        "expected the codec sources under {}",
        root.display()
    );
    let forbidden = [
        "crate::app",
        "crate::cli",
        "crate::http",
        "crate::grpc",
        "crate::store",
        "crate::server",
        "tokio",
        "sqlx",
        "axum",
        "tonic",
        "std::fs",
        "std::net",
    ];
    let mut hits = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in forbidden {
                if code.contains(word) {
                    hits.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        hits.is_empty(),
        "src/codec must not import app, cli, the transports or the store:\n{}",
        hits.join("\n")
    );
}

/// The lines of the Rust files under `dir` (comments stripped) that contain a forbidden word.
fn hits_under(dir: &str, forbidden: &[&str], except: &[&str]) -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    assert!(
        !files.is_empty(),
        "expected sources under {}",
        root.display()
    );
    let mut hits = Vec::new();
    for f in &files {
        if except.iter().any(|e| f.ends_with(e)) {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in forbidden {
                if code.contains(word) {
                    hits.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
                }
            }
        }
    }
    hits
}

#[test]
fn app_knows_neither_the_cli_nor_a_transport() {
    let hits = hits_under(
        "src/app",
        &[
            "crate::cli",
            "crate::http",
            "crate::grpc",
            "crate::server",
            "axum",
            "tonic",
            "prost",
            "hyper",
        ],
        &[],
    );
    assert!(
        hits.is_empty(),
        "src/app must not import the CLI or a transport:\n{}",
        hits.join("\n")
    );
}

#[test]
fn the_transports_do_not_import_each_other() {
    let hits = hits_under("src/http", &["crate::grpc", "tonic", "prost"], &[]);
    assert!(
        hits.is_empty(),
        "src/http must not import gRPC:\n{}",
        hits.join("\n")
    );
    let hits = hits_under(
        "src/grpc",
        &["crate::http", "axum::extract", "axum::routing"],
        &[],
    );
    assert!(
        hits.is_empty(),
        "src/grpc must not import the REST adapter:\n{}",
        hits.join("\n")
    );
}

#[test]
fn only_the_record_decoding_sees_untyped_documents() {
    // Every use case speaks domain types; the store's JSON documents become typed values in
    // one place (`records.rs`). The REST body of a new motor is parsed once, in `motors.rs`,
    // straight from bytes (the MOTOR.json document with the service's own fields).
    let hits = hits_under(
        "src/app",
        &["serde_json::Value", ": Value", "-> Value", "Value>"],
        &["records.rs", "motors.rs"],
    );
    assert!(
        hits.is_empty(),
        "untyped JSON in the app layer:\n{}",
        hits.join("\n")
    );
    // And in motors.rs, no public function takes or returns one.
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/app/motors.rs"))
            .unwrap();
    let public_untyped: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with("pub fn") && l.contains("Value"))
        .collect();
    assert!(public_untyped.is_empty(), "{public_untyped:?}");
    // No JSON text inside protobuf messages either.
    let proto = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("proto/motor_phm/v1/motor_phm.proto"),
    )
    .unwrap();
    let json_fields: Vec<&str> = proto
        .lines()
        .filter(|l| !l.trim_start().starts_with("//") && l.contains("_json"))
        .collect();
    assert!(json_fields.is_empty(), "{json_fields:?}");
}
