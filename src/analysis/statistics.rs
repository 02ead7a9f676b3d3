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

/// Standard error of the mean of a correlated stationary series by block averaging: the
/// series is halved repeatedly into block means, the naive standard error computed at each
/// level, and the largest over levels with at least [`MIN_BLOCKS`] blocks returned (the
/// plateau value once blocks are longer than the correlation; conservative before it).
/// `None` with fewer than [`MIN_BLOCKS`] samples.
pub fn block_standard_error(series: &[f64]) -> Option<f64> {
    if series.len() < MIN_BLOCKS {
        return None;
    }
    let mut blocks = series.to_vec();
    let mut best: f64 = 0.0;
    while blocks.len() >= MIN_BLOCKS {
        if let (_, Some(se)) = mean_and_standard_error(&blocks) {
            best = best.max(se);
        }
        blocks = blocks
            .chunks_exact(2)
            .map(|c| 0.5 * (c[0] + c[1]))
            .collect();
    }
    Some(best)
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
}
