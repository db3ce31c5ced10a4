//! Pushing posterior samples of the health trajectories through the physics to system EOL.
//!
//! For a sample, S(t) = sys(x(h(t))) is one simulated cycle of the motor's declared performance
//! model and integrator ([`Performance::evaluate`], ≈ 600 affine steps). Evaluating S at every
//! future cycle of every sample would cost 10⁴ × 10³ simulations, so the first failing cycle is
//! found by a bracket-and-bisect search instead: start at a guess (the previous sample's EOL;
//! samples are similar), step by 4, 8, 16, … cycles toward the crossing until it is bracketed,
//! then bisect to one cycle — typically 6-10 evaluations per sample.
//!
//! The search is exact (it returns the first integer cycle with S < threshold) when S(t) is
//! non-increasing over the bracket, which holds when every component model is monotone in its
//! degrading direction (linear and exponential models always are; a double exponential fitted
//! to a decaying series is over the range that matters). A sample whose S recovers and falls
//! again inside one bracket step could have its first crossing missed; the search never reports
//! a cycle where S ≥ threshold.

use crate::core::degradation::HealthPosterior;
use crate::core::physics::MotorParams;
use crate::core::physics::performance::Performance;
use rayon::prelude::*;
use std::ops::Range;

/// How a component is treated from the replacement cycle on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Treatment {
    /// Not replaced: the fitted trajectory.
    Fitted,
    /// Reset to its initial value, stays there.
    Frozen,
    /// Reset to its initial value, degrades again with its fitted model from the replacement.
    Restart,
}

/// A what-if scenario: per-component treatment from cycle `at` on.
#[derive(Clone, Debug)]
pub(crate) struct Scenario {
    pub at: u32,
    pub treatment: Vec<Treatment>,
}

impl Scenario {
    pub fn none(m: usize) -> Self {
        Self {
            at: u32::MAX,
            treatment: vec![Treatment::Fitted; m],
        }
    }
}

pub(crate) struct Engine<'a> {
    pub perf: Performance,
    pub nominal: MotorParams,
    /// Failure threshold on S.
    pub threshold: f64,
    pub posterior: &'a HealthPosterior,
    /// Initial (nominal) value of each component.
    pub initial: Vec<f64>,
    offsets: Vec<usize>,
    dims: Vec<usize>,
}

impl<'a> Engine<'a> {
    pub fn new(
        perf: Performance,
        nominal: MotorParams,
        threshold: f64,
        posterior: &'a HealthPosterior,
    ) -> Self {
        let m = posterior.components.len();
        Self {
            initial: posterior
                .components
                .iter()
                .map(|c| nominal.get(c.parameter))
                .collect(),
            offsets: (0..m).map(|j| posterior.offset(j)).collect(),
            dims: posterior
                .components
                .iter()
                .map(|c| c.model.model().dim())
                .collect(),
            perf,
            nominal,
            threshold,
            posterior,
        }
    }

    /// Component j's value in sample s at cycle t under `scenario`.
    #[inline]
    pub fn component(&self, s: usize, j: usize, scenario: &Scenario, t: f64) -> f64 {
        let c = &self.posterior.components[j];
        let theta = &self.posterior.samples[s][self.offsets[j]..self.offsets[j] + self.dims[j]];
        if t >= f64::from(scenario.at) {
            match scenario.treatment[j] {
                Treatment::Fitted => {}
                Treatment::Frozen => return self.initial[j],
                Treatment::Restart => {
                    return c.model.model().restarted_value(
                        theta,
                        self.initial[j],
                        f64::from(scenario.at),
                        t,
                    );
                }
            }
        }
        c.model.value(theta, t)
    }

    /// System performance S of sample s at cycle t.
    pub fn performance(&self, s: usize, scenario: &Scenario, t: u32) -> f64 {
        let tf = f64::from(t);
        let mut p = self.nominal;
        for (j, c) in self.posterior.components.iter().enumerate() {
            p.set(c.parameter, self.component(s, j, scenario, tf));
        }
        self.perf.evaluate(&p)
    }

    /// First cycle in [start, end] at which sample s's S is below the threshold (see
    /// [`first_failure`] for `guess` and `start_failed`).
    pub fn system_eol(
        &self,
        s: usize,
        scenario: &Scenario,
        start: u32,
        end: u32,
        guess: Guess,
        start_failed: Option<bool>,
    ) -> Option<u32> {
        first_failure(start, end, guess, start_failed, |t| {
            self.performance(s, scenario, t) < self.threshold
        })
    }
}

/// Where the crossing search of a sample starts: near the previous sample's crossing, or, if
/// the previous sample never failed, by probing the end of the horizon first (one evaluation
/// for a sample that does not fail either).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Guess {
    /// Start at this cycle.
    Near(u32),
    /// Probe the horizon end first.
    Never,
}

impl Guess {
    /// The guess for the next sample after a search returned `r`.
    pub fn after(r: Option<u32>) -> Self {
        r.map_or(Self::Never, Self::Near)
    }
}

/// Smallest t in [start, end] with `failed(t)`, assuming `failed` switches once from false to
/// true (see the module docs). `start_failed` is `failed(start)` if the caller knows it.
pub(crate) fn first_failure(
    start: u32,
    end: u32,
    guess: Guess,
    start_failed: Option<bool>,
    mut failed: impl FnMut(u32) -> bool,
) -> Option<u32> {
    if start_failed.unwrap_or_else(|| failed(start)) {
        return Some(start);
    }
    if start >= end {
        return None;
    }
    let mut good = start;
    let mut bad;
    match guess {
        Guess::Never => {
            if !failed(end) {
                return None;
            }
            bad = end;
        }
        Guess::Near(guess) => {
            let g = guess.clamp(start + 1, end);
            if failed(g) {
                bad = g;
                let mut step = 4u32;
                while bad - good > 1 {
                    let q = bad.saturating_sub(step);
                    if q <= good {
                        break;
                    }
                    if failed(q) {
                        bad = q;
                        step = step.saturating_mul(2);
                    } else {
                        good = q;
                        break;
                    }
                }
            } else {
                good = g;
                let mut step = 4u32;
                loop {
                    if good >= end {
                        return None;
                    }
                    let q = good.saturating_add(step).min(end);
                    if failed(q) {
                        bad = q;
                        break;
                    }
                    good = q;
                    step = step.saturating_mul(2);
                }
            }
        }
    }
    while bad - good > 1 {
        let mid = good + (bad - good) / 2;
        if failed(mid) {
            bad = mid;
        } else {
            good = mid;
        }
    }
    Some(bad)
}

/// Samples per unit of parallel work. Fixed, so the work split (and each chunk's search
/// guesses, which restart at every chunk) does not depend on the number of threads.
pub(crate) const CHUNK: usize = 256;

/// Chunks per call of the caller's progress check.
const CHUNKS_PER_BATCH: usize = 8;

/// Maps `f` over `0..n` on the rayon pool in chunks of [`CHUNK`] indices, in order: `f` gets
/// a chunk's range and returns one value per index (so a chunk may carry state, such as the
/// previous sample's EOL as the next search's guess, from one index to the next). Between
/// batches of chunks, `keep_going(done)` runs on the calling thread; returning `false` stops
/// with `None`. The result is the same for any thread count.
pub(crate) fn par_chunks<T: Send>(
    n: usize,
    keep_going: impl Fn(usize) -> bool,
    f: impl Fn(Range<usize>) -> Vec<T> + Sync,
) -> Option<Vec<T>> {
    let mut out = Vec::with_capacity(n);
    let batch = CHUNK * CHUNKS_PER_BATCH;
    let mut start = 0;
    while start < n {
        if !keep_going(start) {
            return None;
        }
        let stop = (start + batch).min(n);
        let parts: Vec<Vec<T>> = (start..stop)
            .step_by(CHUNK)
            .collect::<Vec<usize>>()
            .into_par_iter()
            .map(|c| f(c..(c + CHUNK).min(stop)))
            .collect();
        for part in parts {
            out.extend(part);
        }
        start = stop;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_failure_finds_the_switch_from_any_guess_with_few_evaluations() {
        for truth in [0u32, 1, 5, 37, 364, 999, 1000] {
            for guess in [0u32, 3, 360, 370, 2000] {
                let mut evals = 0;
                let r = first_failure(0, 1000, Guess::Near(guess), None, |t| {
                    evals += 1;
                    t >= truth
                });
                assert_eq!(r, Some(truth), "truth {truth} guess {guess}");
                assert!(evals <= 25, "{evals} evaluations");
            }
        }
        assert_eq!(
            first_failure(0, 1000, Guess::Near(10), None, |t| t >= 5000),
            None
        );
        // After a sample that never failed: one probe at the end decides a non-failing sample,
        // and a failing one is still found exactly.
        let mut evals = 0;
        let never = first_failure(0, 1000, Guess::Never, Some(false), |t| {
            evals += 1;
            t >= 5000
        });
        assert_eq!((never, evals), (None, 1));
        assert_eq!(
            first_failure(0, 1000, Guess::Never, Some(false), |t| t >= 377),
            Some(377)
        );
        assert_eq!(
            first_failure(0, 1000, Guess::Near(3), Some(true), |_| false),
            Some(0)
        );
        let mut evals = 0;
        first_failure(109, 5000, Guess::Near(366), Some(false), |t| {
            evals += 1;
            t >= 364
        });
        assert!(evals <= 5, "near guess: {evals}");
    }
}
