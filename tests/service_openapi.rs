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
use serde_json::Value;
use service_common::*;
use std::collections::BTreeSet;

/// Methods probed on every documented path (HEAD is answered by GET routes, so it is left out).
const METHODS: [&str; 5] = ["get", "post", "put", "delete", "patch"];

/// Paths that are not routes, next to ones that are.
const UNDOCUMENTED_PATHS: &[&str] = &[
    "/",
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
    h.send(req).await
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
    for (status, body) in [&method_fallback, &route_fallback] {
        assert!((400..500).contains(status), "{status} {body}");
        assert_error(
            *status,
            body,
            *status,
            body["error"]["kind"].as_str().unwrap(),
            None,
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
