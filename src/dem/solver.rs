//! The linear solve of a time step: prepares R once (block-Jacobi inverses or the sparse
//! Cholesky factor) and solves it for as many right-hand sides as the step needs, counting
//! what it did (for `shearlab bench dem`).

use nalgebra::{Matrix6, Vector6};

use super::cholesky::SparseCholesky;
use super::linalg::{self, CgWorkspace, SolveError, SsorWorkspace, TaskSizes};
use super::resistance::{LinearSolver, Preconditioner, ResistanceMatrix, step_tolerance};

/// Iteration cap of the conjugate gradient (far above what a converging solve needs: a few
/// hundred iterations at N = 2000 in a dense sheared state).
pub const MAX_ITERATIONS: usize = 100_000;

/// Which solve of a step a right-hand side is: the predictor's (warm-started from the last
/// step), the corrector's (warm-started from the predictor's solution) or a force group of
/// the stress (from zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Predictor,
    Corrector,
    Group,
}

/// Counters of the solver, for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverCounters {
    pub solves: u64,
    pub iterations: u64,
    /// Predictor and corrector solves and their iterations.
    pub predictor: (u64, u64),
    pub corrector: (u64, u64),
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
    ssor_work: SsorWorkspace,
    pub counters: SolverCounters,
}

impl Solver {
    /// The solver for steps of `disp_max` (which sets the default PCG tolerance).
    pub fn new(kind: LinearSolver, disp_max: f64) -> Solver {
        let kind = match kind {
            LinearSolver::Pcg {
                rel_tol: None,
                preconditioner,
            } => LinearSolver::Pcg {
                rel_tol: Some(step_tolerance(disp_max)),
                preconditioner,
            },
            other => other,
        };
        Solver {
            kind,
            cholesky: SparseCholesky::default(),
            preconditioner: Vec::new(),
            work: CgWorkspace::default(),
            ssor_work: SsorWorkspace::default(),
            counters: SolverCounters::default(),
        }
    }

    /// Split the preconditioner and the conjugate gradient's passes into tasks of these
    /// sizes (production's by default; results do not depend on them).
    pub fn set_task_sizes(&mut self, tasks: TaskSizes) {
        self.work.tasks = tasks;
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
                // SSOR reads the matrix's rows in place (lower part first in each row): its
                // preparation is only the block inverses, as block-Jacobi's.
                linalg::block_jacobi_into(
                    &m.diagonal,
                    &mut self.preconditioner,
                    self.work.tasks.rows,
                )?;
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
        role: Role,
    ) -> Result<(), SolveError> {
        self.counters.solves += 1;
        match self.kind {
            LinearSolver::Cholesky => self.cholesky.solve(f, u),
            LinearSolver::Pcg {
                rel_tol,
                preconditioner,
            } => {
                let rel_tol = rel_tol.expect("resolved in Solver::new");
                let it = match preconditioner {
                    Preconditioner::BlockJacobi => linalg::pcg(
                        m,
                        &self.preconditioner,
                        f,
                        u,
                        rel_tol,
                        MAX_ITERATIONS,
                        &mut self.work,
                    )?,
                    // The domains are in the matrix's rows (cut by the assembly).
                    Preconditioner::Ssor { omega } | Preconditioner::DomainSsor { omega, .. } => {
                        linalg::pcg_ssor(
                            &m.diagonal,
                            &self.preconditioner,
                            m.block_rows(),
                            omega,
                            f,
                            u,
                            rel_tol,
                            MAX_ITERATIONS,
                            &mut self.ssor_work,
                        )?
                    }
                };
                self.counters.iterations += it as u64;
                match role {
                    Role::Predictor => {
                        self.counters.predictor.0 += 1;
                        self.counters.predictor.1 += it as u64;
                    }
                    Role::Corrector => {
                        self.counters.corrector.0 += 1;
                        self.counters.corrector.1 += it as u64;
                    }
                    Role::Group => {}
                }
                Ok(())
            }
        }
    }

    /// Nonzeros of the last Cholesky factor (0 for PCG).
    pub fn factor_nonzeros(&self) -> usize {
        self.cholesky.factor_nonzeros()
    }
}
