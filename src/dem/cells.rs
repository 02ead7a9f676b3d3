//! Neighbour search with a cell list in the Lees–Edwards box (dem-method.md §5): bulk cells
//! see their 27 neighbours; cells of the top layer see, across the gradient boundary, a 4 × 4
//! patch of bottom-layer cells centred on the position shifted by the current (two-component)
//! shift. Rebuilt each call: O(N).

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
    let l = &b.lengths;
    let n = [
        (l.x / range).floor() as usize,
        (l.y / range).floor() as usize,
        (l.z / range).floor() as usize,
    ];
    if n.iter().any(|&c| c < 4) {
        return brute_force(b, positions, range);
    }
    let size = Vector3::new(l.x / n[0] as f64, l.y / n[1] as f64, l.z / n[2] as f64);
    let index = |c: [usize; 3]| (c[1] * n[2] + c[2]) * n[0] + c[0];
    let cell_of = |x: &Vector3<f64>| {
        [
            ((x.x / size.x) as usize).min(n[0] - 1),
            ((x.y / size.y) as usize).min(n[1] - 1),
            ((x.z / size.z) as usize).min(n[2] - 1),
        ]
    };
    // Counting sort of particles by cell.
    let cells = n[0] * n[1] * n[2];
    let mut start = vec![0usize; cells + 1];
    let home: Vec<usize> = positions.iter().map(|x| index(cell_of(x))).collect();
    for &c in &home {
        start[c + 1] += 1;
    }
    for c in 0..cells {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut members = vec![0usize; positions.len()];
    for (p, &c) in home.iter().enumerate() {
        members[fill[c]] = p;
        fill[c] += 1;
    }
    let wrap = |v: i64, m: usize| v.rem_euclid(m as i64) as usize;
    let mut out = Vec::new();
    let visit = |a: usize, other: usize, out: &mut Vec<Neighbour>| {
        for &p in &members[start[a]..start[a + 1]] {
            for &q in &members[start[other]..start[other + 1]] {
                // Each unordered pair once: within a cell p < q, across cells by cell order.
                if a == other && q <= p {
                    continue;
                }
                let (i, j) = if p < q { (p, q) } else { (q, p) };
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
    };
    for cy in 0..n[1] {
        for cz in 0..n[2] {
            for cx in 0..n[0] {
                let a = index([cx, cy, cz]);
                let mut others: Vec<usize> = Vec::with_capacity(27);
                for dy in -1i64..=1 {
                    let y = cy as i64 + dy;
                    if y < 0 || y >= n[1] as i64 {
                        continue; // across the gradient boundary: handled below
                    }
                    for dz in -1i64..=1 {
                        for dx in -1i64..=1 {
                            others.push(index([
                                wrap(cx as i64 + dx, n[0]),
                                y as usize,
                                wrap(cz as i64 + dz, n[2]),
                            ]));
                        }
                    }
                }
                // Each unordered pair of bulk cells once, by index order.
                others.sort_unstable();
                others.dedup();
                for &other in others.iter().filter(|&&o| o >= a) {
                    visit(a, other, &mut out);
                }
                if cy == n[1] - 1 {
                    // The image of the bottom layer above the top one is displaced by +s: the
                    // cells it brings next to (cx, cz) are centred on (cx, cz) − s. A 5 × 5
                    // patch covers the 4 × 4 the shifted cell can overlap. Only the top layer
                    // looks across, so each boundary pair is visited once.
                    let ox = ((cx as f64 + 0.5) * size.x - b.shift.x) / size.x;
                    let oz = ((cz as f64 + 0.5) * size.z - b.shift.z) / size.z;
                    let (bx, bz) = (ox.floor() as i64, oz.floor() as i64);
                    let mut patch: Vec<usize> = Vec::with_capacity(25);
                    for dz in -2i64..=2 {
                        for dx in -2i64..=2 {
                            patch.push(index([wrap(bx + dx, n[0]), 0, wrap(bz + dz, n[2])]));
                        }
                    }
                    patch.sort_unstable();
                    patch.dedup();
                    for other in patch {
                        visit(a, other, &mut out);
                    }
                }
            }
        }
    }
    out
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
