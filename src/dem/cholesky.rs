//! Sparse Cholesky factorisation of the resistance matrix with faer, the direct solver the
//! reference code uses (CHOLMOD there), kept to compare with the conjugate gradient.
//!
//! The fill-reducing ordering is computed on the particle graph (approximate minimum degree
//! on N nodes rather than 6N rows: the 6×6 blocks are dense, so the orderings are equivalent
//! and this one is 36× cheaper), the matrix is assembled already permuted, and faer's
//! symbolic analysis (elimination tree, supernodes) is kept and reused for every numeric
//! factorisation while the set of interacting pairs is the same. The cache is keyed by that
//! set exactly, so a cache hit gives bit for bit what a fresh analysis would: results do not
//! depend on the history of the run (a resumed run factorises as an uninterrupted one).
//! Factorisation and solves run sequentially (`Par::Seq`), which keeps them deterministic.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use nalgebra::Vector6;

use super::linalg::SolveError;
use super::resistance::ResistanceMatrix;

/// Where a 6×6 block of the permuted upper triangle comes from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// The diagonal block of this (original) particle.
    Diagonal(usize),
    /// Off-diagonal block `k` of the matrix; transposed when the pair's i is the column.
    Pair { k: usize, transposed: bool },
}

/// The symbolic analysis for one pattern of pairs.
#[derive(Debug)]
struct Analysis {
    /// The pairs (i, j) that define the pattern, in the matrix's order.
    pattern: Vec<(usize, usize)>,
    /// New position of each original particle.
    position: Vec<usize>,
    /// Column pointers and row indices of the permuted upper triangle (6N × 6N).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Per block column of the permuted matrix (in new order), its blocks from top to
    /// bottom; `block_ptr` indexes `blocks`.
    block_ptr: Vec<usize>,
    blocks: Vec<Source>,
    symbolic: SymbolicCholesky<usize>,
}

/// A factorisation of R and the analysis it was built on (reused while the pattern holds).
#[derive(Debug, Default)]
pub struct SparseCholesky {
    analysis: Option<Analysis>,
    values: Vec<f64>,
    /// Values of the permuted upper triangle of R.
    matrix_values: Vec<f64>,
    factored: bool,
    /// How many numeric factorisations reused the symbolic analysis, and how many did not.
    pub reused: u64,
    pub analysed: u64,
}

impl Clone for SparseCholesky {
    /// A clone starts without a cached analysis (faer's symbolic structure is not `Clone`);
    /// the next factorisation analyses again, with the same result.
    fn clone(&self) -> Self {
        SparseCholesky::default()
    }
}

fn pattern_of(m: &ResistanceMatrix) -> impl Iterator<Item = (usize, usize)> + '_ {
    m.pairs().iter().map(|p| (p.i, p.j))
}

fn analyse(m: &ResistanceMatrix) -> Result<Analysis, SolveError> {
    let n = m.len();
    // Particle graph, one triangle (AMD orders the pattern of A + Aᵀ).
    let mut degree = vec![0usize; n];
    for (i, j) in pattern_of(m) {
        degree[i.min(j)] += 1;
    }
    let mut graph_ptr = vec![0usize; n + 1];
    for k in 0..n {
        graph_ptr[k + 1] = graph_ptr[k] + degree[k];
    }
    let mut fill = graph_ptr.clone();
    let mut graph_idx = vec![0usize; graph_ptr[n]];
    for (i, j) in pattern_of(m) {
        let (lo, hi) = (i.min(j), i.max(j));
        graph_idx[fill[lo]] = hi;
        fill[lo] += 1;
    }
    let graph = SymbolicSparseColMatRef::new_unsorted_checked(n, n, &graph_ptr, None, &graph_idx);
    let mut fwd = vec![0usize; n];
    let mut inv = vec![0usize; n];
    let req = amd::order_maybe_unsorted_scratch::<usize>(n, graph_idx.len());
    let mut mem = MemBuffer::try_new(req).map_err(|_| SolveError::Factorisation {
        reason: "out of memory for the ordering".into(),
    })?;
    amd::order_maybe_unsorted(
        &mut fwd,
        &mut inv,
        graph,
        amd::Control::default(),
        MemStack::new(&mut mem),
    )
    .map_err(|e| SolveError::Factorisation {
        reason: format!("ordering: {e:?}"),
    })?;
    // fwd[new] = old, inv[old] = new.
    let position = inv;
    // Blocks above the diagonal of each new column, sorted by new row.
    let mut above: Vec<Vec<(usize, Source)>> = vec![Vec::new(); n];
    for (k, (i, j)) in pattern_of(m).enumerate() {
        let (pi, pj) = (position[i], position[j]);
        // Stored block is R[i][j]; the upper triangle holds R[row][col] with row < col.
        let (row, col, transposed) = if pi < pj {
            (pi, pj, false)
        } else {
            (pj, pi, true)
        };
        above[col].push((row, Source::Pair { k, transposed }));
    }
    let mut col_ptr = Vec::with_capacity(6 * n + 1);
    let mut row_idx = Vec::new();
    let mut block_ptr = Vec::with_capacity(n + 1);
    let mut blocks = Vec::new();
    col_ptr.push(0);
    block_ptr.push(0);
    for (c, list) in above.iter_mut().enumerate() {
        list.sort_by_key(|(row, _)| *row);
        blocks.extend(list.iter().map(|(_, s)| *s));
        blocks.push(Source::Diagonal(fwd[c]));
        block_ptr.push(blocks.len());
        for a in 0..6 {
            // Whole off-diagonal blocks, then the diagonal block down to the diagonal.
            for (row, _) in list.iter() {
                row_idx.extend((6 * row)..(6 * row + 6));
            }
            row_idx.extend((6 * c)..=(6 * c + a));
            col_ptr.push(row_idx.len());
        }
    }
    let symbolic = factorize_symbolic_cholesky(
        SymbolicSparseColMatRef::new_checked(6 * n, 6 * n, &col_ptr, None, &row_idx),
        Side::Upper,
        SymmetricOrdering::Identity,
        CholeskySymbolicParams::default(),
    )
    .map_err(|e| SolveError::Factorisation {
        reason: format!("symbolic analysis: {e:?}"),
    })?;
    Ok(Analysis {
        pattern: pattern_of(m).collect(),
        position,
        col_ptr,
        row_idx,
        block_ptr,
        blocks,
        symbolic,
    })
}

impl SparseCholesky {
    /// Factorise R (numerically), analysing its pattern first if it changed.
    pub fn factorise(&mut self, m: &ResistanceMatrix) -> Result<(), SolveError> {
        self.factored = false;
        let same = self.analysis.as_ref().is_some_and(|a| {
            a.pattern.len() == m.pairs().len() && a.pattern.iter().copied().eq(pattern_of(m))
        });
        if same {
            self.reused += 1;
        } else {
            self.analysis = None;
            self.analysis = Some(analyse(m)?);
            self.analysed += 1;
        }
        let a = self.analysis.as_ref().expect("analysed above");
        let n = m.len();
        // The pairs' blocks dense (the matrix stores them compact).
        let dense: Vec<nalgebra::Matrix6<f64>> = m.pairs().iter().map(|p| p.matrix()).collect();
        // Values column by column, in the order of `row_idx`.
        self.matrix_values.clear();
        self.matrix_values.reserve(a.row_idx.len());
        for c in 0..n {
            let list = &a.blocks[a.block_ptr[c]..a.block_ptr[c + 1]];
            for col in 0..6 {
                for (b, source) in list.iter().enumerate() {
                    match *source {
                        Source::Diagonal(old) => {
                            debug_assert_eq!(b + 1, list.len());
                            let d = &m.diagonal[old];
                            self.matrix_values
                                .extend((0..=col).map(|row| d[(row, col)]));
                        }
                        Source::Pair { k, transposed } => {
                            let block = &dense[k];
                            if transposed {
                                self.matrix_values
                                    .extend((0..6).map(|row| block[(col, row)]));
                            } else {
                                self.matrix_values
                                    .extend((0..6).map(|row| block[(row, col)]));
                            }
                        }
                    }
                }
            }
        }
        let matrix = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(6 * n, 6 * n, &a.col_ptr, None, &a.row_idx),
            &self.matrix_values,
        );
        self.values.clear();
        self.values.resize(a.symbolic.len_val(), 0.0);
        let req = a
            .symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut mem = MemBuffer::try_new(req).map_err(|_| SolveError::Factorisation {
            reason: "out of memory for the factor".into(),
        })?;
        a.symbolic
            .factorize_numeric_llt(
                &mut self.values,
                matrix,
                Side::Upper,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| SolveError::Factorisation {
                reason: format!("{e:?} (the matrix is not numerically positive definite)"),
            })?;
        self.factored = true;
        Ok(())
    }

    /// Solve R u = f with the last factorisation.
    pub fn solve(&self, f: &[Vector6<f64>], u: &mut [Vector6<f64>]) -> Result<(), SolveError> {
        let a = match (&self.analysis, self.factored) {
            (Some(a), true) => a,
            _ => {
                return Err(SolveError::Factorisation {
                    reason: "no factorisation to solve with".into(),
                });
            }
        };
        let n = f.len();
        let mut rhs = vec![0.0; 6 * n];
        for (old, v) in f.iter().enumerate() {
            rhs[6 * a.position[old]..6 * a.position[old] + 6].copy_from_slice(v.as_slice());
        }
        let req = a.symbolic.solve_in_place_scratch::<f64>(1, Par::Seq);
        let mut mem = MemBuffer::try_new(req).map_err(|_| SolveError::Factorisation {
            reason: "out of memory for the solve".into(),
        })?;
        LltRef::new(&a.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut rhs, 6 * n, 1),
            Par::Seq,
            MemStack::new(&mut mem),
        );
        for (old, x) in u.iter_mut().enumerate() {
            let p = 6 * a.position[old];
            *x = Vector6::from_column_slice(&rhs[p..p + 6]);
        }
        if u.iter().any(|x| !x.iter().all(|v| v.is_finite())) {
            return Err(SolveError::NonFinite);
        }
        Ok(())
    }

    /// Nonzeros of the factor L (fill-in included), for reports.
    pub fn factor_nonzeros(&self) -> usize {
        self.analysis.as_ref().map_or(0, |a| a.symbolic.len_val())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::cells::neighbours;
    use crate::dem::linalg::{Generalised, TaskSizes, dot};
    use crate::dem::packing::generate;
    use crate::dem::resistance::{Hydrodynamics, PairGeometry, assemble, strain_forces};
    use nalgebra::Matrix3;

    fn dense_system(n: usize, seed: u64) -> (ResistanceMatrix, Generalised) {
        // φ = 0.55: a dense packing, many lubricated pairs with small gaps (large
        // resistances next to the drag of order 1: a badly conditioned R).
        let p = generate(n, 1.4, 0.55, seed).unwrap();
        let pairs: Vec<PairGeometry> = neighbours(&p.cell, &p.positions, 3.5)
            .into_iter()
            .map(|nb| {
                let mean = 0.5 * (p.radii[nb.i] + p.radii[nb.j]);
                let r = nb.separation.norm();
                PairGeometry {
                    i: nb.i,
                    j: nb.j,
                    normal: nb.separation / r,
                    reduced_gap: r / mean - 2.0,
                }
            })
            .collect();
        let h = Hydrodynamics::default();
        let m = assemble(&p.radii, &pairs, &h);
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        let mut f = strain_forces(&p.radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION);
        // Plus forces and torques on every particle, as contact springs give.
        for (k, v) in f.iter_mut().enumerate() {
            let x = k as f64;
            *v += Vector6::new(x.sin(), x.cos(), (2.0 * x).sin(), 0.1 * x.cos(), 0.0, -0.2);
        }
        (m, f)
    }

    fn norm(v: &[Vector6<f64>]) -> f64 {
        dot(v, v, TaskSizes::PRODUCTION.light).sqrt()
    }

    fn residual(m: &ResistanceMatrix, u: &[Vector6<f64>], f: &[Vector6<f64>]) -> f64 {
        let mut ru = vec![Vector6::zeros(); u.len()];
        m.apply(u, &mut ru);
        let r: Generalised = ru.iter().zip(f).map(|(a, b)| a - b).collect();
        norm(&r) / norm(f)
    }

    #[test]
    fn cholesky_and_conjugate_gradient_give_the_same_velocities() {
        let (m, f) = dense_system(400, 3);
        assert!(m.pairs().len() > 1000, "{}", m.pairs().len());
        let mut chol = SparseCholesky::default();
        chol.factorise(&m).unwrap();
        let mut u_chol = vec![Vector6::zeros(); f.len()];
        chol.solve(&f, &mut u_chol).unwrap();
        // The direct solve is exact to rounding: an independent product R u − f.
        let r_chol = residual(&m, &u_chol, &f);
        assert!(r_chol < 1e-14, "Cholesky residual {r_chol:e}");
        for rtol in [1e-6, 1e-9, 1e-12] {
            let mut u_cg = vec![Vector6::zeros(); f.len()];
            m.solve_pcg(&f, &mut u_cg, rtol, 100_000).unwrap();
            let diff: Generalised = u_cg.iter().zip(&u_chol).map(|(a, b)| a - b).collect();
            let error = norm(&diff) / norm(&u_chol);
            // The velocity error is bounded by the residual times the condition number;
            // measured here it is 2–5 × rtol.
            assert!(
                error < 100.0 * rtol,
                "rtol {rtol:e}: velocity error {error:e}"
            );
            assert!(residual(&m, &u_cg, &f) <= rtol);
        }
    }

    #[test]
    fn the_symbolic_analysis_is_reused_while_the_pattern_holds() {
        let (m, f) = dense_system(300, 4);
        let mut chol = SparseCholesky::default();
        chol.factorise(&m).unwrap();
        // Same pattern, other values (drag doubled): reused, and the result is exactly a
        // fresh factorisation's.
        let mut m2 = m.clone();
        for d in &mut m2.diagonal {
            *d *= 2.0;
        }
        chol.factorise(&m2).unwrap();
        assert_eq!((chol.analysed, chol.reused), (1, 1));
        let mut u = vec![Vector6::zeros(); f.len()];
        chol.solve(&f, &mut u).unwrap();
        let mut fresh = SparseCholesky::default();
        fresh.factorise(&m2).unwrap();
        let mut v = vec![Vector6::zeros(); f.len()];
        fresh.solve(&f, &mut v).unwrap();
        assert_eq!(u, v);
        assert!(residual(&m2, &u, &f) < 1e-14);
        // A pair fewer: analysed again, still exact.
        let mut blocks = m.pairs().to_vec();
        blocks.pop();
        let m3 = ResistanceMatrix::from_blocks(m.diagonal.clone(), blocks);
        chol.factorise(&m3).unwrap();
        assert_eq!(chol.analysed, 2);
        chol.solve(&f, &mut u).unwrap();
        assert!(residual(&m3, &u, &f) < 1e-14);
        // The fill-reducing ordering keeps the factor sparse.
        let n6 = 6 * m.len();
        assert!(chol.factor_nonzeros() < n6 * n6 / 4);
    }
}
