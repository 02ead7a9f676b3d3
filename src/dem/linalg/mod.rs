//! The DEM's linear algebra: symmetric positive definite systems in 6×6 blocks, one block
//! row per particle, acting on generalised vectors (one 6-vector per particle).
//!
//! The interface is [`Operator`]: anything that can give a range of rows of A x (the
//! resistance matrix does, from its dense diagonal and compact [`BlockRows`]). On it,
//! [`cg::pcg`] is the block-Jacobi preconditioned conjugate gradient, with the
//! preconditioner from [`block_jacobi`], and [`ssor::pcg_ssor`] the block-SSOR one. Every loop is deterministic whatever the thread
//! pool ([`parallel`]): the solver gives the same bits on one thread or many.
//!
//! # Layout
//! [`parallel`]: fixed chunks, per-thread ranges, the dot product; [`block_rows`]: the
//! compact off-diagonal rows and their product (AVX2 where the CPU has it);
//! [`block_jacobi`]: the preconditioner (6×6 SPD inverses); [`cg`]: the conjugate gradient;
//! [`ssor`]: the block SSOR preconditioned conjugate gradient (Eisenstat's trick);
//! [`domain_ssor`]: the same with SSOR within domains of rows, each domain on a thread.

pub mod block_jacobi;
pub mod block_rows;
pub mod cg;
pub mod domain_ssor;
pub mod parallel;
pub mod ssor;

use nalgebra::Vector6;

pub use block_jacobi::{block_jacobi, block_jacobi_into, spd_inverse};
pub use block_rows::{BlockRows, RowBlock};
pub use cg::{CgWorkspace, apply, apply_dot, pcg};
pub use parallel::{CHUNK, TaskSizes, dot, map_chunks};
pub use ssor::{SsorWorkspace, pcg_ssor};

/// Generalised vectors: one 6-vector (force, torque) or (velocity, angular velocity) per
/// particle.
pub type Generalised = Vec<Vector6<f64>>;

/// A square block matrix A of 6×6 blocks, as the conjugate gradient uses it.
pub trait Operator: Sync {
    /// Block rows (particles).
    fn rows(&self) -> usize;
    /// Rows `first..first + ys.len()` of A x into `ys`; returns Σ x_k·y_k over these rows
    /// (the conjugate gradient's p·Ap comes with the product, in the same pass).
    fn rows_product(&self, first: usize, x: &[Vector6<f64>], ys: &mut [Vector6<f64>]) -> f64;
}

/// Why a linear solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the resistance matrix is not positive definite (particle {particle})")]
    NotPositiveDefinite { particle: usize },
    #[error("the solution became non-finite")]
    NonFinite,
    #[error("conjugate gradients did not converge in {iterations} iterations")]
    NoConvergence { iterations: usize },
    #[error("the Cholesky factorisation failed: {reason}")]
    Factorisation { reason: String },
}
