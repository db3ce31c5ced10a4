//! The OpenAPI document at /v1/openapi.json lists exactly the routes the server serves, and
//! Swagger UI is served offline.

mod service_common;

use service_common::*;
use std::collections::BTreeSet;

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
    let served: BTreeSet<(String, String)> = motor_phm::http::ROUTES
        .iter()
        .map(|(m, p)| ((*m).to_owned(), (*p).to_owned()))
        .collect();
    assert_eq!(documented, served);

    // Every documented route exists on the server: a request never hits the 404 fallback
    // with kind "not_found" for the route itself (ids that do not exist give a resource 404).
    for (method, path) in &served {
        let concrete = path
            .replace("{motor_id}", "1")
            .replace("{job_id}", "1")
            .replace("{fleet_id}", "f");
        let req = match method.as_str() {
            "get" => h.http.get(h.url(&concrete)),
            "post" => h
                .http
                .post(h.url(&concrete))
                .header("content-type", "application/json")
                .body("{}"),
            "put" => h
                .http
                .put(h.url(&concrete))
                .header("content-type", "application/json")
                .body("{}"),
            other => panic!("unexpected method {other}"),
        };
        let (status, body) = h.send(req).await;
        let msg = body["error"]["message"].as_str().unwrap_or("");
        assert!(
            !msg.contains("route"),
            "{method} {concrete}: {status} {body}"
        );
    }

    let resp = h.http.get(h.url("/swagger-ui/")).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert!(
        resp.text().await.unwrap().contains("swagger"),
        "Swagger UI page"
    );
    h.server.shutdown().await.unwrap();
}
