//! The linear solve of a time step: prepares R once (block-Jacobi inverses or the sparse
//! Cholesky factor) and solves it for as many right-hand sides as the step needs, counting
//! what it did (for `shearlab bench dem`).

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use super::cholesky::SparseCholesky;
use super::resistance::{
    CgWorkspace, LinearSolver, ROWS_PER_TASK, ResistanceMatrix, SolveError, step_tolerance,
};

/// Iteration cap of the conjugate gradient (far above what a converging solve needs: a few
/// hundred iterations at N = 2000 in a dense sheared state).
pub const MAX_ITERATIONS: usize = 100_000;

/// Counters of the solver, for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverCounters {
    pub solves: u64,
    pub iterations: u64,
    /// Cholesky: symbolic analyses done, and factorisations that reused one.
    pub analyses: u64,
    pub reuses: u64,
}

#[derive(Debug, Clone)]
pub struct Solver {
    pub kind: LinearSolver,
    cholesky: SparseCholesky,
    preconditioner: Vec<Matrix6<f64>>,
    work: CgWorkspace,
    pub counters: SolverCounters,
}

impl Solver {
    /// The solver for steps of `disp_max` (which sets the default PCG tolerance).
    pub fn new(kind: LinearSolver, disp_max: f64) -> Solver {
        let kind = match kind {
            LinearSolver::Pcg { rel_tol: None } => LinearSolver::Pcg {
                rel_tol: Some(step_tolerance(disp_max)),
            },
            other => other,
        };
        Solver {
            kind,
            cholesky: SparseCholesky::default(),
            preconditioner: Vec::new(),
            work: CgWorkspace::default(),
            counters: SolverCounters::default(),
        }
    }

    /// Factorise R (Cholesky) or invert its diagonal blocks (PCG's preconditioner).
    pub fn prepare(&mut self, m: &ResistanceMatrix) -> Result<(), SolveError> {
        match self.kind {
            LinearSolver::Cholesky => {
                let (a, r) = (self.cholesky.analysed, self.cholesky.reused);
                self.cholesky.factorise(m)?;
                self.counters.analyses += self.cholesky.analysed - a;
                self.counters.reuses += self.cholesky.reused - r;
            }
            LinearSolver::Pcg { .. } => {
                block_jacobi_into(m, &mut self.preconditioner)?;
            }
        }
        Ok(())
    }

    /// Solve R u = f with the prepared R; `u` holds the initial guess of the conjugate
    /// gradient (ignored by Cholesky).
    pub fn solve(
        &mut self,
        m: &ResistanceMatrix,
        f: &[Vector6<f64>],
        u: &mut [Vector6<f64>],
    ) -> Result<(), SolveError> {
        self.counters.solves += 1;
        match self.kind {
            LinearSolver::Cholesky => self.cholesky.solve(f, u),
            LinearSolver::Pcg { rel_tol } => {
                let rel_tol = rel_tol.expect("resolved in Solver::new");
                let it = m.solve_pcg_in(
                    &self.preconditioner,
                    f,
                    u,
                    rel_tol,
                    MAX_ITERATIONS,
                    &mut self.work,
                )?;
                self.counters.iterations += it as u64;
                Ok(())
            }
        }
    }

    /// Nonzeros of the last Cholesky factor (0 for PCG).
    pub fn factor_nonzeros(&self) -> usize {
        self.cholesky.factor_nonzeros()
    }
}

/// Inverses of the diagonal blocks (each SPD: drag plus PSD pair contributions).
pub fn block_jacobi(m: &ResistanceMatrix) -> Result<Vec<Matrix6<f64>>, SolveError> {
    let mut out = Vec::new();
    block_jacobi_into(m, &mut out)?;
    Ok(out)
}

/// [`block_jacobi`] into `out`, reusing its memory. A block that is not positive definite
/// (NaN in its place) is reported by the first such particle.
pub fn block_jacobi_into(
    m: &ResistanceMatrix,
    out: &mut Vec<Matrix6<f64>>,
) -> Result<(), SolveError> {
    m.diagonal
        .par_iter()
        .with_min_len(ROWS_PER_TASK)
        .map(|d| spd_inverse(d).unwrap_or(Matrix6::from_element(f64::NAN)))
        .collect_into_vec(out);
    match out.iter().position(|b| b[(0, 0)].is_nan()) {
        Some(particle) => Err(SolveError::NotPositiveDefinite { particle }),
        None => Ok(()),
    }
}

/// The inverse of a symmetric positive definite 6×6 matrix (its lower triangle is read)
/// from its Cholesky factor L: A⁻¹ = L⁻ᵀ L⁻¹; `None` if A is not positive definite.
/// Unrolled on arrays: nalgebra's generic factor-and-solve took 3× longer, a tenth of a
/// step's time.
pub fn spd_inverse(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut l = [[0.0f64; 6]; 6];
    for j in 0..6 {
        let d = l[j][..j].iter().fold(a[(j, j)], |d, x| d - x * x);
        // Not positive (or NaN): not positive definite.
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in j + 1..6 {
            let s = l[i][..j]
                .iter()
                .zip(&l[j][..j])
                .fold(a[(i, j)], |s, (x, y)| s - x * y);
            l[i][j] = s / ljj;
        }
    }
    // W = L⁻¹, lower triangular.
    let mut w = [[0.0f64; 6]; 6];
    for j in 0..6 {
        w[j][j] = 1.0 / l[j][j];
        for i in j + 1..6 {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i][k] * w[k][j];
            }
            w[i][j] = s / l[i][i];
        }
    }
    // A⁻¹ = Wᵀ W: entry (i, j) = Σ_{k ≥ max(i, j)} w_ki w_kj.
    let mut inv = Matrix6::zeros();
    for i in 0..6 {
        for j in 0..=i {
            let mut s = 0.0;
            for row in w.iter().skip(i) {
                s += row[i] * row[j];
            }
            inv[(i, j)] = s;
            inv[(j, i)] = s;
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_inverse_inverts_spd_blocks_and_rejects_the_others() {
        // Badly conditioned SPD blocks like a lubricated particle's (drag 1 next to pair
        // terms of 1e3): A A⁻¹ = 1 to the conditioning, and the inverse is symmetric.
        for seed in 0..50u32 {
            let b =
                Matrix6::from_fn(|i, j| ((seed * 36 + (6 * i + j) as u32) as f64 * 0.618).sin());
            let scale = 10f64.powi((seed % 4) as i32);
            let a = b * b.transpose() * scale + Matrix6::identity();
            let inv = spd_inverse(&a).expect("SPD");
            let cond = a.norm() * inv.norm();
            assert!(
                (a * inv - Matrix6::identity()).amax() < 1e-15 * cond,
                "seed {seed}"
            );
            assert_eq!(inv, inv.transpose());
        }
        let mut indefinite = Matrix6::identity();
        indefinite[(4, 4)] = -1e-9;
        assert_eq!(spd_inverse(&indefinite), None);
        let mut singular = Matrix6::identity();
        singular[(2, 2)] = 0.0;
        assert_eq!(spd_inverse(&singular), None);
        assert_eq!(spd_inverse(&(Matrix6::identity() * f64::NAN)), None);
    }
}
