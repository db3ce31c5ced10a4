//! Systems of members through the core's public API: a 3-of-4 redundant wheel set and a
//! sum criterion (the quadcopter's hover thrust), with sampled member forecasts.

use motor_phm::core::system::{LinearForecast, Member, SystemCriterion, system_prognosis};

fn members(f: &[LinearForecast]) -> Vec<Member<'_>> {
    f.iter()
        .enumerate()
        .map(|(i, f)| Member {
            name: format!("wheel {}", i + 1),
            forecast: f,
        })
        .collect()
}

/// Torque-like performance 14 mN·m declining at a per-sample rate, threshold 5 mN·m: member
/// EOL = ⌈9e-3 / rate⌉ (first t with 14e-3 − rate·t < 5e-3).
fn wheel(rates: impl Iterator<Item = f64>) -> LinearForecast {
    LinearForecast {
        samples: rates.map(|r| (0.014, r)).collect(),
        threshold: 0.005,
        initial: 0.014,
    }
}

#[test]
fn three_of_four_wheels_against_the_order_statistics() {
    // Four wheels with rate spreads; the 3-of-4 system fails at the second wheel failure of
    // each joint sample. Checked against a direct computation on the same samples.
    let n = 2000;
    let f: Vec<LinearForecast> = [1.0e-5, 2.0e-5, 3.0e-5, 4.0e-5]
        .iter()
        .map(|base| wheel((0..n).map(move |i| base * (0.8 + 0.4 * f64::from(i) / f64::from(n)))))
        .collect();
    // Decorrelate the members' samples (independent posteriors): reverse two of them.
    let mut f = f;
    f[1].samples.reverse();
    f[3].samples.rotate_left(777);
    let m = members(&f);
    let r = system_prognosis(&SystemCriterion::KOfN { k: 3 }, &m, 0, 10_000, 0.9, None).unwrap();
    let eol = |rate: f64| (9e-3 / rate).floor() as u32 + 1;
    let mut direct: Vec<u32> = (0..n as usize)
        .map(|s| {
            let mut e: Vec<u32> = f.iter().map(|w| eol(w.samples[s].1)).collect();
            e.sort_unstable();
            e[1]
        })
        .collect();
    direct.sort_unstable();
    let med = direct[direct.len().div_ceil(2) - 1];
    assert!(
        r.eol.median.unwrap().abs_diff(med) <= 1,
        "{:?} vs {med}",
        r.eol
    );
    // Replacing the fastest wheel adds life; the critical member is one of the two fastest.
    let crit = r.critical_member.clone().unwrap();
    assert!(crit == "wheel 4" || crit == "wheel 3", "{crit}");
    assert!(r.what_if[3].added_life_median > 0.0);
    // A 4-of-4 (series) system fails first, a 1-of-4 last.
    let series = system_prognosis(&SystemCriterion::Series, &m, 0, 10_000, 0.9, None).unwrap();
    let one = system_prognosis(&SystemCriterion::KOfN { k: 1 }, &m, 0, 10_000, 0.9, None).unwrap();
    assert!(series.eol.median < r.eol.median && r.eol.median < one.eol.median);
    assert!(system_prognosis(&SystemCriterion::KOfN { k: 0 }, &m, 0, 100, 0.9, None).is_err());
}

#[test]
fn sum_criterion_hover_thrust_interval_and_what_if() {
    // Rotors 1-3 hold 0.232 N; rotor 4 declines by U(1.5, 2.5) mN per flight. The vehicle
    // fails when Σ < 4 × 0.2133 N: t > 0.0748 / rate, so EOL ∈ (30, 50].
    let healthy = LinearForecast {
        samples: vec![(0.232, 0.0)],
        threshold: 0.2133,
        initial: 0.232,
    };
    let worn = LinearForecast {
        samples: (0..1001)
            .map(|i| (0.232, 0.0015 + 1e-6 * f64::from(i)))
            .collect(),
        threshold: 0.2133,
        initial: 0.232,
    };
    let f = vec![healthy.clone(), healthy.clone(), healthy, worn];
    let m = members(&f);
    let req = 4.0 * 0.2133;
    let r = system_prognosis(
        &SystemCriterion::SumBelow { requirement: req },
        &m,
        5,
        1000,
        0.9,
        None,
    )
    .unwrap();
    let exact = |rate: f64| ((4.0 * 0.232 - req) / rate).floor() as u32 + 1;
    assert_eq!(r.eol.median, Some(exact(0.002)));
    assert!(r.eol.lower.unwrap() >= exact(0.0025) && r.eol.upper.unwrap() <= exact(0.0015));
    assert_eq!(r.rul.median, Some(exact(0.002) - 5));
    assert_eq!(r.critical_member.as_deref(), Some("wheel 4"));
    assert_eq!(
        r.what_if[3].system_eol.median, None,
        "a new rotor 4 never fails"
    );
    assert_eq!(r.what_if[0].added_life_median, 0.0);
    // Its own threshold (0.2133 N) is crossed long before the vehicle's sum is.
    assert!(r.members[3].eol.median.unwrap() < r.eol.median.unwrap());
}
