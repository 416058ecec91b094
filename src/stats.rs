//! The crate's statistics: of one evaluation's scores (mean, standard deviation, median), and
//! across independent runs, after Agarwal et al. 2021 ("Deep RL at the Edge of the
//! Statistical Precipice", `rliable`): the mean, the median and the interquartile mean (IQM), each
//! with a 95% percentile-bootstrap confidence interval over runs (with one task, the stratified
//! bootstrap resamples the runs with replacement), and the share of runs past a threshold.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

/// Bootstrap resamples (rliable's default is 50,000; 10,000 keeps the report's CIs stable to
/// about 1%).
pub const RESAMPLES: usize = 10_000;

/// A point estimate and its 95% confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// The interval's low end.
    pub low: f64,
    /// The interval's high end.
    pub high: f64,
}

/// The aggregate figures of a set of runs' scores.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Aggregate {
    /// Runs counted.
    pub runs: usize,
    /// Their mean, with its interval.
    pub mean: Estimate,
    /// Their median, with its interval.
    pub median: Estimate,
    /// Their interquartile mean, with its interval.
    pub iqm: Estimate,
    /// Runs whose score is at least `threshold`, as a share of all runs.
    pub share_past: f64,
    /// The score a run should pass.
    pub threshold: f64,
}

/// The mean.
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// The population standard deviation (over `n`, as numpy's `std`).
pub fn std(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

/// The median (of an even count, the mean of the middle two).
pub fn median(x: &[f64]) -> f64 {
    let s = sorted(x);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// The interquartile mean: the mean of the middle half, as `scipy.stats.trim_mean(x, 0.25)`
/// (which rliable uses) cuts `floor(n / 4)` values off each end.
pub fn iqm(x: &[f64]) -> f64 {
    let s = sorted(x);
    let cut = s.len() / 4;
    mean(&s[cut..s.len() - cut])
}

fn sorted(x: &[f64]) -> Vec<f64> {
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    s
}

/// `statistic` of `x` with its 95% percentile-bootstrap interval (`RESAMPLES` resamples from a
/// generator seeded with `seed`: the same runs give the same interval).
pub fn bootstrap(x: &[f64], statistic: fn(&[f64]) -> f64, seed: u64) -> Estimate {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut sample = vec![0.0; x.len()];
    let mut values: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            for s in sample.iter_mut() {
                *s = x[rng.random_range(0..x.len())];
            }
            statistic(&sample)
        })
        .collect();
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Estimate {
        value: statistic(x),
        low: at(0.025),
        high: at(0.975),
    }
}

/// The aggregate figures of `scores` (one per run; at least one).
pub fn aggregate(scores: &[f64], threshold: f64) -> Aggregate {
    assert!(!scores.is_empty(), "no runs to aggregate");
    Aggregate {
        runs: scores.len(),
        mean: bootstrap(scores, mean, 1),
        median: bootstrap(scores, median, 2),
        iqm: bootstrap(scores, iqm, 3),
        share_past: scores.iter().filter(|&&s| s >= threshold).count() as f64 / scores.len() as f64,
        threshold,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_iqm_is_the_mean_of_the_middle_half() {
        assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        // scipy.stats.trim_mean([0, 1, 2, 3, 100], 0.25) == 2.0: one value cut off each end.
        assert_eq!(iqm(&[100.0, 0.0, 3.0, 1.0, 2.0]), 2.0);
        assert_eq!(iqm(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]), 3.5);
        assert_eq!(median(&[5.0, 1.0, 3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    #[test]
    fn bootstrap_intervals_hold_the_estimate_and_repeat() {
        let x = [10.0, 0.0, 4000.0, 2500.0, 3100.0];
        let a = aggregate(&x, 1000.0);
        for e in [a.mean, a.median, a.iqm] {
            assert!(e.low <= e.value && e.value <= e.high, "{e:?}");
            assert!(e.low >= 0.0 && e.high <= 4000.0, "{e:?}");
        }
        assert_eq!(a.share_past, 0.6);
        assert_eq!(a, aggregate(&x, 1000.0), "same runs, same intervals");
        // One run: no spread.
        let one = aggregate(&[7.0], 5.0);
        assert_eq!((one.iqm.low, one.iqm.high, one.share_past), (7.0, 7.0, 1.0));
    }
}
