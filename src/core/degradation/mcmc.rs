//! Joint Bayesian fit of the degradation models of all health parameters of one motor by MCMC
//! (Sect. 3.3: 10⁴ samples).
//!
//! Likelihood: z_k = μ(t_k, θ) + ε_k, ε_k ~ N(0, Σ) with Σ = L Lᵀ a *fitted* m × m noise
//! covariance (m components). Fitting the off-diagonal of Σ is what keeps the correlation
//! between the components of one motor: the EKF's errors on k_T and T_L are strongly
//! correlated within a cycle (both are read off the same torque balance), and independent fits
//! would ignore that and mis-state the uncertainty of the system performance.
//!
//! Parameters: each model's local coordinates anchored at the mean data cycle t̄ (level and rate
//! nearly uncorrelated there), then ln L_jj, then the strictly-lower entries of L. Priors are
//! flat in these coordinates (so Jeffreys-like on the noise scales).
//!
//! Sampler: `chains` chains, each on its own ChaCha8 stream of the seed (stream c + 1 for chain
//! c; stream 0 draws the starting points), run on the rayon pool. Burn-in: random-walk
//! Metropolis started from a Gauss-Newton/Laplace approximation, adapting its scale
//! (Robbins-Monro to acceptance 0.234) and covariance (pooled over chains, Haario et al. 2001)
//! at fixed sync points every 50 iterations, from the pooled draws in a fixed order; so a seed
//! gives bit-identical draws whatever the number of threads. Kept draws: a fixed mixture kernel,
//! half random-walk, half independence Metropolis-Hastings from a multivariate t₅ fitted to the
//! burn-in; both leave the posterior invariant, and the independence move gives nearly
//! independent draws when the posterior is close to Gaussian (linear and exponential models).
//!
//! Limitation: with flat priors the double exponential (eq 23) is weakly identified on a short
//! series whose acceleration is only starting (amplitude and rate of the accelerating term trade
//! off along a ridge); the chains then disagree and the diagnostics say so (split R-hat > 1.05,
//! reported as a warning by the prognosis). Use the regularized particle filter with a proper
//! prior for that model, as the paper does (Sect. 5.4.2).

use super::diagnostics::{effective_sample_size, split_r_hat};
use super::{ComponentModel, HealthPosterior, Observation, check_observations, series};
use nalgebra::{DMatrix, DVector};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::{ChiSquared, Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// MCMC settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct McmcOptions {
    /// Kept draws over all chains (default 10⁴, as the paper).
    pub samples: usize,
    /// Number of chains (≥ 2; default 4).
    pub chains: usize,
    /// Burn-in iterations per chain, with adaptation (default 2000).
    pub burn_in: usize,
    /// Keep every `thin`-th draw (default 1).
    pub thin: usize,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

impl Default for McmcOptions {
    fn default() -> Self {
        Self {
            samples: 10_000,
            chains: 4,
            burn_in: 2000,
            thin: 1,
            seed: 1,
        }
    }
}

/// Convergence diagnostics of a fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct McmcDiagnostics {
    /// Number of chains.
    pub chains: usize,
    /// Kept draws per chain.
    pub draws_per_chain: usize,
    /// Burn-in iterations per chain.
    pub burn_in: usize,
    /// Acceptance rate of the kept phase.
    pub acceptance_rate: f64,
    /// Names of the sampled coordinates (`torque_constant.level@t̄`, …, `noise.ln_l00`, …).
    pub parameter_names: Vec<String>,
    /// Split R-hat per coordinate.
    pub split_r_hat: Vec<f64>,
    /// Effective sample size per coordinate.
    pub effective_sample_size: Vec<f64>,
    /// Largest split R-hat.
    pub max_split_r_hat: f64,
    /// Smallest effective sample size.
    pub min_effective_sample_size: f64,
}

/// Result of an MCMC fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct McmcFit {
    /// Samples of the joint model parameters (absolute coordinates).
    pub posterior: HealthPosterior,
    /// Posterior median of each component's observation-noise std (same units as the parameter).
    pub noise_std: Vec<f64>,
    /// Posterior median of the observation-noise correlation matrix.
    pub noise_correlation: Vec<Vec<f64>>,
    /// Diagnostics.
    pub diagnostics: McmcDiagnostics,
}

/// Why an MCMC fit failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum McmcError {
    /// Bad input.
    #[error("invalid input {field}: {reason}")]
    InvalidInput {
        /// The offending input.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Fewer observations than the model needs.
    #[error("{got} observations, the fit needs at least {needed}")]
    TooFewObservations {
        /// Minimum.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// No least-squares starting point for a component.
    #[error("no starting point for the {model} model of {parameter}")]
    NoInitialGuess {
        /// The parameter.
        parameter: String,
        /// The model.
        model: &'static str,
    },
    /// The log-posterior is not finite at the starting point.
    #[error("the log-posterior is not finite at the starting point")]
    NonFiniteStart,
    /// The caller cancelled the fit.
    #[error("cancelled")]
    Cancelled,
}

/// The posterior density of the joint fit.
struct Target<'a> {
    components: &'a [ComponentModel],
    t: Vec<f64>,
    z: Vec<Vec<f64>>,
    t_ref: f64,
    dims: Vec<usize>,
    model_dim: usize,
    m: usize,
}

impl Target<'_> {
    fn dim(&self) -> usize {
        self.model_dim + self.m * (self.m + 1) / 2
    }

    /// Absolute θ of component j from the sampled vector (into `out`).
    fn theta(&self, x: &[f64], j: usize, out: &mut [f64]) {
        let o: usize = self.dims[..j].iter().sum();
        self.components[j]
            .model
            .model()
            .to_absolute(&x[o..o + self.dims[j]], self.t_ref, out);
    }

    /// Lower Cholesky factor L of Σ from the sampled vector (row-major m × m).
    fn cholesky(&self, x: &[f64]) -> [[f64; 3]; 3] {
        let mut l = [[0.0; 3]; 3];
        let base = self.model_dim;
        for (j, row) in l.iter_mut().enumerate().take(self.m) {
            row[j] = x[base + j].exp();
        }
        let mut k = base + self.m;
        for i in 1..self.m {
            for j in 0..i {
                l[i][j] = x[k];
                k += 1;
            }
        }
        l
    }

    fn log_density(&self, x: &[f64]) -> f64 {
        let mut thetas = [[0.0; 8]; 3];
        for j in 0..self.m {
            self.theta(x, j, &mut thetas[j][..self.dims[j]]);
        }
        let l = self.cholesky(x);
        let mut sum = 0.0;
        for (tk, zk) in self.t.iter().zip(&self.z) {
            // Forward substitution: u = L⁻¹ (z − μ).
            let mut u = [0.0; 3];
            for i in 0..self.m {
                let model = self.components[i].model;
                let mut r = zk[i] - model.value(&thetas[i][..self.dims[i]], *tk);
                for (j, uj) in u.iter().enumerate().take(i) {
                    r -= l[i][j] * uj;
                }
                u[i] = r / l[i][i];
                sum += u[i] * u[i];
            }
        }
        let log_det: f64 = (0..self.m).map(|j| x[self.model_dim + j]).sum();
        let v = -0.5 * sum - self.t.len() as f64 * log_det;
        if v.is_finite() { v } else { f64::NEG_INFINITY }
    }
}

/// Fits the joint degradation models of `components` to `data` by MCMC.
///
/// `progress` is called with the fraction done (0..1) every few hundred iterations; returning
/// `false` cancels the fit.
///
/// # Errors
/// [`McmcError`]: invalid or too few observations, no starting point, cancellation.
pub fn fit_mcmc(
    components: &[ComponentModel],
    data: &[Observation],
    opts: &McmcOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<McmcFit, McmcError> {
    let target = Target::new(components, data, opts)?;
    let (x0, l) = starting_point(&target, data)?;
    let lp0 = target.log_density(&x0);
    if !lp0.is_finite() {
        return Err(McmcError::NonFiniteStart);
    }
    let proposal_cov = laplace_covariance(&target, &x0, &l);
    let sampled = sample(&target, &x0, lp0, &proposal_cov, opts, progress)?;
    if !progress(1.0) {
        return Err(McmcError::Cancelled);
    }
    let diagnostics = diagnose(&target, &sampled, opts);
    Ok(collect(&target, data, &sampled, opts, diagnostics))
}

impl<'a> Target<'a> {
    /// Checks the inputs and builds the posterior density of the joint fit.
    fn new(
        components: &'a [ComponentModel],
        data: &[Observation],
        opts: &McmcOptions,
    ) -> Result<Self, McmcError> {
        let m = components.len();
        if m == 0 || m > 3 {
            return Err(McmcError::InvalidInput {
                field: "components",
                reason: format!("need 1 to 3 components, got {m}"),
            });
        }
        if opts.chains < 2 || opts.samples < opts.chains || opts.thin == 0 {
            return Err(McmcError::InvalidInput {
                field: "options",
                reason: format!("need chains ≥ 2, samples ≥ chains and thin ≥ 1, got {opts:?}"),
            });
        }
        check_observations(data, m).map_err(|reason| McmcError::InvalidInput {
            field: "observations",
            reason,
        })?;
        let dims: Vec<usize> = components.iter().map(|c| c.model.model().dim()).collect();
        let needed = dims.iter().max().copied().unwrap_or(0) + 2;
        if data.len() < needed {
            return Err(McmcError::TooFewObservations {
                needed,
                got: data.len(),
            });
        }
        let t: Vec<f64> = data.iter().map(|o| f64::from(o.cycle)).collect();
        let t_ref = (t.iter().sum::<f64>() / t.len() as f64).round();
        Ok(Target {
            components,
            t,
            z: data.iter().map(|o| o.values.clone()).collect(),
            t_ref,
            model_dim: dims.iter().sum(),
            dims,
            m,
        })
    }
}

/// Starting point: per-component least squares, then the residual covariance (its Cholesky
/// factor is returned too, for the Laplace proposal).
fn starting_point(
    target: &Target<'_>,
    data: &[Observation],
) -> Result<(Vec<f64>, DMatrix<f64>), McmcError> {
    let (m, dims, t_ref) = (target.m, &target.dims, target.t_ref);
    let mut x0 = vec![0.0; target.dim()];
    let mut residuals = vec![vec![0.0; data.len()]; m];
    let mut o = 0;
    for (j, c) in target.components.iter().enumerate() {
        let model = c.model.model();
        let (tj, yj) = series(data, j);
        let theta = model
            .initial_guess(&tj, &yj)
            .ok_or_else(|| McmcError::NoInitialGuess {
                parameter: c.parameter.as_str().to_string(),
                model: model.name(),
            })?;
        model.to_local(&theta, t_ref, &mut x0[o..o + dims[j]]);
        for (k, (tk, yk)) in tj.iter().zip(&yj).enumerate() {
            residuals[j][k] = yk - model.value(&theta, *tk);
        }
        o += dims[j];
    }
    let n = data.len() as f64;
    let mut cov = DMatrix::<f64>::zeros(m, m);
    for a in 0..m {
        for b in 0..m {
            cov[(a, b)] = residuals[a]
                .iter()
                .zip(&residuals[b])
                .map(|(x, y)| x * y)
                .sum::<f64>()
                / n;
        }
        // Floor: a perfect fit (noise-free data) must not give σ = 0.
        let floor = 1e-12 * target.z.iter().map(|z| z[a].abs()).fold(1e-300, f64::max);
        cov[(a, a)] = cov[(a, a)].max(floor * floor);
    }
    let l = cov
        .clone()
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(|| DMatrix::from_diagonal(&cov.diagonal().map(f64::sqrt)));
    for j in 0..m {
        x0[target.model_dim + j] = l[(j, j)].ln();
    }
    let mut k = target.model_dim + m;
    for i in 1..m {
        for j in 0..i {
            x0[k] = l[(i, j)];
            k += 1;
        }
    }
    Ok((x0, l))
}

/// What the chains kept.
struct Sampled {
    /// Kept states per chain (sampled coordinates).
    kept: Vec<Vec<Vec<f64>>>,
    /// Kept draws per chain.
    per_chain: usize,
    /// Accepted proposals and proposals of the kept phase, over all chains.
    accepts: usize,
    proposals: usize,
}

/// Overdispersed starting states (Laplace draws at twice the scale around `x0`), chain c on
/// stream c + 1 of the seed; stream 0 draws the starting points.
fn start_chains(
    target: &Target<'_>,
    x0: &[f64],
    lp0: f64,
    chol0: &DMatrix<f64>,
    opts: &McmcOptions,
    per_chain: usize,
) -> Vec<Chain> {
    let d = target.dim();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut chain_states: Vec<Chain> = Vec::with_capacity(opts.chains);
    for c in 0..opts.chains {
        let mut best = (x0.to_vec(), lp0);
        for _ in 0..20 {
            let z = std_normal_vec(&mut rng, d);
            let x: Vec<f64> = (0..d)
                .map(|i| x0[i] + 2.0 * (0..=i).map(|j| chol0[(i, j)] * z[j]).sum::<f64>())
                .collect();
            let lp = target.log_density(&x);
            if lp.is_finite() {
                best = (x, lp);
                break;
            }
        }
        let mut chain_rng = ChaCha8Rng::seed_from_u64(opts.seed);
        chain_rng.set_stream(c as u64 + 1);
        chain_states.push(Chain {
            x: best.0,
            lp: best.1,
            rng: chain_rng,
            z: vec![0.0; d],
            y: vec![0.0; d],
            block: Vec::new(),
            window_accepts: 0,
            kept: Vec::with_capacity(per_chain),
            accepts: 0,
            proposals: 0,
        });
    }
    chain_states
}

/// Runs the chains: adaptive burn-in, then the kept phase with a fixed mixture kernel.
fn sample(
    target: &Target<'_>,
    x0: &[f64],
    lp0: f64,
    proposal_cov: &DMatrix<f64>,
    opts: &McmcOptions,
    progress: &dyn Fn(f64) -> bool,
) -> Result<Sampled, McmcError> {
    let d = target.dim();
    let chains = opts.chains;
    let per_chain = opts.samples.div_ceil(chains);
    let total_iter = opts.burn_in + per_chain * opts.thin;
    let chol0 = robust_cholesky(proposal_cov);
    let mut chain_states = start_chains(target, x0, lp0, &chol0, opts, per_chain);
    let mut kernel = Kernel {
        scale: 2.38 / (d as f64).sqrt(),
        chol: chol0,
        indep: None,
    };
    let mut history: Vec<Vec<f64>> = Vec::new();

    // Burn-in in windows of ADAPT_WINDOW iterations: the chains run a window in parallel with
    // a fixed kernel, then the pooled window adapts it (a sync point at a fixed iteration, so
    // the adaptation sees the same draws whatever the thread count). The kept phase runs in
    // blocks only so that `progress` is called from this thread between them.
    let mut iter = 0;
    let mut next_report = 0;
    while iter < total_iter {
        if iter >= next_report {
            if !progress(iter as f64 / total_iter as f64) {
                return Err(McmcError::Cancelled);
            }
            next_report = (iter / 256 + 1) * 256;
        }
        let burning = iter < opts.burn_in;
        if iter == opts.burn_in {
            fix_kernel(&mut kernel, &history, d);
        }
        let end = if burning {
            (iter + ADAPT_WINDOW).min(opts.burn_in)
        } else {
            (iter + 256).min(total_iter)
        };
        let phase = if burning {
            Phase::BurnIn
        } else {
            Phase::Kept {
                burn_in: opts.burn_in,
                thin: opts.thin,
                per_chain,
            }
        };
        let kernel_ref = &kernel;
        chain_states
            .par_iter_mut()
            .for_each(|ch| ch.run(target, kernel_ref, iter..end, phase));
        if burning {
            adapt(&mut kernel, &mut history, &mut chain_states, iter..end, d);
        }
        iter = end;
    }
    Ok(Sampled {
        kept: chain_states
            .iter_mut()
            .map(|ch| std::mem::take(&mut ch.kept))
            .collect(),
        per_chain,
        accepts: chain_states.iter().map(|ch| ch.accepts).sum(),
        proposals: chain_states.iter().map(|ch| ch.proposals).sum(),
    })
}

/// End of burn-in: the kernel of the kept phase, from the pooled burn-in covariance (second
/// half) for both moves.
fn fix_kernel(kernel: &mut Kernel, history: &[Vec<f64>], d: usize) {
    let tail = &history[history.len() / 2..];
    if tail.len() > 2 * d {
        let (mean, c) = mean_cov(tail);
        let c_chol = robust_cholesky(&c);
        kernel.chol = c_chol.clone();
        let big = &c_chol * 1.2;
        kernel.indep = Some(Independence { mean, chol: big });
    }
    kernel.scale = kernel.scale.clamp(0.3 / (d as f64).sqrt(), 3.0);
}

/// A sync point of the burn-in: pools the block's states into `history` and, after a full
/// window, adapts the kernel's scale and covariance.
fn adapt(
    kernel: &mut Kernel,
    history: &mut Vec<Vec<f64>>,
    chain_states: &mut [Chain],
    block: Range<usize>,
    d: usize,
) {
    let chains = chain_states.len();
    // Pooled history in iteration-major order (the order is fixed, so are the sums).
    let mut blocks: Vec<std::vec::IntoIter<Vec<f64>>> = chain_states
        .iter_mut()
        .map(|ch| std::mem::take(&mut ch.block).into_iter())
        .collect();
    for _ in block.clone() {
        for b in &mut blocks {
            history.push(b.next().expect("one state per iteration"));
        }
    }
    let last = block.end - 1;
    if block.len() == ADAPT_WINDOW {
        // Robbins-Monro on log scale toward acceptance 0.234.
        let accepted: usize = chain_states
            .iter_mut()
            .map(|ch| std::mem::take(&mut ch.window_accepts))
            .sum();
        let rate = accepted as f64 / (ADAPT_WINDOW * chains) as f64;
        let gain = 1.0 / ((last / ADAPT_WINDOW + 1) as f64).sqrt();
        kernel.scale *= ((rate - 0.234) * 2.0 * gain).exp();
        // Covariance adaptation from the pooled history once it is informative.
        if history.len() > 20 * d * chains && last % 200 < ADAPT_WINDOW {
            let tail = &history[history.len() / 2..];
            let (_, c) = mean_cov(tail);
            kernel.chol = robust_cholesky(&c);
        }
    }
}

/// Diagnostics on the sampled coordinates.
fn diagnose(target: &Target<'_>, sampled: &Sampled, opts: &McmcOptions) -> McmcDiagnostics {
    let (m, d, t_ref) = (target.m, target.dim(), target.t_ref);
    let mut names = Vec::with_capacity(d);
    for c in target.components {
        let model = c.model.model();
        for (i, pn) in model.parameter_names().iter().enumerate() {
            if i == 0 && model.name() != "double_exponential" {
                names.push(format!("{}.level@{t_ref}", c.parameter));
            } else {
                names.push(format!("{}.{pn}", c.parameter));
            }
        }
    }
    for j in 0..m {
        names.push(format!("noise.ln_l{j}{j}"));
    }
    for i in 1..m {
        for j in 0..i {
            names.push(format!("noise.l{i}{j}"));
        }
    }
    let mut r_hats = Vec::with_capacity(d);
    let mut esss = Vec::with_capacity(d);
    for i in 0..d {
        let per: Vec<Vec<f64>> = sampled
            .kept
            .iter()
            .map(|ch| ch.iter().map(|x| x[i]).collect())
            .collect();
        r_hats.push(split_r_hat(&per));
        esss.push(effective_sample_size(&per));
    }
    McmcDiagnostics {
        chains: opts.chains,
        draws_per_chain: sampled.per_chain,
        burn_in: opts.burn_in,
        acceptance_rate: sampled.accepts as f64 / sampled.proposals.max(1) as f64,
        parameter_names: names,
        max_split_r_hat: r_hats.iter().copied().fold(f64::NAN, f64::max),
        min_effective_sample_size: esss.iter().copied().fold(f64::NAN, f64::min),
        split_r_hat: r_hats,
        effective_sample_size: esss,
    }
}

/// Posterior samples in absolute coordinates, chains interleaved, trimmed to `samples`, and
/// the posterior medians of the noise std and correlation.
fn collect(
    target: &Target<'_>,
    data: &[Observation],
    sampled: &Sampled,
    opts: &McmcOptions,
    diagnostics: McmcDiagnostics,
) -> McmcFit {
    let (m, dims) = (target.m, &target.dims);
    let mut samples = Vec::with_capacity(opts.samples);
    let mut stds: Vec<Vec<f64>> = vec![Vec::new(); m];
    let mut corrs: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); m]; m];
    'outer: for i in 0..sampled.per_chain {
        for ch in &sampled.kept {
            if samples.len() == opts.samples {
                break 'outer;
            }
            let x = &ch[i];
            let mut theta = vec![0.0; target.model_dim];
            let mut o = 0;
            for j in 0..m {
                target.theta(x, j, &mut theta[o..o + dims[j]]);
                o += dims[j];
            }
            samples.push(theta);
            let l = target.cholesky(x);
            let sigma = |a: usize, b: usize| (0..m).map(|k| l[a][k] * l[b][k]).sum::<f64>();
            for a in 0..m {
                stds[a].push(sigma(a, a).sqrt());
                for b in 0..m {
                    corrs[a][b].push(sigma(a, b) / (sigma(a, a) * sigma(b, b)).sqrt());
                }
            }
        }
    }
    let med = |v: &[f64]| crate::core::uncertain::quantile(v, 0.5).unwrap_or(f64::NAN);
    McmcFit {
        posterior: HealthPosterior {
            components: target.components.to_vec(),
            fit_start: data[0].cycle,
            current_cycle: data[data.len() - 1].cycle,
            samples,
        },
        noise_std: stds.iter().map(|s| med(s)).collect(),
        noise_correlation: corrs
            .iter()
            .map(|row| row.iter().map(|c| med(c)).collect())
            .collect(),
        diagnostics,
    }
}

/// Burn-in iterations between two adaptations of the proposal (the sync points of the chains).
const ADAPT_WINDOW: usize = 50;

/// Degrees of freedom of the independence proposal.
const NU: f64 = 5.0;

/// The independence proposal: a multivariate t_ν with location `mean` and scale L Lᵀ.
struct Independence {
    mean: Vec<f64>,
    chol: DMatrix<f64>,
}

/// The proposal all chains share during a block.
struct Kernel {
    scale: f64,
    chol: DMatrix<f64>,
    indep: Option<Independence>,
}

#[derive(Clone, Copy)]
enum Phase {
    BurnIn,
    Kept {
        burn_in: usize,
        thin: usize,
        per_chain: usize,
    },
}

/// One chain: its state, its own random stream and what it records.
struct Chain {
    x: Vec<f64>,
    lp: f64,
    rng: ChaCha8Rng,
    /// Scratch: normal draws and the proposal.
    z: Vec<f64>,
    y: Vec<f64>,
    /// States of the current burn-in block, one per iteration.
    block: Vec<Vec<f64>>,
    /// Accepted proposals of the current burn-in window.
    window_accepts: usize,
    kept: Vec<Vec<f64>>,
    accepts: usize,
    proposals: usize,
}

impl Chain {
    /// Runs iterations `iters` with a fixed kernel.
    fn run(&mut self, target: &Target<'_>, kernel: &Kernel, iters: Range<usize>, phase: Phase) {
        let d = self.x.len();
        let chi = ChiSquared::new(NU).expect("ν > 0");
        for iter in iters {
            let indep = match phase {
                Phase::Kept { .. } => kernel.indep.as_ref().filter(|_| self.rng.random::<bool>()),
                Phase::BurnIn => None,
            };
            for zi in &mut self.z {
                *zi = StandardNormal.sample(&mut self.rng);
            }
            let log_q_ratio = if let Some(ind) = indep {
                let w: f64 = chi.sample(&mut self.rng);
                let f = (NU / w).sqrt();
                for i in 0..d {
                    let dz: f64 = (0..=i).map(|j| ind.chol[(i, j)] * self.z[j]).sum();
                    self.y[i] = ind.mean[i] + f * dz;
                }
                let lq = |x: &[f64]| t_log_density(x, &ind.mean, &ind.chol, NU);
                lq(&self.x) - lq(&self.y)
            } else {
                for i in 0..d {
                    let dz: f64 = (0..=i).map(|j| kernel.chol[(i, j)] * self.z[j]).sum();
                    self.y[i] = self.x[i] + kernel.scale * dz;
                }
                0.0
            };
            let lp = target.log_density(&self.y);
            let accept =
                lp.is_finite() && (lp - self.lp + log_q_ratio) >= self.rng.random::<f64>().ln();
            if accept {
                std::mem::swap(&mut self.x, &mut self.y);
                self.lp = lp;
            }
            match phase {
                Phase::BurnIn => {
                    self.window_accepts += usize::from(accept);
                    self.block.push(self.x.clone());
                }
                Phase::Kept {
                    burn_in,
                    thin,
                    per_chain,
                } => {
                    self.proposals += 1;
                    self.accepts += usize::from(accept);
                    if (iter - burn_in).is_multiple_of(thin) && self.kept.len() < per_chain {
                        self.kept.push(self.x.clone());
                    }
                }
            }
        }
    }
}

/// Gauss-Newton covariance of the model block (with the residual covariance as the noise),
/// and the asymptotic variances of the noise coordinates; block-diagonal.
fn laplace_covariance(target: &Target<'_>, x0: &[f64], l: &DMatrix<f64>) -> DMatrix<f64> {
    let d = target.dim();
    let md = target.model_dim;
    let m = target.m;
    let n = target.t.len();
    let sigma = l * l.transpose();
    let sigma_inv = sigma
        .clone()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::identity(m, m));
    // Jacobian of μ (n·m rows) with respect to the model coordinates, by central differences.
    let mean_at = |x: &[f64]| -> Vec<f64> {
        let mut out = Vec::with_capacity(n * m);
        let mut th = [0.0; 8];
        for tk in &target.t {
            for j in 0..m {
                let dj = target.dims[j];
                target.theta(x, j, &mut th[..dj]);
                out.push(target.components[j].model.model().value(&th[..dj], *tk));
            }
        }
        out
    };
    let mut jac = DMatrix::<f64>::zeros(n * m, md);
    for i in 0..md {
        let h = 1e-6 * x0[i].abs().max(1e-6);
        let mut xp = x0.to_vec();
        let mut xm = x0.to_vec();
        xp[i] += h;
        xm[i] -= h;
        let (fp, fm) = (mean_at(&xp), mean_at(&xm));
        for r in 0..n * m {
            jac[(r, i)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    let mut info = DMatrix::<f64>::zeros(md, md);
    for k in 0..n {
        let jk = jac.rows(k * m, m);
        info += jk.transpose() * &sigma_inv * jk;
    }
    let mut cov = DMatrix::<f64>::zeros(d, d);
    let model_cov = info
        .clone()
        .try_inverse()
        .filter(|c| (0..md).all(|i| c[(i, i)] > 0.0))
        .unwrap_or_else(|| {
            DMatrix::from_diagonal(&DVector::from_iterator(
                md,
                (0..md).map(|i| (1e-2 * x0[i].abs().max(1e-8)).powi(2)),
            ))
        });
    cov.view_mut((0, 0), (md, md)).copy_from(&model_cov);
    let nf = n as f64;
    for j in 0..m {
        cov[(md + j, md + j)] = 1.0 / (2.0 * nf);
    }
    let mut k = md + m;
    for i in 1..m {
        for _j in 0..i {
            cov[(k, k)] = sigma[(i, i)] / nf;
            k += 1;
        }
    }
    cov
}

fn mean_cov(xs: &[Vec<f64>]) -> (Vec<f64>, DMatrix<f64>) {
    let d = xs[0].len();
    let n = xs.len() as f64;
    let mut mean = vec![0.0; d];
    for x in xs {
        for i in 0..d {
            mean[i] += x[i] / n;
        }
    }
    let mut c = DMatrix::<f64>::zeros(d, d);
    for x in xs {
        for i in 0..d {
            for j in 0..=i {
                c[(i, j)] += (x[i] - mean[i]) * (x[j] - mean[j]) / (n - 1.0);
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            c[(j, i)] = c[(i, j)];
        }
    }
    (mean, c)
}

/// Lower Cholesky factor, with growing diagonal jitter if the matrix is not positive definite.
pub(crate) fn robust_cholesky(c: &DMatrix<f64>) -> DMatrix<f64> {
    let d = c.nrows();
    let mut jitter = 0.0;
    let scale = (0..d)
        .map(|i| c[(i, i)].abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    for _ in 0..30 {
        let mut a = c.clone();
        for i in 0..d {
            a[(i, i)] += jitter;
        }
        if let Some(ch) = a.cholesky() {
            return ch.l();
        }
        jitter = if jitter == 0.0 {
            1e-12 * scale
        } else {
            jitter * 10.0
        };
    }
    DMatrix::from_diagonal(&DVector::from_iterator(
        d,
        (0..d).map(|i| c[(i, i)].abs().sqrt().max(1e-12)),
    ))
}

fn std_normal_vec(rng: &mut ChaCha8Rng, d: usize) -> Vec<f64> {
    (0..d).map(|_| StandardNormal.sample(rng)).collect()
}

/// log density (up to a constant) of the multivariate t_ν with location `mean` and scale L Lᵀ.
fn t_log_density(x: &[f64], mean: &[f64], l: &DMatrix<f64>, nu: f64) -> f64 {
    let d = x.len();
    let mut u = vec![0.0; d];
    let mut q = 0.0;
    for i in 0..d {
        let mut r = x[i] - mean[i];
        for j in 0..i {
            r -= l[(i, j)] * u[j];
        }
        u[i] = r / l[(i, i)];
        q += u[i] * u[i];
    }
    -0.5 * (nu + d as f64) * (1.0 + q / nu).ln()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::core::degradation::ModelKind;
    use crate::core::physics::HealthParameter;

    fn synthetic(seed: u64, rho: f64) -> Vec<Observation> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..110u32)
            .map(|k| {
                let t = f64::from(k);
                let (a, b): (f64, f64) = (
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                let e1 = 0.0012 * a;
                let e2 = 0.0006 * (rho * a + (1.0 - rho * rho).sqrt() * b);
                Observation {
                    cycle: k,
                    values: vec![1.28 - 5.7974e-4 * t + e1, 0.05 * (3.9e-3 * t).exp() + e2],
                    covariance: None,
                }
            })
            .collect()
    }

    /// The case-3 components (k_T linear, T_L exponential); also the particle tests'.
    pub(crate) fn case3_components() -> Vec<ComponentModel> {
        vec![
            ComponentModel {
                parameter: HealthParameter::TorqueConstant,
                model: ModelKind::Linear,
            },
            ComponentModel {
                parameter: HealthParameter::LoadTorque,
                model: ModelKind::Exponential,
            },
        ]
    }

    #[test]
    fn joint_fit_recovers_rates_and_noise_correlation_and_converges() {
        let data = synthetic(3, 0.8);
        let opts = McmcOptions {
            samples: 4000,
            burn_in: 1500,
            ..Default::default()
        };
        let fit = fit_mcmc(&case3_components(), &data, &opts, &|_| true).unwrap();
        let d = &fit.diagnostics;
        assert!(d.max_split_r_hat < 1.05, "R-hat {}", d.max_split_r_hat);
        assert!(
            d.min_effective_sample_size > 400.0,
            "ESS {}",
            d.min_effective_sample_size
        );
        assert!(
            d.acceptance_rate > 0.1 && d.acceptance_rate < 0.95,
            "acceptance {}",
            d.acceptance_rate
        );
        assert_eq!(fit.posterior.len(), 4000);
        // Rates within 4 posterior sd of the truth.
        for (idx, truth) in [(1usize, -5.7974e-4), (3, 3.9e-3)] {
            let v: Vec<f64> = fit.posterior.samples.iter().map(|s| s[idx]).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            assert!(
                (mean - truth).abs() < 4.0 * sd,
                "param {idx}: {mean} ± {sd} vs {truth}"
            );
        }
        assert!(
            (fit.noise_std[0] / 0.0012 - 1.0).abs() < 0.2,
            "σ kT {}",
            fit.noise_std[0]
        );
        assert!(
            (fit.noise_std[1] / 0.0006 - 1.0).abs() < 0.2,
            "σ TL {}",
            fit.noise_std[1]
        );
        assert!(
            (fit.noise_correlation[0][1] - 0.8).abs() < 0.1,
            "ρ {}",
            fit.noise_correlation[0][1]
        );
    }

    #[test]
    fn seeded_fit_is_bit_identical_with_one_two_and_three_threads() {
        // The chains run on the rayon pool with their own streams and sync at fixed iterations:
        // the draws, diagnostics and noise summaries must not depend on the thread count.
        let data = synthetic(7, 0.5);
        let opts = McmcOptions {
            samples: 2000,
            burn_in: 600,
            ..Default::default()
        };
        let run_with = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| fit_mcmc(&case3_components(), &data, &opts, &|_| true).unwrap())
        };
        let one = run_with(1);
        let bits = |f: &McmcFit| -> Vec<u64> {
            f.posterior
                .samples
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect()
        };
        for threads in [2, 3] {
            let other = run_with(threads);
            assert_eq!(bits(&one), bits(&other), "{threads} threads");
            assert_eq!(one, other, "{threads} threads");
        }
        // Distinct chains: each has its own stream, so no two chains repeat each other's draws.
        let per = one.diagnostics.draws_per_chain;
        assert_eq!(one.diagnostics.chains, 4);
        let chain0: Vec<&Vec<f64>> = one.posterior.samples.iter().step_by(4).take(per).collect();
        let chain1: Vec<&Vec<f64>> = one.posterior.samples[1..]
            .iter()
            .step_by(4)
            .take(per)
            .collect();
        assert_ne!(chain0, chain1);
    }

    #[test]
    fn seeded_fits_are_reproducible_and_cancellable() {
        let data = synthetic(5, 0.0);
        let opts = McmcOptions {
            samples: 400,
            burn_in: 300,
            ..Default::default()
        };
        let a = fit_mcmc(&case3_components(), &data, &opts, &|_| true).unwrap();
        let b = fit_mcmc(&case3_components(), &data, &opts, &|_| true).unwrap();
        assert_eq!(a.posterior.samples, b.posterior.samples);
        let err = fit_mcmc(&case3_components(), &data, &opts, &|f| f < 0.5).unwrap_err();
        assert_eq!(err, McmcError::Cancelled);
        let err = fit_mcmc(&case3_components(), &data[..2], &opts, &|_| true).unwrap_err();
        assert!(matches!(err, McmcError::TooFewObservations { .. }));
    }
}
