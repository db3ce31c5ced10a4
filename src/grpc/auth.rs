//! gRPC side of authentication: a tower layer around `MotorPhm` (the health and reflection
//! services are added beside it, unwrapped, so they stay open). It maps the method path to its
//! [`Operation`] through [`METHODS`], checks the `authorization` metadata with
//! [`Authenticator::check`] (the same rules and errors as REST) and hands the [`Principal`] to
//! the method through the request's extensions.

use super::error::status_of;
use crate::app::auth::{Authenticator, Operation, Principal, TENANT_HEADER};
use axum::http::{Request, Response, header};
use std::convert::Infallible;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use tonic::body::Body;
use tonic::server::NamedService;

/// Every method of `motor_phm.v1.MotorPhm` and the operation it runs.
pub const METHODS: &[(&str, Operation)] = &[
    ("PutFleet", Operation::PutFleet),
    ("GetFleet", Operation::GetFleet),
    ("ListFleets", Operation::ListFleets),
    ("CreateMotor", Operation::CreateMotor),
    ("GetMotor", Operation::GetMotor),
    ("ListMotors", Operation::ListMotors),
    ("RetireMotor", Operation::RetireMotor),
    ("UploadCycles", Operation::UploadCycles),
    ("ListEstimates", Operation::ListEstimates),
    ("StartPrognosis", Operation::StartPrognosis),
    ("GetJob", Operation::GetJob),
    ("CancelJob", Operation::CancelJob),
    ("WatchJob", Operation::GetJob),
    ("GetMotorRul", Operation::GetRul),
    ("ListRulHistory", Operation::GetRul),
    ("ListRul", Operation::ListRul),
    ("WhatIf", Operation::WhatIf),
    ("PlanMaintenance", Operation::PlanMaintenance),
];

/// The operation of a method path (`/motor_phm.v1.MotorPhm/GetMotor`).
pub fn operation_of(path: &str) -> Option<Operation> {
    let method = path.rsplit('/').next()?;
    METHODS
        .iter()
        .find(|(m, _)| *m == method)
        .map(|(_, op)| *op)
}

/// `MotorPhm` behind authentication.
#[derive(Clone)]
pub struct Authenticated<S> {
    inner: S,
    auth: Authenticator,
}

impl<S> Authenticated<S> {
    /// Wraps the service.
    pub fn new(inner: S, auth: Authenticator) -> Self {
        Self { inner, auth }
    }
}

impl<S: NamedService> NamedService for Authenticated<S> {
    const NAME: &'static str = S::NAME;
}

impl<S> tower::Service<Request<Body>> for Authenticated<S>
where
    S: tower::Service<Request<Body>, Response = Response<Body>, Error = Infallible>
        + Clone
        + Send
        + 'static,
    S::Future: Send + 'static,
{
    type Response = Response<Body>;
    type Error = Infallible;
    type Future = Pin<Box<dyn Future<Output = Result<Response<Body>, Infallible>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: Request<Body>) -> Self::Future {
        // The ready service answers this call; a fresh clone waits for the next poll_ready.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let auth = self.auth.clone();
        Box::pin(async move {
            // An unknown method goes through: tonic answers UNIMPLEMENTED.
            if let Some(op) = operation_of(req.uri().path()) {
                let value = req
                    .headers()
                    .get(header::AUTHORIZATION)
                    .map(|v| v.to_str().unwrap_or("\u{0}"));
                let tenant = req
                    .headers()
                    .get(TENANT_HEADER)
                    .map(|v| v.to_str().unwrap_or("\u{0}"));
                match auth.check(op, value, tenant).await {
                    Ok(p) => {
                        req.extensions_mut().insert::<Principal>(p);
                    }
                    Err(e) => return Ok(status_of(e).into_http()),
                }
            }
            inner.call(req).await
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn every_method_of_the_service_has_one_operation() {
        let set =
            prost_types::FileDescriptorSet::decode(super::super::pb::FILE_DESCRIPTOR_SET).unwrap();
        let methods: Vec<String> = set
            .file
            .iter()
            .flat_map(|f| &f.service)
            .filter(|s| s.name() == "MotorPhm")
            .flat_map(|s| &s.method)
            .map(|m| m.name().to_owned())
            .collect();
        assert_eq!(methods.len(), METHODS.len(), "{methods:?}");
        for m in &methods {
            assert_eq!(
                METHODS.iter().filter(|(n, _)| n == m).count(),
                1,
                "method {m}"
            );
            assert!(operation_of(&format!("/motor_phm.v1.MotorPhm/{m}")).is_some());
        }
    }
}
