//! Where a global search starts: a Latin-hypercube design over the bounds of the freed
//! parameters (each parameter's range cut into as many strata as there are design points,
//! one point per stratum, the strata paired at random), seeded so that a fit is
//! reproducible. The user's `start` is the first start.
//!
//! A parameter whose bounds are positive and span a decade or more (β ∈ [0.1, 100]) is
//! spread log-uniformly: its scale is what is unknown, and a uniform spread would leave
//! its lowest decade with 1 % of the starts.

use crate::job::plan::Freed;

/// A small seeded generator (SplitMix64, Steele, Lea & Flood 2014): the design depends on
/// the seed alone, on every platform and thread count.
pub struct SplitMix(u64);

impl SplitMix {
    pub fn new(seed: u64) -> SplitMix {
        SplitMix(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Uniform in 0..n.
    fn below(&mut self, n: usize) -> usize {
        (self.uniform() * n as f64) as usize % n.max(1)
    }
}

/// Whether a parameter is spread on a log scale (positive bounds, a decade or more).
pub fn log_scaled(f: &Freed) -> bool {
    f.min > 0.0 && f.max / f.min >= 10.0
}

/// `count` starts: the user's start first, then a Latin hypercube of `count − 1` points.
pub fn starts(freed: &[Freed], count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut out = vec![freed.iter().map(|f| f.start).collect::<Vec<f64>>()];
    let m = count.saturating_sub(1);
    if m == 0 {
        return out;
    }
    let mut rng = SplitMix::new(seed);
    // Per parameter: a random pairing of strata with points (Fisher–Yates).
    let columns: Vec<Vec<f64>> = freed
        .iter()
        .map(|f| {
            let mut strata: Vec<usize> = (0..m).collect();
            for i in (1..m).rev() {
                let j = rng.below(i + 1);
                strata.swap(i, j);
            }
            strata
                .into_iter()
                .map(|s| {
                    let t = (s as f64 + rng.uniform()) / m as f64;
                    if log_scaled(f) {
                        f.min * (f.max / f.min).powf(t)
                    } else {
                        f.min + (f.max - f.min) * t
                    }
                })
                .collect()
        })
        .collect();
    for i in 0..m {
        out.push(columns.iter().map(|c| c[i]).collect());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn freed() -> Vec<Freed> {
        vec![
            Freed {
                name: "beta",
                start: 3.0,
                min: 0.1,
                max: 100.0,
                target: None,
            },
            Freed {
                name: "alpha0",
                start: 2.0,
                min: 0.0,
                max: 10.0,
                target: None,
            },
        ]
    }

    #[test]
    fn one_point_per_stratum_of_every_parameter_and_the_start_first() {
        let f = freed();
        let s = starts(&f, 33, 7);
        assert_eq!(s.len(), 33);
        assert_eq!(s[0], vec![3.0, 2.0]);
        let m = 32;
        // β log-uniform: stratum ⌊m · ln(β/min)/ln(max/min)⌋; α0 uniform.
        let mut seen = [vec![0; m], vec![0; m]];
        for p in &s[1..] {
            let t0 = (p[0] / 0.1).ln() / 1000f64.ln();
            let t1 = p[1] / 10.0;
            seen[0][(t0 * m as f64) as usize] += 1;
            seen[1][(t1 * m as f64) as usize] += 1;
            assert!((0.1..=100.0).contains(&p[0]) && (0.0..=10.0).contains(&p[1]));
        }
        assert!(seen.iter().all(|c| c.iter().all(|&n| n == 1)), "{seen:?}");
    }

    #[test]
    fn the_seed_alone_fixes_the_design() {
        let f = freed();
        assert_eq!(starts(&f, 17, 42), starts(&f, 17, 42));
        assert_ne!(starts(&f, 17, 42), starts(&f, 17, 43));
        assert_eq!(starts(&f, 1, 42).len(), 1);
    }
}
