//! The block symmetric successive over-relaxation (SSOR) preconditioned conjugate gradient,
//! with Eisenstat's trick: an iteration costs two triangular sweeps over the 6×6 blocks,
//! which together read each off-diagonal block once, as one product with A does.
//!
//! A = D + L + Lᵀ (D the dense diagonal blocks, L the blocks below them in particle order).
//! With D̃ = D/ω the preconditioner is M = (D̃ + L) D̃⁻¹ (D̃ + Lᵀ) (up to a constant; ω = 1 is
//! symmetric Gauss–Seidel). Preconditioned CG on A is CG on the congruent system
//! B = (D̃ + L)⁻¹ A (D̃ + Lᵀ)⁻¹ preconditioned by D̃, and since A = (D̃ + L) + (D̃ + Lᵀ) + (D − 2D̃),
//!
//!   B p = t + (D̃ + L)⁻¹ (p + (1 − 2/ω) D t),   t = (D̃ + Lᵀ)⁻¹ p,
//!
//! so A itself is never multiplied inside the loop. The solution is kept in the original
//! variables (u += α t, t being (D̃ + Lᵀ)⁻¹ p), and the true residual f − A u = (D̃ + L) r̂ is
//! checked before stopping: the stopping rule is the block-Jacobi solver's,
//! ‖f − A u‖ ≤ rtol ‖f‖.
//!
//! The sweeps are sequential in particle order (no parallel split: results are the same on
//! any pool because nothing here runs on it, except the fixed-chunk dot products).

use nalgebra::{Matrix6, Vector6};

use super::block_rows::{BlockRows, RowBlock};
use super::cg::apply_dot;
use super::parallel::dot;
use super::{Generalised, Operator, SolveError};

/// The off-diagonal rows of A split into the blocks below (column < row) and above the
/// diagonal, each row's blocks in their original order; rebuilt at every prepare.
#[derive(Debug, Clone, Default)]
pub struct TriangularSplit {
    pub lower: BlockRows,
    pub upper: BlockRows,
}

impl TriangularSplit {
    /// Split `rows` into `self`, reusing its memory.
    pub fn split_from(&mut self, rows: &BlockRows) {
        let n = rows.row_ptr.len().saturating_sub(1);
        for part in [&mut self.lower, &mut self.upper] {
            part.row_ptr.clear();
            part.row_ptr.push(0);
            part.entries.clear();
        }
        for k in 0..n {
            for b in &rows.entries[rows.row_ptr[k]..rows.row_ptr[k + 1]] {
                if b.col < k {
                    self.lower.entries.push(*b);
                } else {
                    self.upper.entries.push(*b);
                }
            }
            self.lower.row_ptr.push(self.lower.entries.len());
            self.upper.row_ptr.push(self.upper.entries.len());
        }
    }
}

/// The vectors of the SSOR conjugate gradient, kept from solve to solve.
#[derive(Debug, Clone, Default)]
pub struct SsorWorkspace {
    r: Generalised,
    z: Generalised,
    p: Generalised,
    s: Generalised,
    t: Generalised,
    w: Generalised,
}

/// Σ over a row's blocks of R_kj x_j (the blocks as they act in row k).
#[inline(always)]
fn row_sum(entries: &[RowBlock], x: &[Vector6<f64>]) -> [f64; 6] {
    let mut sum = [0.0; 6];
    for b in entries {
        let v = b.block.apply(&b.normal, &x[b.col].into());
        for (s, v) in sum.iter_mut().zip(v) {
            *s += v;
        }
    }
    sum
}

/// Solve (D̃ + L) s = w (forward, rows in increasing order); `inverse` holds D⁻¹.
pub fn forward_sweep(
    lower: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    w: &[Vector6<f64>],
    s: &mut [Vector6<f64>],
) {
    for k in 0..w.len() {
        let sum = row_sum(&lower.entries[lower.row_ptr[k]..lower.row_ptr[k + 1]], s);
        s[k] = inverse[k] * (w[k] - Vector6::from(sum)) * omega;
    }
}

/// Solve (D̃ + Lᵀ) t = v (backward, rows in decreasing order); `inverse` holds D⁻¹.
pub fn backward_sweep(
    upper: &BlockRows,
    inverse: &[Matrix6<f64>],
    omega: f64,
    v: &[Vector6<f64>],
    t: &mut [Vector6<f64>],
) {
    for k in (0..v.len()).rev() {
        let sum = row_sum(&upper.entries[upper.row_ptr[k]..upper.row_ptr[k + 1]], t);
        t[k] = inverse[k] * (v[k] - Vector6::from(sum)) * omega;
    }
}

/// The vectors one iteration reads and writes.
struct Iterate<'a> {
    p: &'a mut [Vector6<f64>],
    z: &'a [Vector6<f64>],
    t: &'a mut [Vector6<f64>],
    s: &'a mut [Vector6<f64>],
}

/// One product q = B p, fused with the new direction p = z + β p (β = 0: p = z), in two
/// sweeps: backward t = (D̃ + Lᵀ)⁻¹ p; forward s = (D̃ + L)⁻¹ (p + (1 − 2/ω) D t), which
/// row by row is s_k = ω D_k⁻¹ (p_k − Σ_{j<k} A_kj s_j) + (ω − 2) t_k, so that D t is never
/// formed. B p = t + s. Returns p·Bp (summed in chunks of [`super::CHUNK`], in order).
#[inline(always)]
fn sweeps(
    split: &TriangularSplit,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    v: Iterate<'_>,
) -> f64 {
    let Iterate { p, z, t, s } = v;
    let (lower, upper) = (&split.lower, &split.upper);
    let n = p.len();
    for k in (0..n).rev() {
        p[k] = z[k] + p[k] * beta;
        let sum = row_sum(&upper.entries[upper.row_ptr[k]..upper.row_ptr[k + 1]], t);
        t[k] = inverse[k] * (p[k] - Vector6::from(sum)) * omega;
    }
    let mut pq = 0.0;
    let mut chunk = 0.0;
    for k in 0..n {
        let sum = row_sum(&lower.entries[lower.row_ptr[k]..lower.row_ptr[k + 1]], s);
        s[k] = inverse[k] * (p[k] - Vector6::from(sum)) * omega + t[k] * (omega - 2.0);
        chunk += p[k].dot(&(s[k] + t[k]));
        if (k + 1) % super::CHUNK == 0 {
            pq += chunk;
            chunk = 0.0;
        }
    }
    pq + chunk
}

/// [`sweeps`] compiled for AVX2 (no FMA: the same operations in the same order, the same
/// bits as the generic build, as for the product in [`super::block_rows`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweeps_avx2(
    split: &TriangularSplit,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    v: Iterate<'_>,
) -> f64 {
    sweeps(split, inverse, omega, beta, v)
}

fn product(
    split: &TriangularSplit,
    inverse: &[Matrix6<f64>],
    omega: f64,
    beta: f64,
    v: Iterate<'_>,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { sweeps_avx2(split, inverse, omega, beta, v) };
    }
    sweeps(split, inverse, omega, beta, v)
}

/// Solve A u = f, A = `a` with diagonal blocks `diagonal` (their inverses `inverse`, from
/// [`super::block_jacobi`]) and off-diagonal blocks `split`, by SSOR(ω)-preconditioned
/// conjugate gradients from the initial guess `u`, to ‖f − A u‖ ≤ rtol ‖f‖. Returns the
/// iterations used (each one B product: two sweeps), or why it failed.
#[allow(clippy::too_many_arguments)]
pub fn pcg_ssor(
    a: &impl Operator,
    diagonal: &[Matrix6<f64>],
    inverse: &[Matrix6<f64>],
    split: &TriangularSplit,
    omega: f64,
    f: &[Vector6<f64>],
    u: &mut [Vector6<f64>],
    rtol: f64,
    max_iterations: usize,
    work: &mut SsorWorkspace,
) -> Result<usize, SolveError> {
    let n = a.rows();
    let light = super::TaskSizes::PRODUCTION.light;
    let norm_f = dot(f, f, light).sqrt();
    if norm_f == 0.0 {
        u.iter_mut().for_each(|x| *x = Vector6::zeros());
        return Ok(0);
    }
    let target = rtol * norm_f;
    let SsorWorkspace { r, z, p, s, t, w } = work;
    for v in [&mut *r, &mut *z, &mut *p, &mut *s, &mut *t, &mut *w] {
        v.clear();
        v.resize(n, Vector6::zeros());
    }
    // The true residual of the initial guess; done if it is already small enough.
    apply_dot(a, u, s, usize::MAX);
    for k in 0..n {
        w[k] = f[k] - s[k];
    }
    let norm_r0 = dot(w, w, light).sqrt();
    if !norm_r0.is_finite() {
        return Err(SolveError::NonFinite);
    }
    if norm_r0 <= target {
        return Ok(0);
    }
    // r̂ = (D̃ + L)⁻¹ r, z = D̃ r̂.
    forward_sweep(&split.lower, inverse, omega, w, r);
    for k in 0..n {
        z[k] = diagonal[k] * r[k] / omega;
    }
    let mut rz = dot(r, z, light);
    let rz0 = rz;
    // ‖f − A u‖ is estimated from the D̃-norm of r̂ and calibrated at every true check.
    let mut calibration = 1.0;
    let mut beta = 0.0;
    for iteration in 1..=max_iterations {
        // p = z + β p, t = (D̃ + Lᵀ)⁻¹ p, s: B p = t + s.
        let pq = product(
            split,
            inverse,
            omega,
            beta,
            Iterate {
                p: &mut p[..],
                z: &z[..],
                t: &mut t[..],
                s: &mut s[..],
            },
        );
        if pq.is_nan() {
            return Err(SolveError::NonFinite);
        }
        if pq <= 0.0 {
            return Err(SolveError::NotPositiveDefinite {
                particle: usize::MAX,
            });
        }
        let alpha = rz / pq;
        let mut rz_new = 0.0;
        for first in (0..n).step_by(super::CHUNK) {
            let mut partial = 0.0;
            for k in first..(first + super::CHUNK).min(n) {
                u[k] += t[k] * alpha;
                r[k] -= (s[k] + t[k]) * alpha;
                z[k] = diagonal[k] * r[k] / omega;
                partial += r[k].dot(&z[k]);
            }
            rz_new += partial;
        }
        if !rz_new.is_finite() {
            return Err(SolveError::NonFinite);
        }
        let estimate = norm_r0 * (rz_new.max(0.0) / rz0).sqrt() * calibration;
        if estimate <= target {
            // The true residual (D̃ + L) r̂ = z + L r̂.
            let mut rr = 0.0;
            for (k, zk) in z.iter().enumerate() {
                let lower =
                    &split.lower.entries[split.lower.row_ptr[k]..split.lower.row_ptr[k + 1]];
                let res = zk + Vector6::from(row_sum(lower, r));
                rr += res.dot(&res);
            }
            let true_norm = rr.sqrt();
            if true_norm <= target {
                return Ok(iteration);
            }
            calibration *= true_norm / estimate.max(f64::MIN_POSITIVE);
        }
        beta = rz_new / rz;
        rz = rz_new;
    }
    Err(SolveError::NoConvergence {
        iterations: max_iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::lubrication::BlockCoefficients;
    use nalgebra::DMatrix;

    /// A deterministic generator of test numbers (splitmix64) in [-1, 1).
    struct Numbers(u64);

    impl Numbers {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// A symmetric positive definite block system like a lubricated suspension's: pairs of
    /// random particles with a squeeze block a(n n) (stiff, up to 1e3) and a weaker shear and
    /// rotation part, each pair's 12×12 block PSD, plus a drag on the diagonal.
    struct System {
        diagonal: Vec<Matrix6<f64>>,
        rows: BlockRows,
        dense: DMatrix<f64>,
    }

    impl Operator for System {
        fn rows(&self) -> usize {
            self.diagonal.len()
        }
        fn rows_product(&self, first: usize, x: &[Vector6<f64>], ys: &mut [Vector6<f64>]) -> f64 {
            self.rows.product(&self.diagonal, first, x, ys)
        }
    }

    fn system(n: usize, pairs: usize, seed: u64) -> System {
        let mut g = Numbers(seed);
        let mut dense = DMatrix::<f64>::zeros(6 * n, 6 * n);
        for k in 0..n {
            for d in 0..3 {
                dense[(6 * k + d, 6 * k + d)] += 1.0;
                dense[(6 * k + 3 + d, 6 * k + 3 + d)] += 4.0 / 3.0;
            }
        }
        let mut list = Vec::new();
        for _ in 0..pairs {
            let i = (((g.next() + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
            let mut j = (((g.next() + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
            if j == i {
                j = (i + 1) % n;
            }
            let v = nalgebra::Vector3::new(g.next(), g.next(), g.next()).normalize();
            let normal = [v.x, v.y, v.z];
            let squeeze = 10f64.powf(3.0 * (g.next() + 1.0) / 2.0);
            let shear = 0.5 * (g.next() + 1.5);
            // The pair's 12×12 block [[K, −K], [−K, K]] of a PSD K: the ij block is −K.
            let mut k6 = Matrix6::zeros();
            let ij = BlockCoefficients {
                squeeze: -squeeze,
                shear: -shear,
                force_spin: 0.0,
                torque_velocity: 0.0,
                spin: -0.3 * shear,
            };
            ij.add_to(&normal, &mut k6);
            for r in 0..6 {
                for c in 0..6 {
                    let kv = -k6[(r, c)];
                    dense[(6 * i + r, 6 * i + c)] += kv;
                    dense[(6 * j + r, 6 * j + c)] += kv;
                    dense[(6 * i + r, 6 * j + c)] -= kv;
                    dense[(6 * j + r, 6 * i + c)] -= kv;
                }
            }
            list.push((i, j, normal, ij));
        }
        let diagonal: Vec<Matrix6<f64>> = (0..n)
            .map(|k| dense.fixed_view::<6, 6>(6 * k, 6 * k).into_owned())
            .collect();
        // Rows: for each row, its blocks in pair order (R_ij in row i, R_ijᵀ in row j).
        let mut rows = BlockRows::default();
        rows.row_ptr.push(0);
        for k in 0..n {
            for &(i, j, normal, block) in &list {
                if i == k {
                    rows.entries.push(RowBlock {
                        col: j,
                        normal,
                        block,
                    });
                } else if j == k {
                    rows.entries.push(RowBlock {
                        col: i,
                        normal,
                        block: block.transposed(),
                    });
                }
            }
            rows.row_ptr.push(rows.entries.len());
        }
        System {
            diagonal,
            rows,
            dense,
        }
    }

    fn flat(v: &[Vector6<f64>]) -> nalgebra::DVector<f64> {
        nalgebra::DVector::from_iterator(6 * v.len(), v.iter().flat_map(|x| x.iter().copied()))
    }

    #[test]
    fn the_ssor_solve_is_the_dense_cholesky_solve() {
        for (seed, (n, pairs)) in [(3usize, 4usize), (40, 90), (200, 600)]
            .into_iter()
            .enumerate()
        {
            let s = system(n, pairs, seed as u64 + 5);
            // The test matrix is symmetric positive definite (the dense Cholesky exists).
            assert!((&s.dense - s.dense.transpose()).amax() < 1e-12);
            let chol = s.dense.clone().cholesky().expect("SPD");
            let mut g = Numbers(99 + seed as u64);
            let f: Vec<Vector6<f64>> = (0..n).map(|_| Vector6::from_fn(|_, _| g.next())).collect();
            let exact = chol.solve(&flat(&f));
            let inverse = super::super::block_jacobi(&s.diagonal).expect("SPD blocks");
            let mut split = TriangularSplit::default();
            split.split_from(&s.rows);
            for omega in [1.0, 1.4] {
                let mut u = vec![Vector6::zeros(); n];
                let mut work = SsorWorkspace::default();
                let it = pcg_ssor(
                    &s,
                    &s.diagonal,
                    &inverse,
                    &split,
                    omega,
                    &f,
                    &mut u,
                    1e-10,
                    10_000,
                    &mut work,
                )
                .expect("converges");
                assert!(it > 0);
                // The stopping rule holds for the true residual...
                let au = &s.dense * flat(&u);
                let res = (flat(&f) - au).norm() / flat(&f).norm();
                assert!(res <= 1e-10, "n = {n}, ω = {omega}: residual {res:e}");
                // ...and the solution is the direct solve's, to the conditioning.
                let err = (flat(&u) - &exact).norm() / exact.norm();
                assert!(err < 1e-6, "n = {n}, ω = {omega}: error {err:e}");
                // A warm start at the answer needs no iteration.
                let mut again = u.clone();
                let it = pcg_ssor(
                    &s,
                    &s.diagonal,
                    &inverse,
                    &split,
                    omega,
                    &f,
                    &mut again,
                    1e-10,
                    10_000,
                    &mut work,
                )
                .unwrap();
                assert_eq!(it, 0);
                assert_eq!(again, u);
            }
        }
    }

    #[test]
    fn the_sweeps_invert_their_triangles() {
        // (D̃ + L) s = w and (D̃ + Lᵀ) t = v checked against the dense triangles.
        let (n, omega) = (30, 1.3);
        let s = system(n, 70, 17);
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let mut split = TriangularSplit::default();
        split.split_from(&s.rows);
        let mut lower = s.dense.clone();
        for r in 0..6 * n {
            for c in 0..6 * n {
                if c / 6 > r / 6 {
                    lower[(r, c)] = 0.0;
                } else if c / 6 == r / 6 {
                    lower[(r, c)] /= omega;
                }
            }
        }
        let upper = lower.transpose();
        let mut g = Numbers(3);
        let w: Vec<Vector6<f64>> = (0..n).map(|_| Vector6::from_fn(|_, _| g.next())).collect();
        let mut x = vec![Vector6::zeros(); n];
        forward_sweep(&split.lower, &inverse, omega, &w, &mut x);
        assert!((&lower * flat(&x) - flat(&w)).amax() < 1e-10);
        backward_sweep(&split.upper, &inverse, omega, &w, &mut x);
        assert!((&upper * flat(&x) - flat(&w)).amax() < 1e-10);
    }

    #[test]
    fn an_indefinite_matrix_is_reported_not_solved() {
        // Flip the sign of one pair's stiff squeeze in the off-diagonal blocks only: the
        // matrix is no longer positive definite, and the solve must say so (not return).
        let mut s = system(20, 40, 8);
        for b in s.rows.entries.iter_mut() {
            b.block.squeeze *= -3.0;
        }
        let inverse = super::super::block_jacobi(&s.diagonal).unwrap();
        let mut split = TriangularSplit::default();
        split.split_from(&s.rows);
        let f: Vec<Vector6<f64>> = (0..20).map(|k| Vector6::repeat(k as f64 - 9.5)).collect();
        let mut u = vec![Vector6::zeros(); 20];
        let got = pcg_ssor(
            &s,
            &s.diagonal,
            &inverse,
            &split,
            1.0,
            &f,
            &mut u,
            1e-10,
            10_000,
            &mut SsorWorkspace::default(),
        );
        assert!(
            matches!(
                got,
                Err(SolveError::NotPositiveDefinite { .. }) | Err(SolveError::NoConvergence { .. })
            ),
            "{got:?}"
        );
    }
}
