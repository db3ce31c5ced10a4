//! Server reflection through both protocol versions: v1, and v1alpha (the only one Python's
//! grpcio reflection client speaks). Each lists the services and resolves the MotorPhm
//! service to a descriptor that names its typed messages and imports the well-known
//! Timestamp (which the server must serve too, or a client cannot decode the schema).

mod service_common;

use prost::Message;
use service_common::*;
use tokio_stream::StreamExt;

const SERVICE: &str = "motor_phm.v1.MotorPhm";

/// What both versions must answer, as (services listed, file descriptors of the symbol,
/// file descriptors of its imported file).
struct Answers {
    services: Vec<String>,
    files: Vec<prost_types::FileDescriptorProto>,
    timestamp: Vec<prost_types::FileDescriptorProto>,
}

fn check(a: &Answers, version: &str) {
    for s in [SERVICE, "grpc.health.v1.Health"] {
        assert!(
            a.services.iter().any(|n| n == s),
            "{version}: {s} not listed in {:?}",
            a.services
        );
    }
    let f = a
        .files
        .iter()
        .find(|f| f.package() == "motor_phm.v1")
        .unwrap_or_else(|| panic!("{version}: no motor_phm.v1 file"));
    let svc = f.service.iter().find(|s| s.name() == "MotorPhm").unwrap();
    let what_if = svc.method.iter().find(|m| m.name() == "WhatIf").unwrap();
    assert_eq!(
        what_if.output_type(),
        ".motor_phm.v1.WhatIfResult",
        "{version}"
    );
    let names: Vec<&str> = f.message_type.iter().map(|m| m.name()).collect();
    for m in [
        "MotorSpec",
        "PrognosisReport",
        "WhatIfResult",
        "FitSummary",
        "CycleInterval",
    ] {
        assert!(names.contains(&m), "{version}: {m} missing from {names:?}");
    }
    // No JSON-in-a-string fields anywhere.
    for m in &f.message_type {
        for field in &m.field {
            assert!(
                !field.name().ends_with("_json"),
                "{version}: {}.{}",
                m.name(),
                field.name()
            );
        }
    }
    assert!(
        f.dependency
            .iter()
            .any(|d| d == "google/protobuf/timestamp.proto"),
        "{version}: {:?}",
        f.dependency
    );
    assert!(
        a.timestamp
            .iter()
            .any(|t| t.message_type.iter().any(|m| m.name() == "Timestamp")),
        "{version}: Timestamp not served"
    );
}

fn decode(files: Vec<Vec<u8>>) -> Vec<prost_types::FileDescriptorProto> {
    files
        .iter()
        .map(|b| prost_types::FileDescriptorProto::decode(b.as_slice()).unwrap())
        .collect()
}

async fn ask_v1(channel: tonic::transport::Channel) -> Answers {
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::{ServerReflectionRequest, ServerReflectionResponse};
    let req = |m| ServerReflectionRequest {
        host: String::new(),
        message_request: Some(m),
    };
    let reqs = vec![
        req(MessageRequest::ListServices(String::new())),
        req(MessageRequest::FileContainingSymbol(SERVICE.into())),
        req(MessageRequest::FileByFilename(
            "google/protobuf/timestamp.proto".into(),
        )),
    ];
    let mut client = ServerReflectionClient::new(channel);
    let out: Vec<ServerReflectionResponse> = client
        .server_reflection_info(tokio_stream::iter(reqs))
        .await
        .unwrap()
        .into_inner()
        .map(Result::unwrap)
        .collect()
        .await;
    let files = |r: &ServerReflectionResponse| match r.message_response.clone() {
        Some(MessageResponse::FileDescriptorResponse(f)) => decode(f.file_descriptor_proto),
        other => panic!("v1: {other:?}"),
    };
    let Some(MessageResponse::ListServicesResponse(list)) = out[0].message_response.clone() else {
        panic!("v1: {:?}", out[0])
    };
    Answers {
        services: list.service.into_iter().map(|s| s.name).collect(),
        files: files(&out[1]),
        timestamp: files(&out[2]),
    }
}

async fn ask_v1alpha(channel: tonic::transport::Channel) -> Answers {
    use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1alpha::{ServerReflectionRequest, ServerReflectionResponse};
    let req = |m| ServerReflectionRequest {
        host: String::new(),
        message_request: Some(m),
    };
    let reqs = vec![
        req(MessageRequest::ListServices(String::new())),
        req(MessageRequest::FileContainingSymbol(SERVICE.into())),
        req(MessageRequest::FileByFilename(
            "google/protobuf/timestamp.proto".into(),
        )),
    ];
    let mut client = ServerReflectionClient::new(channel);
    let out: Vec<ServerReflectionResponse> = client
        .server_reflection_info(tokio_stream::iter(reqs))
        .await
        .unwrap()
        .into_inner()
        .map(Result::unwrap)
        .collect()
        .await;
    let files = |r: &ServerReflectionResponse| match r.message_response.clone() {
        Some(MessageResponse::FileDescriptorResponse(f)) => decode(f.file_descriptor_proto),
        other => panic!("v1alpha: {other:?}"),
    };
    let Some(MessageResponse::ListServicesResponse(list)) = out[0].message_response.clone() else {
        panic!("v1alpha: {:?}", out[0])
    };
    Answers {
        services: list.service.into_iter().map(|s| s.name).collect(),
        files: files(&out[1]),
        timestamp: files(&out[2]),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_v1_and_v1alpha_list_and_describe_the_services() {
    let dir = tempfile::tempdir().unwrap();
    let h = Harness::start(args_for(&dir.path().join("phm.db"))).await;
    let channel = h.channel().await;
    let v1 = ask_v1(channel.clone()).await;
    check(&v1, "v1");
    let v1alpha = ask_v1alpha(channel).await;
    check(&v1alpha, "v1alpha");
    // Each version describes the same MotorPhm file.
    let file = |a: &Answers| {
        a.files
            .iter()
            .find(|f| f.package() == "motor_phm.v1")
            .cloned()
            .unwrap()
    };
    assert_eq!(file(&v1), file(&v1alpha));
    h.server.shutdown().await.unwrap();
}
