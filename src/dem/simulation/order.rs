//! The order in which particles are kept in memory: along a space-filling curve (Morton,
//! or Z, order of the box's cells), so that particles that are neighbours in space are
//! neighbours in memory and the pair loops, the matrix rows and the solver's vectors are
//! read nearly in order (docs/dem-engine.md, "Particle order").
//!
//! A packing comes in random order: without sorting, every pair reads two particles far
//! apart in memory. Measured, this does not cost what was expected (docs/benchmarks.md,
//! "Particle order": sorted runs are 10–20 % slower at N = 2000, likely because the
//! Gauss–Seidel sweeps and the diagonal accumulation then depend on the row just done,
//! and 5–15 % faster in assembly at N = 16000), so jobs keep the given order; the sort is
//! here for the bench and for a domain split of the sweeps over cores, whose subdomains
//! are contiguous ranges of this order. Shear mixes the order again (neighbours at Δy ≈ 2a drift
//! apart by 2aγ), so the particles are sorted again whenever the strain crosses a multiple
//! of [`ParticleOrder::SpaceFilling::every_strain`]: a rule that depends on the state only,
//! so a restored run sorts where the uninterrupted one does. Sorting changes the order of
//! floating-point sums, not the physics: results move by rounding, within the accuracy
//! checks (tested), and [`Simulation::state`] carries the order so that a restored run
//! continues bit for bit.

use super::Simulation;
use crate::dem::lees_edwards::LeesEdwardsBox;
use crate::dem::lubrication::CoefficientTable;
use nalgebra::Vector3;

/// How particles are ordered in memory ([`super::Numerics::particle_order`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParticleOrder {
    /// As given, never changed (compatibility mode: LF_DEM's order, in which pairs are
    /// appended and compared).
    Given,
    /// Morton order of cells about one large diameter wide, sorted again at every strain
    /// that crosses a multiple of `every_strain`.
    SpaceFilling { every_strain: f64 },
}

impl ParticleOrder {
    /// Sorted every quarter strain unit (a sort costs about one step; neighbours have
    /// drifted half a radius apart by then). Not the default: measured no faster at
    /// N = 2000–16000 on one core (docs/benchmarks.md, "Particle order").
    pub const MORTON: ParticleOrder = ParticleOrder::SpaceFilling { every_strain: 0.25 };

    /// Whether a step from strain `before` to `after` crosses a sorting strain.
    pub fn sorts_between(self, before: f64, after: f64) -> bool {
        match self {
            ParticleOrder::Given => false,
            ParticleOrder::SpaceFilling { every_strain } => {
                every_strain > 0.0
                    && (before / every_strain).floor() != (after / every_strain).floor()
            }
        }
    }
}

/// Bits per axis of the Morton code (3 × 21 = 63 bits in a u64).
const MORTON_BITS: u32 = 21;

/// Spread the low 21 bits of `v` so that bit k lands at bit 3k.
fn spread(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The Morton code of a cell's integer coordinates.
pub fn morton(c: [u64; 3]) -> u64 {
    spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
}

/// The permutation that puts `positions` in Morton order of cells of side ≥ `cell_side`
/// (`order[new] = old`; ties, particles of one cell, keep their relative order).
pub fn morton_order(
    cell: &LeesEdwardsBox,
    positions: &[Vector3<f64>],
    cell_side: f64,
) -> Vec<usize> {
    let l = cell.lengths;
    let per_axis = |length: f64| -> f64 {
        let m = (length / cell_side).floor();
        m.clamp(1.0, f64::from(1u32 << MORTON_BITS))
    };
    let m = [per_axis(l.x), per_axis(l.y), per_axis(l.z)];
    let coordinate = |x: f64, length: f64, cells: f64| -> u64 {
        // Positions are inside the box; the clamp only guards rounding at its faces.
        ((x / length * cells).floor()).clamp(0.0, cells - 1.0) as u64
    };
    let mut keyed: Vec<(u64, usize)> = positions
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let c = [
                coordinate(x.x, l.x, m[0]),
                coordinate(x.y, l.y, m[1]),
                coordinate(x.z, l.z, m[2]),
            ];
            (morton(c), k)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, k)| k).collect()
}

/// The mean index distance |i − j| of `pairs` over the number of particles: about 1/3 for
/// a random order, small for one that follows space (a locality measure for reports).
pub fn index_spread(pairs: impl Iterator<Item = (usize, usize)>, n: usize) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (i, j) in pairs {
        sum += i.abs_diff(j) as f64;
        count += 1;
    }
    if count == 0 || n == 0 {
        0.0
    } else {
        sum / count as f64 / n as f64
    }
}

impl Simulation {
    /// The original index (the packing's, or the configuration's) of the particle in each
    /// slot; empty while the order is the given one.
    pub fn particle_order(&self) -> &[u32] {
        &self.order
    }

    /// The slot of each particle by its original index (the inverse of
    /// [`Self::particle_order`]).
    pub fn slots(&self) -> Vec<usize> {
        let mut slot: Vec<usize> = (0..self.radii.len()).collect();
        for (k, &original) in self.order.iter().enumerate() {
            slot[original as usize] = k;
        }
        slot
    }

    /// [`index_spread`] of the current pairs.
    pub fn pair_index_spread(&self) -> f64 {
        index_spread(self.pairs.iter().map(|p| (p.i, p.j)), self.radii.len())
    }

    /// Sort the particles along the Morton curve (every array indexed by particle follows).
    pub fn sort_particles(&mut self) {
        let a_max = self.radii.iter().copied().fold(0.0, f64::max);
        let order = morton_order(&self.cell, &self.positions, 2.0 * a_max);
        if order.iter().enumerate().all(|(new, &old)| new == old) {
            return;
        }
        self.permute(&order);
    }

    /// Put the particles back in their original order (the one [`Simulation::new`] was
    /// given).
    pub fn unsort_particles(&mut self) {
        if self.order.is_empty() {
            return;
        }
        let slots = self.slots();
        self.permute(&slots);
        self.order.clear();
    }

    /// Put the particle of slot `order[k]` into slot k: radii, positions, warm starts, the
    /// pairs' indices (each pair keeps its orientation, so its stretch keeps its sign), and
    /// the record of original indices. The pairs are then listed by their new indices, and
    /// the caches built on the old numbering are dropped.
    pub(super) fn permute(&mut self, order: &[usize]) {
        let n = self.radii.len();
        debug_assert_eq!(order.len(), n);
        let mut inverse = vec![0usize; n];
        for (new, &old) in order.iter().enumerate() {
            inverse[old] = new;
        }
        fn gather<T: Copy>(v: &[T], order: &[usize]) -> Vec<T> {
            order.iter().map(|&k| v[k]).collect()
        }
        self.radii = gather(&self.radii, order);
        self.positions = gather(&self.positions, order);
        if let Some(w) = &mut self.warm {
            *w = gather(w, order);
        }
        if let Some((_, w)) = &mut self.warm_change {
            *w = gather(w, order);
        }
        if let Some(w) = &mut self.force_warm {
            for u in w.iter_mut() {
                *u = gather(u, order);
            }
        }
        self.order = if self.order.is_empty() {
            order.iter().map(|&k| k as u32).collect()
        } else {
            gather(&self.order, order)
        };
        for p in &mut self.pairs {
            (p.i, p.j) = (inverse[p.i], inverse[p.j]);
        }
        self.pairs
            .sort_unstable_by_key(|p| (p.i.min(p.j), p.i.max(p.j)));
        self.coefficients = CoefficientTable::new(&self.radii);
        self.end_geometry = None;
        self.verlet.invalidate();
    }

    /// The radii in their original order (the order [`Simulation::new`] was given).
    pub(super) fn original_radii(&self) -> Vec<f64> {
        if self.order.is_empty() {
            return self.radii.clone();
        }
        let mut radii = vec![0.0; self.radii.len()];
        for (slot, &k) in self.order.iter().enumerate() {
            radii[k as usize] = self.radii[slot];
        }
        radii
    }

    /// Take on the particle order of a checkpoint (`order[slot]` = original index; empty:
    /// the given order): the radii are put in that order. Positions, pairs and warm starts
    /// come from the checkpoint in it already.
    pub(super) fn adopt_order(&mut self, order: &[u32]) -> Result<(), String> {
        let n = self.radii.len();
        if !order.is_empty() {
            if order.len() != n {
                return Err(format!(
                    "checkpoint particle order of {} particles for {n}",
                    order.len()
                ));
            }
            let mut seen = vec![false; n];
            for &k in order {
                match seen.get_mut(k as usize) {
                    Some(s) if !*s => *s = true,
                    _ => {
                        return Err(format!(
                            "checkpoint particle order repeats or exceeds particle {k}"
                        ));
                    }
                }
            }
        }
        if order == self.order.as_slice() {
            return Ok(());
        }
        let original = self.original_radii();
        self.radii = if order.is_empty() {
            original
        } else {
            order.iter().map(|&k| original[k as usize]).collect()
        };
        self.order = order.to_vec();
        self.coefficients = CoefficientTable::new(&self.radii);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_morton_code_interleaves_the_axes_bits() {
        // Bit k of x goes to 3k, of y to 3k + 1, of z to 3k + 2.
        assert_eq!(morton([1, 0, 0]), 0b001);
        assert_eq!(morton([0, 1, 0]), 0b010);
        assert_eq!(morton([0, 0, 1]), 0b100);
        assert_eq!(morton([3, 0, 0]), 0b001_001);
        assert_eq!(morton([(1 << 21) - 1, 0, 0]), 0x1249_2492_4924_9249);
        // Z order within a 2 × 2 × 2 block: x fastest, then y, then z.
        let mut cells: Vec<[u64; 3]> = (0..8).map(|k| [k & 1, (k >> 1) & 1, k >> 2]).collect();
        cells.reverse();
        cells.sort_by_key(|&c| morton(c));
        assert_eq!(
            cells,
            (0..8)
                .map(|k| [k & 1, (k >> 1) & 1, k >> 2])
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn sorting_strains_are_crossed_once_each() {
        let order = ParticleOrder::SpaceFilling { every_strain: 0.25 };
        assert!(!order.sorts_between(0.1, 0.2));
        assert!(order.sorts_between(0.2, 0.26));
        assert!(order.sorts_between(0.24, 0.25));
        assert!(!order.sorts_between(0.25, 0.3));
        assert!(!ParticleOrder::Given.sorts_between(0.2, 0.3));
    }

    #[test]
    fn morton_order_is_a_permutation_that_brings_neighbours_together() {
        use crate::dem::cells::neighbours;
        let p = crate::dem::packing::generate(1000, 1.4, 0.5, 7).unwrap();
        let pairs = neighbours(&p.cell, &p.positions, 2.0 * 1.4 + 0.2);
        let before = index_spread(pairs.iter().map(|nb| (nb.i, nb.j)), 1000);
        let order = morton_order(&p.cell, &p.positions, 2.8);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..1000).collect::<Vec<_>>());
        let mut inverse = vec![0; 1000];
        for (new, &old) in order.iter().enumerate() {
            inverse[old] = new;
        }
        let after = index_spread(pairs.iter().map(|nb| (inverse[nb.i], inverse[nb.j])), 1000);
        // Random order: E|i − j| / N = 1/3.
        assert!(
            (before - 1.0 / 3.0).abs() < 0.03,
            "random order spread {before}"
        );
        assert!(
            after < before / 3.0,
            "Morton spread {after} against {before}"
        );
    }
}
