//! The numerics core: physics, online estimation, degradation fitting, prognosis, metrics.
//!
//! Pure computation. Nothing here does I/O, spawns tasks or knows about storage or transport;
//! randomness is always injected (a seed or an `&mut impl Rng`).

pub mod characteristic;
pub mod degradation;
pub mod estimate;
pub mod metrics;
pub mod physics;
pub mod prognosis;
pub mod spec;
pub mod system;
pub mod truth;
pub mod uncertain;
pub mod vehicle;
