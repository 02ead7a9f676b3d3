//! Eigen-decomposition of the fabric operator M, for evaluating exp(Mγ) at many strains at the
//! cost of six complex exponentials per strain (instead of one 7×7 Padé exponential).
//!
//! M is real and non-symmetric; its eigenvalues come in real values and conjugate pairs (the
//! oscillating modes of the preshear). Eigenvectors are found by inverse iteration in complex
//! arithmetic. The decomposition is only used when it reconstructs M to near rounding and
//! the eigenvector matrix is well conditioned; otherwise callers fall back to the Padé
//! exponential, which is exact for any M.

use nalgebra::{Complex, Matrix6, Vector6};

type C = Complex<f64>;
type CMatrix6 = Matrix6<C>;
type CVector6 = Vector6<C>;

/// Largest accepted ‖V‖·‖V⁻¹‖ (max-row-sum norms): rounding is amplified by at most this.
const MAX_CONDITION: f64 = 1e3;

/// M = V Λ V⁻¹.
#[derive(Debug, Clone)]
pub struct Spectral {
    values: CVector6,
    /// The real and imaginary parts of V, column k at `[k]`: contiguous rows for
    /// [`Spectral::evaluate`], which the compiler then does two rows at a time.
    vectors_re: [[f64; 6]; 6],
    vectors_im: [[f64; 6]; 6],
    inverse: CMatrix6,
    /// ‖V‖·‖V⁻¹‖: rounding errors of an evaluation are this many ulps of the state.
    pub condition: f64,
}

fn norm_inf(m: &CMatrix6) -> f64 {
    (0..6)
        .map(|i| (0..6).map(|j| m[(i, j)].norm()).sum::<f64>())
        .fold(0.0, f64::max)
}

impl Spectral {
    /// Decompose `m`, or `None` if it is not safely diagonalisable.
    pub fn new(m: &Matrix6<f64>) -> Option<Spectral> {
        if m.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let values = m.complex_eigenvalues();
        let mc: CMatrix6 = m.map(|x| C::new(x, 0.0));
        let scale = m.amax().max(f64::MIN_POSITIVE);
        let mut vectors = CMatrix6::zeros();
        for (k, lambda) in values.iter().enumerate() {
            // Shift slightly off the eigenvalue so that the system is solvable; two inverse
            // iterations from a generic start converge to machine precision.
            let shift = lambda + C::new(1e-10 * scale, 1e-10 * scale);
            let lu = (mc - CMatrix6::identity() * shift).lu();
            let mut v =
                CVector6::from_fn(|i, _| C::new(1.0 + 0.1 * i as f64, 0.3 - 0.05 * i as f64));
            for _ in 0..3 {
                v = lu.solve(&v)?;
                let n = v.norm();
                if !n.is_finite() || n == 0.0 {
                    return None;
                }
                v /= C::new(n, 0.0);
            }
            vectors.set_column(k, &v);
        }
        let inverse = vectors.lu().try_inverse()?;
        let condition = norm_inf(&vectors) * norm_inf(&inverse);
        if !condition.is_finite() || condition > MAX_CONDITION {
            return None;
        }
        let rebuilt = vectors * CMatrix6::from_diagonal(&values) * inverse;
        let residual = (rebuilt - mc).iter().map(|z| z.norm()).fold(0.0, f64::max);
        if residual > 1e-12 * scale * condition {
            return None;
        }
        let part = |f: fn(&C) -> f64| -> [[f64; 6]; 6] {
            std::array::from_fn(|k| std::array::from_fn(|i| f(&vectors[(i, k)])))
        };
        Some(Spectral {
            values,
            vectors_re: part(|z| z.re),
            vectors_im: part(|z| z.im),
            inverse,
            condition,
        })
    }

    /// Modal coefficients V⁻¹ d of a deviation d.
    pub fn coefficients(&self, d: &Vector6<f64>) -> CVector6 {
        self.inverse * d.map(|x| C::new(x, 0.0))
    }

    /// e^{λ_k γ} for every eigenvalue.
    pub fn exponentials(&self, strain: f64) -> CVector6 {
        self.values.map(|l| (l * strain).exp())
    }

    /// exp(Mγ) d = Re V (e^{Λγ} ⊙ V⁻¹ d), from the coefficients and exponentials above.
    /// Written out: this is the inner loop of every exact series.
    pub fn evaluate(&self, coefficients: &CVector6, exponentials: &CVector6) -> Vector6<f64> {
        let mut out = [0.0; 6];
        for k in 0..6 {
            let w = coefficients[k] * exponentials[k];
            let (re, im) = (&self.vectors_re[k], &self.vectors_im[k]);
            for i in 0..6 {
                out[i] += re[i] * w.re - im[i] * w.im;
            }
        }
        Vector6::from(out)
    }
}
