//! The quadcopter of Sect. 5 through the service (issue 9), on a real server: the vehicle
//! document of `examples/quadcopter_vehicle.json`, hover flights 0..=39 of
//! `examples/quadcopter_scenario.json` (flights 0..=19 as REST CSV, 20..=39 as a gRPC stream),
//! the per-flight pipeline on upload (force KF, mixer, per-rotor friction EKF, max thrust),
//! the per-rotor estimates, a vehicle prognosis job (naive Bayes FPT + eq-23 RPF per rotor,
//! the vehicle from the four rotors), and its RUL over both transports, against the scenario's
//! truth: rotor 4's true EOL inside its 90 % interval, rotors 1-3 healthy, the vehicle's true
//! EOL inside its interval.

mod service_common;

use motor_phm::core::vehicle::{VehicleScenario, simulate_flight, vehicle_truth};
use motor_phm::grpc::systems::pb;
use serde_json::{Value, json};
use service_common::*;
use std::time::{Duration, Instant};

type SystemsClient = pb::systems_service_client::SystemsServiceClient<tonic::transport::Channel>;

fn example(name: &str) -> String {
    std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples")
            .join(name),
    )
    .unwrap()
}

fn flight_pb(vehicle_id: i64, f: &motor_phm::core::vehicle::HoverFlight) -> pb::HoverFlight {
    let v = |j: usize| f.voltage.iter().map(|u| u[j]).collect();
    pb::HoverFlight {
        vehicle_id,
        flight: f.flight,
        dt: f.dt,
        altitude: f.altitude.clone(),
        roll: f.roll.clone(),
        pitch: f.pitch.clone(),
        yaw: f.yaw.clone(),
        altitude_rate: f.altitude_rate.clone(),
        roll_rate: f.roll_rate.clone(),
        pitch_rate: f.pitch_rate.clone(),
        yaw_rate: f.yaw_rate.clone(),
        v1: v(0),
        v2: v(1),
        v3: v(2),
        v4: v(3),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn quadcopter_flights_rotor_estimates_and_vehicle_prognosis_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let s = VehicleScenario::from_json(&example("quadcopter_scenario.json")).unwrap();
    let truth = vehicle_truth(&s, 1000);
    assert_eq!(truth.rotor_eol, [None, None, None, Some(43)]);
    assert_eq!(truth.vehicle_eol, Some(53));
    let flights: Vec<_> = (0..40).map(|t| simulate_flight(&s, t)).collect();

    // The document as shipped is accepted; a bad one names the field.
    let doc: Value = serde_json::from_str(&example("quadcopter_vehicle.json")).unwrap();
    let (st, v) = h.post("/v1/vehicles", &doc).await;
    assert_eq!(st, 201, "{v}");
    let id = v["vehicle_id"].as_i64().unwrap();
    assert!(
        (v["per_motor_threshold"].as_f64().unwrap() - 0.2133).abs() < 1e-4,
        "{v}"
    );
    let mut bad = doc.clone();
    bad["airframe"]["mass"] = json!(-1.0);
    let (st, b) = h.post("/v1/vehicles", &bad).await;
    assert_error(st, &b, 400, "invalid_input", Some("airframe.mass"));
    let mut bad = doc.clone();
    bad["max_voltage"] = json!(1.0);
    let (st, b) = h.post("/v1/vehicles", &bad).await;
    assert_error(st, &b, 400, "invalid_input", Some("max_voltage"));

    // Too few flights for a prognosis.
    let (st, b) = h
        .post(&format!("/v1/vehicles/{id}/prognoses"), &json!({}))
        .await;
    assert_error(st, &b, 422, "infeasible", None);

    // Flights 0..=19 as CSV over REST.
    let csv = motor_phm::codec::flights::write_flights_csv(&flights[..20]);
    let started = Instant::now();
    let (st, up) = h
        .post_raw(&format!("/v1/vehicles/{id}/flights"), "text/csv", csv)
        .await;
    assert_eq!(st, 201, "{up}");
    assert_eq!(up["created"], 20);
    println!("20 flights over REST CSV in {:?}", started.elapsed());
    // An identical re-upload (JSON, one flight) is a no-op with the stored estimate.
    let one = serde_json::to_value(&flights[5]).unwrap();
    let (st, again) = h.post(&format!("/v1/vehicles/{id}/flights"), &one).await;
    assert_eq!(st, 200, "{again}");
    assert_eq!(again["flights"][0]["created"], false);
    assert_eq!(
        again["flights"][0]["estimate"],
        up["flights"][5]["estimate"]
    );
    // A different log for a stored flight conflicts; a malformed one names the field.
    let mut other = one.clone();
    other["altitude"][0] = json!(1.5);
    let (st, b) = h.post(&format!("/v1/vehicles/{id}/flights"), &other).await;
    assert_error(st, &b, 409, "conflict", Some("flight"));
    let mut short = serde_json::to_value(&flights[20]).unwrap();
    short["roll"].as_array_mut().unwrap().pop();
    let (st, b) = h
        .post(&format!("/v1/vehicles/{id}/flights"), &json!([short]))
        .await;
    assert_error(st, &b, 400, "invalid_input", Some("flights[0].roll"));

    // Flights 20..=39 as a gRPC stream.
    let mut g = SystemsClient::new(h.channel().await)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let msgs: Vec<pb::HoverFlight> = flights[20..].iter().map(|f| flight_pb(id, f)).collect();
    let r = g
        .upload_flights(tokio_stream::iter(msgs))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((r.created, r.unchanged), (20, 0));

    // Per rotor, like a motor's estimates: the stored max thrust is the pipeline's
    // (`core::vehicle::estimate_flight`, bit for bit) and within 5 % of the truth every flight
    // (the 1 % flight-to-flight friction variation and the EKF's error).
    let core_est: Vec<_> = [0usize, 39]
        .iter()
        .map(|&k| motor_phm::core::vehicle::estimate_flight(&s.vehicle, &flights[k]).unwrap())
        .collect();
    for rotor in 1..=4usize {
        let (st, e) = h
            .get(&format!("/v1/vehicles/{id}/rotors/{rotor}/estimates"))
            .await;
        assert_eq!(st, 200, "{e}");
        let items = e["items"].as_array().unwrap();
        assert_eq!(items.len(), 40);
        for it in items {
            let t = it["flight"].as_u64().unwrap() as u32;
            let want = s.true_max_thrust(rotor - 1, t);
            let got = it["max_thrust"].as_f64().unwrap();
            assert!(
                (got - want).abs() < 0.05 * want,
                "rotor {rotor} flight {t}: {got} vs {want}"
            );
            for e in core_est.iter().filter(|e| e.flight == t) {
                assert_eq!(got.to_bits(), e.max_thrust[rotor - 1].to_bits());
            }
        }
    }
    let (st, page) = h
        .get(&format!("/v1/vehicles/{id}/estimates?limit=10&after=35"))
        .await;
    assert_eq!(st, 200, "{page}");
    assert_eq!(page["items"].as_array().unwrap().len(), 4);
    let (st, b) = h
        .get(&format!("/v1/vehicles/{id}/rotors/5/estimates"))
        .await;
    assert_error(st, &b, 400, "invalid_input", Some("rotor"));

    // The prognosis job at flight 39, over REST; watched over gRPC.
    let (st, job) = h
        .post(
            &format!("/v1/vehicles/{id}/prognoses"),
            &json!({"current_flight": 39, "seed": 1}),
        )
        .await;
    assert_eq!(st, 202, "{job}");
    let job_id = job["job_id"].as_i64().unwrap();
    let started = Instant::now();
    let done = loop {
        let j = g
            .get_vehicle_job(pb::GetVehicleJobRequest { job_id })
            .await
            .unwrap()
            .into_inner();
        if j.status == pb::VehicleJobStatus::Succeeded as i32 {
            break j;
        }
        assert_ne!(j.status, pb::VehicleJobStatus::Failed as i32, "{j:?}");
        assert!(started.elapsed() < Duration::from_secs(300), "{j:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    println!("vehicle prognosis job in {:?}", started.elapsed());
    assert!(done.finished_at.is_some());
    let (st, rul) = h.get(&format!("/v1/vehicles/{id}/rul")).await;
    assert_eq!(st, 200, "{rul}");
    let p = &rul["prognosis"];
    assert_eq!(p["current_flight"], 39);
    for r in p["rotors"].as_array().unwrap() {
        let k = r["rotor"].as_u64().unwrap() as usize;
        println!("rotor {k}: {r}");
        if k < 4 {
            assert_eq!(r["healthy"], true, "rotor {k}: {r}");
        } else {
            assert_eq!(r["healthy"], false, "{r}");
            // A `null` upper bound is beyond the 500-flight horizon.
            let (lo, hi) = (
                r["eol"]["lower"].as_u64().unwrap(),
                r["eol"]["upper"].as_u64().unwrap_or(u64::MAX),
            );
            assert!(lo <= 43 && 43 <= hi, "rotor 4 EOL [{lo}, {hi}] vs truth 43");
        }
    }
    let veh = &p["vehicle"]["eol"];
    let (lo, hi) = (
        veh["lower"].as_u64().unwrap(),
        veh["upper"].as_u64().unwrap_or(u64::MAX),
    );
    println!("vehicle EOL: {veh}");
    assert!(lo <= 53 && 53 <= hi, "vehicle EOL [{lo}, {hi}] vs truth 53");
    assert_eq!(p["vehicle"]["critical_member"], "rotor 4");

    let gr = g
        .get_vehicle_rul(pb::GetVehicleRulRequest { vehicle_id: id })
        .await
        .unwrap()
        .into_inner();
    let gp = gr.prognosis.unwrap();
    assert_eq!(gp.rotors.len(), 4);
    assert!(gp.rotors[..3].iter().all(|r| r.healthy));
    let e4 = gp.rotors[3].eol.unwrap();
    assert_eq!(
        e4.lower.map(u64::from),
        p["rotors"][3]["eol"]["lower"].as_u64()
    );
    assert_eq!(gr.last_flight, Some(39));

    // gRPC validation and not-found answers.
    let bad = g
        .start_vehicle_prognosis(pb::StartVehiclePrognosisRequest {
            vehicle_id: id,
            particles: Some(50),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument);
    let missing = g
        .get_vehicle(pb::GetVehicleRequest { vehicle_id: 999 })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), tonic::Code::NotFound);
    let gv = g
        .get_vehicle(pb::GetVehicleRequest { vehicle_id: id })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(gv.name, "parrot-mambo");
    // A vehicle created over gRPC from typed fields.
    let created = g
        .create_vehicle(pb::CreateVehicleRequest { spec: gv.spec })
        .await
        .unwrap()
        .into_inner();
    assert!(created.vehicle_id > id);
    assert!((created.hover_requirement - gv.hover_requirement).abs() < 1e-12);
    h.server.shutdown().await.unwrap();
}

async fn token(db: &std::path::Path, tenant: &str, role: motor_phm::app::auth::Role) -> String {
    let store = motor_phm::store::Store::open(&database_url(db), 1)
        .await
        .unwrap();
    let t = motor_phm::app::auth::create_token(&store, tenant, role, Some("test"))
        .await
        .unwrap();
    store.close().await;
    t.token
}

/// `SystemsService` and the new REST routes apply the one rule table and the tenants: a
/// vehicle and a system belong to their tenant (another tenant's id answers not found), roles
/// are those of the motor operations they mirror, on both transports.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn systems_and_vehicles_are_per_tenant_and_need_the_roles() {
    use motor_phm::app::auth::Role;
    use tonic::metadata::MetadataValue;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("phm.db");
    let mut args = args_for(&db);
    args.insecure_no_auth = false;
    let h = Harness::start(args).await;
    let ingest_a = token(&db, "a", Role::Ingest).await;
    let read_a = token(&db, "a", Role::Read).await;
    let read_b = token(&db, "b", Role::Read).await;
    let doc: Value = serde_json::from_str(&example("quadcopter_vehicle.json")).unwrap();
    let post =
        |t: &str, path: &str, body: &Value| h.http.post(h.url(path)).bearer_auth(t).json(body);
    let (s, v) = h.send(post(&ingest_a, "/v1/vehicles", &doc)).await;
    assert_eq!(s, 201, "{v}");
    let vid = v["vehicle_id"].as_i64().unwrap();
    let (s, b) = h.send(post(&read_a, "/v1/vehicles", &doc)).await;
    assert_error(s, &b, 403, "permission_denied", None);
    let (s, b) = h.send(h.http.get(h.url("/v1/vehicles"))).await;
    assert_error(s, &b, 401, "unauthenticated", None);
    let get = |t: &str, path: &str| h.http.get(h.url(path)).bearer_auth(t);
    let (s, b) = h.send(get(&read_a, &format!("/v1/vehicles/{vid}"))).await;
    assert_eq!(s, 200, "{b}");
    let (s, b) = h.send(get(&read_b, &format!("/v1/vehicles/{vid}"))).await;
    assert_error(s, &b, 404, "not_found", None);
    let (s, b) = h.send(get(&read_b, "/v1/vehicles")).await;
    assert_eq!(s, 200);
    assert!(b["items"].as_array().unwrap().is_empty(), "{b}");
    // A system of tenant a's motor; tenant b cannot see it nor use a's motor.
    let (s, m) = h
        .send(post(&ingest_a, "/v1/motors", &motor_doc(json!({}))))
        .await;
    assert_eq!(s, 201, "{m}");
    let mid = m["motor_id"].as_i64().unwrap();
    let sys = json!({"name": "s", "members": [mid], "criterion": {"kind": "series"}});
    let (s, b) = h.send(post(&ingest_a, "/v1/systems", &sys)).await;
    assert_eq!(s, 201, "{b}");
    let sid = b["system_id"].as_i64().unwrap();
    let ingest_b = token(&db, "b", Role::Ingest).await;
    let (s, b) = h.send(post(&ingest_b, "/v1/systems", &sys)).await;
    assert_error(s, &b, 404, "not_found", None);
    let (s, b) = h.send(get(&read_b, &format!("/v1/systems/{sid}"))).await;
    assert_error(s, &b, 404, "not_found", None);

    // gRPC: the same rules.
    let channel = h.channel().await;
    let client = |t: Option<String>| {
        SystemsClient::with_interceptor(channel.clone(), move |mut req: tonic::Request<()>| {
            if let Some(t) = &t {
                req.metadata_mut().insert(
                    "authorization",
                    MetadataValue::try_from(format!("Bearer {t}")).unwrap(),
                );
            }
            Ok(req)
        })
    };
    let e = client(None)
        .get_vehicle(pb::GetVehicleRequest { vehicle_id: vid })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    let e = client(Some(read_a.clone()))
        .create_system(pb::CreateSystemRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::PermissionDenied);
    let e = client(Some(read_b.clone()))
        .get_vehicle(pb::GetVehicleRequest { vehicle_id: vid })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    let ok = client(Some(read_a.clone()))
        .get_system(pb::GetSystemRequest { system_id: sid })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ok.members, vec![mid]);
    h.server.shutdown().await.unwrap();
}
