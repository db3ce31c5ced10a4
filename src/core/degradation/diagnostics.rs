//! MCMC convergence diagnostics: split R-hat and effective sample size (Gelman et al., BDA3
//! §11.4-11.5; the ESS uses Geyer's initial monotone sequence on the multi-chain
//! autocorrelation, as Stan does).

/// Split R-hat of one scalar over chains (each chain split into halves). 1 at convergence;
/// > 1.01-1.05 signals chains that disagree. NaN with fewer than 4 draws per chain.
pub fn split_r_hat(chains: &[Vec<f64>]) -> f64 {
    let halves = split(chains);
    let n = halves.first().map_or(0, Vec::len);
    if n < 2 || halves.len() < 2 {
        return f64::NAN;
    }
    let (w, b) = within_between(&halves);
    let nf = n as f64;
    let var_plus = (nf - 1.0) / nf * w + b / nf;
    if w <= 0.0 {
        return if var_plus <= 0.0 { 1.0 } else { f64::INFINITY };
    }
    (var_plus / w).sqrt()
}

/// Effective sample size of one scalar over chains (split chains, Geyer initial monotone
/// sequence). At most the number of draws times log10 of it (anti-correlated chains can exceed
/// the draw count; the cap follows Stan).
pub fn effective_sample_size(chains: &[Vec<f64>]) -> f64 {
    let halves = split(chains);
    let m = halves.len();
    let n = halves.first().map_or(0, Vec::len);
    if n < 4 || m == 0 {
        return f64::NAN;
    }
    let nf = n as f64;
    let (w, b) = within_between(&halves);
    let var_plus = (nf - 1.0) / nf * w + if m > 1 { b / nf } else { 0.0 };
    if var_plus <= 0.0 {
        return (m * n) as f64;
    }
    let means: Vec<f64> = halves.iter().map(|c| c.iter().sum::<f64>() / nf).collect();
    // Mean over chains of the lag-t autocovariance (biased estimator, divisor n).
    let acov = |lag: usize| -> f64 {
        halves
            .iter()
            .zip(&means)
            .map(|(c, mu)| {
                (0..n - lag)
                    .map(|i| (c[i] - mu) * (c[i + lag] - mu))
                    .sum::<f64>()
                    / nf
            })
            .sum::<f64>()
            / m as f64
    };
    let rho = |lag: usize| 1.0 - (w - acov(lag)) / var_plus;
    // Geyer: sum pairs P_k = ρ_{2k} + ρ_{2k+1} while positive, forced monotone.
    let mut tau = -1.0;
    let mut prev_pair = f64::INFINITY;
    let mut lag = 0;
    while lag + 1 < n {
        let mut pair = rho(lag) + rho(lag + 1);
        if pair <= 0.0 {
            break;
        }
        if pair > prev_pair {
            pair = prev_pair;
        }
        tau += 2.0 * pair;
        prev_pair = pair;
        lag += 2;
    }
    let total = (m * n) as f64;
    let tau = tau.max(1.0 / total.log10().max(1.0));
    total / tau
}

fn split(chains: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = chains.iter().map(Vec::len).min().unwrap_or(0) / 2;
    chains
        .iter()
        .flat_map(|c| [c[..n].to_vec(), c[n..2 * n].to_vec()])
        .collect()
}

/// (W, B): mean within-chain variance and n × variance of the chain means.
fn within_between(chains: &[Vec<f64>]) -> (f64, f64) {
    let m = chains.len() as f64;
    let n = chains[0].len() as f64;
    let means: Vec<f64> = chains.iter().map(|c| c.iter().sum::<f64>() / n).collect();
    let grand = means.iter().sum::<f64>() / m;
    let w = chains
        .iter()
        .zip(&means)
        .map(|(c, mu)| c.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / (n - 1.0))
        .sum::<f64>()
        / m;
    let b = if m > 1.0 {
        n * means
            .iter()
            .map(|mu| (mu - grand) * (mu - grand))
            .sum::<f64>()
            / (m - 1.0)
    } else {
        0.0
    };
    (w, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn ar1(phi: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut x = 0.0;
        (0..n)
            .map(|_| {
                let e: f64 = StandardNormal.sample(&mut rng);
                x = phi * x + e;
                x
            })
            .collect()
    }

    #[test]
    fn ess_of_ar1_matches_theory() {
        // AR(1) with φ: τ = (1 + φ)/(1 − φ). φ = 0.5 → τ = 3.
        let chains: Vec<Vec<f64>> = (0..4).map(|s| ar1(0.5, 5000, s)).collect();
        let ess = effective_sample_size(&chains);
        let expected = 20_000.0 / 3.0;
        assert!(
            (ess / expected - 1.0).abs() < 0.15,
            "ess {ess} vs {expected}"
        );
        let iid: Vec<Vec<f64>> = (10..14).map(|s| ar1(0.0, 2000, s)).collect();
        let ess = effective_sample_size(&iid);
        assert!((ess / 8000.0 - 1.0).abs() < 0.15, "iid ess {ess}");
    }

    #[test]
    fn r_hat_is_one_for_agreeing_chains_and_large_for_shifted_ones() {
        let chains: Vec<Vec<f64>> = (0..4).map(|s| ar1(0.3, 2000, s)).collect();
        let r = split_r_hat(&chains);
        assert!((r - 1.0).abs() < 0.01, "r_hat {r}");
        let mut shifted = chains;
        shifted[0].iter_mut().for_each(|x| *x += 3.0);
        assert!(split_r_hat(&shifted) > 1.2);
    }
}
