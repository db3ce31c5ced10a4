//! Text formats shared by the CLI and the service, below `app` and the transports.
//!
//! Pure text in, domain types out (and back): no I/O, no transport, no storage. `app`, `cli`,
//! `http` and `grpc` use it; it uses none of them (`tests/architecture.rs` checks it).

pub mod csv;
pub mod cycle_json;
pub mod flights;
pub mod json;
