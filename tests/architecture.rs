//! Layering: the numerics core (`src/core`) must not reach for transport, storage, async or I/O;
//! the text codecs (`src/codec`) sit below `app` and the transports and import none of them.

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
