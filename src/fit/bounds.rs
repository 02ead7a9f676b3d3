//! Bounds by a smooth change of variables: the minimiser works on an unbounded u and each
//! parameter is p = a + (b − a)(1 + sin u)/2 ∈ [a, b] (the transform of MINUIT, F. James,
//! *MINUIT Reference Manual*, CERN D506 §1.3). Every u is a parameter set inside the bounds,
//! so no evaluation ever leaves them; a parameter that wants to cross a bound settles on it
//! (where dp/du = 0, which the report flags). Standard errors are computed in p, never in u.

use crate::job::plan::Freed;

/// A start this close to a bound (relative to the range) is moved inside by this much:
/// at the bound dp/du = 0 and the minimiser could not move the parameter.
pub const START_INSET: f64 = 1e-3;

/// A parameter this close to a bound (relative to the range) is on it. p − a grows as the
/// square of u's distance from the bound, so a parameter that wants to cross the bound
/// approaches it ever more slowly and the minimiser's stopping rules leave it some 1e-6 to
/// 1e-5 of the range short (α0 = 0.50006 in [0.5, 20] in issue 31's case).
pub const AT_BOUND: f64 = 1e-4;

#[derive(Debug, Clone)]
pub struct Transform {
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl Transform {
    pub fn new(freed: &[Freed]) -> Transform {
        Transform {
            lo: freed.iter().map(|f| f.min).collect(),
            hi: freed.iter().map(|f| f.max).collect(),
        }
    }

    pub fn to_p(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .enumerate()
            .map(|(k, &u)| {
                let (a, b) = (self.lo[k], self.hi[k]);
                (a + (b - a) * (1.0 + u.sin()) / 2.0).clamp(a, b)
            })
            .collect()
    }

    pub fn to_u(&self, p: &[f64]) -> Vec<f64> {
        p.iter()
            .enumerate()
            .map(|(k, &p)| {
                let (a, b) = (self.lo[k], self.hi[k]);
                let inset = START_INSET * (b - a);
                let p = p.clamp(a + inset, b - inset);
                (2.0 * (p - a) / (b - a) - 1.0).asin()
            })
            .collect()
    }

    /// Whether p_k sits on a bound (within [`AT_BOUND`] of the range).
    pub fn at_bound(&self, k: usize, p: f64) -> bool {
        let (a, b) = (self.lo[k], self.hi[k]);
        let tol = AT_BOUND * (b - a);
        p - a <= tol || b - p <= tol
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t() -> Transform {
        Transform::new(&[Freed {
            name: "beta",
            start: 7.0,
            min: 0.1,
            max: 50.0,
            target: None,
        }])
    }

    #[test]
    fn every_u_maps_inside_the_bounds_and_back() {
        let t = t();
        for k in -2000..2000 {
            let u = k as f64 * 0.37;
            let p = t.to_p(&[u])[0];
            assert!((0.1..=50.0).contains(&p), "{u} -> {p}");
        }
        for p in [0.2, 1.0, 7.0, 49.0] {
            let back = t.to_p(&t.to_u(&[p]))[0];
            assert!((back - p).abs() < 1e-12 * 50.0, "{p} -> {back}");
        }
        // A start on a bound is moved inside by START_INSET of the range.
        let inside = t.to_p(&t.to_u(&[0.1]))[0];
        assert!((inside - (0.1 + START_INSET * 49.9)).abs() < 1e-12);
        assert!(t.at_bound(0, 50.0) && !t.at_bound(0, 49.0));
    }
}
