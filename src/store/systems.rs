//! Systems of motors, vehicles, their hover flights, per-rotor estimates and vehicle prognosis
//! jobs (`migrations/0080_systems_vehicles.sql`). Returns domain types: the criterion, the
//! vehicle document and the flight estimates are parsed here, once.

use super::StoreError;
use super::blob::{decode_f64s, encode_f64s};
use crate::core::system::SystemCriterion;
use crate::core::vehicle::{HoverFlight, VehicleSpec};

/// A stored system.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemRow {
    /// Id.
    pub system_id: i64,
    /// Tenant.
    pub tenant: String,
    /// Name.
    pub name: String,
    /// Failure criterion.
    pub criterion: SystemCriterion,
    /// Member motors, in the given order.
    pub members: Vec<i64>,
    /// Creation time.
    pub created_at: String,
}

/// A stored vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleRow {
    /// Id.
    pub vehicle_id: i64,
    /// Tenant.
    pub tenant: String,
    /// The validated vehicle document.
    pub spec: VehicleSpec,
    /// Creation time.
    pub created_at: String,
}

/// Status of a vehicle prognosis job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VehicleJobStatus {
    /// Waiting.
    Queued,
    /// Running.
    Running,
    /// Finished with a result.
    Succeeded,
    /// Finished with an error.
    Failed,
}

impl VehicleJobStatus {
    /// Stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
        }
    }

    pub(crate) fn parse(s: &str) -> Option<Self> {
        [Self::Queued, Self::Running, Self::Succeeded, Self::Failed]
            .into_iter()
            .find(|x| x.as_str() == s)
    }
}

/// A vehicle prognosis job row (`params` and `result` are the app's documents as JSON text).
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleJobRow {
    /// Id.
    pub vehicle_job_id: i64,
    /// Vehicle.
    pub vehicle_id: i64,
    /// Status.
    pub status: VehicleJobStatus,
    /// Options with the seed fixed (JSON).
    pub params: String,
    /// Result document (JSON), succeeded jobs.
    pub result: Option<String>,
    /// Failure reason.
    pub error: Option<String>,
    /// Claims.
    pub attempts: i64,
    /// Creation time.
    pub created_at: String,
    /// Finish time.
    pub finished_at: Option<String>,
}

pub(crate) fn corrupt(what: &'static str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        what,
        reason: e.to_string(),
    }
}

/// The raw log of a flight as one channel-major blob (12 channels).
pub(crate) fn log_blob(f: &HoverFlight) -> Vec<u8> {
    let mut v = Vec::with_capacity(12 * f.altitude.len());
    for ch in [
        &f.altitude,
        &f.roll,
        &f.pitch,
        &f.yaw,
        &f.altitude_rate,
        &f.roll_rate,
        &f.pitch_rate,
        &f.yaw_rate,
    ] {
        v.extend_from_slice(ch);
    }
    for j in 0..4 {
        v.extend(f.voltage.iter().map(|u| u[j]));
    }
    encode_f64s(&v)
}

/// The flight back from its stored blob.
pub(crate) fn flight_of(
    flight: u32,
    dt: f64,
    n: usize,
    blob: &[u8],
) -> Result<HoverFlight, StoreError> {
    let v = decode_f64s(blob).ok_or_else(|| corrupt("vehicle_flight.log", "length"))?;
    if v.len() != 12 * n {
        return Err(corrupt(
            "vehicle_flight.log",
            format!("{} values for {n} samples", v.len()),
        ));
    }
    let ch = |k: usize| v[k * n..(k + 1) * n].to_vec();
    Ok(HoverFlight {
        flight,
        dt,
        altitude: ch(0),
        roll: ch(1),
        pitch: ch(2),
        yaw: ch(3),
        altitude_rate: ch(4),
        roll_rate: ch(5),
        pitch_rate: ch(6),
        yaw_rate: ch(7),
        voltage: (0..n)
            .map(|i| std::array::from_fn(|j| v[(8 + j) * n + i]))
            .collect(),
    })
}
