//! Particle filters over cycles (eqs 15-18): SIR with systematic resampling, the regularized
//! PF (kernel jitter after resampling, Sect. 5) and the shifting-kernel PF with the anomaly
//! decision function of eq 18 (Sect. 4.3.3).
//!
//! A particle is θ = [x, β, σ] as in the paper: for each component the model's local
//! coordinates anchored at the current cycle (first coordinate the health state x_k, then the
//! rates β), then ln σ of each component. The transition x_k = f(x_{k−1}, β) (eq 15) is the model
//! re-anchored from cycle k−1 to k — for the exponential model exactly eq 17,
//! x_k = exp(β Δt) x_{k−1}; for the linear model x_k = x_{k−1} + α₂ Δt. The measurement (eq 16)
//! is the EKF estimate z_k = x_k + n_k with n_k ~ N(0, Σ), Σ = D R D, D = diag(σ) per particle and
//! R the correlation of the estimator's covariance (identity if none is given), so the filter
//! keeps the correlation between the components of one motor.
//!
//! The whole filter is a serializable value: the service stores it and advances it by one cycle
//! per upload with [`ParticleFilter::step`]. Randomness is ChaCha8 seeded from the filter's seed
//! and the cycle index, so a replay of the same observations gives the same particles.

use super::mcmc::robust_cholesky;
use super::{ComponentModel, HealthPosterior, Observation, Prior};
use nalgebra::DMatrix;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Which particle filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PfKind {
    /// Sampling-importance-resampling with systematic resampling and Gordon, Salmond & Smith's
    /// (1993) roughening: after each resampling every coordinate gets independent Gaussian
    /// jitter of std K·E·N^(−1/d) (E the coordinate's range over the cloud, d the particle
    /// width, K = [`ParticleOptions::roughening`]). With K = 0 it is the textbook filter whose
    /// static parameters are never rejuvenated, so the cloud collapses over many cycles.
    Sir,
    /// Regularized PF: after each resampling every particle is jittered with a Gaussian kernel
    /// of the weighted particle covariance, shrunk toward the mean (Liu & West 2001) so the
    /// jitter does not inflate the posterior variance.
    Regularized,
    /// Shifting-kernel PF: a regularized PF that also computes the decision function d_k of
    /// eq 18; when d_k exceeds the threshold the cycle is flagged as an anomaly and for the next
    /// `shift_cycles` cycles the resampling kernel is shifted: widened on the state and the rates
    /// by the amount that would explain the innovation (see [`ParticleOptions::shift_scale`]), so
    /// the cloud moves to the new degradation trend (after `shift_after` consecutive
    /// anomalies).
    ShiftingKernel,
}

/// Threshold of the SKPF decision function d_k (eq 18).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum DecisionThreshold {
    /// Flag when d_k > this value (nats).
    Absolute(f64),
    /// Flag when d_k exceeds the median of d over the unflagged cycles so far by this many nats
    /// (after 10 cycles of warm-up). Scale-free: d_k itself depends on the units of h.
    AboveBaseline(f64),
}

/// Particle-filter settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticleOptions {
    /// Number of particles (default 10⁴).
    pub particles: usize,
    /// Resample when the effective sample size falls below this fraction of N (default 0.5).
    pub resample_below: f64,
    /// Liu-West discount δ ∈ (0.5, 1] of the regularization kernel (default 0.95): shrinkage
    /// a = (3δ − 1)/(2δ), kernel variance (1 − a²) × particle covariance.
    pub discount: f64,
    /// SKPF decision threshold (default: 4 nats above the baseline).
    pub decision_threshold: DecisionThreshold,
    /// SKPF: size of the shifted kernel (default 1). After an anomaly with excess innovation
    /// e = max(0, |z − predicted mean| − 2σ), every rate coordinate is jittered with std
    /// `shift_scale` × |e| / |∂h(t + shift_cycles)/∂rate| (the rate change that would explain
    /// the innovation over `shift_cycles` cycles) and the state with std `shift_scale` × |e|.
    pub shift_scale: f64,
    /// SKPF: cycles the shifted kernel stays on after an anomaly (default 5).
    pub shift_cycles: u32,
    /// SKPF: consecutive anomalous cycles before the kernel shifts (default 2). Every crossing
    /// is flagged, but a single outlying estimate does not move the cloud.
    pub shift_after: u32,
    /// Relative std of the initial state around the first observation (default 0.01 of the
    /// nominal value).
    pub initial_level_std: f64,
    /// SIR: roughening constant K (default 0.1; Gordon et al. 1993 suggest 0.2, which doubled the
    /// case-3 EOL interval here); 0 disables it (textbook SIR, which collapses).
    pub roughening: f64,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

impl Default for ParticleOptions {
    fn default() -> Self {
        Self {
            particles: 10_000,
            resample_below: 0.5,
            discount: 0.95,
            decision_threshold: DecisionThreshold::AboveBaseline(4.0),
            shift_scale: 1.0,
            shift_cycles: 5,
            shift_after: 2,
            initial_level_std: 0.01,
            roughening: 0.1,
            seed: 1,
        }
    }
}

/// Prior of one component in local coordinates, and of its noise std.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentPrior {
    /// Nominal (healthy) value of the parameter; scales the default priors.
    pub nominal: f64,
    /// Priors of the local coordinates. For anchored models (linear, exponential) the first one,
    /// the state, is replaced by N(first observation, `initial_level_std` × |nominal|) unless
    /// `fixed_level` is set.
    pub local: Vec<Prior>,
    /// Use `local[0]` as given instead of centring the state on the first observation.
    #[serde(default)]
    pub fixed_level: bool,
    /// Prior of σ, the observation-noise std.
    pub noise_std: Prior,
}

impl ComponentPrior {
    /// The model's default prior for a parameter of nominal value `nominal` degrading in
    /// direction `sign`; σ log-uniform on [10⁻⁴, 5·10⁻²] × |nominal|.
    pub fn default_for(component: &ComponentModel, nominal: f64) -> Self {
        let s = nominal.abs().max(1e-12);
        Self {
            nominal,
            local: component
                .model
                .model()
                .default_prior(nominal, component.parameter.degradation_sign()),
            fixed_level: false,
            noise_std: Prior::LogUniform {
                low: 1e-4 * s,
                high: 5e-2 * s,
            },
        }
    }
}

/// One value of the decision function.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DecisionPoint {
    /// Cycle.
    pub cycle: u32,
    /// d_k = −ln(Σ w_i L(z_k | particle i)) (eq 18, with the weights of the predicted cloud;
    /// equal weights give the paper's 1/N).
    pub value: f64,
    /// The threshold in force at that cycle (`None` during the warm-up of
    /// [`DecisionThreshold::AboveBaseline`]).
    pub threshold: Option<f64>,
    /// True if d_k crossed the threshold (SKPF).
    pub anomaly: bool,
}

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// The cycle.
    pub cycle: u32,
    /// The decision function of this cycle.
    pub decision: DecisionPoint,
    /// Effective sample size after the weight update (before resampling).
    pub effective_sample_size: f64,
    /// Whether the cloud was resampled.
    pub resampled: bool,
}

/// Why a particle filter failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PfError {
    /// Bad input.
    #[error("invalid input {field}: {reason}")]
    InvalidInput {
        /// The offending input.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Every particle has zero (or non-finite) likelihood.
    #[error("particle degeneracy at cycle {cycle}: no particle explains the observation")]
    ParticleDegeneracy {
        /// The cycle.
        cycle: u32,
    },
    /// The filter has seen no observation yet.
    #[error("the filter has no particles yet: step it with at least one observation")]
    Empty,
}

/// A particle filter over cycles: settings, prior and the current cloud. Serializable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParticleFilter {
    /// The filter variant.
    pub kind: PfKind,
    /// The components, in observation order.
    pub components: Vec<ComponentModel>,
    /// Priors, one per component.
    pub priors: Vec<ComponentPrior>,
    /// Settings.
    pub options: ParticleOptions,
    /// First cycle seen.
    pub first_cycle: Option<u32>,
    /// Cycle the cloud is anchored at (the last one seen).
    pub current_cycle: Option<u32>,
    /// Particles, row-major N × D (D = Σ dim_j + m).
    pub particles: Vec<f64>,
    /// Normalised log-weights (log Σ exp = 0).
    pub log_weights: Vec<f64>,
    /// The decision function history.
    pub decision: Vec<DecisionPoint>,
    /// Cycles flagged as anomalies (SKPF).
    pub anomalies: Vec<u32>,
    /// Cycles left with the shifted kernel.
    pub shift_remaining: u32,
    /// Per-coordinate std of the shifted kernel (set at the last anomaly).
    pub shift_sd: Vec<f64>,
}

impl ParticleFilter {
    /// A filter with no particles yet; the first [`step`](Self::step) draws them from the prior.
    ///
    /// # Errors
    /// [`PfError::InvalidInput`] for inconsistent components/priors or settings.
    pub fn new(
        kind: PfKind,
        components: Vec<ComponentModel>,
        priors: Vec<ComponentPrior>,
        options: ParticleOptions,
    ) -> Result<Self, PfError> {
        let bad = |field, reason: String| Err(PfError::InvalidInput { field, reason });
        if components.is_empty() || components.len() > 3 {
            return bad(
                "components",
                format!("need 1 to 3, got {}", components.len()),
            );
        }
        if priors.len() != components.len() {
            return bad(
                "priors",
                format!(
                    "{} priors for {} components",
                    priors.len(),
                    components.len()
                ),
            );
        }
        for (c, p) in components.iter().zip(&priors) {
            if p.local.len() != c.model.model().dim() {
                return bad(
                    "priors",
                    format!(
                        "{}: {} priors for {} parameters",
                        c.parameter,
                        p.local.len(),
                        c.model.model().dim()
                    ),
                );
            }
            for pr in p.local.iter().chain(std::iter::once(&p.noise_std)) {
                pr.validate().map_err(|reason| PfError::InvalidInput {
                    field: "priors",
                    reason,
                })?;
            }
        }
        let o = &options;
        if o.particles < 10
            || !(o.resample_below > 0.0 && o.resample_below <= 1.0)
            || !(o.discount > 0.5 && o.discount <= 1.0)
        {
            return bad(
                "options",
                format!(
                    "need particles ≥ 10, resample_below in (0, 1], discount in (0.5, 1]; got {o:?}"
                ),
            );
        }
        if !(o.shift_scale.is_finite() && o.shift_scale > 0.0)
            || o.shift_cycles == 0
            || !(o.initial_level_std.is_finite() && o.initial_level_std > 0.0)
        {
            return bad(
                "options",
                "shift_scale > 0, shift_cycles ≥ 1 and initial_level_std > 0 are required".into(),
            );
        }
        Ok(Self {
            kind,
            components,
            priors,
            options,
            first_cycle: None,
            current_cycle: None,
            particles: Vec::new(),
            log_weights: Vec::new(),
            decision: Vec::new(),
            anomalies: Vec::new(),
            shift_remaining: 0,
            shift_sd: Vec::new(),
        })
    }

    fn m(&self) -> usize {
        self.components.len()
    }

    fn dims(&self) -> Vec<usize> {
        self.components
            .iter()
            .map(|c| c.model.model().dim())
            .collect()
    }

    /// Width D of one particle.
    pub fn width(&self) -> usize {
        self.dims().iter().sum::<usize>() + self.m()
    }

    /// Number of particles in the cloud (0 before the first step).
    pub fn len(&self) -> usize {
        self.log_weights.len()
    }

    /// True before the first step.
    pub fn is_empty(&self) -> bool {
        self.log_weights.is_empty()
    }

    /// Effective sample size 1/Σ w² of the current weights.
    pub fn effective_sample_size(&self) -> f64 {
        1.0 / self
            .log_weights
            .iter()
            .map(|l| (2.0 * l).exp())
            .sum::<f64>()
    }

    fn rng_for(&self, cycle: u32) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.seed);
        rng.set_stream(u64::from(cycle) + 1);
        rng
    }

    fn initialise(&mut self, obs: &Observation, rng: &mut ChaCha8Rng) {
        let n = self.options.particles;
        let dims = self.dims();
        let d = self.width();
        let md: usize = dims.iter().sum();
        let t0 = f64::from(obs.cycle);
        self.particles = vec![0.0; n * d];
        for i in 0..n {
            let row = &mut self.particles[i * d..(i + 1) * d];
            let mut o = 0;
            for (j, (c, p)) in self.components.iter().zip(&self.priors).enumerate() {
                let model = c.model.model();
                let dj = dims[j];
                let mut local0 = vec![0.0; dj];
                for (k, pr) in p.local.iter().enumerate() {
                    local0[k] = pr.sample(rng);
                }
                if is_anchored(c) {
                    // Rates are anchor-independent for linear/exponential: the state is drawn
                    // around the first observation.
                    if !p.fixed_level {
                        let s = self.options.initial_level_std * p.nominal.abs().max(1e-12);
                        let z: f64 = StandardNormal.sample(rng);
                        local0[0] = obs.values[j] + s * z;
                    }
                    row[o..o + dj].copy_from_slice(&local0);
                } else {
                    // Absolute parameters (the prior is on them directly).
                    let mut theta = vec![0.0; dj];
                    model.to_absolute(&local0, 0.0, &mut theta);
                    model.to_local(&theta, t0, &mut row[o..o + dj]);
                }
                row[md + j] = p.noise_std.sample(rng).max(1e-300).ln();
                o += dj;
            }
        }
        self.log_weights = vec![-(n as f64).ln(); n];
        self.first_cycle = Some(obs.cycle);
        self.current_cycle = Some(obs.cycle);
    }

    /// Advances the filter to `observation.cycle` and updates it with the observation: predict
    /// (eq 15), decision function (eq 18), weight update (eq 16), systematic resampling when the
    /// ESS is low, and kernel jitter (regularized / shifting-kernel variants). On the first call
    /// the cloud is drawn from the prior at that cycle.
    ///
    /// Cost: O(N·D) — about a millisecond for 10⁴ particles in a release build.
    ///
    /// # Errors
    /// [`PfError::InvalidInput`] if the cycle does not increase or the observation has the wrong
    /// width or non-finite values; [`PfError::ParticleDegeneracy`] if no particle has a finite
    /// likelihood (the filter is left unchanged).
    pub fn step(&mut self, observation: &Observation) -> Result<StepReport, PfError> {
        let m = self.m();
        super::check_observations(std::slice::from_ref(observation), m).map_err(|reason| {
            PfError::InvalidInput {
                field: "observation",
                reason,
            }
        })?;
        if let Some(c) = self.current_cycle
            && observation.cycle <= c
        {
            return Err(PfError::InvalidInput {
                field: "observation.cycle",
                reason: format!(
                    "cycle {} is not after the filter's cycle {c}",
                    observation.cycle
                ),
            });
        }
        let mut rng = self.rng_for(observation.cycle);
        let mut next = self.clone();
        let t_new = f64::from(observation.cycle);
        if next.is_empty() {
            next.initialise(observation, &mut rng);
        } else {
            next.predict(t_new);
        }
        next.current_cycle = Some(observation.cycle);
        let corr_chol = correlation_cholesky(observation.covariance.as_deref(), m);
        let loglik = next.log_likelihoods(observation, &corr_chol);
        // Eq 18 with the predicted weights: d = −ln Σ w_i L_i.
        let joint: Vec<f64> = next
            .log_weights
            .iter()
            .zip(&loglik)
            .map(|(w, l)| w + l)
            .collect();
        let log_pred = log_sum_exp(&joint);
        if !log_pred.is_finite() {
            return Err(PfError::ParticleDegeneracy {
                cycle: observation.cycle,
            });
        }
        let d_k = -log_pred;
        let threshold = next.threshold_now();
        let anomaly = next.kind == PfKind::ShiftingKernel && threshold.is_some_and(|thr| d_k > thr);
        let point = DecisionPoint {
            cycle: observation.cycle,
            value: d_k,
            threshold,
            anomaly,
        };
        next.decision.push(point);
        if anomaly {
            next.anomalies.push(observation.cycle);
            let run = next.decision.iter().rev().take_while(|p| p.anomaly).count();
            if run >= next.options.shift_after.max(1) as usize {
                next.shift_remaining = next.options.shift_cycles;
                next.shift_sd = next.shifted_kernel(observation);
            }
        }
        for (w, j) in next.log_weights.iter_mut().zip(&joint) {
            *w = j - log_pred;
        }
        let ess = next.effective_sample_size();
        let shifting = next.kind == PfKind::ShiftingKernel && next.shift_remaining > 0;
        let resample = ess < next.options.resample_below * next.len() as f64 || shifting;
        if resample {
            let shift = if shifting {
                Some(next.shift_sd.clone())
            } else {
                None
            };
            next.resample_and_jitter(&mut rng, shift.as_deref());
        }
        if shifting {
            next.shift_remaining -= 1;
        }
        *self = next;
        Ok(StepReport {
            cycle: observation.cycle,
            decision: point,
            effective_sample_size: ess,
            resampled: resample,
        })
    }

    fn threshold_now(&self) -> Option<f64> {
        match self.options.decision_threshold {
            DecisionThreshold::Absolute(v) => Some(v),
            DecisionThreshold::AboveBaseline(delta) => {
                let normal: Vec<f64> = self
                    .decision
                    .iter()
                    .filter(|p| !p.anomaly)
                    .map(|p| p.value)
                    .collect();
                if normal.len() < 10 {
                    return None;
                }
                crate::core::uncertain::quantile(&normal, 0.5).map(|med| med + delta)
            }
        }
    }

    /// Re-anchors every particle from the current cycle to `t_new` (eq 15 / eq 17).
    fn predict(&mut self, t_new: f64) {
        let t_old = f64::from(self.current_cycle.expect("initialised"));
        let dims = self.dims();
        let d = self.width();
        let mut theta = [0.0; 8];
        for row in self.particles.chunks_exact_mut(d) {
            let mut o = 0;
            for (j, c) in self.components.iter().enumerate() {
                let model = c.model.model();
                let dj = dims[j];
                model.to_absolute(&row[o..o + dj], t_old, &mut theta[..dj]);
                model.to_local(&theta[..dj], t_new, &mut row[o..o + dj]);
                o += dj;
            }
        }
    }

    fn log_likelihoods(&self, obs: &Observation, corr_chol: &[[f64; 3]; 3]) -> Vec<f64> {
        let m = self.m();
        let dims = self.dims();
        let d = self.width();
        let md: usize = dims.iter().sum();
        let t = f64::from(obs.cycle);
        let log_det_r: f64 = (0..m).map(|j| corr_chol[j][j].ln()).sum();
        let mut theta = [0.0; 8];
        self.particles
            .chunks_exact(d)
            .map(|row| {
                let mut u = [0.0; 3];
                let mut q = 0.0;
                let mut log_sigma = 0.0;
                let mut o = 0;
                for j in 0..m {
                    let c = &self.components[j];
                    let dj = dims[j];
                    let mean = if is_anchored(c) {
                        row[o]
                    } else {
                        let model = c.model.model();
                        model.to_absolute(&row[o..o + dj], t, &mut theta[..dj]);
                        model.value(&theta[..dj], t)
                    };
                    let ls = row[md + j];
                    log_sigma += ls;
                    let mut r = (obs.values[j] - mean) / ls.exp();
                    for (k, uk) in u.iter().enumerate().take(j) {
                        r -= corr_chol[j][k] * uk;
                    }
                    u[j] = r / corr_chol[j][j];
                    q += u[j] * u[j];
                    o += dj;
                }
                let v = -0.5 * q
                    - log_sigma
                    - log_det_r
                    - 0.5 * m as f64 * (2.0 * std::f64::consts::PI).ln();
                if v.is_nan() { f64::NEG_INFINITY } else { v }
            })
            .collect()
    }

    /// Std per coordinate of the shifted kernel from the innovation of `obs` against the
    /// predicted (weighted-mean) particle.
    fn shifted_kernel(&self, obs: &Observation) -> Vec<f64> {
        let d = self.width();
        let dims = self.dims();
        let t = f64::from(obs.cycle);
        let horizon = f64::from(self.options.shift_cycles);
        let mut mean = vec![0.0; d];
        for (row, lw) in self.particles.chunks_exact(d).zip(&self.log_weights) {
            let w = lw.exp();
            for k in 0..d {
                mean[k] += w * row[k];
            }
        }
        let sigma = self.noise_std();
        let mut sd = vec![0.0; d];
        let mut o = 0;
        let mut theta = [0.0; 8];
        for (j, c) in self.components.iter().enumerate() {
            let model = c.model.model();
            let dj = dims[j];
            let value_at = |local: &[f64], when: f64, theta: &mut [f64]| {
                model.to_absolute(local, t, theta);
                model.value(theta, when)
            };
            let local = mean[o..o + dj].to_vec();
            // Only the part of the innovation that the noise does not explain (beyond 2σ)
            // shifts the kernel: a false alarm at 3σ barely moves the cloud, a new trend does.
            let e = ((obs.values[j] - value_at(&local, t, &mut theta[..dj])).abs()
                - 2.0 * sigma[j])
                .max(0.0);
            let anchored = is_anchored(c);
            for k in 0..dj {
                if anchored && k == 0 {
                    sd[o] = self.options.shift_scale * e;
                    continue;
                }
                // ∂h(t + H)/∂local_k by a central difference.
                let h = 1e-6 * local[k].abs().max(1e-9);
                let mut up = local.clone();
                let mut down = local.clone();
                up[k] += h;
                down[k] -= h;
                let s = (value_at(&up, t + horizon, &mut theta[..dj])
                    - value_at(&down, t + horizon, &mut theta[..dj]))
                    / (2.0 * h);
                sd[o + k] = if s.abs() > 0.0 && s.is_finite() {
                    self.options.shift_scale * e / s.abs()
                } else {
                    0.0
                };
            }
            o += dj;
        }
        sd
    }

    fn resample_and_jitter(&mut self, rng: &mut ChaCha8Rng, shift_sd: Option<&[f64]>) {
        let n = self.len();
        let d = self.width();
        let weights: Vec<f64> = self.log_weights.iter().map(|l| l.exp()).collect();
        // Weighted mean and covariance before resampling (the kernel's shape).
        let (mean, cov) = weighted_mean_cov(&self.particles, &weights, d);
        let idx = systematic_resample(&weights, n, rng.random::<f64>());
        let mut out = Vec::with_capacity(n * d);
        for &i in &idx {
            out.extend_from_slice(&self.particles[i * d..(i + 1) * d]);
        }
        if self.kind == PfKind::Sir && self.options.roughening > 0.0 && n > 1 {
            // Roughening: σ_k = K · range_k · N^(−1/d), independent per coordinate.
            let scale = self.options.roughening * (n as f64).powf(-1.0 / d as f64);
            let sd: Vec<f64> = (0..d)
                .map(|k| {
                    let (lo, hi) = out
                        .chunks_exact(d)
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                            (lo.min(r[k]), hi.max(r[k]))
                        });
                    scale * (hi - lo)
                })
                .collect();
            for row in out.chunks_exact_mut(d) {
                for (x, s) in row.iter_mut().zip(&sd) {
                    if *s > 0.0 {
                        let e: f64 = StandardNormal.sample(rng);
                        *x += s * e;
                    }
                }
            }
        } else if self.kind != PfKind::Sir {
            let delta = self.options.discount;
            let a = (3.0 * delta - 1.0) / (2.0 * delta);
            let h = (1.0 - a * a).max(0.0).sqrt();
            let chol = robust_cholesky(&cov);
            let mut z = vec![0.0; d];
            for row in out.chunks_exact_mut(d) {
                for zk in z.iter_mut() {
                    *zk = StandardNormal.sample(rng);
                }
                for k in 0..d {
                    let jitter: f64 = (0..=k).map(|l| chol[(k, l)] * z[l]).sum();
                    row[k] = a * row[k] + (1.0 - a) * mean[k] + h * jitter;
                }
                if let Some(sd) = shift_sd {
                    for (x, s) in row.iter_mut().zip(sd) {
                        if *s > 0.0 {
                            let e: f64 = StandardNormal.sample(rng);
                            *x += s * e;
                        }
                    }
                }
            }
        }
        self.particles = out;
        self.log_weights = vec![-(n as f64).ln(); n];
    }

    /// The cloud's value of every component at its current cycle, weighted mean per component.
    pub fn current_state_mean(&self) -> Result<Vec<f64>, PfError> {
        let post = self.posterior(self.len().min(2000))?;
        let t = f64::from(post.current_cycle);
        Ok((0..self.m())
            .map(|j| {
                let model = self.components[j].model.model();
                post.samples
                    .iter()
                    .enumerate()
                    .map(|(s, _)| model.value(post.theta(s, j), t))
                    .sum::<f64>()
                    / post.len() as f64
            })
            .collect())
    }

    /// `samples` equally weighted posterior samples of the joint model parameters (absolute
    /// coordinates), by systematic resampling of the current cloud (deterministic).
    ///
    /// # Errors
    /// [`PfError::Empty`] before the first step.
    pub fn posterior(&self, samples: usize) -> Result<HealthPosterior, PfError> {
        let (Some(first), Some(cur)) = (self.first_cycle, self.current_cycle) else {
            return Err(PfError::Empty);
        };
        let d = self.width();
        let dims = self.dims();
        let md: usize = dims.iter().sum();
        let t = f64::from(cur);
        let weights: Vec<f64> = self.log_weights.iter().map(|l| l.exp()).collect();
        let idx = systematic_resample(&weights, samples, 0.5);
        let out = idx
            .iter()
            .map(|&i| {
                let row = &self.particles[i * d..(i + 1) * d];
                let mut theta = vec![0.0; md];
                let mut o = 0;
                for (j, c) in self.components.iter().enumerate() {
                    c.model.model().to_absolute(
                        &row[o..o + dims[j]],
                        t,
                        &mut theta[o..o + dims[j]],
                    );
                    o += dims[j];
                }
                theta
            })
            .collect();
        Ok(HealthPosterior {
            components: self.components.clone(),
            fit_start: first,
            current_cycle: cur,
            samples: out,
        })
    }

    /// Number of distinct rows (bit for bit) among the particles of finite weight.
    pub fn distinct_particles(&self) -> usize {
        let d = self.width();
        let row = |i: u32| &self.particles[i as usize * d..(i as usize + 1) * d];
        // Rows keyed by a hash of their bits and sorted by it (a cheap comparison); equal rows
        // are then adjacent. Rows of equal hash are told apart exactly (a run is a particle
        // and its copies from resampling, or, rarely, a collision).
        let mut keys: Vec<(u64, u32)> = (0..self.len() as u32)
            .filter(|&i| self.log_weights[i as usize].is_finite())
            .map(|i| (row_hash(row(i)), i))
            .collect();
        keys.sort_unstable();
        let mut distinct = 0;
        let mut run: Vec<u32> = Vec::new();
        for group in keys.chunk_by(|a, b| a.0 == b.0) {
            let first = row(group[0].1);
            if group.iter().all(|&(_, i)| bits_eq(row(i), first)) {
                distinct += 1;
                continue;
            }
            run.clear();
            run.extend(group.iter().map(|&(_, i)| i));
            run.sort_unstable_by(|&a, &b| bits_cmp(row(a), row(b)));
            run.dedup_by(|a, b| bits_eq(row(*a), row(*b)));
            distinct += run.len();
        }
        distinct
    }

    /// Weighted median of each component's observation-noise σ.
    ///
    /// The particles are ordered by log σ with ties by index, which is their order by
    /// σ = exp(log σ) as long as no two different log σ give one σ: that needs them within
    /// about 4e-16 of each other (or beyond exp's range), so when two neighbours differ by less
    /// than 1e-13 the order is taken by σ itself. Either way the weights are summed in the
    /// order by (σ, index), and σ is computed only for the median.
    pub fn noise_std(&self) -> Vec<f64> {
        let d = self.width();
        let md: usize = self.dims().iter().sum();
        let weights: Vec<f64> = self.log_weights.iter().map(|l| l.exp()).collect();
        let mut v: Vec<(i64, u32)> = Vec::with_capacity(weights.len());
        (0..self.m())
            .map(|j| {
                let log_sigma = |i: u32| self.particles[i as usize * d + md + j];
                v.clear();
                v.extend((0..self.len() as u32).map(|i| (total_order_key(log_sigma(i)), i)));
                v.sort_unstable();
                // Sorted, so the extremes bound every log σ: within ±700, exp neither
                // overflows nor underflows.
                let in_range =
                    |e: Option<&(i64, u32)>| e.is_some_and(|&(_, i)| log_sigma(i).abs() <= 700.0);
                let close = v.windows(2).any(|w| {
                    let (a, b) = (log_sigma(w[0].1), log_sigma(w[1].1));
                    a.to_bits() != b.to_bits() && (b - a).abs() < 1e-13
                });
                if close || !in_range(v.first()) || !in_range(v.last()) {
                    // Possible ties of σ from distinct logarithms (−0 and 0 included), or
                    // logarithms beyond exp's range: by σ.
                    v.clear();
                    v.extend(
                        (0..self.len() as u32).map(|i| (total_order_key(log_sigma(i).exp()), i)),
                    );
                    v.sort_unstable();
                }
                let mut acc = 0.0;
                v.iter()
                    .find(|(_, i)| {
                        acc += weights[*i as usize];
                        acc >= 0.5
                    })
                    .map_or(f64::NAN, |&(_, i)| log_sigma(i).exp())
            })
            .collect()
    }
}

/// An integer whose order is [`f64::total_cmp`]'s.
fn total_order_key(x: f64) -> i64 {
    let b = x.to_bits() as i64;
    b ^ (((b >> 63) as u64) >> 1) as i64
}

/// A hash of a row's bits (FxHash's multiply-rotate, with a final mix).
fn row_hash(row: &[f64]) -> u64 {
    let mut h: u64 = 0;
    for x in row {
        h = (h.rotate_left(5) ^ x.to_bits()).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h ^ (h >> 29)
}

fn bits_eq(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn bits_cmp(a: &[f64], b: &[f64]) -> std::cmp::Ordering {
    a.iter()
        .map(|x| x.to_bits())
        .cmp(b.iter().map(|x| x.to_bits()))
}

fn is_anchored(c: &ComponentModel) -> bool {
    !matches!(c.model, super::ModelKind::DoubleExponential)
}

/// Systematic resampling (Kitagawa 1996): `count` indices at positions (u + i)/count on the
/// cumulative weights, `u ∈ [0, 1)`. The weights need not be normalised.
pub fn systematic_resample(weights: &[f64], count: usize, u: f64) -> Vec<usize> {
    let total: f64 = weights.iter().sum();
    let mut idx = Vec::with_capacity(count);
    let mut cum = 0.0;
    let mut i = 0;
    for k in 0..count {
        let pos = (u + k as f64) / count as f64 * total;
        while i + 1 < weights.len() && cum + weights[i] <= pos {
            cum += weights[i];
            i += 1;
        }
        idx.push(i);
    }
    idx
}

fn log_sum_exp(v: &[f64]) -> f64 {
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    max + v.iter().map(|x| (x - max).exp()).sum::<f64>().ln()
}

fn weighted_mean_cov(particles: &[f64], weights: &[f64], d: usize) -> (Vec<f64>, DMatrix<f64>) {
    let total: f64 = weights.iter().sum();
    let mut mean = vec![0.0; d];
    for (row, w) in particles.chunks_exact(d).zip(weights) {
        for k in 0..d {
            mean[k] += w * row[k] / total;
        }
    }
    let mut cov = DMatrix::<f64>::zeros(d, d);
    for (row, w) in particles.chunks_exact(d).zip(weights) {
        let wf = w / total;
        if wf == 0.0 {
            continue;
        }
        for k in 0..d {
            let dk = row[k] - mean[k];
            for l in 0..=k {
                cov[(k, l)] += wf * dk * (row[l] - mean[l]);
            }
        }
    }
    for k in 0..d {
        for l in 0..k {
            cov[(l, k)] = cov[(k, l)];
        }
    }
    (mean, cov)
}

/// Cholesky factor of the correlation matrix of `covariance` (identity if absent or not
/// positive definite).
fn correlation_cholesky(covariance: Option<&[Vec<f64>]>, m: usize) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    for (j, row) in l.iter_mut().enumerate().take(m) {
        row[j] = 1.0;
    }
    let Some(c) = covariance else { return l };
    if c.len() != m || c.iter().any(|r| r.len() != m) {
        return l;
    }
    let mut r = DMatrix::<f64>::zeros(m, m);
    for a in 0..m {
        for b in 0..m {
            let denom = (c[a][a] * c[b][b]).sqrt();
            r[(a, b)] = if a == b {
                1.0
            } else if denom > 0.0 && denom.is_finite() {
                (c[a][b] / denom).clamp(-0.999, 0.999)
            } else {
                0.0
            };
        }
    }
    if let Some(ch) = r.cholesky() {
        let lm = ch.l();
        for a in 0..m {
            for b in 0..=a {
                l[a][b] = lm[(a, b)];
            }
        }
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::degradation::ModelKind;
    use crate::core::physics::HealthParameter;

    #[test]
    fn systematic_resampling_reproduces_the_weights() {
        let idx = systematic_resample(&[0.1, 0.0, 0.6, 0.3], 10, 0.5);
        let count = |k| idx.iter().filter(|&&i| i == k).count();
        assert_eq!((count(0), count(1), count(2), count(3)), (1, 0, 6, 3));
        // Unnormalised weights give the same indices.
        assert_eq!(systematic_resample(&[1.0, 0.0, 6.0, 3.0], 10, 0.5), idx);
    }

    #[test]
    fn log_sum_exp_is_stable() {
        assert!((log_sum_exp(&[-1000.0, -1000.0]) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY]), f64::NEG_INFINITY);
    }

    /// The plain definitions `distinct_particles` and `noise_std` must equal.
    fn distinct_reference(pf: &ParticleFilter) -> usize {
        let d = pf.width();
        let bits = |i: u32| {
            pf.particles[i as usize * d..(i as usize + 1) * d]
                .iter()
                .map(|x| x.to_bits())
        };
        let mut rows: Vec<u32> = (0..pf.len() as u32)
            .filter(|&i| pf.log_weights[i as usize].is_finite())
            .collect();
        rows.sort_unstable_by(|&a, &b| bits(a).cmp(bits(b)));
        rows.dedup_by(|a, b| bits(*a).eq(bits(*b)));
        rows.len()
    }

    fn noise_reference(pf: &ParticleFilter) -> Vec<f64> {
        let d = pf.width();
        let md: usize = pf.dims().iter().sum();
        let weights: Vec<f64> = pf.log_weights.iter().map(|l| l.exp()).collect();
        (0..pf.m())
            .map(|j| {
                let mut v: Vec<(f64, u32)> = pf
                    .particles
                    .chunks_exact(d)
                    .enumerate()
                    .map(|(i, r)| (r[md + j].exp(), i as u32))
                    .collect();
                v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let mut acc = 0.0;
                v.iter()
                    .find(|(_, i)| {
                        acc += weights[*i as usize];
                        acc >= 0.5
                    })
                    .map_or(f64::NAN, |x| x.0)
            })
            .collect()
    }

    /// Clouds built to hit every path: copies from resampling, rows equal but for one
    /// coordinate, −0 beside 0, log σ a few ulps apart (one σ from two logarithms), log σ beyond
    /// exp's range, NaN, zero weights, and weights tied at the median.
    #[test]
    fn distinct_particles_and_noise_std_equal_their_plain_definitions() {
        use rand::rngs::ChaCha8Rng;
        use rand::{RngExt, SeedableRng};
        let comps = crate::core::degradation::mcmc::tests::case3_components();
        let priors = comps
            .iter()
            .map(|c| ComponentPrior::default_for(c, 1.0))
            .collect();
        let mut pf =
            ParticleFilter::new(PfKind::Sir, comps, priors, ParticleOptions::default()).unwrap();
        let d = pf.width();
        let md: usize = pf.dims().iter().sum();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut fallbacks, mut collapsed) = (0, 0);
        for case in 0..400 {
            let n: usize = [1, 2, 3, 17, 200, 2000][case % 6];
            let parents = 1 + rng.random_range(0..n.div_ceil(4));
            let base: Vec<f64> = (0..parents * d)
                .map(|_| rng.random::<f64>() - 0.5)
                .collect();
            pf.particles = (0..n)
                .flat_map(|_| {
                    let p = rng.random_range(0..parents);
                    base[p * d..(p + 1) * d].to_vec()
                })
                .collect();
            for i in 0..n {
                let row = &mut pf.particles[i * d..(i + 1) * d];
                match rng.random_range(0..40) {
                    0 => row[0] = -0.0,
                    1 => row[0] = 0.0,
                    2 => row[md] = f64::from_bits(row[md].to_bits() + rng.random_range(1..4)),
                    3 => row[md + 1] = 0.0,
                    4 => row[md + 1] = -0.0,
                    5 => row[d - 1] += 1e-15,
                    6 if case % 7 == 0 => row[md] = 800.0 * (rng.random::<f64>() - 0.5).signum(),
                    7 if case % 11 == 0 => row[md + 1] = f64::NAN,
                    _ => {}
                }
            }
            let w: Vec<f64> = (0..n)
                .map(|_| match rng.random_range(0..10) {
                    0 => 0.0,
                    1..=4 => 1.0,
                    _ => rng.random::<f64>(),
                })
                .collect();
            let total: f64 = w.iter().sum::<f64>().max(1e-300);
            pf.log_weights = w.iter().map(|x| (x / total).ln()).collect();
            assert_eq!(
                pf.distinct_particles(),
                distinct_reference(&pf),
                "case {case}"
            );
            let (a, b) = (pf.noise_std(), noise_reference(&pf));
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                    "case {case}: {a:?} {b:?}"
                );
            }
            // Whether some component's σ had to be ordered by σ itself (the fallback).
            let fell_back = (0..2).any(|j| {
                let mut logs: Vec<f64> = pf.particles.chunks_exact(d).map(|r| r[md + j]).collect();
                logs.sort_by(f64::total_cmp);
                logs.iter().any(|l| l.is_nan() || l.abs() > 700.0)
                    || logs
                        .windows(2)
                        .any(|w| w[0].to_bits() != w[1].to_bits() && (w[1] - w[0]).abs() < 1e-13)
            });
            fallbacks += usize::from(fell_back);
            collapsed += usize::from(distinct_reference(&pf) < n / 2);
        }
        // Both the sorted-by-logarithm path and the fallbacks ran, and clouds with many copies.
        assert!(fallbacks > 20 && fallbacks < 380, "{fallbacks}");
        assert!(collapsed > 50, "{collapsed}");
    }

    #[test]
    fn filter_state_round_trips_through_json_and_replays_identically() {
        let comp = ComponentModel {
            parameter: HealthParameter::LoadTorque,
            model: ModelKind::Exponential,
        };
        let prior = ComponentPrior::default_for(&comp, 0.05);
        let opts = ParticleOptions {
            particles: 300,
            ..Default::default()
        };
        let mut a =
            ParticleFilter::new(PfKind::Regularized, vec![comp], vec![prior], opts).unwrap();
        let obs = |k: u32| Observation {
            cycle: k,
            values: vec![0.05 * (3.9e-3 * f64::from(k)).exp()],
            covariance: None,
        };
        for k in 0..5 {
            a.step(&obs(k)).unwrap();
        }
        let json = serde_json::to_string(&a).unwrap();
        let mut b: ParticleFilter = serde_json::from_str(&json).unwrap();
        let mut c = a.clone();
        b.step(&obs(5)).unwrap();
        c.step(&obs(5)).unwrap();
        assert_eq!(b, c);
        assert!(matches!(c.step(&obs(5)), Err(PfError::InvalidInput { .. })));
    }
}
