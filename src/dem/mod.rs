//! Particle simulation (DEM) of lubricated frictional spheres under shear rotation, after
//! `docs/dem-method.md` (the method of Mari, Seto, Morris & Denn 2014, as coded in LF_DEM);
//! how a job runs is `docs/dem-engine.md`. Pure and synchronous.
//!
//! Modules: [`lubrication`], the pair resistance coefficients and the
//! 12×12 pair blocks of the resistance matrix (dense, and in the compact form the solver
//! uses); [`lees_edwards`], the periodic box with a
//! two-component shift; [`cells`], neighbour search (cell list, and the Verlet list kept
//! between searches); [`rng`], the seeded generator;
//! [`packing`], seeded bidisperse packings with overlap removal; [`resistance`], the
//! resistance matrix and strain forces; [`linalg`], the block linear algebra (the
//! block-SSOR and block-Jacobi preconditioned conjugate gradients on an operator, the compact row
//! product, deterministic parallel loops); [`cholesky`], the sparse Cholesky alternative
//! (faer); [`solver`], the choice between them per step; [`contact`], springs
//! with Coulomb friction; [`stress`], lubrication stresslets; [`initial`], which state files a
//! runner may read and the bounded read; [`lfdem`], the reference code's
//! configuration files and binary restart states; [`simulation`], predictor–corrector time
//! stepping with lubrication, drag, contact springs, Coulomb friction and dashpots, and shear
//! rotation; [`stiffness`], the `"auto"` stiffness tuning; [`job`], a `"kind": "dem"` job:
//! replicas with error bars, a tolerance that adds replicas, checkpoints and bit-for-bit
//! resumption. Checked against LF_DEM in compat mode (docs/dem-lfdem.md): every column of its
//! output through contacts (N = 500, 0.2 strain) and a θ = 90° rotation restarted from its
//! binary state.

/// Version of the simulation's physics and numerics. A stored preshear state made by another
/// version is never used (it is part of the state's key, `job::reuse`): bump it whenever a
/// change makes a trajectory differ by a single bit (the dem-speed work included, if its
/// sums run in another order).
pub const ENGINE_VERSION: u32 = 1;

pub mod cells;
pub mod cholesky;
pub mod contact;
pub mod initial;
pub mod job;
pub mod lees_edwards;
pub mod lfdem;
pub mod linalg;
pub mod lubrication;
pub mod packing;
pub mod resistance;
pub mod rng;
pub mod simulation;
pub mod solver;
pub mod stiffness;
pub mod stress;
