//! Neighbour search with a cell list in the Lees–Edwards box (dem-method.md §5): bulk cells
//! see their 27 neighbours; cells of the top layer see, across the gradient boundary, a 4 × 4
//! patch of bottom-layer cells centred on the position shifted by the current (two-component)
//! shift. Rebuilt each call: O(N). [`VerletList`] keeps the pairs of a search with a skin
//! and repeats the cell search only when particles have moved enough to need it.

use nalgebra::Vector3;

use super::lees_edwards::LeesEdwardsBox;

/// A pair (i < j) closer than the search range, with its minimum-image separation
/// r = x_j − x_i and the image index k of j (see [`LeesEdwardsBox::minimum_image`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub i: usize,
    pub j: usize,
    pub separation: Vector3<f64>,
    pub image: i32,
}

/// All pairs with |r| < `range`. Boxes with fewer than 4 cells of size ≥ `range` along a
/// side fall back to the brute-force search.
pub fn neighbours(b: &LeesEdwardsBox, positions: &[Vector3<f64>], range: f64) -> Vec<Neighbour> {
    let Some(grid) = Grid::new(b, range) else {
        return brute_force(b, positions, range);
    };
    let search = Search {
        b,
        positions,
        range,
        members: Members::sort(&grid, positions),
        grid,
    };
    let n = search.grid.n;
    let mut out = Vec::new();
    for cy in 0..n[1] {
        for cz in 0..n[2] {
            for cx in 0..n[0] {
                let a = search.grid.index([cx, cy, cz]);
                // Each unordered pair of bulk cells once, by index order.
                for other in search.grid.bulk_neighbours(cx, cy, cz) {
                    if other >= a {
                        search.visit(a, other, &mut out);
                    }
                }
                // Only the top layer looks across the gradient boundary, so each boundary
                // pair is visited once.
                if cy == n[1] - 1 {
                    for other in search.grid.across_boundary(b, cx, cz) {
                        search.visit(a, other, &mut out);
                    }
                }
            }
        }
    }
    out
}

/// The cells: `n` along each axis, each of `size` (≥ the search range).
struct Grid {
    n: [usize; 3],
    size: Vector3<f64>,
}

impl Grid {
    /// The grid of cells of at least `range` in `b`; `None` if a side has fewer than 4.
    fn new(b: &LeesEdwardsBox, range: f64) -> Option<Grid> {
        let l = &b.lengths;
        let n = [
            (l.x / range).floor() as usize,
            (l.y / range).floor() as usize,
            (l.z / range).floor() as usize,
        ];
        if n.iter().any(|&c| c < 4) {
            return None;
        }
        let size = Vector3::new(l.x / n[0] as f64, l.y / n[1] as f64, l.z / n[2] as f64);
        Some(Grid { n, size })
    }

    fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    /// The index of cell (cx, cy, cz): x fastest, then z, then y (the layers of the
    /// gradient direction are contiguous).
    fn index(&self, c: [usize; 3]) -> usize {
        (c[1] * self.n[2] + c[2]) * self.n[0] + c[0]
    }

    /// The cell of a position inside the box.
    fn cell_of(&self, x: &Vector3<f64>) -> [usize; 3] {
        [
            ((x.x / self.size.x) as usize).min(self.n[0] - 1),
            ((x.y / self.size.y) as usize).min(self.n[1] - 1),
            ((x.z / self.size.z) as usize).min(self.n[2] - 1),
        ]
    }

    /// `v` modulo `m`, into 0..m (periodic in x and z).
    fn wrap(v: i64, m: usize) -> usize {
        v.rem_euclid(m as i64) as usize
    }

    /// The cells next to (cx, cy, cz) in the bulk (itself included), sorted, each once:
    /// periodic in x and z, not across the gradient boundary (see [`Self::across_boundary`]).
    fn bulk_neighbours(&self, cx: usize, cy: usize, cz: usize) -> Vec<usize> {
        let n = self.n;
        let mut others: Vec<usize> = Vec::with_capacity(27);
        for dy in -1i64..=1 {
            let y = cy as i64 + dy;
            if y < 0 || y >= n[1] as i64 {
                continue;
            }
            for dz in -1i64..=1 {
                for dx in -1i64..=1 {
                    others.push(self.index([
                        Self::wrap(cx as i64 + dx, n[0]),
                        y as usize,
                        Self::wrap(cz as i64 + dz, n[2]),
                    ]));
                }
            }
        }
        others.sort_unstable();
        others.dedup();
        others
    }

    /// The bottom-layer cells that the top-layer cell (cx, cz) meets across the gradient
    /// boundary, sorted, each once. The image of the bottom layer above the top one is
    /// displaced by +s: the cells it brings next to (cx, cz) are centred on (cx, cz) − s. A
    /// 5 × 5 patch covers the 4 × 4 the shifted cell can overlap.
    fn across_boundary(&self, b: &LeesEdwardsBox, cx: usize, cz: usize) -> Vec<usize> {
        let (n, size) = (self.n, self.size);
        let ox = ((cx as f64 + 0.5) * size.x - b.shift.x) / size.x;
        let oz = ((cz as f64 + 0.5) * size.z - b.shift.z) / size.z;
        let (bx, bz) = (ox.floor() as i64, oz.floor() as i64);
        let mut patch: Vec<usize> = Vec::with_capacity(25);
        for dz in -2i64..=2 {
            for dx in -2i64..=2 {
                patch.push(self.index([Self::wrap(bx + dx, n[0]), 0, Self::wrap(bz + dz, n[2])]));
            }
        }
        patch.sort_unstable();
        patch.dedup();
        patch
    }
}

/// The particles of each cell: those of cell c are `list[start[c]..start[c + 1]]`, in
/// particle order (a counting sort).
struct Members {
    start: Vec<usize>,
    list: Vec<usize>,
}

impl Members {
    fn sort(grid: &Grid, positions: &[Vector3<f64>]) -> Members {
        let cells = grid.cells();
        let mut start = vec![0usize; cells + 1];
        let home: Vec<usize> = positions
            .iter()
            .map(|x| grid.index(grid.cell_of(x)))
            .collect();
        for &c in &home {
            start[c + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut list = vec![0usize; positions.len()];
        for (p, &c) in home.iter().enumerate() {
            list[fill[c]] = p;
            fill[c] += 1;
        }
        Members { start, list }
    }

    fn of(&self, cell: usize) -> &[usize] {
        &self.list[self.start[cell]..self.start[cell + 1]]
    }
}

/// One search: the box, the particles sorted into cells, and the range.
struct Search<'a> {
    b: &'a LeesEdwardsBox,
    positions: &'a [Vector3<f64>],
    range: f64,
    grid: Grid,
    members: Members,
}

impl Search<'_> {
    /// The pairs closer than the range between the particles of cells `a` and `other`.
    fn visit(&self, a: usize, other: usize, out: &mut Vec<Neighbour>) {
        for &p in self.members.of(a) {
            for &q in self.members.of(other) {
                // Each unordered pair once: within a cell p < q, across cells by cell order.
                if a == other && q <= p {
                    continue;
                }
                let (i, j) = if p < q { (p, q) } else { (q, p) };
                let (r, k) = self
                    .b
                    .minimum_image(&(self.positions[j] - self.positions[i]));
                if r.norm() < self.range {
                    out.push(Neighbour {
                        i,
                        j,
                        separation: r,
                        image: k,
                    });
                }
            }
        }
    }
}

/// A Verlet list: the pairs closer than `range + skin` found by a cell search, kept from
/// search to search while no other pair can have come closer than `range`. Since the list
/// was built, a pair's separation has changed by at most twice the largest displacement of
/// a particle plus the change of the Lees–Edwards shift (for pairs across the gradient
/// boundary); while that stays below the skin the list holds every pair within `range`.
/// The displacements are measured at each search from the positions of the build (not
/// accumulated from the steps), so positions changed by any means are covered.
///
/// [`Self::within`] returns exactly the pairs that [`neighbours`] with `range` returns, in
/// the order of the list (the cell search's order at the build).
#[derive(Debug, Clone, Default)]
pub struct VerletList {
    pairs: Vec<(usize, usize)>,
    reference: Vec<Vector3<f64>>,
    shift: Vector3<f64>,
    lengths: Vector3<f64>,
    range: f64,
    skin: f64,
    /// Built by [`Self::for_each_candidate`] (only pairs within their own range plus the
    /// skin) rather than [`Self::for_each_within`] (all pairs within `range` plus the skin).
    own_ranges: bool,
    /// Cell searches done (for reports).
    pub builds: u64,
}

impl VerletList {
    /// Forget the list (the particles were renumbered or the configuration replaced): the
    /// next search rebuilds it.
    pub fn invalidate(&mut self) {
        self.reference.clear();
    }

    /// The pairs closer than `range`, from the list (rebuilt first if it may miss one).
    pub fn within(
        &mut self,
        b: &LeesEdwardsBox,
        positions: &[Vector3<f64>],
        range: f64,
        skin: f64,
    ) -> Vec<Neighbour> {
        let mut out = Vec::new();
        self.for_each_within(b, positions, range, skin, |nb| out.push(nb));
        out
    }

    /// [`Self::within`] without collecting: `found` is called with each pair closer than
    /// `range`, in the order of the list.
    pub fn for_each_within(
        &mut self,
        b: &LeesEdwardsBox,
        positions: &[Vector3<f64>],
        range: f64,
        skin: f64,
        mut found: impl FnMut(Neighbour),
    ) {
        if self.own_ranges || !self.holds(b, positions, range, skin) {
            self.build(b, positions, range, skin, None::<fn(usize, usize) -> f64>);
        }
        for &(i, j) in &self.pairs {
            let (r, k) = b.minimum_image(&(positions[j] - positions[i]));
            if r.norm() < range {
                found(Neighbour {
                    i,
                    j,
                    separation: r,
                    image: k,
                });
            }
        }
    }

    /// The pairs (i < j) of the list that may be closer than their own range
    /// `cutoff(i, j)` (at most `range`; the same function at every call), rebuilt first if
    /// it may miss one; `found(i, j)` decides. The list keeps only the pairs within their
    /// own range plus the skin (a pair now within `cutoff(i, j)` was within
    /// `cutoff(i, j) + skin` at the build, by the argument of the list), so a bidisperse
    /// packing's small pairs (range 2.5 against the large pairs' 3.5) are mostly left out,
    /// and `found` computes the separation only of the pairs it needs.
    pub fn for_each_candidate(
        &mut self,
        b: &LeesEdwardsBox,
        positions: &[Vector3<f64>],
        range: f64,
        skin: f64,
        cutoff: impl Fn(usize, usize) -> f64,
        mut found: impl FnMut(usize, usize),
    ) {
        if !self.own_ranges || !self.holds(b, positions, range, skin) {
            self.build(b, positions, range, skin, Some(cutoff));
        }
        for &(i, j) in &self.pairs {
            found(i, j);
        }
    }

    /// A cell search with `range + skin` (of the pairs within `cutoff + skin` if given).
    fn build(
        &mut self,
        b: &LeesEdwardsBox,
        positions: &[Vector3<f64>],
        range: f64,
        skin: f64,
        cutoff: Option<impl Fn(usize, usize) -> f64>,
    ) {
        self.pairs.clear();
        let all = neighbours(b, positions, range + skin).into_iter();
        match &cutoff {
            Some(c) => self.pairs.extend(
                all.filter(|nb| nb.separation.norm() < c(nb.i, nb.j) + skin)
                    .map(|nb| (nb.i, nb.j)),
            ),
            None => self.pairs.extend(all.map(|nb| (nb.i, nb.j))),
        }
        self.own_ranges = cutoff.is_some();
        self.reference.clear();
        self.reference.extend_from_slice(positions);
        self.shift = b.shift;
        self.lengths = b.lengths;
        self.range = range;
        self.skin = skin;
        self.builds += 1;
    }

    /// The pairs in the list (for reports).
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Whether the list still holds every pair within `range`.
    fn holds(&self, b: &LeesEdwardsBox, positions: &[Vector3<f64>], range: f64, skin: f64) -> bool {
        if self.builds == 0
            || positions.len() != self.reference.len()
            || b.lengths != self.lengths
            || range != self.range
            || skin != self.skin
        {
            return false;
        }
        let l = &b.lengths;
        let mut ds = b.shift - self.shift;
        ds.x -= l.x * (ds.x / l.x).round();
        ds.z -= l.z * (ds.z / l.z).round();
        let mut largest: f64 = 0.0;
        for (x, x0) in positions.iter().zip(&self.reference) {
            let (d, _) = b.minimum_image(&(x - x0));
            largest = largest.max(d.norm());
            if 2.0 * largest + ds.norm() >= skin {
                return false;
            }
        }
        // A displacement beyond half the box would not be seen by the minimum image.
        2.0 * largest + ds.norm() < skin && skin < 0.25 * l.min()
    }
}

/// Every pair, for small boxes and as the reference in tests.
pub fn brute_force(b: &LeesEdwardsBox, positions: &[Vector3<f64>], range: f64) -> Vec<Neighbour> {
    let mut out = Vec::new();
    for i in 0..positions.len() {
        for j in i + 1..positions.len() {
            let (r, k) = b.minimum_image(&(positions[j] - positions[i]));
            if r.norm() < range {
                out.push(Neighbour {
                    i,
                    j,
                    separation: r,
                    image: k,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::rng::Rng;

    fn sorted(mut v: Vec<Neighbour>) -> Vec<(usize, usize, i32)> {
        v.sort_by_key(|n| (n.i, n.j));
        v.into_iter().map(|n| (n.i, n.j, n.image)).collect()
    }

    #[test]
    fn the_verlet_list_finds_the_cell_search_pairs_as_particles_move_and_the_box_shears() {
        // Random walks of every particle and a growing shift: at every search the list
        // gives exactly the brute-force pairs, rebuilding only now and then.
        let mut rng = Rng::new(11);
        let mut b = LeesEdwardsBox::new(Vector3::new(21.0, 17.5, 24.5));
        let mut positions = uniform_positions(&mut rng, &b, 700);
        let flow = Vector3::new(0.8f64.cos(), 0.0, 0.8f64.sin());
        let mut list = VerletList::default();
        let searches = 200;
        for step in 0..searches {
            let fast = sorted(list.within(&b, &positions, 3.5, 0.4));
            let slow = sorted(brute_force(&b, &positions, 3.5));
            assert_eq!(fast, slow, "search {step}");
            b.advance(&flow, 1.0, 2e-4);
            for x in positions.iter_mut() {
                let step = Vector3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 2e-3
                    + flow * x.y * 2e-4;
                let (wrapped, _) = b.wrap_position(&(*x + step));
                *x = wrapped;
            }
        }
        assert!(
            list.builds > 1 && list.builds < searches / 5,
            "{} builds",
            list.builds
        );
        // Positions moved far by other means: the list notices and rebuilds.
        let builds = list.builds;
        positions.iter_mut().for_each(|x| {
            let (w, _) = b.wrap_position(&(*x + Vector3::new(0.3, 0.1, -0.2)));
            *x = w;
        });
        let fast = sorted(list.within(&b, &positions, 3.5, 0.4));
        assert_eq!(fast, sorted(brute_force(&b, &positions, 3.5)));
        assert_eq!(list.builds, builds + 1);
    }

    /// `n` positions uniform in the box.
    fn uniform_positions(rng: &mut Rng, b: &LeesEdwardsBox, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.uniform() * b.lengths.x,
                    rng.uniform() * b.lengths.y,
                    rng.uniform() * b.lengths.z,
                )
            })
            .collect()
    }

    #[test]
    fn the_candidates_hold_every_pair_within_its_own_range() {
        // Bidisperse radii, ranges 2.5 ā: as particles move and the box shears, the pairs
        // within their own range among the candidates are exactly the brute-force ones,
        // and the list is smaller than the uniform one.
        let mut rng = Rng::new(5);
        let mut b = LeesEdwardsBox::new(Vector3::new(21.0, 17.5, 24.5));
        let n = 700;
        let radii: Vec<f64> = (0..n).map(|k| if k % 2 == 0 { 1.0 } else { 1.4 }).collect();
        let cutoff = |i: usize, j: usize| 2.5 * 0.5 * (radii[i] + radii[j]);
        let mut positions = uniform_positions(&mut rng, &b, n);
        let flow = Vector3::new(0.8f64.cos(), 0.0, 0.8f64.sin());
        let (mut list, mut uniform) = (VerletList::default(), VerletList::default());
        for step in 0..150 {
            let mut fast = Vec::new();
            list.for_each_candidate(&b, &positions, 3.5, 0.4, cutoff, |i, j| {
                let (r, k) = b.minimum_image(&(positions[j] - positions[i]));
                if r.norm() < cutoff(i, j) {
                    fast.push((i, j, k));
                }
            });
            fast.sort();
            let slow: Vec<(usize, usize, i32)> = brute_force(&b, &positions, 3.5)
                .into_iter()
                .filter(|nb| nb.separation.norm() < cutoff(nb.i, nb.j))
                .map(|nb| (nb.i, nb.j, nb.image))
                .collect();
            assert!(!slow.is_empty());
            assert_eq!(fast, sorted_triples(slow), "search {step}");
            uniform.within(&b, &positions, 3.5, 0.4);
            assert!(list.len() < uniform.len());
            b.advance(&flow, 1.0, 2e-4);
            for x in positions.iter_mut() {
                let step = Vector3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 2e-3
                    + flow * x.y * 2e-4;
                let (wrapped, _) = b.wrap_position(&(*x + step));
                *x = wrapped;
            }
        }
        assert!(
            list.builds > 1 && list.builds < 30,
            "{} builds",
            list.builds
        );
    }

    fn sorted_triples(mut v: Vec<(usize, usize, i32)>) -> Vec<(usize, usize, i32)> {
        v.sort();
        v
    }

    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs_for_any_shift() {
        let mut rng = Rng::new(7);
        let b0 = LeesEdwardsBox::new(Vector3::new(21.0, 17.5, 24.5));
        let positions: Vec<Vector3<f64>> = (0..900)
            .map(|_| {
                Vector3::new(
                    rng.uniform() * b0.lengths.x,
                    rng.uniform() * b0.lengths.y,
                    rng.uniform() * b0.lengths.z,
                )
            })
            .collect();
        for trial in 0..12 {
            let mut b = b0.clone();
            // Shifts including both in-plane components and values next to a wrap.
            b.shift = match trial {
                0 => Vector3::zeros(),
                1 => Vector3::new(b.lengths.x - 1e-9, 0.0, 0.0),
                2 => Vector3::new(0.0, 0.0, b.lengths.z - 1e-9),
                _ => Vector3::new(
                    rng.uniform() * b.lengths.x,
                    0.0,
                    rng.uniform() * b.lengths.z,
                ),
            };
            let fast = sorted(neighbours(&b, &positions, 3.5));
            let slow = sorted(brute_force(&b, &positions, 3.5));
            assert!(!slow.is_empty());
            assert_eq!(fast, slow, "trial {trial}, shift {}", b.shift);
        }
    }
}
