//! Pushing posterior samples of the health trajectories through the physics to system EOL.
//!
//! For a sample, S(t) = sys(x(h(t))) is one simulated cycle of the motor's declared performance
//! model and integrator ([`Performance::evaluate`], ≈ 600 affine steps). Evaluating S at every
//! future cycle of every sample would cost 10⁴ × 10³ simulations, so the first failing cycle is
//! found by a search instead ([`first_crossing`]): a safeguarded secant on the margin
//! S − threshold over integer cycles, started from the previous sample's crossing and the
//! margin's slope there (samples are similar), ending on two adjacent cycles, good then failed
//! — typically 3-5 evaluations per sample (the bracket-and-bisect search it replaced took 6-10).
//!
//! The search is exact (it returns the first integer cycle with S < threshold) when S(t) is
//! non-increasing over the range, which holds when every component model is monotone in its
//! degrading direction (linear and exponential models always are; a double exponential fitted
//! to a decaying series is over the range that matters). A sample whose S recovers and falls
//! again between two probes could have its first crossing missed; the search never reports a
//! cycle where S ≥ threshold.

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
    /// [`first_crossing`] for `guess`), and the guess for the next, similar sample; `s_start`
    /// is S at `start` if the caller knows it.
    pub fn system_eol(
        &self,
        s: usize,
        scenario: &Scenario,
        start: u32,
        end: u32,
        guess: Guess,
        s_start: Option<f64>,
    ) -> (Option<u32>, Guess) {
        // S − threshold < 0 exactly when S < threshold (IEEE subtraction keeps the sign).
        first_crossing(
            start,
            end,
            guess,
            s_start.map(|v| v - self.threshold),
            |t| self.performance(s, scenario, t) - self.threshold,
        )
    }
}

/// Where the crossing search of a sample starts: near the previous sample's crossing (with
/// the margin's fall per cycle there, if known), or, if the previous sample never failed, by
/// probing the end of the horizon first (one evaluation for a sample that does not fail either).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Guess {
    /// Start at this cycle.
    Near(u32),
    /// Start at this cycle, where the margin changes by about this much per cycle (< 0).
    Sloped(u32, f64),
    /// Probe the horizon end first.
    Never,
}

/// Smallest t in [start, end] with `margin(t) < 0` (a NaN margin is not a failure), assuming
/// the margin is non-increasing over the range (see the module docs); `at_start` is
/// `margin(start)` if the caller knows it.
///
/// A safeguarded secant search on the integer cycles: each probe is the first cycle past the
/// crossing of the line through the last two evaluated points (S is smooth in the cycle, so
/// this lands within a cycle or two of the crossing), kept strictly inside the bracket known so
/// far; a probe that did not halve the bracket is followed by a bisection, and the search
/// before the crossing is bracketed grows its step geometrically when the secant stalls. It
/// ends only with two adjacent cycles evaluated, good then failed, so for a monotone margin it
/// returns exactly the first failing cycle, whatever the guess: typically 3-5 evaluations per
/// sample near a good guess, never more than about three times a bisection's. It also returns
/// the guess for the next, similar sample: the crossing with the margin's fall per cycle there.
pub(crate) fn first_crossing(
    start: u32,
    end: u32,
    guess: Guess,
    at_start: Option<f64>,
    mut margin: impl FnMut(u32) -> f64,
) -> (Option<u32>, Guess) {
    let m0 = at_start.unwrap_or_else(|| margin(start));
    if m0 < 0.0 {
        return (Some(start), Guess::Near(start));
    }
    if start >= end {
        return (None, Guess::Never);
    }
    // `good`: the last cycle known not to fail (and its margin); `bad`: the first known to
    // fail, if any.
    let (mut good, mut m_good) = (start, m0);
    let mut bad: Option<(u32, f64)> = None;
    // The last two evaluated points, for the secant.
    let mut last = (start, m0);
    let (mut probe, mut hint) = match guess {
        Guess::Never => (end, None),
        Guess::Near(g) => (g.clamp(start + 1, end), None),
        Guess::Sloped(g, slope) => (g.clamp(start + 1, end), Some(slope)),
    };
    // Before the bracket: the least advance of the next probe, doubled at every probe.
    let mut min_advance = 1u32;
    let mut last_was_secant = false;
    loop {
        let width_before = bad.map_or(u32::MAX, |(b, _)| b - good);
        let m = margin(probe);
        let prev = std::mem::replace(&mut last, (probe, m));
        if m < 0.0 {
            bad = Some((probe, m));
        } else if probe >= end {
            return (None, Guess::Never);
        } else {
            (good, m_good) = (probe, m);
        }
        // The first failing cycle of the line through the last two points (after the first
        // probe: of the line with the hinted slope, if any).
        let slope = hint
            .take()
            .unwrap_or_else(|| (last.1 - prev.1) / (f64::from(last.0) - f64::from(prev.0)));
        let x = f64::from(last.0) - last.1 / slope;
        let secant = (slope < 0.0 && x.is_finite())
            .then(|| (x.floor() + 1.0).clamp(0.0, f64::from(u32::MAX)) as u32);
        probe = match bad {
            Some((b, m_bad)) if b - good == 1 => {
                let fall = m_bad - m_good;
                let next = if fall < 0.0 && fall.is_finite() {
                    Guess::Sloped(b, fall)
                } else {
                    Guess::Near(b)
                };
                return (Some(b), next);
            }
            Some((b, _)) => {
                // Strictly inside the bracket; after a secant probe that did not halve it,
                // a bisection.
                let width = b - good;
                let stalled = last_was_secant && 2 * width > width_before;
                last_was_secant = secant.is_some() && !stalled;
                match secant {
                    Some(p) if !stalled => p.clamp(good + 1, b - 1),
                    _ => good + width / 2,
                }
            }
            None => {
                // Not bracketed yet: the secant's crossing (a fixed step if S does not fall
                // between the points), at least `min_advance` further.
                let p = secant.unwrap_or_else(|| good.saturating_add(4 * min_advance));
                let p = p.max(good.saturating_add(min_advance));
                min_advance = min_advance.saturating_mul(2);
                p.clamp(good + 1, end)
            }
        };
    }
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

    /// The first failing cycle by brute force.
    fn scan(start: u32, end: u32, margin: impl Fn(u32) -> f64) -> Option<u32> {
        (start..=end).find(|&t| margin(t) < 0.0)
    }

    #[test]
    fn first_crossing_finds_a_switch_from_any_guess_with_few_evaluations() {
        let switch = |truth: u32| move |t: u32| if t >= truth { -1.0 } else { 1.0 };
        for truth in [0u32, 1, 5, 37, 364, 999, 1000] {
            for guess in [0u32, 3, 360, 370, 2000] {
                let mut evals = 0;
                let (r, _) = first_crossing(0, 1000, Guess::Near(guess), None, |t| {
                    evals += 1;
                    switch(truth)(t)
                });
                assert_eq!(r, Some(truth), "truth {truth} guess {guess}");
                assert!(evals <= 25, "{evals} evaluations");
            }
        }
        assert_eq!(
            first_crossing(0, 1000, Guess::Near(10), None, switch(5000)).0,
            None
        );
        // After a sample that never failed: one probe at the end decides a non-failing sample,
        // and a failing one is still found exactly.
        let mut evals = 0;
        let (never, _) = first_crossing(0, 1000, Guess::Never, Some(1.0), |t| {
            evals += 1;
            switch(5000)(t)
        });
        assert_eq!((never, evals), (None, 1));
        assert_eq!(
            first_crossing(0, 1000, Guess::Never, Some(1.0), switch(377)).0,
            Some(377)
        );
        assert_eq!(
            first_crossing(0, 1000, Guess::Near(3), Some(-1.0), |_| 1.0).0,
            Some(0)
        );
        // A margin of exactly 0 is not a failure; NaN is not either.
        assert_eq!(
            first_crossing(0, 100, Guess::Near(50), None, |t| 40.0 - f64::from(t)).0,
            Some(41)
        );
        assert_eq!(
            first_crossing(0, 100, Guess::Near(50), None, |_| f64::NAN).0,
            None
        );
    }

    #[test]
    fn first_crossing_is_exact_for_monotone_margins_and_fast_for_smooth_ones() {
        use rand::{RngExt as _, SeedableRng as _};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(7);
        // Evaluations (the start's included) of searches for a smooth margin's crossing:
        // started near it, and started from the guess a similar sample's search returned.
        let (mut near, mut guided) = ((0usize, 0usize), (0usize, 0usize));
        for case in 0..4000 {
            let start = rng.random_range(0..200u32);
            let end = start + rng.random_range(0..3000u32);
            let a: f64 = rng.random_range(0.5..2.0);
            let b: f64 = rng.random_range(1e-4..2e-2);
            let c: f64 = rng.random_range(-0.5..1.5);
            let t0 = f64::from(start);
            // Smooth decays (convex, concave, straight) and non-smooth monotone shapes.
            let kind = case % 6;
            let smooth = !matches!(kind, 3 | 4);
            let margin = move |scale: f64, t: u32| {
                let x = f64::from(t) - t0;
                let (a, b) = (a * scale, b / scale);
                match kind {
                    0 => a * (-b * x).exp() - c,
                    1 => c + 0.3 - a * ((b * x).exp() - 1.0),
                    2 => c - b * x,
                    3 => c - (b * x).floor() * 0.1,
                    4 => {
                        if x < c * 1000.0 {
                            a
                        } else {
                            -a
                        }
                    }
                    _ => c + 0.5 - (b * x).powi(3),
                }
            };
            let bound = 3 * (32 - (end - start + 1).leading_zeros()) + 4;
            // A sample, then a similar one (its parameters 1 % off), as the engine meets them.
            let mut returned = None;
            for scale in [1.0, 1.01] {
                let m = |t| margin(scale, t);
                let truth = scan(start, end, m);
                let mut guesses = vec![
                    Guess::Never,
                    Guess::Near(rng.random_range(0..=end.saturating_mul(2).max(1))),
                    Guess::Near(
                        truth
                            .unwrap_or(end)
                            .saturating_add(rng.random_range(0..7))
                            .saturating_sub(3),
                    ),
                ];
                guesses.extend(returned);
                for (g, guess) in guesses.into_iter().enumerate() {
                    let known = (case % 2 == 0).then(|| m(start));
                    let mut evals = 0u32;
                    let (r, next) = first_crossing(start, end, guess, known, |t| {
                        evals += 1;
                        m(t)
                    });
                    assert_eq!(r, truth, "case {case} kind {kind} guess {guess:?}");
                    assert!(evals <= bound, "case {case}: {evals} evaluations > {bound}");
                    let n = evals as usize + usize::from(known.is_none());
                    if smooth && truth.is_some_and(|t| t > start + 8) {
                        let tally = match g {
                            2 => Some(&mut near),
                            3 => Some(&mut guided),
                            _ => None,
                        };
                        if let Some(t) = tally {
                            t.0 += n;
                            t.1 += 1;
                        }
                    }
                    if g == 2 {
                        returned = Some(next);
                    }
                }
            }
        }
        // The bracket-and-bisect search this replaced took 6-10 evaluations per sample.
        let mean = |(n, k): (usize, usize)| n as f64 / k as f64;
        eprintln!("near guess {:.2}, guided {:.2}", mean(near), mean(guided));
        assert!(
            mean(near) <= 5.0,
            "near a guess: {:.2} evaluations",
            mean(near)
        );
        assert!(
            mean(guided) <= 4.0,
            "guided: {:.2} evaluations",
            mean(guided)
        );
    }
}
