//! motor-phm: prognostics and health management of DC electric motors.
//!
//! The method is the systems approach of Kim et al. (Kalman filter-based PHM of electric
//! motors): an EKF estimates the health parameters h of each motor from every uploaded cycle,
//! a degradation model is fitted to the history of h (MCMC or particle filters), and the
//! fitted futures are pushed through the motor physics to the system performance S, whose
//! crossing of the failure threshold gives the end of life (EOL) and remaining useful life (RUL).
//!
//! # Layout
//! - [`core`]: pure numerics (physics, estimation, degradation, prognosis, metrics). No I/O,
//!   no async, no storage, no transport: a test fails if it reaches for tokio, sqlx, axum or tonic.
//! - [`codec`]: text formats shared by the CLI and the service (the cycles CSV).
//! - [`store`]: SQLite persistence (sqlx); returns plain domain records.
//! - [`app`]: the use cases shared by both transports, the durable job runner, `AppError`.
//! - [`http`]: the axum REST adapter (`/v1`, OpenAPI, Swagger UI, `/healthz`).
//! - [`grpc`]: the tonic adapter (`motor_phm.v1.MotorPhm`, health, reflection).
//! - [`plots`]: the paper's figures as SVG charts (plotters), pure functions of core types.
//! - [`server`]: configuration, startup of both listeners, graceful shutdown.
//!
//! Dependencies point one way: `http`/`grpc`/`cli` → `app` → (`store`, `codec`, `core`).
//!
//! # Notation
//! | symbol | name in the API | meaning |
//! |---|---|---|
//! | ω | `speed` | angular velocity (rad/s) |
//! | i | `current` | armature current (A) |
//! | V | `voltage` | input voltage (V) |
//! | k_T | `torque_constant` | electromechanical coupling (N·m/A) |
//! | T_L | `load_torque` | load torque (N·m) |
//! | b | `friction` | viscous friction (N·m·s/rad) |
//! | x | `state` | filter state [ω, i, h…] |
//! | P, Q, R | `covariance`, `process_noise`, `measurement_noise` | filter covariances |
//! | h | `health` | health parameters, a subset of {k_T, T_L, b} |
//! | S | `performance` | system performance of one cycle, S = sys(x) |

pub mod app;
pub mod cli;
pub mod codec;
pub mod core;
pub mod grpc;
pub mod http;
pub mod plots;
pub mod server;
pub mod store;
