//! Degradation of health parameters over cycles: models (eqs 7, 8, 23), fitters (MCMC; SIR,
//! regularized and shifting-kernel particle filters, eqs 15-18) and first-prediction-time
//! detection (naive Bayes, Sect. 5.3.3).
//!
//! The data are the per-cycle health estimates z_k (one value per health parameter of the motor,
//! optionally with the estimator's covariance). Every fitter returns a [`HealthPosterior`]:
//! samples of the *joint* model parameters of all components of one motor, so the correlation
//! between components (through the shared observation-noise covariance) reaches the system
//! prognosis. No I/O; randomness comes from a seed (ChaCha8).

pub mod diagnostics;
pub mod fpt;
pub mod mcmc;
pub mod model;
pub mod particle;

use crate::core::physics::HealthParameter;
use serde::{Deserialize, Serialize};

pub use model::{DegradationModel, DoubleExponential, Exponential, Linear, ModelKind, Prior};

/// One health parameter and the model of its degradation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ComponentModel {
    /// The health parameter.
    pub parameter: HealthParameter,
    /// Its degradation model.
    pub model: ModelKind,
}

impl ComponentModel {
    /// The paper's default model for `parameter` ([`ModelKind::default_for`]).
    pub fn default_for(parameter: HealthParameter) -> Self {
        Self {
            parameter,
            model: ModelKind::default_for(parameter),
        }
    }
}

/// The health estimate of one cycle, in the order of the fit's components.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Cycle index t.
    pub cycle: u32,
    /// Estimated value of each health parameter.
    pub values: Vec<f64>,
    /// The estimator's covariance of `values` (row-major m × m), if known. Fitters use only its
    /// correlation structure (particle filters) or ignore it (MCMC fits the full noise
    /// covariance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Vec<Vec<f64>>>,
}

/// Samples of the joint degradation-model parameters of one motor's components.
///
/// Sample `s` gives every component's absolute parameters, concatenated in `components`
/// order; component `j` of sample `s` is `theta(s, j)`. Serializable, so a fit can be stored and
/// re-used (what-if, re-summaries) without refitting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HealthPosterior {
    /// The components, in the order of the parameter blocks.
    pub components: Vec<ComponentModel>,
    /// First cycle used by the fit (the first prediction time, or the first data cycle).
    pub fit_start: u32,
    /// Last cycle of data the fit saw.
    pub current_cycle: u32,
    /// The samples: each of length Σ_j dim_j.
    pub samples: Vec<Vec<f64>>,
}

impl HealthPosterior {
    /// Offset of component `j`'s block in a sample.
    pub fn offset(&self, j: usize) -> usize {
        self.components[..j]
            .iter()
            .map(|c| c.model.model().dim())
            .sum()
    }

    /// Component `j`'s absolute parameters in sample `s`.
    pub fn theta(&self, s: usize, j: usize) -> &[f64] {
        let o = self.offset(j);
        &self.samples[s][o..o + self.components[j].model.model().dim()]
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True if there is no sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Total parameter dimension of one sample.
    pub fn dim(&self) -> usize {
        self.components.iter().map(|c| c.model.model().dim()).sum()
    }
}

/// Splits observations into per-component series (t, y).
pub(crate) fn series(data: &[Observation], j: usize) -> (Vec<f64>, Vec<f64>) {
    data.iter()
        .map(|o| (f64::from(o.cycle), o.values[j]))
        .unzip()
}

/// Checks that observations are finite, in increasing cycle order and of the right width.
pub(crate) fn check_observations(data: &[Observation], m: usize) -> Result<(), String> {
    for (i, o) in data.iter().enumerate() {
        if o.values.len() != m {
            return Err(format!(
                "observation {i} (cycle {}) has {} values, expected {m}",
                o.cycle,
                o.values.len()
            ));
        }
        if let Some(v) = o.values.iter().find(|v| !v.is_finite()) {
            return Err(format!(
                "observation {i} (cycle {}) has a non-finite value {v}",
                o.cycle
            ));
        }
        if i > 0 && o.cycle <= data[i - 1].cycle {
            return Err(format!(
                "cycles must increase strictly: {} after {}",
                o.cycle,
                data[i - 1].cycle
            ));
        }
    }
    Ok(())
}
