//! Error bars of simulated quantities: the standard error over independent replicas, and
//! block averaging (Flyvbjerg & Petersen 1989) for the mean of one correlated time series.

/// Mean and standard error of the mean of independent samples (`None` for the error with
/// fewer than two samples).
pub fn mean_and_standard_error(samples: &[f64]) -> (f64, Option<f64>) {
    let n = samples.len();
    if n == 0 {
        return (f64::NAN, None);
    }
    let mean = samples.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, None);
    }
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, Some((var / n as f64).sqrt()))
}

/// Fewest blocks a blocking level may have to count.
const MIN_BLOCKS: usize = 4;

/// The blocking analysis of a correlated stationary series (H. Flyvbjerg and H. G. Petersen,
/// J. Chem. Phys. 91, 461 (1989)): the series is halved repeatedly into block means and the
/// naive standard error of the mean computed at each level; it grows with the block length
/// until blocks are longer than the correlation, then stays on a plateau.
///
/// The block length is chosen by the criterion of U. Wolff (Comput. Phys. Commun. 156, 143
/// (2004)) as automated by Lee, Booth and Alavi (Phys. Rev. B 84, 245117 (2011), "pyblock"):
/// the shortest block B (in samples) with B³ > 2 N (SE_B/SE_1)⁴, N the number of samples —
/// blocks long enough that the correlation left between them is negligible against the
/// statistical error of SE_B itself. When no level with at least [`MIN_BLOCKS`] blocks meets
/// it the series is too short for its correlation: the largest error over the levels is kept
/// and the analysis says it has not converged (the error is then a lower bound).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blocking {
    /// Samples analysed.
    pub samples: usize,
    /// Mean and sample variance of one sample.
    pub mean: f64,
    pub variance: f64,
    /// Chosen block length (samples) and the standard error of the mean there.
    pub block: usize,
    pub standard_error: f64,
    /// Statistical inefficiency g = N SE²/variance (1 for independent samples; the number of
    /// samples one independent sample is worth).
    pub inefficiency: f64,
    /// Whether a level met the criterion.
    pub converged: bool,
}

impl Blocking {
    /// Correlation of neighbouring samples of the AR(1) (exponentially correlated) series
    /// with this inefficiency: g = (1 + ρ)/(1 − ρ).
    pub fn lag_one_correlation(&self) -> f64 {
        let g = self.inefficiency.max(1.0);
        (g - 1.0) / (g + 1.0)
    }
}

/// The blocking analysis of `series` (`None` with fewer than [`MIN_BLOCKS`] samples or a
/// non-finite value).
pub fn blocking(series: &[f64]) -> Option<Blocking> {
    let n = series.len();
    if n < MIN_BLOCKS || series.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let (mean, se1) = mean_and_standard_error(series);
    let se1 = se1?;
    let variance = se1 * se1 * n as f64;
    let mut blocks = series.to_vec();
    let mut block = 1usize;
    let mut largest = (1usize, se1);
    let mut chosen = None;
    while blocks.len() >= MIN_BLOCKS {
        if let (_, Some(se)) = mean_and_standard_error(&blocks) {
            if se > largest.1 {
                largest = (block, se);
            }
            let ratio = if se1 > 0.0 { se / se1 } else { 1.0 };
            if chosen.is_none() && (block as f64).powi(3) > 2.0 * n as f64 * ratio.powi(4) {
                chosen = Some((block, se));
            }
        }
        blocks = blocks
            .chunks_exact(2)
            .map(|c| 0.5 * (c[0] + c[1]))
            .collect();
        block *= 2;
    }
    let ((block, se), converged) = match chosen {
        Some(c) => (c, true),
        None => (largest, false),
    };
    let inefficiency = if variance > 0.0 {
        (n as f64 * se * se / variance).max(1.0)
    } else {
        1.0
    };
    Some(Blocking {
        samples: n,
        mean,
        variance,
        block,
        standard_error: se,
        inefficiency,
        converged,
    })
}

/// Standard error of the mean of a correlated stationary series by the [`blocking`]
/// analysis (`None` with fewer than [`MIN_BLOCKS`] samples).
pub fn block_standard_error(series: &[f64]) -> Option<f64> {
    blocking(series).map(|b| b.standard_error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::rng::Rng;

    /// Standard normal deviates by Box–Muller from the project's seeded generator.
    fn normals(seed: u64, n: usize) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                let (u1, u2) = (1.0 - rng.uniform(), rng.uniform());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect()
    }

    #[test]
    fn standard_error_of_a_few_numbers() {
        let (m, se) = mean_and_standard_error(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        // s² = 5/3, se = sqrt(5/12).
        assert!((se.unwrap() - (5.0f64 / 12.0).sqrt()).abs() < 1e-15);
        assert_eq!(mean_and_standard_error(&[7.0]), (7.0, None));
    }

    #[test]
    fn blocking_of_independent_samples_is_the_naive_error() {
        let x = normals(3, 1 << 14);
        let se = block_standard_error(&x).unwrap();
        let expected = 1.0 / (x.len() as f64).sqrt();
        // The max over levels of noisy estimates: within ~25 % of σ/√n, never far below.
        assert!(
            se > 0.9 * expected && se < 1.3 * expected,
            "{se} vs {expected}"
        );
    }

    #[test]
    fn blocking_of_an_ar1_series_recovers_the_correlated_error() {
        // x_t = ρ x_{t−1} + √(1−ρ²) ε_t has unit variance and an integrated correlation
        // that inflates the error of the mean by √((1+ρ)/(1−ρ)) = 3 for ρ = 0.8.
        let rho: f64 = 0.8;
        let e = normals(11, 1 << 16);
        let mut x = Vec::with_capacity(e.len());
        let mut prev = 0.0;
        for eps in e {
            prev = rho * prev + (1.0 - rho * rho).sqrt() * eps;
            x.push(prev);
        }
        let se = block_standard_error(&x).unwrap();
        let expected = 3.0 / (x.len() as f64).sqrt();
        let naive = mean_and_standard_error(&x).1.unwrap();
        assert!(naive < 0.5 * expected, "the naive error underestimates");
        assert!(
            se > 0.8 * expected && se < 1.35 * expected,
            "{se} vs {expected}"
        );
    }

    #[test]
    fn the_blocking_criterion_picks_a_block_past_the_correlation_and_flags_short_series() {
        let rho: f64 = 0.9;
        let e = normals(5, 1 << 15);
        let mut x = Vec::with_capacity(e.len());
        let mut prev = 0.0;
        for eps in e {
            prev = rho * prev + (1.0 - rho * rho).sqrt() * eps;
            x.push(prev);
        }
        let b = blocking(&x).unwrap();
        // g = (1 + ρ)/(1 − ρ) = 19; the correlation time is ≈ 10 samples.
        assert!(b.converged && b.block >= 16, "{b:?}");
        assert!(b.inefficiency > 14.0 && b.inefficiency < 25.0, "{b:?}");
        assert!((b.lag_one_correlation() - rho).abs() < 0.03, "{b:?}");
        // 64 samples of the same series cannot resolve that correlation.
        let short = blocking(&x[..64]).unwrap();
        assert!(!short.converged, "{short:?}");
    }
}
