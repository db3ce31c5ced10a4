//! The numerics core: physics, online estimation, degradation fitting, prognosis, metrics.
//!
//! Pure computation. Nothing here does I/O, spawns tasks or knows about storage or transport;
//! randomness is always injected (a seed or an `&mut impl Rng`).

pub mod estimate;
pub mod physics;
pub mod spec;
