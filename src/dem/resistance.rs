//! The resistance matrix R_FU of the overdamped system (dem-method.md §2): Stokes drag on
//! the diagonal, a 12×12 lubrication block per lubricated pair, a dashpot block per contact;
//! stored as 6×6 blocks: one dense diagonal block per particle, and per pair its
//! off-diagonal block in the compact form of [`BlockCoefficients`] (normal and five
//! numbers), with the strain right-hand side R_FE:E∞. R is symmetric positive definite:
//! it is an [`Operator`] for the conjugate gradient of [`super::linalg`]; the sparse
//! Cholesky alternative is in [`super::cholesky`].
//!
//! Why compact: the conjugate gradient's cost is the matrix product, and the product is
//! bound by memory traffic. Dense 6×6 pair blocks (288 bytes, read twice per product)
//! leave the 2 MB cache per core from N ≈ 1000, and the cost per pair grew with N; the
//! compact blocks, copied into one contiguous array per row in product order (72 bytes per
//! entry), keep the cost per pair flat (docs/benchmarks.md, "DEM step cost").
//!
//! Threads: assembly and the matrix–vector product use rayon, with results that do not
//! depend on the number of threads or their scheduling: pair blocks are computed in
//! parallel, each diagonal block and each row of R x is gathered from its blocks in pair
//! order, and dot products add fixed chunks in a fixed order. A run is therefore bitwise
//! reproducible whatever the thread pool. The conjugate gradient's passes give each thread
//! the same range of rows every time ([`linalg::map_chunks`]), and every loop runs on the
//! calling thread below a size where a task outweighs rayon's overhead
//! ([`linalg::TaskSizes`]).

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use rayon::prelude::*;

use super::linalg::Generalised;
use super::linalg::SolveError;
use super::linalg::{self, BlockRows, CgWorkspace, Operator, RowBlock, TaskSizes};
use super::lubrication::{
    BlockCoefficients, CoefficientTable, CompactPair, GapFactors, II, IJ, JI, JJ, LubricationModel,
    PairCoefficients, compact_pair_resistance,
};

/// How a pair in contact resists relative motion (§3, dashpots).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ContactDamping {
    /// Lubrication frozen at contact: c_n = 1/δ, c_t = ln(1/δ) (Mari et al. 2014; default).
    FrozenLubrication,
    /// c_n = 4 kn τ_n (LF_DEM's default τ_n = 1e-3), c_t = ln(1/δ).
    RelaxationTime { tau_n: f64, kn: f64 },
}

/// Parameters of the hydrodynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hydrodynamics {
    pub model: LubricationModel,
    /// Regularisation δ of the gap factors.
    pub regularisation: f64,
    /// Lubrication range ξ_max (reduced gap).
    pub max_gap: f64,
    pub damping: ContactDamping,
}

impl Default for Hydrodynamics {
    fn default() -> Self {
        Hydrodynamics {
            model: LubricationModel::Full,
            regularisation: 1e-3,
            max_gap: 0.5,
            damping: ContactDamping::FrozenLubrication,
        }
    }
}

/// A pair as the matrix sees it: particles, unit normal from i to j, reduced gap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairGeometry {
    pub i: usize,
    pub j: usize,
    pub normal: Vector3<f64>,
    pub reduced_gap: f64,
}

impl Hydrodynamics {
    /// Whether a pair at this reduced gap enters the matrix ([`Self::factors`] is `Some`).
    pub fn in_range(&self, reduced_gap: f64) -> bool {
        reduced_gap <= 0.0 || reduced_gap < self.max_gap
    }

    /// Gap factors of a pair, or `None` if it is out of lubrication range. Contacts (ξ ≤ 0)
    /// use the dashpot factors.
    pub fn factors(&self, reduced_gap: f64) -> Option<GapFactors> {
        if reduced_gap <= 0.0 {
            let shear = (1.0 / self.regularisation).ln().max(0.0);
            let squeeze = match self.damping {
                ContactDamping::FrozenLubrication => 1.0 / self.regularisation,
                ContactDamping::RelaxationTime { tau_n, kn } => 4.0 * kn * tau_n,
            };
            Some(GapFactors { squeeze, shear })
        } else if reduced_gap < self.max_gap {
            Some(GapFactors::new(reduced_gap, self.regularisation))
        } else {
            None
        }
    }
}

/// How the resistance system R 𝒰 = F is solved (see docs/dem-engine.md, "Linear solver").
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinearSolver {
    /// Preconditioned conjugate gradient to ‖F − R𝒰‖ ≤ rel_tol ‖F‖, warm-started from the
    /// previous solution. `None`: the tolerance follows the time step, [`step_tolerance`].
    Pcg {
        rel_tol: Option<f64>,
        preconditioner: Preconditioner,
    },
    /// Sparse Cholesky (faer), symbolic analysis reused while the pair pattern holds.
    Cholesky,
}

/// The conjugate gradient's preconditioner (docs/dem-engine.md, "Linear solver", for what
/// each costs and gains).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Preconditioner {
    /// The inverses of the 6×6 diagonal blocks (the loops split across threads beyond
    /// ≈ 4000 particles).
    BlockJacobi,
    /// Block SSOR(ω) in particle order (ω = 1: symmetric Gauss–Seidel), applied with
    /// Eisenstat's trick ([`crate::dem::linalg::ssor`]); sequential. The default: half the
    /// iterations of block-Jacobi at ≈ 1.3× the cost of one (ω = 1 measured best).
    Ssor { omega: f64 },
    /// Block SSOR(ω) within each of `domains` contiguous ranges of particles and
    /// block-Jacobi between them ([`crate::dem::linalg::domain_ssor`]): each domain's
    /// sweeps on a thread of their own. The results depend on `domains`, never on the
    /// threads. Meant for particles in a space-filling order (`ParticleOrder::MORTON`),
    /// where a range of particles is a compact region and few pairs cross domains.
    DomainSsor { omega: f64, domains: usize },
}

impl Preconditioner {
    /// The default, [`Preconditioner::Ssor`] with ω = 1 (symmetric Gauss–Seidel).
    pub const DEFAULT: Preconditioner = Preconditioner::Ssor { omega: 1.0 };
}

impl Default for Preconditioner {
    fn default() -> Self {
        Preconditioner::DEFAULT
    }
}

impl LinearSolver {
    /// The domains the resistance matrix's rows are cut into for this solver (1 but for
    /// [`Preconditioner::DomainSsor`]).
    pub fn domains(&self) -> usize {
        match self {
            LinearSolver::Pcg {
                preconditioner: Preconditioner::DomainSsor { domains, .. },
                ..
            } => (*domains).max(1),
            _ => 1,
        }
    }

    /// The default conjugate gradient: the step's tolerance and the default preconditioner.
    pub const PCG: LinearSolver = LinearSolver::Pcg {
        rel_tol: None,
        preconditioner: Preconditioner::DEFAULT,
    };
}

/// The conjugate gradient's relative residual tied to the accuracy of the time step:
/// 10 (disp_max)², clamped to [1e-12, 1e-4]. The predictor–corrector's error is second
/// order in the step (∝ disp_max²), while a relative residual ε moves η12 by ≈ 0.07 ε
/// (measured against Cholesky at N = 2000 over 0.01 strain: 4.1e-8, 6.6e-7, 7.2e-6 at
/// ε = 1e-6, 1e-5, 1e-4, against a time-step error of 5.3e-6): with ε ∝ disp_max² the
/// solver's error stays a fixed fraction (≈ 1/8) of the step error as disp_max is refined.
/// At the default disp_max = 1e-3 this is 1e-5 (docs/dem-engine.md, "Linear solver", for
/// the figures; it was disp_max², 1e-6, until issue 14 part 4).
pub fn step_tolerance(disp_max: f64) -> f64 {
    (10.0 * disp_max * disp_max).clamp(1e-12, 1e-4)
}

/// The tolerance of `compat: "lfdem"`: disp_max², clamped to [1e-12, 1e-4] (1e-6 at the
/// default step), the rule before issue 14 part 4. Compatibility mode is for following
/// LF_DEM (a direct solver) to its printed digits, parts of η to 1e-6 of η; it keeps the
/// tighter residual rather than spend that margin.
pub fn compat_tolerance(disp_max: f64) -> f64 {
    (disp_max * disp_max).clamp(1e-12, 1e-4)
}

/// A pair's off-diagonal block R_ij (rows of i, columns of j; R_ji = R_ijᵀ) in compact form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairBlock {
    pub i: usize,
    pub j: usize,
    pub normal: [f64; 3],
    pub block: BlockCoefficients,
}

impl PairBlock {
    /// The dense 6×6 block R_ij.
    pub fn matrix(&self) -> Matrix6<f64> {
        self.block.matrix(&Vector3::from(self.normal))
    }
}

/// R_FU in 6×6 blocks, ordered (U_x, U_y, U_z, Ω_x, Ω_y, Ω_z) per particle: dense diagonal
/// blocks, compact off-diagonal blocks (one per pair, in pair order). Reassembling into
/// an existing matrix ([`Self::assemble_into`]) reuses its memory: allocating and faulting
/// in a megabyte of fresh pages per solve cost as much as the assembly's arithmetic.
#[derive(Debug, Clone, Default)]
pub struct ResistanceMatrix {
    pub diagonal: Vec<Matrix6<f64>>,
    /// The per-pair block list, built on first use from the compact pairs (only the
    /// Cholesky factorisation and tests read it; the conjugate gradient reads the rows).
    pairs: std::sync::OnceLock<Vec<PairBlock>>,
    /// The off-diagonal blocks in the order the product reads them: per row, the blocks
    /// below the diagonal then those above, each part in pair order ([`row_structure`]).
    rows: BlockRows,
    /// The domains the rows are cut into for the domain-split SSOR (0 or 1: one).
    domains: usize,
    scratch: Scratch,
}

/// Working memory of the assembly, kept between assemblies.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Indices of the pairs in lubrication range (listed only for the parallel pair pass,
    /// empty otherwise), their particles (i, j) and their compact resistances.
    kept: Vec<usize>,
    ends: Vec<[usize; 2]>,
    compact: Vec<CompactPair>,
    /// Per row entry, its source: 2 × pair index, + 1 in the row of j.
    source: Vec<u32>,
    fill: Vec<usize>,
    /// The `ends` the row structure (row pointers, lower ends, sources) was last built
    /// from: while they are the same (the corrector's pairs are mostly the predictor's, and
    /// the next predictor's mostly the corrector's), so is the structure, and it is kept.
    structure_of: Vec<[usize; 2]>,
}

/// A diagonal block accumulated from the drag and the ii (or jj) blocks of its pairs,
/// holding only the 18 numbers that differ, with exactly the additions that
/// [`BlockCoefficients::add_to`] makes on a dense 6×6 block: the same bits (tested), at
/// two thirds of the additions and without the 288-byte read–modify–write per pair. In
/// a block a P + b Q, c [n]×, d [n]×, e Q the translation and rotation parts are
/// symmetric (n_r n_k = n_k n_r), and the two cross parts antisymmetric with a zero
/// diagonal: entry (k, r) of one gets −(c v) where (r, k) gets c v, so its sum is the
/// other's negated, which is `0.0 − sum` (also for a sum that cancels to +0, as the
/// dense sum gives; the sums start from +0 and never reach −0).
#[derive(Debug, Clone, Copy)]
struct CompactDiagonal {
    /// Translation (0,0), (1,1), (2,2), (0,1), (0,2), (1,2).
    t: [f64; 6],
    /// Rotation, the same entries of the lower right 3×3.
    r: [f64; 6],
    /// Upper right (force from spin): entries (1,0), (0,2), (2,1) of its 3×3.
    c: [f64; 3],
    /// Lower left (torque from velocity): the same entries.
    d: [f64; 3],
}

impl CompactDiagonal {
    /// The drag of a particle of radius a, as [`drag`].
    #[inline(always)]
    fn drag(a: f64) -> CompactDiagonal {
        let spin = 4.0 / 3.0 * a * a * a;
        CompactDiagonal {
            t: [a, a, a, 0.0, 0.0, 0.0],
            r: [spin, spin, spin, 0.0, 0.0, 0.0],
            c: [0.0; 3],
            d: [0.0; 3],
        }
    }

    /// [`BlockCoefficients::add_to`] of `b` with normal `n`.
    #[inline(always)]
    fn add(&mut self, b: &BlockCoefficients, n: &[f64; 3]) {
        let (a_b, shear, c, d, e) = (
            b.squeeze - b.shear,
            b.shear,
            b.force_spin,
            b.torque_velocity,
            b.spin,
        );
        let nn = [
            n[0] * n[0],
            n[1] * n[1],
            n[2] * n[2],
            n[0] * n[1],
            n[0] * n[2],
            n[1] * n[2],
        ];
        let (diagonal, off) = nn.split_at(3);
        let (t_diagonal, t_off) = self.t.split_at_mut(3);
        let (r_diagonal, r_off) = self.r.split_at_mut(3);
        for ((t, r), nn) in t_diagonal.iter_mut().zip(r_diagonal).zip(diagonal) {
            *t += shear + a_b * nn;
            *r += e * (1.0 - nn);
        }
        for ((t, r), nn) in t_off.iter_mut().zip(r_off).zip(off) {
            *t += a_b * nn;
            *r -= e * nn;
        }
        // (1,0) gets n_z, (0,2) n_y, (2,1) n_x (their transposes the negatives).
        for ((sc, sd), v) in self.c.iter_mut().zip(&mut self.d).zip([n[2], n[1], n[0]]) {
            *sc += c * v;
            *sd += d * v;
        }
    }

    /// The dense block.
    #[inline(always)]
    fn matrix(&self) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        let off = [(0, 1, 3), (0, 2, 4), (1, 2, 5)];
        for k in 0..3 {
            m[(k, k)] = self.t[k];
            m[(k + 3, k + 3)] = self.r[k];
        }
        for (r, k, x) in off {
            m[(r, k)] = self.t[x];
            m[(k, r)] = self.t[x];
            m[(r + 3, k + 3)] = self.r[x];
            m[(k + 3, r + 3)] = self.r[x];
        }
        // Positions (row, column) of the three accumulated entries of a cross part and
        // of their negated transposes.
        for (k, (r, col)) in [(1, 0), (0, 2), (2, 1)].into_iter().enumerate() {
            m[(r, col + 3)] = self.c[k];
            m[(col, r + 3)] = 0.0 - self.c[k];
            m[(r + 3, col)] = self.d[k];
            m[(col + 3, r)] = 0.0 - self.d[k];
        }
        m
    }
}

/// One-body Stokes drag: a for translation, (4/3) a³ for rotation (units 6πη0); the
/// assembly uses [`CompactDiagonal::drag`], the same numbers.
#[cfg(test)]
fn drag(a: f64) -> Matrix6<f64> {
    let mut d = Matrix6::zeros();
    for k in 0..3 {
        d[(k, k)] = a;
        d[(k + 3, k + 3)] = 4.0 / 3.0 * a * a * a;
    }
    d
}

/// Assemble R_FU for particles of `radii` and the given pairs (out-of-range pairs are
/// skipped).
pub fn assemble(radii: &[f64], pairs: &[PairGeometry], h: &Hydrodynamics) -> ResistanceMatrix {
    let mut m = ResistanceMatrix::default();
    m.assemble_into(radii, pairs, h, TaskSizes::PRODUCTION);
    m
}

/// The first row of each of `domains` contiguous ranges of `n` rows as equal as can be,
/// and `n`; empty for one domain.
pub fn domain_bounds(n: usize, domains: usize) -> Vec<usize> {
    if domains <= 1 {
        return Vec::new();
    }
    (0..=domains).map(|d| d * n / domains).collect()
}

/// Row pointers of the pairs' blocks and the source of each row entry (see [`Scratch`]):
/// in each row first the blocks below the diagonal (the pairs whose other particle has a
/// smaller index), then those above, each part in pair order, with `lower_end` the end of
/// the first part ([`BlockRows`]: the SSOR sweeps read the parts in place). With domains
/// (`bounds`, [`domain_bounds`]), the blocks whose other particle is in another domain come
/// between the two parts, in pair order, from `lower_end` to `upper_start`.
#[allow(clippy::too_many_arguments)]
fn row_structure(
    n: usize,
    ends: &[[usize; 2]],
    bounds: &[usize],
    row_ptr: &mut Vec<usize>,
    lower_end: &mut Vec<usize>,
    upper_start: &mut Vec<usize>,
    source: &mut Vec<u32>,
    fill: &mut Vec<usize>,
) {
    let domain = |k: usize| bounds.partition_point(|&b| b <= k);
    // The part of row `row` a block of column `col` goes to: 0 lower, 1 cross, 2 upper.
    let part = |row: usize, col: usize| {
        if bounds.len() > 2 && domain(row) != domain(col) {
            1
        } else if col < row {
            0
        } else {
            2
        }
    };
    row_ptr.clear();
    row_ptr.resize(n + 1, 0);
    lower_end.clear();
    lower_end.resize(n, 0);
    upper_start.clear();
    upper_start.resize(n, 0);
    for &[i, j] in ends {
        row_ptr[i + 1] += 1;
        row_ptr[j + 1] += 1;
        for (row, col) in [(i, j), (j, i)] {
            match part(row, col) {
                0 => lower_end[row] += 1,
                1 => upper_start[row] += 1,
                _ => {}
            }
        }
    }
    for k in 0..n {
        row_ptr[k + 1] += row_ptr[k];
        lower_end[k] += row_ptr[k];
        upper_start[k] += lower_end[k];
    }
    // fill[k]: the next lower slot of row k; fill[n + k]: its next cross slot; fill[2n + k]:
    // its next upper slot.
    fill.clear();
    fill.extend_from_slice(&row_ptr[..n]);
    fill.extend_from_slice(lower_end);
    fill.extend_from_slice(upper_start);
    source.clear();
    source.resize(row_ptr[n], 0);
    for (k, &[i, j]) in ends.iter().enumerate() {
        let slot = |row: usize, col: usize| part(row, col) * n + row;
        let (si, sj) = (slot(i, j), slot(j, i));
        source[fill[si]] = 2 * k as u32;
        fill[si] += 1;
        source[fill[sj]] = 2 * k as u32 + 1;
        fill[sj] += 1;
    }
}

impl ResistanceMatrix {
    /// Assemble R_FU for particles of `radii` and the given pairs (out-of-range pairs are
    /// skipped) into this matrix, reusing its memory; the loops split into `tasks`.
    pub fn assemble_into(
        &mut self,
        radii: &[f64],
        pairs: &[PairGeometry],
        h: &Hydrodynamics,
        tasks: TaskSizes,
    ) {
        let table = CoefficientTable::new(radii);
        self.assemble_pass(radii, pairs, h, &table, tasks, None, |_, _| {});
    }

    /// The whole assembly of a time step (the time step's path): one pass over the pairs
    /// in pair order computes each in-range pair's compact blocks, sums the strain forces
    /// R_FE:E∞ ([`strain_forces`]) into `out` when `strain = Some((E∞, out))` (`out` resized
    /// to the particles), and calls `visit(k, blocks)` for every pair k with its blocks
    /// (`None` out of range), so that the right-hand side's dashpots use the blocks the
    /// matrix has; then one pass over the rows gathers each diagonal block (the drag plus
    /// its pairs' ii or jj blocks, in row order) and each row's entries, in the order the
    /// product reads them. `table` must be the table of `radii`.
    ///
    /// Every sum runs in a fixed order (pair order; a row's, lower part then upper, for the
    /// diagonal blocks and rows since session 8): the same bits on any pool. Gathering by
    /// rows (rather than scattering each pair into the diagonal blocks and rows of its two
    /// particles) was measured faster: the scatter's read–modify–write of 288-byte
    /// diagonal blocks in pair order missed the cache. With more pairs than one task of
    /// `tasks.pairs` and more than one thread the pairs' blocks are computed in parallel
    /// first, and the row passes split by rows: the same bits on any number of threads.
    /// Nothing is allocated once the matrix has held a system of this size.
    #[allow(clippy::too_many_arguments)]
    pub fn assemble_pass(
        &mut self,
        radii: &[f64],
        pairs: &[PairGeometry],
        h: &Hydrodynamics,
        table: &CoefficientTable,
        tasks: TaskSizes,
        strain: Option<(&Matrix3<f64>, &mut Vec<Vector6<f64>>)>,
        mut visit: impl FnMut(usize, Option<&CompactPair>),
    ) {
        let n = radii.len();
        let ResistanceMatrix {
            diagonal,
            pairs: blocks,
            rows:
                BlockRows {
                    row_ptr,
                    lower_end,
                    upper_start,
                    domain_bounds: bounds_now,
                    entries: rows,
                },
            domains,
            scratch,
        } = self;
        let Scratch {
            kept,
            ends,
            compact,
            source,
            fill,
            structure_of,
        } = scratch;
        // The block list of the last assembly is stale (rebuilt if asked for).
        blocks.take();
        // The dashpots' factors do not depend on the overlap.
        let contact_factors = h.factors(0.0).expect("contacts are in range");
        let factors = |gap: f64| {
            if gap <= 0.0 {
                contact_factors
            } else {
                GapFactors::new(gap, h.regularisation)
            }
        };
        // The in-range pairs are listed only where they split into at least two tasks of
        // `tasks.pairs` (more than one thread): with one task, the parallel path's separate
        // passes only add work (measured: twice the assembly at N = 2000 on two threads,
        // docs/benchmarks.md, "Two threads against one").
        kept.clear();
        let parallel = pairs.len() >= 2 * tasks.pairs && rayon::current_num_threads() > 1 && {
            kept.extend((0..pairs.len()).filter(|&k| h.in_range(pairs[k].reduced_gap)));
            kept.len() >= 2 * tasks.pairs
        };
        if parallel {
            kept.par_iter()
                .with_min_len(tasks.pairs)
                .map(|&k| {
                    let p = &pairs[k];
                    table.with(radii, p.i, p.j, |c| {
                        compact_pair_resistance(c, &p.normal, factors(p.reduced_gap), h.model)
                    })
                })
                .collect_into_vec(compact);
        } else {
            compact.clear();
        }
        let (e_inf, mut strain_out) = match strain {
            Some((e, out)) => {
                out.clear();
                out.resize(n, Vector6::zeros());
                (Some(e), Some(out))
            }
            None => (None, None),
        };
        let mut next = 0usize;
        ends.clear();
        for (k, p) in pairs.iter().enumerate() {
            if !h.in_range(p.reduced_gap) {
                visit(k, None);
                continue;
            }
            ends.push([p.i, p.j]);
            let gap = factors(p.reduced_gap);
            let pair_strain = table.with(radii, p.i, p.j, |c| {
                if !parallel {
                    compact.push(compact_pair_resistance(c, &p.normal, gap, h.model));
                }
                // Only lubricated pairs carry strain terms; contacts use dashpots (§2.1).
                match e_inf {
                    Some(e) if p.reduced_gap > 0.0 => Some(strain_terms(c, &p.normal, gap, h, e)),
                    _ => None,
                }
            });
            if let (Some([ti, tj]), Some(out)) = (pair_strain, strain_out.as_deref_mut()) {
                out[p.i] += ti;
                out[p.j] += tj;
            }
            visit(k, Some(&compact[next]));
            next += 1;
        }
        // The structure is a function of n, the domains and `ends` only.
        let bounds = domain_bounds(n, *domains);
        if row_ptr.len() != n + 1 || structure_of != ends || *bounds_now != bounds {
            *bounds_now = bounds;
            row_structure(
                n,
                ends,
                bounds_now,
                row_ptr,
                lower_end,
                upper_start,
                source,
                fill,
            );
            structure_of.clear();
            structure_of.extend_from_slice(ends);
        }
        // Each diagonal block: the drag plus the pairs' ii (or jj) blocks, in row order
        // (lower part, then upper), accumulated compactly (the bits of the dense sum).
        let (row_ptr, source, compact) = (&*row_ptr, &*source, &*compact);
        let diagonal_block = |k: usize| {
            let mut d = CompactDiagonal::drag(radii[k]);
            for &s in &source[row_ptr[k]..row_ptr[k + 1]] {
                let c = &compact[s as usize / 2];
                let b = if s % 2 == 0 { &c.ii } else { &c.jj };
                d.add(b, &c.normal);
            }
            d.matrix()
        };
        let pair = |k: usize| (ends[k], compact[k].normal, compact[k].ij);
        if parallel || n > tasks.rows {
            (0..n)
                .into_par_iter()
                .with_min_len(tasks.rows)
                .map(diagonal_block)
                .collect_into_vec(diagonal);
            fill_rows(pair, source, rows, tasks.light);
        } else {
            // On one task, one pass per row does both (each pair's blocks read once per
            // row): the same blocks and entries as the two passes above.
            diagonal.clear();
            rows.clear();
            for k in 0..n {
                let row = &source[row_ptr[k]..row_ptr[k + 1]];
                rows.extend(row.iter().map(|&s| row_entry(pair(s as usize / 2), s)));
                // The accumulation on its own (no call in the loop: the 18 sums can stay
                // in registers), on the row's pairs just read.
                let mut d = CompactDiagonal::drag(radii[k]);
                for &s in row {
                    let c = &compact[s as usize / 2];
                    let b = if s % 2 == 0 { &c.ii } else { &c.jj };
                    d.add(b, &c.normal);
                }
                diagonal.push(d.matrix());
            }
        }
    }

    /// The matrix of these blocks (each off-diagonal block R_ij also stands for R_ji).
    pub fn from_blocks(diagonal: Vec<Matrix6<f64>>, pairs: Vec<PairBlock>) -> ResistanceMatrix {
        ResistanceMatrix::from_blocks_in_domains(diagonal, pairs, 1)
    }

    /// [`Self::from_blocks`] with the rows cut into `domains` ([`Self::set_domains`]).
    pub fn from_blocks_in_domains(
        diagonal: Vec<Matrix6<f64>>,
        pairs: Vec<PairBlock>,
        domains: usize,
    ) -> ResistanceMatrix {
        let mut m = ResistanceMatrix {
            rows: BlockRows {
                domain_bounds: domain_bounds(diagonal.len(), domains),
                ..BlockRows::default()
            },
            diagonal,
            domains,
            ..ResistanceMatrix::default()
        };
        let s = &mut m.scratch;
        s.ends.extend(pairs.iter().map(|p| [p.i, p.j]));
        row_structure(
            m.diagonal.len(),
            &s.ends,
            &m.rows.domain_bounds,
            &mut m.rows.row_ptr,
            &mut m.rows.lower_end,
            &mut m.rows.upper_start,
            &mut s.source,
            &mut s.fill,
        );
        s.structure_of.clone_from(&s.ends);
        fill_rows(
            |k| ([pairs[k].i, pairs[k].j], pairs[k].normal, pairs[k].block),
            &s.source,
            &mut m.rows.entries,
            TaskSizes::PRODUCTION.light,
        );
        m.pairs = std::sync::OnceLock::from(pairs);
        m
    }

    /// The off-diagonal blocks, one per pair (i, j) with R_ij, in pair order (built from
    /// the assembly's compact pairs on the first call after an assembly).
    pub fn pairs(&self) -> &[PairBlock] {
        self.pairs.get_or_init(|| {
            let s = &self.scratch;
            s.ends
                .iter()
                .zip(&s.compact)
                .map(|(&[i, j], c)| PairBlock {
                    i,
                    j,
                    normal: c.normal,
                    block: c.ij,
                })
                .collect()
        })
    }
}

/// The rows' entries from their sources (R_ij in the row of i, R_ijᵀ in the row of j), in
/// tasks of at least `min_entries`; `pair(k)` gives pair k's particles, normal and R_ij.
fn fill_rows(
    pair: impl Fn(usize) -> ([usize; 2], [f64; 3], BlockCoefficients) + Sync,
    source: &[u32],
    rows: &mut Vec<RowBlock>,
    min_entries: usize,
) {
    source
        .par_iter()
        .with_min_len(min_entries)
        .map(|&s| row_entry(pair(s as usize / 2), s))
        .collect_into_vec(rows);
}

/// The row entry of source `s` (see [`Scratch`]) of a pair's particles, normal and R_ij.
#[inline(always)]
fn row_entry(
    ([i, j], normal, block): ([usize; 2], [f64; 3], BlockCoefficients),
    s: u32,
) -> RowBlock {
    if s.is_multiple_of(2) {
        RowBlock {
            col: j,
            normal,
            block,
        }
    } else {
        RowBlock {
            col: i,
            normal,
            block: block.transposed(),
        }
    }
}

impl ResistanceMatrix {
    pub fn len(&self) -> usize {
        self.diagonal.len()
    }

    pub fn is_empty(&self) -> bool {
        self.diagonal.is_empty()
    }

    /// The off-diagonal blocks as the product reads them (row by row).
    pub fn block_rows(&self) -> &BlockRows {
        &self.rows
    }

    /// Cut the rows into `domains` contiguous ranges from the next assembly on (the
    /// domain-split SSOR's; 1: one domain, the matrix of the sequential SSOR).
    pub fn set_domains(&mut self, domains: usize) {
        self.domains = domains;
    }

    /// y = R x, each row gathered from its blocks in row order.
    pub fn apply(&self, x: &[Vector6<f64>], y: &mut [Vector6<f64>]) {
        linalg::apply(self, x, y);
    }

    /// Solve R u = f by conjugate gradients preconditioned with the inverse diagonal
    /// blocks, from the initial guess `u` (warm start), to ‖f − R u‖ ≤ rtol ‖f‖. Returns the
    /// iterations used, or an error if a diagonal block is not positive definite or the
    /// iteration does not converge in `max_iterations` ([`linalg::pcg`]; the time step
    /// goes through [`super::solver::Solver`], which keeps the preconditioner and vectors).
    pub fn solve_pcg(
        &self,
        f: &[Vector6<f64>],
        u: &mut [Vector6<f64>],
        rtol: f64,
        max_iterations: usize,
    ) -> Result<usize, SolveError> {
        let preconditioner = linalg::block_jacobi(&self.diagonal)?;
        let mut work = CgWorkspace::default();
        linalg::pcg(self, &preconditioner, f, u, rtol, max_iterations, &mut work)
    }
}

impl Operator for ResistanceMatrix {
    fn rows(&self) -> usize {
        self.diagonal.len()
    }

    fn rows_product(&self, first: usize, x: &[Vector6<f64>], ys: &mut [Vector6<f64>]) -> f64 {
        self.rows.product(&self.diagonal, first, x, ys)
    }
}

/// E∞ n with the operations of nalgebra's `e_inf * n` (row r: (E_r0 n_0 + E_r1 n_1) +
/// E_r2 n_2; the same bits, tested) without its generic matrix product, which cost ≈ 110
/// instructions per pair in the assembly (callgrind, docs/benchmarks.md).
#[inline(always)]
fn strain_times(e_inf: &Matrix3<f64>, n: &Vector3<f64>) -> Vector3<f64> {
    let row = |r: usize| e_inf[(r, 0)] * n.x + e_inf[(r, 1)] * n.y + e_inf[(r, 2)] * n.z;
    Vector3::new(row(0), row(1), row(2))
}

/// A lubricated pair's strain forces and torques R_FE:E∞ on i and on j (§2.4). Inlined
/// into the assembly's pair loop: returned through memory, its two vectors cost a
/// store-forwarding stall per pair.
#[inline(always)]
fn strain_terms(
    c: &PairCoefficients,
    n: &Vector3<f64>,
    gap: GapFactors,
    h: &Hydrodynamics,
    e_inf: &Matrix3<f64>,
) -> [Vector6<f64>; 2] {
    let en = strain_times(e_inf, n);
    let e = n.dot(&en);
    let (kappa, ell) = (gap.squeeze, gap.shear);
    let squeeze_i = (c.xg[II] + c.xg[JI]) * kappa * e;
    let squeeze_j = (c.xg[IJ] + c.xg[JJ]) * kappa * e;
    let mut fi = n * squeeze_i;
    let mut fj = n * squeeze_j;
    let mut ti = Vector3::zeros();
    let mut tj = Vector3::zeros();
    if h.model == LubricationModel::Full {
        let tangential = en - n * e;
        fi += tangential * (2.0 * (c.yg[II] + c.yg[JI]) * ell);
        fj += tangential * (2.0 * (c.yg[IJ] + c.yg[JJ]) * ell);
        let twist = n.cross(&en);
        ti = twist * (2.0 * (c.yh[II] + c.yh[JI]) * ell);
        tj = twist * (2.0 * (c.yh[IJ] + c.yh[JJ]) * ell);
    }
    [
        Vector6::new(fi.x, fi.y, fi.z, ti.x, ti.y, ti.z),
        Vector6::new(fj.x, fj.y, fj.z, tj.x, tj.y, tj.z),
    ]
}

/// Lubrication forces and torques due to the imposed strain rate E∞ (§2.4), R_FE:E∞.
/// The pairs' terms are computed in parallel and summed in pair order (the time step sums
/// them in its assembly pass, [`ResistanceMatrix::assemble_pass`], with the same bits).
pub fn strain_forces(
    radii: &[f64],
    pairs: &[PairGeometry],
    h: &Hydrodynamics,
    e_inf: &Matrix3<f64>,
    tasks: TaskSizes,
) -> Generalised {
    let table = CoefficientTable::new(radii);
    let terms: Vec<Option<[Vector6<f64>; 2]>> = pairs
        .par_iter()
        .with_min_len(tasks.pairs)
        .map(|p| {
            // Only lubricated pairs carry strain terms; contacts use dashpots (§2.1).
            if p.reduced_gap <= 0.0 {
                return None;
            }
            let gap = h.factors(p.reduced_gap)?;
            Some(table.with(radii, p.i, p.j, |c| {
                strain_terms(c, &p.normal, gap, h, e_inf)
            }))
        })
        .collect();
    let mut out = vec![Vector6::zeros(); radii.len()];
    for (p, t) in pairs.iter().zip(terms) {
        if let Some([ti, tj]) = t {
            out[p.i] += ti;
            out[p.j] += tj;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::cells::neighbours;
    use crate::dem::packing::generate;

    fn two_spheres(
        ai: f64,
        aj: f64,
        gap: f64,
        normal: Vector3<f64>,
    ) -> (Vec<f64>, Vec<PairGeometry>) {
        (
            vec![ai, aj],
            vec![PairGeometry {
                i: 0,
                j: 1,
                normal: normal.normalize(),
                reduced_gap: gap,
            }],
        )
    }

    fn solve(m: &ResistanceMatrix, f: &[Vector6<f64>]) -> Generalised {
        let mut u = vec![Vector6::zeros(); f.len()];
        m.solve_pcg(f, &mut u, 1e-14, 1000).unwrap();
        u
    }

    #[test]
    fn two_sphere_squeeze_through_the_assembled_matrix() {
        // §9.3: unit forces +n on i and −n on j, ξ = 0.01, δ = 1e−3, no flow.
        let n = Vector3::new(0.2, 0.9, -0.4).normalize();
        for ((ai, aj), expected) in [((1.0, 1.0), 0.043053), ((1.0, 1.4), 0.037933)] {
            let (radii, pairs) = two_spheres(ai, aj, 0.01, n);
            let m = assemble(&radii, &pairs, &Hydrodynamics::default());
            let f = vec![
                Vector6::new(n.x, n.y, n.z, 0.0, 0.0, 0.0),
                Vector6::new(-n.x, -n.y, -n.z, 0.0, 0.0, 0.0),
            ];
            let u = solve(&m, &f);
            let ui = u[0].fixed_rows::<3>(0).into_owned();
            let uj = u[1].fixed_rows::<3>(0).into_owned();
            let approach = n.dot(&(ui - uj));
            assert!(
                (approach - expected).abs() < 1e-6,
                "({ai}, {aj}): {approach}"
            );
        }
    }

    #[test]
    fn two_spheres_on_the_extensional_axis_separate_as_the_document_says() {
        // §9.4: n = (f + g)/√2 in simple shear (f = x, g = y), ξ = 0.01, full model.
        let n = Vector3::new(1.0, 1.0, 0.0).normalize();
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        for ((ai, aj), expected) in [((1.0, 1.0), 0.026526), ((1.0, 1.4), 0.032553)] {
            for sign in [1.0, -1.0] {
                // sign −1: the compressional axis (f − g)/√2, where the sign flips.
                let n = Vector3::new(n.x, sign * n.y, 0.0);
                let (radii, pairs) = two_spheres(ai, aj, 0.01, n);
                let h = Hydrodynamics::default();
                let m = assemble(&radii, &pairs, &h);
                let u = solve(
                    &m,
                    &strain_forces(&radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION),
                );
                let r = (2.0 + 0.01) * 0.5 * (ai + aj);
                let affine = n.dot(&(e_inf * n)) * r;
                let ui = u[0].fixed_rows::<3>(0).into_owned();
                let uj = u[1].fixed_rows::<3>(0).into_owned();
                let rate = affine + n.dot(&(uj - ui));
                assert!(
                    (rate - sign * expected).abs() < 1e-6,
                    "({ai}, {aj}) sign {sign}: {rate}"
                );
                // The non-affine angular velocities vanish.
                for v in &u {
                    assert!(v.fixed_rows::<3>(3).norm() < 1e-12);
                }
            }
        }
    }

    /// Pairs of a dense packing, squeezed so that some overlap (contacts) and some lie
    /// beyond the lubrication range, in a scrambled order with some pairs as (j, i).
    fn mixed_pairs(n: usize, seed: u64) -> (Vec<f64>, Vec<PairGeometry>) {
        let p = generate(n, 1.4, 0.5, seed).unwrap();
        let mut pairs: Vec<PairGeometry> = neighbours(&p.cell, &p.positions, 3.5)
            .into_iter()
            .enumerate()
            .map(|(k, nb)| {
                let mean = 0.5 * (p.radii[nb.i] + p.radii[nb.j]);
                let r = nb.separation.norm();
                let (i, j, normal) = if k % 3 == 0 {
                    (nb.j, nb.i, -nb.separation / r)
                } else {
                    (nb.i, nb.j, nb.separation / r)
                };
                PairGeometry {
                    i,
                    j,
                    normal,
                    reduced_gap: r / mean - 2.0 - 0.02,
                }
            })
            .collect();
        let len = pairs.len();
        for k in 0..len {
            pairs.swap(k, (k * 7919 + 13) % len);
        }
        (p.radii, pairs)
    }

    #[test]
    fn the_one_pass_assembly_is_the_sum_of_the_dense_pair_resistances() {
        // A second method: every in-range pair's dense 12 × 12 resistance
        // (`pair_resistance`, or the dashpot's for contacts) and the drag summed into a dense
        // 6N matrix; the strain forces against `strain_forces` (bit for bit: the same terms
        // in the same order); `visit` sees every pair once, in order, with its blocks.
        use crate::dem::lubrication::pair_resistance;
        let (radii, pairs) = mixed_pairs(150, 9);
        let h = Hydrodynamics::default();
        assert!(pairs.iter().any(|p| p.reduced_gap <= 0.0), "contacts");
        assert!(
            pairs.iter().any(|p| !h.in_range(p.reduced_gap)),
            "out of range"
        );
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        e_inf[(2, 1)] = 0.2;
        e_inf[(1, 2)] = 0.2;
        let table = CoefficientTable::new(&radii);
        let n = radii.len();
        let mut want = nalgebra::DMatrix::<f64>::zeros(6 * n, 6 * n);
        for (k, a) in radii.iter().enumerate() {
            want.view_mut((6 * k, 6 * k), (6, 6)).copy_from(&drag(*a));
        }
        for p in &pairs {
            let Some(gap) = h.factors(p.reduced_gap) else {
                continue;
            };
            let r = pair_resistance(&table.get(&radii, p.i, p.j), &p.normal, gap, h.model);
            for (a, x) in [(0, p.i), (1, p.j)] {
                for (b, y) in [(0, p.i), (1, p.j)] {
                    let mut v = want.view_mut((6 * x, 6 * y), (6, 6));
                    v += r.fixed_view::<6, 6>(6 * a, 6 * b);
                }
            }
        }
        let scale = want.amax();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut results = Vec::new();
        for tasks in [TaskSizes::PRODUCTION, TaskSizes::ONE_CHUNK] {
            let mut m = ResistanceMatrix::default();
            // Twice into the same matrix: the second assembly reuses the first's memory.
            let (mut forces, mut seen) = (Vec::new(), Vec::new());
            for _ in 0..2 {
                seen.clear();
                pool.install(|| {
                    m.assemble_pass(
                        &radii,
                        &pairs,
                        &h,
                        &table,
                        tasks,
                        Some((&e_inf, &mut forces)),
                        |k, block| seen.push((k, block.copied())),
                    )
                });
            }
            assert_eq!(seen.len(), pairs.len());
            for (k, (index, block)) in seen.iter().enumerate() {
                assert_eq!(*index, k);
                let p = &pairs[k];
                assert_eq!(block.is_some(), h.in_range(p.reduced_gap), "pair {k}");
                if let Some(b) = block {
                    let gap = h.factors(p.reduced_gap).unwrap();
                    let c = table.get(&radii, p.i, p.j);
                    assert_eq!(*b, compact_pair_resistance(&c, &p.normal, gap, h.model));
                }
            }
            let mut dense = nalgebra::DMatrix::<f64>::zeros(6 * n, 6 * n);
            for k in 0..n {
                dense
                    .view_mut((6 * k, 6 * k), (6, 6))
                    .copy_from(&m.diagonal[k]);
                let rows = m.block_rows();
                for b in &rows.entries[rows.row_ptr[k]..rows.row_ptr[k + 1]] {
                    let mut v = dense.view_mut((6 * k, 6 * b.col), (6, 6));
                    v += b.block.matrix(&Vector3::from(b.normal));
                }
            }
            assert!((&dense - &want).amax() <= 1e-12 * scale);
            let reference = strain_forces(&radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION);
            let bits = |v: &[Vector6<f64>]| -> Vec<u64> {
                v.iter()
                    .flat_map(|x| x.iter().map(|c| c.to_bits()))
                    .collect()
            };
            assert_eq!(bits(&forces), bits(&reference));
            results.push((matrix_bits(&m), bits(&forces)));
        }
        // The parallel blocks (ONE_CHUNK on two threads) give the serial pass's bits.
        assert_eq!(results[0], results[1]);
    }

    /// Diagonal blocks, row pointers, lower ends and row entries, as bits.
    type MatrixBits = (Vec<u64>, Vec<usize>, Vec<usize>, Vec<(usize, [u64; 8])>);

    /// Every part of an assembled matrix as bits: diagonal blocks, row pointers, lower
    /// ends and row entries.
    fn matrix_bits(m: &ResistanceMatrix) -> MatrixBits {
        let rows = m.block_rows();
        let entries = rows
            .entries
            .iter()
            .map(|b| {
                let c = &b.block;
                let v = [
                    b.normal[0],
                    b.normal[1],
                    b.normal[2],
                    c.squeeze,
                    c.shear,
                    c.force_spin,
                    c.torque_velocity,
                    c.spin,
                ];
                (b.col, v.map(f64::to_bits))
            })
            .collect();
        let diagonal = m
            .diagonal
            .iter()
            .flat_map(|d| d.iter().map(|c| c.to_bits()).collect::<Vec<_>>())
            .collect();
        (
            diagonal,
            rows.row_ptr.clone(),
            rows.lower_end.clone(),
            entries,
        )
    }

    #[test]
    fn a_kept_row_structure_gives_the_bits_of_a_fresh_assembly() {
        // The row structure is kept while the pairs' ends are unchanged: reassembling into
        // a used matrix must give, bit for bit, what a fresh matrix gets, whether the ends
        // are the same (new geometry), fewer (a pair dropped), reordered, or come after a
        // matrix built by `from_blocks` (whose structure is that of its own blocks).
        let (radii, pairs) = mixed_pairs(120, 4);
        let h = Hydrodynamics::default();
        let table = CoefficientTable::new(&radii);
        let fresh = |pairs: &[PairGeometry]| {
            let mut m = ResistanceMatrix::default();
            m.assemble_pass(
                &radii,
                pairs,
                &h,
                &table,
                TaskSizes::PRODUCTION,
                None,
                |_, _| {},
            );
            matrix_bits(&m)
        };
        // The same ends with moved normals and gaps.
        let moved: Vec<PairGeometry> = pairs
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let t = 1e-3 * (k % 5) as f64;
                PairGeometry {
                    normal: (p.normal + Vector3::new(t, -t, 0.5 * t)).normalize(),
                    reduced_gap: p.reduced_gap + 0.3 * t,
                    ..*p
                }
            })
            .collect();
        let mut dropped = moved.clone();
        dropped.remove(dropped.len() / 3);
        let mut swapped = dropped.clone();
        let last = swapped.len() - 1;
        swapped.swap(1, last);
        let mut m = ResistanceMatrix::default();
        for case in [&pairs, &moved, &moved, &dropped, &swapped, &pairs] {
            m.assemble_pass(
                &radii,
                case,
                &h,
                &table,
                TaskSizes::PRODUCTION,
                None,
                |_, _| {},
            );
            assert_eq!(matrix_bits(&m), fresh(case));
        }
        // From blocks, then an assembly of no pairs and one of the pairs.
        let blocks = m.pairs().to_vec();
        let mut b = ResistanceMatrix::from_blocks(m.diagonal.clone(), blocks);
        for case in [&Vec::new(), &pairs] {
            b.assemble_pass(
                &radii,
                case,
                &h,
                &table,
                TaskSizes::PRODUCTION,
                None,
                |_, _| {},
            );
            assert_eq!(matrix_bits(&b), fresh(case));
        }
    }

    #[test]
    fn the_compact_diagonal_accumulation_has_the_bits_of_the_dense_sum() {
        // A second method: `add_to` on a dense 6×6 block from the dense drag, against the
        // 18-number accumulation, bit for bit, for sums of 1 to 40 blocks with arbitrary
        // coefficients (signs mixed, c and d unrelated, a few exact zeros and blocks that
        // cancel) and normals (some along an axis, with zero components).
        let mut rng = crate::dem::rng::Rng::new(3);
        let mut uniform = move || 2.0 * rng.uniform() - 1.0;
        for case in 0..300 {
            let a = 1.0 + 0.4 * (case % 2) as f64;
            let mut dense = drag(a);
            let mut compact = CompactDiagonal::drag(a);
            assert_eq!(compact.matrix(), dense);
            let mut last: Option<(BlockCoefficients, [f64; 3])> = None;
            for k in 0..1 + case % 40 {
                // The previous block negated: its entries cancel (for the second block,
                // to exact zeros in the entries the drag leaves at zero).
                let negate = k == 1 || k % 7 == 3;
                let (b, n) = match (negate, k % 7, last) {
                    (true, _, Some((b, n))) => (
                        BlockCoefficients {
                            squeeze: -b.squeeze,
                            shear: -b.shear,
                            force_spin: -b.force_spin,
                            torque_velocity: -b.torque_velocity,
                            spin: -b.spin,
                        },
                        n,
                    ),
                    (_, 5, _) => (
                        BlockCoefficients {
                            squeeze: uniform(),
                            shear: 0.0,
                            force_spin: uniform(),
                            torque_velocity: 0.0,
                            spin: uniform(),
                        },
                        [0.0, 1.0, 0.0],
                    ),
                    _ => {
                        let n = Vector3::new(uniform(), uniform(), uniform()).normalize();
                        (
                            BlockCoefficients {
                                squeeze: 100.0 * uniform(),
                                shear: uniform(),
                                force_spin: uniform(),
                                torque_velocity: uniform(),
                                spin: uniform(),
                            },
                            [n.x, n.y, n.z],
                        )
                    }
                };
                b.add_to(&n, &mut dense);
                compact.add(&b, &n);
                last = Some((b, n));
            }
            let bits = |m: &Matrix6<f64>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&compact.matrix()), bits(&dense), "case {case}");
        }
    }

    #[test]
    fn the_strain_rate_product_has_the_bits_of_nalgebras() {
        let mut rng = crate::dem::rng::Rng::new(23);
        let mut uniform = move || 2.0 * rng.uniform() - 1.0;
        for case in 0..5000 {
            let mut e = Matrix3::from_fn(|_, _| uniform());
            if case % 3 == 0 {
                // Simple shear along an oblique flow direction, with its zeros.
                let f = Vector3::new(uniform(), 0.0, uniform()).normalize();
                let g = Vector3::new(0.0, 1.0, 0.0);
                e = (f * g.transpose() + g * f.transpose()) * 0.5;
            }
            let n = Vector3::new(uniform(), uniform(), uniform()).normalize();
            let (want, got) = (e * n, strain_times(&e, &n));
            for k in 0..3 {
                assert_eq!(got[k].to_bits(), want[k].to_bits(), "case {case}");
            }
        }
    }

    #[test]
    fn no_pairs_means_no_non_affine_motion() {
        // §9.8, dilute limit.
        let radii = vec![1.0, 1.4, 1.0];
        let h = Hydrodynamics::default();
        let m = assemble(&radii, &[], &h);
        let f = strain_forces(&radii, &[], &h, &Matrix3::identity(), TaskSizes::PRODUCTION);
        let u = solve(&m, &f);
        assert!(u.iter().all(|v| v.norm() == 0.0));
    }

    #[test]
    fn a_dense_configuration_is_spd_and_conserves_momentum() {
        // §9.2 and §9.7 on a real packing: R symmetric (by construction of the blocks), CG
        // converges (SPD), and the drag-weighted non-affine velocity sums to zero.
        let p = generate(300, 1.4, 0.5, 5).unwrap();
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
        assert!(
            m.pairs().len() > 300,
            "a dense packing has many lubricated pairs"
        );
        let mut e_inf = Matrix3::zeros();
        e_inf[(0, 1)] = 0.5;
        e_inf[(1, 0)] = 0.5;
        let f = strain_forces(&p.radii, &pairs, &h, &e_inf, TaskSizes::PRODUCTION);
        let mut u = vec![Vector6::zeros(); p.radii.len()];
        let iterations = m.solve_pcg(&f, &mut u, 1e-12, 5000).unwrap();
        assert!(iterations > 0);
        let momentum: Vector3<f64> = u
            .iter()
            .zip(&p.radii)
            .map(|(v, a)| v.fixed_rows::<3>(0).into_owned() * *a)
            .sum();
        let scale: f64 = u.iter().map(|v| v.norm()).sum::<f64>();
        assert!(momentum.norm() < 1e-9 * scale, "{momentum}");
        // Residual check of the solution against an independent product.
        let mut ru = vec![Vector6::zeros(); u.len()];
        m.apply(&u, &mut ru);
        let res: f64 = ru
            .iter()
            .zip(&f)
            .map(|(a, b)| (a - b).norm_squared())
            .sum::<f64>()
            .sqrt();
        let norm: f64 = f.iter().map(|x| x.norm_squared()).sum::<f64>().sqrt();
        assert!(res <= 1e-11 * norm);
    }
}
