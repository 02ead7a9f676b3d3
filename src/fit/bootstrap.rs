//! The bootstrap of a fit (`fit.bootstrap`): for targets whose errors are not known (or not
//! trusted), the spread of the parameters over refits to resampled data.
//!
//! Each resample draws, within every series of the data (an angle, a program, a target's
//! angle), as many points as it has, with replacement; a point drawn m times counts m times
//! in χ² (its residuals, both quantities, multiplied by √m), so the data are never copied.
//! Each resample is refitted by Levenberg–Marquardt from the best parameters (a local
//! minimisation: the resampled minimum is near the fit's). Resample `i` is drawn from
//! SplitMix64 seeded with `seed` and `i`, so the result depends on the seed alone, not on
//! threads. Reported: the mean and standard deviation of each parameter over the refits
//! that converged, and the 2.5 % and 97.5 % percentiles (linear interpolation between order
//! statistics) as its 95 % interval.
//!
//! Decision: points, not replicas. A fit's data carry a simulation's replica means and
//! standard errors, not the replicas themselves, so the resampling unit is the point; the
//! points of one series are correlated in strain, which the case bootstrap ignores (as the
//! covariance error does).

use serde::Serialize;

use super::design::SplitMix;

/// Fewest and most resamples a fit may ask for.
pub const MIN_SAMPLES: u32 = 10;
pub const MAX_SAMPLES: u32 = 10_000;
/// The interval reported: 95 %.
pub const LEVEL: f64 = 0.95;

/// One parameter over the refits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootParameter {
    pub name: String,
    pub mean: f64,
    /// Standard deviation over the refits (n − 1).
    pub std: f64,
    /// The 2.5 % and 97.5 % percentiles.
    pub lower: f64,
    pub upper: f64,
}

/// What the bootstrap found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bootstrap {
    pub samples: u32,
    pub seed: u64,
    /// `points`: points resampled within each series.
    pub resampled: &'static str,
    /// Refits that converged (the statistics are theirs).
    pub converged: usize,
    /// Refits that did not converge, jammed or failed.
    pub failed: usize,
    pub level: f64,
    pub parameters: Vec<BootParameter>,
}

/// The generator of resample `i`.
pub fn rng(seed: u64, i: u32) -> SplitMix {
    let mut mix = SplitMix::new(seed);
    let base = mix.next_u64();
    SplitMix::new(base ^ u64::from(i).wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// √(multiplicity) of every residual for one resample: `series` the points of each series in
/// residual order, every series' `quantities` blocks of its points one after the other.
pub fn weights(series: &[usize], quantities: usize, rng: &mut SplitMix) -> Vec<f64> {
    let mut out = Vec::with_capacity(series.iter().sum::<usize>() * quantities);
    for &n in series {
        let mut count = vec![0u32; n];
        for _ in 0..n {
            let k = ((rng.uniform() * n as f64) as usize).min(n - 1);
            count[k] += 1;
        }
        for _ in 0..quantities {
            out.extend(count.iter().map(|&c| f64::from(c).sqrt()));
        }
    }
    out
}

/// The `q` quantile of sorted values (linear between order statistics).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let x = q * (n - 1) as f64;
    let lo = x.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (x - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Mean, spread and interval of each parameter over `draws` (one parameter vector per
/// converged refit).
pub fn summarise(names: &[String], draws: &[Vec<f64>]) -> Vec<BootParameter> {
    names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let mut v: Vec<f64> = draws.iter().map(|d| d[k]).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
            BootParameter {
                name: name.clone(),
                mean,
                std: var.sqrt(),
                lower: percentile(&v, (1.0 - LEVEL) / 2.0),
                upper: percentile(&v, (1.0 + LEVEL) / 2.0),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_resample_draws_each_series_size_and_depends_on_the_seed_alone() {
        let w = weights(&[5, 3], 2, &mut rng(7, 0));
        assert_eq!(w.len(), 16);
        // Per series the multiplicities add up to its points, both quantities alike.
        let m: Vec<f64> = w.iter().map(|x| x * x).collect();
        assert!((m[..5].iter().sum::<f64>() - 5.0).abs() < 1e-12);
        assert_eq!(m[..5], m[5..10]);
        assert!((m[10..13].iter().sum::<f64>() - 3.0).abs() < 1e-12);
        assert_eq!(w, weights(&[5, 3], 2, &mut rng(7, 0)));
        assert_ne!(w, weights(&[5, 3], 2, &mut rng(7, 1)));
    }

    #[test]
    fn percentiles_interpolate_order_statistics_and_the_spread_is_the_sample_one() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.025), 2.5);
        assert_eq!(percentile(&v, 0.975), 97.5);
        let s = summarise(&["x".into()], &[vec![1.0], vec![2.0], vec![3.0], vec![4.0]]);
        assert_eq!(s[0].mean, 2.5);
        // Sample variance of 1..4: 5/3.
        assert!((s[0].std - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }
}
