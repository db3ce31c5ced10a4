//! The OpenAPI document at /v1/openapi.json lists exactly the routes the server serves, and
//! Swagger UI is served offline.
//!
//! axum cannot enumerate a router's routes, so the served set is probed: the document's
//! (path, method) pairs are taken from the document the server itself serves; each must reach a
//! handler (neither the method fallback nor the route fallback answers it), and every other
//! method on a documented path, and paths next to the documented ones, must reach a fallback.
//! The fallbacks are recognised by their bodies, learnt from requests that can only reach them.

mod service_common;

use reqwest::Method;
use serde_json::{Value, json};
use service_common::*;
use std::collections::BTreeSet;

/// Methods probed on every documented path (HEAD is answered by GET routes, so it is left out).
const METHODS: [&str; 5] = ["get", "post", "put", "delete", "patch"];

/// Paths that are not routes, next to ones that are.
// (`/`, `/motors/{id}` and `/metrics` are the dashboard pages and the Prometheus scrape, served
// outside the JSON API document.)
const UNDOCUMENTED_PATHS: &[&str] = &[
    "/v1/",
    "/v1",
    "/v1/jobs",
    "/v1/motor",
    "/v1/motors/1/cycle",
    "/v1/motors/1/cycles/0",
    "/v1/motors/1/health",
    "/v1/fleets/f/motors",
    "/v1/fleets/f/rul/extra",
    "/v2/motors",
];

/// A documented path with every `{param}` replaced by `1`.
fn concrete(path: &str) -> String {
    let mut out = String::new();
    let mut in_param = false;
    for ch in path.chars() {
        match ch {
            '{' => in_param = true,
            '}' => {
                in_param = false;
                out.push('1');
            }
            _ if in_param => {}
            _ => out.push(ch),
        }
    }
    out
}

async fn probe(h: &Harness, method: &str, path: &str) -> (u16, Value) {
    let m = Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
    let mut req = h.http.request(m, h.url(path));
    if !matches!(method, "get" | "delete") {
        req = req.header("content-type", "application/json").body("{}");
    }
    // Not `h.send`: a documented page (the dashboard at `/`) answers HTML, not JSON.
    let resp = req.send().await.unwrap();
    let status = resp.status().as_u16();
    let body: Value = serde_json::from_str(&resp.text().await.unwrap()).unwrap_or(Value::Null);
    // A fallback is told by its whole error body; the method fallback's message names the
    // method, which is masked so that one probe stands for every method.
    let message = body["error"]["message"]
        .as_str()
        .unwrap_or("")
        .replace(&method.to_uppercase(), "METHOD");
    (
        status,
        serde_json::json!({"kind": body["error"]["kind"], "field": body["error"]["field"],
            "message": message}),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_matches_the_routes_and_swagger_ui_is_served() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let (s, doc) = h.get("/v1/openapi.json").await;
    assert_eq!(s, 200);
    let documented: BTreeSet<(String, String)> = doc["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(path, ops)| {
            ops.as_object()
                .unwrap()
                .keys()
                .map(move |m| (m.clone(), path.clone()))
        })
        .collect();
    assert!(documented.len() >= 10, "{documented:?}");
    for (m, p) in &documented {
        assert!(METHODS.contains(&m.as_str()), "unprobed method {m} {p}");
    }
    let paths: BTreeSet<&str> = documented.iter().map(|(_, p)| p.as_str()).collect();

    // The two fallbacks, from requests only they can answer: a method no route registers
    // (axum routes standard methods only) on a path that exists, and a path that does not.
    let any_path = concrete(paths.first().unwrap());
    let method_fallback = probe(&h, "probe", &any_path).await;
    let route_fallback = probe(&h, "get", "/no/such/route").await;
    for (status, shape) in [&method_fallback, &route_fallback] {
        assert!((400..500).contains(status), "{status} {shape}");
        assert!(
            shape["kind"].is_string(),
            "a fallback answers the error body: {shape}"
        );
    }

    assert_ne!(
        method_fallback, route_fallback,
        "the two fallbacks must be told apart"
    );

    // Every documented operation reaches a handler (ids that do not exist give a resource
    // error, which is not a fallback's body).
    for (method, path) in &documented {
        let url = concrete(path);
        let got = probe(&h, method, &url).await;
        assert!(
            got != method_fallback && got != route_fallback,
            "documented {method} {path} is not routed: {got:?}"
        );
    }
    // Every other method on a documented path falls to the method fallback: the server serves
    // no undocumented operation there.
    for path in &paths {
        let url = concrete(path);
        for method in METHODS {
            if documented.contains(&(method.to_owned(), (*path).to_owned())) {
                continue;
            }
            let got = probe(&h, method, &url).await;
            assert_eq!(
                got, method_fallback,
                "{method} {path} is served but not documented"
            );
        }
    }
    // Paths near the documented ones are not routes.
    for path in UNDOCUMENTED_PATHS {
        for method in METHODS {
            assert_eq!(
                probe(&h, method, path).await,
                route_fallback,
                "{method} {path} is served but not documented"
            );
        }
    }

    let resp = h.http.get(h.url("/swagger-ui/")).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert!(
        resp.text().await.unwrap().contains("swagger"),
        "Swagger UI page"
    );
    h.server.shutdown().await.unwrap();
}

// ------------------------------------------------------------------ response conformance

/// A small JSON-schema check (the subset utoipa emits for OpenAPI 3.1): `$ref`, `type`
/// (one or a list, `null` included), `properties`/`required`/`additionalProperties`,
/// `items`, `prefixItems` (tuples), `oneOf` (exactly one), `anyOf`, `allOf`, `enum`,
/// `minimum`/`maximum`, `exclusiveMinimum`/`exclusiveMaximum`.
/// Returns the first violation as `path: problem`.
///
/// Stricter than JSON Schema in one way: an object schema that lists `properties` and says
/// nothing about `additionalProperties` must list every field the answer has (across the
/// branches of an `allOf`, which is how `#[serde(flatten)]` is documented), so an
/// undocumented field fails the test.
fn check(doc: &Value, schema: &Value, v: &Value, at: &str) -> Result<(), String> {
    check_in(doc, schema, v, at, true)
}

fn resolve<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => resolve(
            doc,
            &doc["components"]["schemas"][r.rsplit('/').next().unwrap_or("")],
        ),
        None => schema,
    }
}

/// The property names an `allOf` composition documents; `None` if a branch allows any.
fn known_properties(doc: &Value, schema: &Value, out: &mut BTreeSet<String>) -> bool {
    let s = resolve(doc, schema);
    if let Some(all) = s.get("allOf").and_then(Value::as_array) {
        for b in all {
            if !known_properties(doc, b, out) {
                return false;
            }
        }
    }
    if matches!(
        s.get("additionalProperties"),
        Some(Value::Object(_) | Value::Bool(true))
    ) {
        return false;
    }
    if let Some(p) = s.get("properties").and_then(Value::as_object) {
        out.extend(p.keys().cloned());
    }
    true
}

fn check_in(doc: &Value, schema: &Value, v: &Value, at: &str, strict: bool) -> Result<(), String> {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let name = r
            .strip_prefix("#/components/schemas/")
            .ok_or_else(|| format!("{at}: unsupported $ref {r}"))?;
        let target = &doc["components"]["schemas"][name];
        if target.is_null() {
            return Err(format!("{at}: dangling $ref {r}"));
        }
        return check_in(doc, target, v, at, strict);
    }
    if let Some(all) = schema.get("allOf").and_then(Value::as_array) {
        for s in all {
            check_in(doc, s, v, at, false)?;
        }
        let mut known = BTreeSet::new();
        if strict
            && known_properties(doc, schema, &mut known)
            && let Some(obj) = v.as_object()
            && let Some(k) = obj.keys().find(|k| !known.contains(*k))
        {
            return Err(format!("{at}: undocumented field {k:?}"));
        }
    }
    if let Some(any) = schema.get("anyOf").and_then(Value::as_array)
        && !any.iter().any(|s| check_in(doc, s, v, at, strict).is_ok())
    {
        return Err(format!("{at}: matches no anyOf branch: {v}"));
    }
    if let Some(one) = schema.get("oneOf").and_then(Value::as_array) {
        let n = one
            .iter()
            .filter(|s| check_in(doc, s, v, at, strict).is_ok())
            .count();
        if n != 1 {
            let why: Vec<String> = one
                .iter()
                .filter_map(|s| check_in(doc, s, v, at, strict).err())
                .collect();
            return Err(format!(
                "{at}: matches {n} oneOf branches (want 1): {why:?}"
            ));
        }
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array)
        && !e.contains(v)
    {
        return Err(format!("{at}: {v} not in enum {e:?}"));
    }
    if let Some(t) = schema.get("type") {
        let types: Vec<&str> = match t {
            Value::String(s) => vec![s.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => return Err(format!("{at}: bad type {t}")),
        };
        let ok = types.iter().any(|t| match *t {
            "null" => v.is_null(),
            "boolean" => v.is_boolean(),
            "string" => v.is_string(),
            "number" => v.is_number(),
            "integer" => v.is_i64() || v.is_u64(),
            "array" => v.is_array(),
            "object" => v.is_object(),
            _ => false,
        });
        if !ok {
            return Err(format!("{at}: {v} is not of type {types:?}"));
        }
    }
    if let Some(x) = v.as_f64() {
        if let Some(min) = schema.get("minimum").and_then(Value::as_f64)
            && x < min
        {
            return Err(format!("{at}: {x} < minimum {min}"));
        }
        if let Some(max) = schema.get("maximum").and_then(Value::as_f64)
            && x > max
        {
            return Err(format!("{at}: {x} > maximum {max}"));
        }
        if let Some(min) = schema.get("exclusiveMinimum").and_then(Value::as_f64)
            && x <= min
        {
            return Err(format!("{at}: {x} <= exclusive minimum {min}"));
        }
        if let Some(max) = schema.get("exclusiveMaximum").and_then(Value::as_f64)
            && x >= max
        {
            return Err(format!("{at}: {x} >= exclusive maximum {max}"));
        }
    }
    if let Some(obj) = v.as_object() {
        let props = schema.get("properties").and_then(Value::as_object);
        if let Some(req) = schema.get("required").and_then(Value::as_array) {
            for r in req.iter().filter_map(Value::as_str) {
                if !obj.contains_key(r) {
                    return Err(format!("{at}: required field {r:?} missing from {v}"));
                }
            }
        }
        for (k, val) in obj {
            let sub = format!("{at}.{k}");
            match props.and_then(|p| p.get(k)) {
                Some(s) => check(doc, s, val, &sub)?,
                None => match schema.get("additionalProperties") {
                    Some(Value::Bool(false)) => {
                        return Err(format!("{at}: undocumented field {k:?}"));
                    }
                    Some(s @ Value::Object(_)) => check(doc, s, val, &sub)?,
                    // A typed object without this property: the document does not say it.
                    _ if props.is_some() && strict => {
                        return Err(format!("{at}: undocumented field {k:?}"));
                    }
                    _ => {}
                },
            }
        }
    }
    // Tuples: `prefixItems`, then `items` (`false`: nothing more) for the rest.
    let prefix = schema
        .get("prefixItems")
        .and_then(Value::as_array)
        .map_or(&[][..], Vec::as_slice);
    if let Some(arr) = v.as_array() {
        for (i, (s, x)) in prefix.iter().zip(arr).enumerate() {
            check(doc, s, x, &format!("{at}[{i}]"))?;
        }
        match schema.get("items") {
            Some(Value::Bool(false)) if arr.len() > prefix.len() => {
                return Err(format!(
                    "{at}: {} items, the tuple has {}",
                    arr.len(),
                    prefix.len()
                ));
            }
            Some(items @ Value::Object(_)) => {
                for (i, x) in arr.iter().enumerate().skip(prefix.len()) {
                    check(doc, items, x, &format!("{at}[{i}]"))?;
                }
            }
            _ => {}
        }
        if arr.len() < prefix.len() {
            return Err(format!(
                "{at}: {} items, the tuple has {}",
                arr.len(),
                prefix.len()
            ));
        }
    }
    Ok(())
}

/// Every `$ref` in the document resolves.
fn refs_resolve(doc: &Value, v: &Value, at: &str, bad: &mut Vec<String>) {
    match v {
        Value::Object(o) => {
            if let Some(r) = o.get("$ref").and_then(Value::as_str) {
                let ok = r
                    .strip_prefix("#/components/schemas/")
                    .is_some_and(|n| !doc["components"]["schemas"][n].is_null());
                if !ok {
                    bad.push(format!("{at}: {r}"));
                }
            }
            for (k, x) in o {
                refs_resolve(doc, x, &format!("{at}/{k}"), bad);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                refs_resolve(doc, x, &format!("{at}/{i}"), bad);
            }
        }
        _ => {}
    }
}

/// One scripted call: the documented route it exercises and what came back.
struct Call {
    method: &'static str,
    route: &'static str,
    status: u16,
    content_type: String,
    body: Value,
}

struct Client<'a> {
    h: &'a Harness,
    calls: Vec<Call>,
}

impl Client<'_> {
    async fn call(
        &mut self,
        method: &'static str,
        route: &'static str,
        path: &str,
        body: Option<(&str, String)>,
    ) -> (u16, Value) {
        let m = Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
        let mut req = self.h.http.request(m, self.h.url(path));
        if let Some((ct, b)) = body {
            req = req.header("content-type", ct).body(b);
        }
        let resp = req.send().await.unwrap();
        let status = resp.status().as_u16();
        let content_type = resp
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned();
        let text = resp.text().await.unwrap();
        let body = if content_type.starts_with("application/json") {
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}: {text}"))
        } else {
            Value::String(text)
        };
        self.calls.push(Call {
            method,
            route,
            status,
            content_type,
            body: body.clone(),
        });
        (status, body)
    }

    async fn json(
        &mut self,
        method: &'static str,
        route: &'static str,
        path: &str,
        body: Value,
    ) -> (u16, Value) {
        self.call(
            method,
            route,
            path,
            Some(("application/json", body.to_string())),
        )
        .await
    }

    async fn get(&mut self, route: &'static str, path: &str) -> (u16, Value) {
        self.call("get", route, path, None).await
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_matches_its_documented_schema() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let (s, doc) = h.get("/v1/openapi.json").await;
    assert_eq!(s, 200);
    if let Ok(path) = std::env::var("MOTOR_PHM_DUMP_OPENAPI") {
        std::fs::write(path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    }

    // ---- the document itself.
    assert!(
        doc["openapi"]
            .as_str()
            .is_some_and(|v| v.starts_with("3.1")),
        "OpenAPI 3.1: {}",
        doc["openapi"]
    );
    let mut bad = Vec::new();
    refs_resolve(&doc, &doc, "#", &mut bad);
    assert!(bad.is_empty(), "dangling refs: {bad:?}");
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            let responses = op["responses"].as_object().unwrap();
            assert!(
                responses.keys().any(|s| s.starts_with('2')),
                "{method} {path}: no success response"
            );
            for (status, r) in responses {
                assert!(
                    r["description"].as_str().is_some_and(|d| !d.is_empty()),
                    "{method} {path} {status}: no description"
                );
            }
            if let Some(content) = op["requestBody"]["content"].as_object() {
                for (ct, media) in content {
                    let schema = &media["schema"];
                    let example = if media.get("example").is_some() {
                        true
                    } else if let Some(r) = schema["$ref"].as_str() {
                        let name = r.rsplit('/').next().unwrap();
                        let s = &doc["components"]["schemas"][name];
                        s.get("example").is_some() || s.get("examples").is_some()
                    } else {
                        false
                    };
                    assert!(example, "{method} {path}: request body {ct} has no example");
                    // The example itself matches the schema.
                    let ex = media.get("example").cloned().or_else(|| {
                        let name = schema["$ref"].as_str()?.rsplit('/').next()?;
                        doc["components"]["schemas"][name].get("example").cloned()
                    });
                    if ct == "application/json"
                        && let Some(ex) = ex
                    {
                        check(&doc, schema, &ex, "example")
                            .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
                    }
                }
            }
        }
    }
    // The common error answers are on every operation (`http::openapi`), and no unsigned
    // integer is left with the range of an `int32`.
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            let want: &[&str] = if path == "/healthz" {
                &["403", "408", "500"]
            } else {
                &["401", "403", "408", "429", "500"]
            };
            for status in want {
                assert!(
                    op["responses"][*status]["content"]["application/json"].is_object(),
                    "{method} {path}: no {status} ErrorBody"
                );
            }
        }
    }
    fn int32_unsigned(v: &Value, at: &str, bad: &mut Vec<String>) {
        match v {
            Value::Object(o) => {
                if o.get("format") == Some(&json!("int32"))
                    && o.get("minimum") == Some(&json!(0))
                    && o.get("maximum").is_none()
                {
                    bad.push(at.to_owned());
                }
                for (k, x) in o {
                    int32_unsigned(x, &format!("{at}/{k}"), bad);
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    int32_unsigned(x, &format!("{at}/{i}"), bad);
                }
            }
            _ => {}
        }
    }
    let mut narrow = Vec::new();
    int32_unsigned(&doc, "#", &mut narrow);
    assert!(narrow.is_empty(), "u32 documented as int32: {narrow:?}");
    assert_eq!(
        doc["components"]["schemas"]["CycleBody"]["properties"]["cycle"]["maximum"],
        json!(u32::MAX)
    );

    // Enums are enums, units are in the descriptions, required is stated.
    let schemas = &doc["components"]["schemas"];
    let method = &schemas["Method"]["enum"];
    assert_eq!(
        method,
        &serde_json::json!(["mcmc", "pf", "rpf", "skpf"]),
        "{}",
        schemas["Method"]
    );
    assert!(schemas["ReplacementMode"]["enum"].is_array());
    assert!(schemas["HealthParameter"]["enum"].is_array());
    assert!(schemas["RulSource"]["enum"].is_array());
    assert!(
        schemas["CycleBody"]["properties"]["dt"]["description"]
            .as_str()
            .is_some_and(|d| d.contains("(s)")),
        "{}",
        schemas["CycleBody"]
    );
    assert!(
        schemas["MotorParams"]["properties"]["resistance"]["description"]
            .as_str()
            .is_some_and(|d| d.contains('Ω')),
        "{}",
        schemas["MotorParams"]
    );
    for (name, field) in [
        ("PrognosisReport", "system"),
        ("WhatIfResult", "system_eol"),
        ("MaintenancePlan", "services"),
        ("MotorSpec", "model"),
        ("FleetList", "items"),
    ] {
        assert!(
            schemas[name]["required"]
                .as_array()
                .is_some_and(|r| r.contains(&Value::from(field))),
            "{name}.{field} is required: {}",
            schemas[name]
        );
    }

    // ---- a scripted client run over every route, success and error statuses.
    let mut c = Client {
        h: &h,
        calls: Vec::new(),
    };
    let motor = serde_json::from_str::<Value>(MOTOR_JSON).unwrap();
    c.get("/healthz", "/healthz").await;
    let fl = "/v1/fleets/{fleet_id}";
    assert_eq!(
        c.json("put", fl, "/v1/fleets/f1", json!({"labels": {"site": "n"}}))
            .await
            .0,
        200
    );
    assert_eq!(
        c.json("put", fl, "/v1/fleets/f1", json!({"labels": {"": "n"}}))
            .await
            .0,
        400
    );
    assert_eq!(c.get(fl, "/v1/fleets/f1").await.0, 200);
    assert_eq!(c.get(fl, "/v1/fleets/nope").await.0, 404);
    assert_eq!(c.get("/v1/fleets", "/v1/fleets").await.0, 200);
    let mut doc_with = motor.clone();
    doc_with["fleet"] = json!("f1");
    doc_with["labels"] = json!({"axis": "x"});
    let (s, m) = c
        .json("post", "/v1/motors", "/v1/motors", doc_with.clone())
        .await;
    assert_eq!(s, 201, "{m}");
    let id = m["motor_id"].as_i64().unwrap();
    let mut live = motor.clone();
    live["name"] = json!("live");
    live["auto_prognosis"] =
        json!({"method": "rpf", "samples": 500, "report_samples": 100, "seed": 1});
    let (s, lm) = c.json("post", "/v1/motors", "/v1/motors", live).await;
    assert_eq!(s, 201, "{lm}");
    let live_id = lm["motor_id"].as_i64().unwrap();
    assert_eq!(
        c.json("post", "/v1/motors", "/v1/motors", json!({"name": 3}))
            .await
            .0,
        400
    );
    assert_eq!(c.get("/v1/motors", "/v1/motors?limit=1").await.0, 200);
    assert_eq!(c.get("/v1/motors", "/v1/motors?limit=0").await.0, 400);
    let mp = "/v1/motors/{motor_id}";
    assert_eq!(c.get(mp, &format!("/v1/motors/{id}")).await.0, 200);
    assert_eq!(c.get(mp, "/v1/motors/999").await.0, 404);

    let cy = "/v1/motors/{motor_id}/cycles";
    let cycles = case3_cycles(40);
    let path = format!("/v1/motors/{id}/cycles");
    assert_eq!(
        c.json("post", cy, &path, cycle_json(cycles[0].0, &cycles[0].1))
            .await
            .0,
        201
    );
    assert_eq!(
        c.json("post", cy, &path, cycle_json(cycles[0].0, &cycles[0].1))
            .await
            .0,
        200
    );
    let batch: Vec<Value> = cycles[1..5]
        .iter()
        .map(|(k, d)| cycle_json(*k, d))
        .collect();
    assert_eq!(
        c.json("post", cy, &path, Value::Array(batch.clone()))
            .await
            .0,
        201
    );
    assert_eq!(c.json("post", cy, &path, Value::Array(batch)).await.0, 200);
    let csv = motor_phm::codec::csv::write_cycles_csv(cycles[5..].iter().map(|(k, d)| (*k, d)));
    assert_eq!(
        c.call("post", cy, &path, Some(("text/csv", csv))).await.0,
        201
    );
    let mut clash = cycle_json(0, &cycles[1].1);
    clash["cycle"] = json!(0);
    assert_eq!(c.json("post", cy, &path, clash).await.0, 409);
    assert_eq!(
        c.json(
            "post",
            cy,
            &path,
            json!({"cycle": 1, "dt": -1.0, "voltage": [], "current": [], "speed": []})
        )
        .await
        .0,
        400
    );
    assert_eq!(
        c.json(
            "post",
            cy,
            "/v1/motors/999/cycles",
            cycle_json(0, &cycles[0].1)
        )
        .await
        .0,
        404
    );
    // The live motor answers its refreshed RUL with the upload.
    let live_path = format!("/v1/motors/{live_id}/cycles");
    let csv = motor_phm::codec::csv::write_cycles_csv(cycles[..10].iter().map(|(k, d)| (*k, d)));
    let (s, up) = c
        .call("post", cy, &live_path, Some(("text/csv", csv)))
        .await;
    assert_eq!(s, 201, "{up}");
    assert!(up["rul"].is_object(), "{up}");
    let (s, up) = c
        .json("post", cy, &live_path, cycle_json(10, &cycles[10].1))
        .await;
    assert_eq!(s, 201, "{up}");
    assert!(up["rul"].is_object(), "{up}");

    let est = "/v1/motors/{motor_id}/estimates";
    assert_eq!(
        c.get(est, &format!("/v1/motors/{id}/estimates?limit=5"))
            .await
            .0,
        200
    );
    assert_eq!(c.get(est, "/v1/motors/999/estimates").await.0, 404);

    let pr = "/v1/motors/{motor_id}/prognoses";
    let ppath = format!("/v1/motors/{id}/prognoses");
    assert_eq!(
        c.json("post", pr, &ppath, json!({"method": "magic"}))
            .await
            .0,
        400
    );
    assert_eq!(
        c.json("post", pr, "/v1/motors/999/prognoses", json!({}))
            .await
            .0,
        404
    );
    let (s, empty) = c
        .json("post", "/v1/motors", "/v1/motors", {
            let mut d = motor.clone();
            d["name"] = json!("empty");
            d
        })
        .await;
    assert_eq!(s, 201);
    let empty_id = empty["motor_id"].as_i64().unwrap();
    assert_eq!(
        c.json(
            "post",
            pr,
            &format!("/v1/motors/{empty_id}/prognoses"),
            json!({})
        )
        .await
        .0,
        422
    );
    let wi = "/v1/motors/{motor_id}/what-if";
    assert_eq!(
        c.json(
            "post",
            wi,
            &format!("/v1/motors/{id}/what-if"),
            json!({"replace": ["load_torque"]})
        )
        .await
        .0,
        422
    );
    let (s, job) = c
        .json(
            "post",
            pr,
            &ppath,
            json!({"method": "pf", "samples": 500, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job_id = job["job_id"].as_i64().unwrap();
    h.wait_job(job_id, std::time::Duration::from_secs(120))
        .await;
    let jp = "/v1/jobs/{job_id}";
    assert_eq!(c.get(jp, &format!("/v1/jobs/{job_id}")).await.0, 200);
    assert_eq!(c.get(jp, "/v1/jobs/999").await.0, 404);
    assert_eq!(c.get(pr, &ppath).await.0, 200);
    assert_eq!(c.get(pr, "/v1/motors/999/prognoses").await.0, 404);
    let cj = "/v1/jobs/{job_id}/cancel";
    assert_eq!(
        c.json("post", cj, &format!("/v1/jobs/{job_id}/cancel"), json!({}))
            .await
            .0,
        409
    );
    assert_eq!(
        c.json("post", cj, "/v1/jobs/999/cancel", json!({})).await.0,
        404
    );
    // A job cancelled while queued or running answers 200 with the job.
    let (s, big) = c
        .json(
            "post",
            pr,
            &ppath,
            json!({"method": "mcmc", "samples": 100000, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{big}");
    let big_id = big["job_id"].as_i64().unwrap();
    assert_eq!(
        c.json("post", cj, &format!("/v1/jobs/{big_id}/cancel"), json!({}))
            .await
            .0,
        200
    );
    h.wait_job(big_id, std::time::Duration::from_secs(120))
        .await;
    let ev = "/v1/jobs/{job_id}/events";
    assert_eq!(c.get(ev, &format!("/v1/jobs/{job_id}/events")).await.0, 200);
    assert_eq!(c.get(ev, "/v1/jobs/999/events").await.0, 404);

    let rp = "/v1/motors/{motor_id}/rul";
    assert_eq!(c.get(rp, &format!("/v1/motors/{id}/rul")).await.0, 200);
    assert_eq!(
        c.get(rp, &format!("/v1/motors/{empty_id}/rul")).await.0,
        422
    );
    assert_eq!(c.get(rp, "/v1/motors/999999/rul").await.0, 404);
    assert_eq!(c.get("/v1/rul", "/v1/rul").await.0, 200);
    assert_eq!(c.get("/v1/rul", "/v1/rul?view=full").await.0, 200);
    assert_eq!(c.get("/v1/rul", "/v1/rul?view=nope").await.0, 400);
    let fr = "/v1/fleets/{fleet_id}/rul";
    assert_eq!(c.get(fr, "/v1/fleets/f1/rul").await.0, 200);
    assert_eq!(c.get(fr, "/v1/fleets/f1/rul?view=full").await.0, 200);
    assert_eq!(c.get(fr, "/v1/fleets/nope/rul").await.0, 404);
    assert_eq!(
        c.json(
            "post",
            wi,
            &format!("/v1/motors/{id}/what-if"),
            json!({"replace": ["load_torque"], "mode": "restart"})
        )
        .await
        .0,
        200
    );
    assert_eq!(
        c.json(
            "post",
            wi,
            &format!("/v1/motors/{id}/what-if"),
            json!({"replace": ["magnet"]})
        )
        .await
        .0,
        400
    );
    assert_eq!(
        c.json(
            "post",
            wi,
            "/v1/motors/999/what-if",
            json!({"replace": ["load_torque"]})
        )
        .await
        .0,
        404
    );
    let mpn = "/v1/fleets/{fleet_id}/maintenance-plan";
    let plan = json!({"horizon": 400, "window": 100, "capacity": 1, "risk_tolerance": 0.05});
    assert_eq!(
        c.json("post", mpn, "/v1/fleets/f1/maintenance-plan", plan.clone())
            .await
            .0,
        200
    );
    assert_eq!(
        c.json("post", mpn, "/v1/fleets/nope/maintenance-plan", plan)
            .await
            .0,
        404
    );
    assert_eq!(
        c.json(
            "post",
            mpn,
            "/v1/fleets/f1/maintenance-plan",
            json!({"horizon": 0, "capacity": 1, "risk_tolerance": 0.05})
        )
        .await
        .0,
        400
    );
    let pl = "/v1/motors/{motor_id}/plots/{file}";
    assert_eq!(
        c.get(pl, &format!("/v1/motors/{id}/plots/health.svg"))
            .await
            .0,
        200
    );
    assert_eq!(
        c.get(pl, &format!("/v1/motors/{id}/plots/nope.svg"))
            .await
            .0,
        400
    );
    assert_eq!(c.get(pl, "/v1/motors/999/plots/health.svg").await.0, 404);
    assert_eq!(
        c.get(pl, &format!("/v1/motors/{empty_id}/plots/health.svg"))
            .await
            .0,
        422
    );
    let rh = "/v1/motors/{motor_id}/rul/history";
    assert_eq!(
        c.get(rh, &format!("/v1/motors/{id}/rul/history")).await.0,
        200
    );
    assert_eq!(c.get(rh, "/v1/motors/999/rul/history").await.0, 404);
    let rt = "/v1/motors/{motor_id}/retire";
    assert_eq!(
        c.json(
            "post",
            rt,
            &format!("/v1/motors/{empty_id}/retire"),
            json!({})
        )
        .await
        .0,
        200
    );
    assert_eq!(
        c.json(
            "post",
            rt,
            &format!("/v1/motors/{empty_id}/retire"),
            json!({})
        )
        .await
        .0,
        409
    );
    assert_eq!(
        c.json("post", rt, "/v1/motors/999/retire", json!({}))
            .await
            .0,
        404
    );
    // A body-less POST takes `{}` or nothing, not another document.
    for body in [json!([]), json!({"reason": "worn"}), json!("x")] {
        assert_eq!(
            c.json("post", rt, &format!("/v1/motors/{id}/retire"), body)
                .await
                .0,
            400
        );
    }
    // Nor does any other object body take an array (serde's structs would: schemathesis
    // found `PUT /v1/fleets/{id}` with `[]` answering 200).
    let fp = "/v1/fleets/{fleet_id}";
    assert_eq!(c.json("put", fp, "/v1/fleets/arr", json!([])).await.0, 400);

    // ---- systems of motors, the figure data, vehicles and their flights.
    let sy = "/v1/systems";
    let (s, sys) = c
        .json(
            "post",
            sy,
            sy,
            json!({"name": "pair", "members": [id], "criterion": {"kind": "series"}}),
        )
        .await;
    assert_eq!(s, 201, "{sys}");
    let sys_id = sys["system_id"].as_i64().unwrap();
    assert_eq!(
        c.json(
            "post",
            sy,
            sy,
            json!({"name": "k", "members": [id], "criterion": {"kind": "k_of_n", "k": 2}})
        )
        .await
        .0,
        400
    );
    assert_eq!(
        c.json(
            "post",
            sy,
            sy,
            json!({"name": "x", "members": [999], "criterion": {"kind": "series"}})
        )
        .await
        .0,
        404
    );
    assert_eq!(c.get(sy, "/v1/systems?limit=1").await.0, 200);
    assert_eq!(c.get(sy, "/v1/systems?limit=0").await.0, 400);
    let sg = "/v1/systems/{system_id}";
    assert_eq!(c.get(sg, &format!("/v1/systems/{sys_id}")).await.0, 200);
    assert_eq!(c.get(sg, "/v1/systems/999").await.0, 404);
    let sr = "/v1/systems/{system_id}/rul";
    let (s, srul) = c
        .get(
            sr,
            &format!("/v1/systems/{sys_id}/rul?samples=200&horizon=2000"),
        )
        .await;
    assert_eq!(s, 200, "{srul}");
    assert_eq!(
        c.get(sr, &format!("/v1/systems/{sys_id}/rul?interval=1"))
            .await
            .0,
        400
    );
    assert_eq!(c.get(sr, "/v1/systems/999/rul").await.0, 404);
    let (s, nofit) = c
        .json("post", "/v1/motors", "/v1/motors", {
            let mut d = motor.clone();
            d["name"] = json!("nofit");
            d
        })
        .await;
    assert_eq!(s, 201, "{nofit}");
    let (s, unfitted) = c
        .json(
            "post",
            sy,
            sy,
            json!({"name": "unfitted", "members": [nofit["motor_id"]], "criterion": {"kind": "series"}}),
        )
        .await;
    assert_eq!(s, 201, "{unfitted}");
    assert_eq!(
        c.get(sr, &format!("/v1/systems/{}/rul", unfitted["system_id"]))
            .await
            .0,
        422
    );
    let sp = "/v1/systems/maintenance-plan";
    assert_eq!(
        c.json(
            "post",
            sp,
            sp,
            json!({"systems": [sys_id], "horizon": 400, "window": 100, "capacity": 1, "risk_tolerance": 0.05})
        )
        .await
        .0,
        200
    );
    assert_eq!(
        c.json(
            "post",
            sp,
            sp,
            json!({"horizon": 0, "capacity": 1, "risk_tolerance": 0.05})
        )
        .await
        .0,
        400
    );
    let ch = "/v1/motors/{motor_id}/cycles/{cycle}/characteristic";
    assert_eq!(
        c.get(ch, &format!("/v1/motors/{id}/cycles/3/characteristic"))
            .await
            .0,
        200
    );
    assert_eq!(
        c.get(ch, &format!("/v1/motors/{id}/cycles/9999/characteristic"))
            .await
            .0,
        404
    );
    let dt = "/v1/jobs/{job_id}/decision";
    assert_eq!(
        c.get(dt, &format!("/v1/jobs/{job_id}/decision")).await.0,
        200
    );
    assert_eq!(c.get(dt, "/v1/jobs/999/decision").await.0, 404);

    let vh = "/v1/vehicles";
    let vdoc: Value =
        serde_json::from_str(include_str!("../examples/quadcopter_vehicle.json")).unwrap();
    let (s, veh) = c.json("post", vh, vh, vdoc.clone()).await;
    assert_eq!(s, 201, "{veh}");
    let vid = veh["vehicle_id"].as_i64().unwrap();
    let mut bad = vdoc.clone();
    bad["airframe"]["mass"] = json!(-1.0);
    assert_eq!(c.json("post", vh, vh, bad).await.0, 400);
    assert_eq!(c.get(vh, "/v1/vehicles?limit=5").await.0, 200);
    let vg = "/v1/vehicles/{vehicle_id}";
    assert_eq!(c.get(vg, &format!("/v1/vehicles/{vid}")).await.0, 200);
    assert_eq!(c.get(vg, "/v1/vehicles/999").await.0, 404);
    let vp = "/v1/vehicles/{vehicle_id}/prognoses";
    let vpath = format!("/v1/vehicles/{vid}/prognoses");
    assert_eq!(c.json("post", vp, &vpath, json!({})).await.0, 422);
    let scenario = motor_phm::core::vehicle::VehicleScenario::from_json(include_str!(
        "../examples/quadcopter_scenario.json"
    ))
    .unwrap();
    let flights: Vec<_> = (0..14)
        .map(|t| motor_phm::core::vehicle::simulate_flight(&scenario, t))
        .collect();
    let fl = "/v1/vehicles/{vehicle_id}/flights";
    let fpath = format!("/v1/vehicles/{vid}/flights");
    let csv = motor_phm::codec::flights::write_flights_csv(&flights[..12]);
    let (s, up) = c.call("post", fl, &fpath, Some(("text/csv", csv))).await;
    assert_eq!(s, 201, "{up}");
    let one = serde_json::to_value(&flights[12]).unwrap();
    assert_eq!(c.json("post", fl, &fpath, one.clone()).await.0, 201);
    assert_eq!(c.json("post", fl, &fpath, one.clone()).await.0, 200);
    assert_eq!(
        c.json(
            "post",
            fl,
            &fpath,
            json!([serde_json::to_value(&flights[13]).unwrap()])
        )
        .await
        .0,
        201
    );
    let mut other = one.clone();
    other["altitude"][0] = json!(1.5);
    assert_eq!(c.json("post", fl, &fpath, other).await.0, 409);
    let mut short = one.clone();
    short["roll"].as_array_mut().unwrap().pop();
    assert_eq!(c.json("post", fl, &fpath, short).await.0, 400);
    assert_eq!(
        c.json("post", fl, "/v1/vehicles/999/flights", one).await.0,
        404
    );
    let ve = "/v1/vehicles/{vehicle_id}/estimates";
    assert_eq!(
        c.get(ve, &format!("/v1/vehicles/{vid}/estimates?limit=5&after=2"))
            .await
            .0,
        200
    );
    assert_eq!(c.get(ve, "/v1/vehicles/999/estimates").await.0, 404);
    let ro = "/v1/vehicles/{vehicle_id}/rotors/{rotor}/estimates";
    assert_eq!(
        c.get(ro, &format!("/v1/vehicles/{vid}/rotors/4/estimates"))
            .await
            .0,
        200
    );
    assert_eq!(
        c.get(ro, &format!("/v1/vehicles/{vid}/rotors/5/estimates"))
            .await
            .0,
        400
    );
    let vr = "/v1/vehicles/{vehicle_id}/rul";
    assert_eq!(c.get(vr, &format!("/v1/vehicles/{vid}/rul")).await.0, 422);
    assert_eq!(
        c.json("post", vp, &vpath, json!({"particles": 5})).await.0,
        400
    );
    let (s, vjob) = c
        .json(
            "post",
            vp,
            &vpath,
            json!({"particles": 200, "horizon": 200, "seed": 1}),
        )
        .await;
    assert_eq!(s, 202, "{vjob}");
    let vjob_id = vjob["job_id"].as_i64().unwrap();
    let vj = "/v1/vehicle-jobs/{job_id}";
    let started = std::time::Instant::now();
    loop {
        let (s, j) = c.get(vj, &format!("/v1/vehicle-jobs/{vjob_id}")).await;
        assert_eq!(s, 200, "{j}");
        match j["status"].as_str().unwrap() {
            "succeeded" => break,
            "failed" | "cancelled" => panic!("vehicle job: {j}"),
            _ => {}
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(300),
            "{j}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
    assert_eq!(c.get(vj, "/v1/vehicle-jobs/999").await.0, 404);
    assert_eq!(c.get(vr, &format!("/v1/vehicles/{vid}/rul")).await.0, 200);

    // ---- every answer against the schema of its route and status.
    let mut problems = Vec::new();
    let mut covered = BTreeSet::new();
    for call in &c.calls {
        covered.insert((call.method, call.route));
        let op = &doc["paths"][call.route][call.method];
        assert!(
            op.is_object(),
            "{} {} is not documented",
            call.method,
            call.route
        );
        let resp = &op["responses"][call.status.to_string()];
        if !resp.is_object() {
            problems.push(format!(
                "{} {} answered {} (undocumented status): {}",
                call.method, call.route, call.status, call.body
            ));
            continue;
        }
        let mime = call
            .content_type
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_owned();
        let Some(media) = resp["content"].get(&mime) else {
            problems.push(format!(
                "{} {} {}: content type {mime} not documented ({})",
                call.method, call.route, call.status, resp["content"]
            ));
            continue;
        };
        if mime == "application/json"
            && let Err(e) = check(&doc, &media["schema"], &call.body, "$")
        {
            problems.push(format!(
                "{} {} {}: {e}",
                call.method, call.route, call.status
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "answers that disagree with the document:\n{}",
        problems.join("\n")
    );
    // Every documented operation was exercised, systems and vehicles included.
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for method in ops.as_object().unwrap().keys() {
            assert!(
                covered.iter().any(|(m, r)| m == method && r == path),
                "{method} {path} is not exercised by the scripted run"
            );
        }
    }
    h.server.shutdown().await.unwrap();
}

#[test]
fn the_schema_check_catches_wrong_answers() {
    let doc = json!({"components": {"schemas": {
        "I": {"type": "object", "properties": {"median": {"type": ["integer", "null"], "minimum": 0}},
              "required": ["median"]},
        "W": {"allOf": [{"$ref": "#/components/schemas/I"},
                        {"type": "object", "properties": {"created": {"type": "boolean"}}}]},
        "E": {"type": "string", "enum": ["a", "b"]},
        "U": {"oneOf": [{"$ref": "#/components/schemas/I"}, {"type": "array", "items": {"$ref": "#/components/schemas/E"}}]}
    }}});
    let r = |n: &str| json!({"$ref": format!("#/components/schemas/{n}")});
    assert!(check(&doc, &r("I"), &json!({"median": null}), "$").is_ok());
    assert!(check(&doc, &r("I"), &json!({"median": 3}), "$").is_ok());
    assert!(check(&doc, &r("I"), &json!({"median": 3.5}), "$").is_err());
    assert!(check(&doc, &r("I"), &json!({"median": -1}), "$").is_err());
    assert!(check(&doc, &r("I"), &json!({}), "$").is_err());
    assert!(check(&doc, &r("I"), &json!({"median": 1, "extra": 1}), "$").is_err());
    assert!(check(&doc, &r("W"), &json!({"median": 1, "created": true}), "$").is_ok());
    assert!(check(&doc, &r("W"), &json!({"median": 1, "created": 1}), "$").is_err());
    assert!(check(&doc, &r("W"), &json!({"median": 1, "extra": 1}), "$").is_err());
    assert!(check(&doc, &r("U"), &json!(["a", "b"]), "$").is_ok());
    assert!(check(&doc, &r("U"), &json!(["c"]), "$").is_err());
    assert!(check(&doc, &r("U"), &json!("a"), "$").is_err());
    assert!(check(&doc, &r("Nope"), &json!(1), "$").is_err());
    let pair = json!({"type": "array", "prefixItems": [{"type": "integer"}, {"type": "number"}], "items": false});
    assert!(check(&doc, &pair, &json!([1, 0.5]), "$").is_ok());
    assert!(check(&doc, &pair, &json!([1, 0.5, 2]), "$").is_err());
    assert!(check(&doc, &pair, &json!([0.5, 1]), "$").is_err());
    assert!(check(&doc, &pair, &json!([1]), "$").is_err());
    let open = json!({"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 1});
    assert!(check(&doc, &open, &json!(0.5), "$").is_ok());
    assert!(check(&doc, &open, &json!(1), "$").is_err());
}
