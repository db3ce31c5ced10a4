//! What the derived OpenAPI document cannot say by itself, added in one pass over it
//! ([`Contract`], an `utoipa::Modify`):
//!
//! - the error answers every route can give (the auth layer's 401/403/429, the request
//!   timeout's 408, 400 for a bad path id, query parameter or content type, 413 for a body over
//!   the limit, 500), each with the service's [`super::error::ErrorBody`];
//! - the true range of unsigned integers: utoipa documents `u32` as `int32` (so 2³¹ looks
//!   invalid although the server takes it) and `u64`/`usize` without a maximum;
//! - the path ids the server parses (`parse_id`: a positive `i64`) and the fleet id rule;
//! - the bearer-token security scheme (every route but `/healthz`).
//!
//! The pass works on the document as JSON and reads it back, so it sees every schema, inline
//! or in `components`, whatever Rust type produced it.

use serde_json::{Map, Value, json};

/// The fleet id rule of `app::motors` (1-64 of `A-Z a-z 0-9 . _ -`).
pub const FLEET_ID_PATTERN: &str = "^[A-Za-z0-9._-]{1,64}$";

/// The `utoipa::Modify` pass (see the module documentation).
pub struct Contract;

impl utoipa::Modify for Contract {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let mut doc = serde_json::to_value(&*openapi).expect("the OpenAPI document serialises");
        amend(&mut doc);
        *openapi = serde_json::from_value(doc).expect("the amended OpenAPI document reads back");
    }
}

fn error_response(description: &str) -> Value {
    json!({
        "description": description,
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}
    })
}

/// Applies every amendment to the document (as JSON).
pub fn amend(doc: &mut Value) {
    integers(doc);
    if let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) {
        for (path, ops) in paths.iter_mut() {
            let Some(ops) = ops.as_object_mut() else {
                continue;
            };
            for (_method, op) in ops.iter_mut() {
                if let Some(op) = op.as_object_mut() {
                    operation(path, op);
                }
            }
        }
    }
    let components = doc
        .as_object_mut()
        .map(|d| d.entry("components").or_insert_with(|| json!({})));
    if let Some(c) = components.and_then(Value::as_object_mut) {
        // Label keys: 1-64 characters (`app::motors::validate_labels`).
        if let Some(labels) = c
            .get_mut("schemas")
            .and_then(|s| s.get_mut("FleetBody"))
            .and_then(|s| s.get_mut("properties"))
            .and_then(|p| p.get_mut("labels"))
            .and_then(Value::as_object_mut)
        {
            labels.insert(
                "propertyNames".into(),
                json!({"type": "string", "minLength": 1, "maxLength": 64}),
            );
        }
        c.entry("securitySchemes").or_insert_with(|| json!({}))["bearer"] = json!({
            "type": "http",
            "scheme": "bearer",
            "description": "An API token (`mphm_…`) from `motor-phm token create`; its role decides the operations, its tenant the objects"
        });
    }
    if let Some(d) = doc.as_object_mut() {
        d.insert("security".into(), json!([{"bearer": []}]));
    }
}

/// One operation: path parameter rules, the common error answers, the security requirement.
fn operation(path: &str, op: &mut Map<String, Value>) {
    let open = path == "/healthz";
    if open {
        // Liveness needs no token.
        op.insert("security".into(), json!([]));
    }
    let mut has_input = op.contains_key("requestBody");
    if let Some(params) = op.get_mut("parameters").and_then(Value::as_array_mut) {
        has_input |= !params.is_empty();
        for p in params.iter_mut() {
            path_parameter(p);
        }
    }
    let has_body = op.contains_key("requestBody");
    let responses = op
        .entry("responses")
        .or_insert_with(|| json!({}))
        .as_object_mut()
        .expect("responses is an object");
    let mut add = |status: &str, description: &str| {
        responses
            .entry(status.to_owned())
            .or_insert_with(|| error_response(description));
    };
    if has_input {
        add(
            "400",
            "Bad path id, query parameter, content type or body; `field` names it",
        );
    }
    if !open {
        add(
            "401",
            "No bearer token, or an unknown or revoked one (`WWW-Authenticate: Bearer`)",
        );
        add(
            "429",
            "Over the token's rate limit (`Retry-After` in seconds)",
        );
    }
    add(
        "403",
        "The token's role does not allow this operation, or a foreign `Host` or `Origin`",
    );
    add("408", "The request or its body was not complete in time");
    if has_body {
        add("413", "The body is over the configured limit");
    }
    add(
        "500",
        "Internal error (the cause is logged, never sent); the database unreachable",
    );
}

/// The server's rules for path segments: ids are positive `i64` (`parse_id`), fleet ids follow
/// [`FLEET_ID_PATTERN`].
fn path_parameter(p: &mut Value) {
    if p["in"] != "path" {
        return;
    }
    let name = p["name"].as_str().unwrap_or("").to_owned();
    let Some(schema) = p.get_mut("schema").and_then(Value::as_object_mut) else {
        return;
    };
    if name == "fleet_id" {
        schema.insert("type".into(), json!("string"));
        schema.insert("pattern".into(), json!(FLEET_ID_PATTERN));
    } else if name.ends_with("_id") && schema.get("type") == Some(&json!("integer")) {
        schema.insert("format".into(), json!("int64"));
        schema.insert("minimum".into(), json!(1));
    }
}

/// Unsigned integers get their real range: utoipa writes `u8`/`u16`/`u32` as `int32` with
/// `minimum: 0` and `u64`/`usize` as `int64`/no format with `minimum: 0`. The only unsigned
/// types under 32 bits in the API are annotated with their own `maximum`, which is kept.
fn integers(v: &mut Value) {
    match v {
        Value::Object(o) => {
            let is_integer = match o.get("type") {
                Some(Value::String(t)) => t == "integer",
                Some(Value::Array(ts)) => ts.iter().any(|t| t == "integer"),
                _ => false,
            };
            let unsigned = o
                .get("minimum")
                .and_then(Value::as_f64)
                .is_some_and(|m| m >= 0.0);
            if is_integer && unsigned && !o.contains_key("maximum") {
                match o.get("format").and_then(Value::as_str) {
                    Some("int32") => {
                        o.insert("format".into(), json!("int64"));
                        o.insert("maximum".into(), json!(u32::MAX));
                    }
                    Some("int64") | None => {
                        o.remove("format");
                        o.insert("maximum".into(), json!(u64::MAX));
                    }
                    Some(_) => {}
                }
            }
            for x in o.values_mut() {
                integers(x);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(integers),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsigned_integers_get_their_range() {
        let mut v = json!({"a": {"type": "integer", "format": "int32", "minimum": 0},
            "b": {"type": ["integer", "null"], "format": "int64", "minimum": 0},
            "c": {"type": "integer", "minimum": 100, "maximum": 1000, "format": "int32"},
            "d": {"type": "integer", "format": "int64"}});
        integers(&mut v);
        assert_eq!(v["a"]["maximum"], json!(4_294_967_295u64));
        assert_eq!(v["a"]["format"], "int64");
        assert_eq!(v["b"]["maximum"], json!(u64::MAX));
        assert!(v["b"].get("format").is_none());
        assert_eq!(v["c"]["maximum"], json!(1000));
        assert!(v["d"].get("maximum").is_none());
    }
}
