//! Seeded bidisperse packings (dem-method.md §7): equal volume fractions of radii 1 and
//! λ (1.4), uniform random positions, then overlap removal by an overdamped soft-sphere
//! relaxation without flow (radii inflated by 1 %, frictionless, kn = 1, Stokes drag,
//! Euler steps moving no particle more than 5e-3) until at most 0.05 contacts per particle
//! remain or the smallest reduced gap is above −0.01; then the true radii are restored.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Vector3;

use super::cells::neighbours;
use super::lees_edwards::LeesEdwardsBox;
use super::rng::Rng;

/// Particles in a cubic box, ready for the preshear (no contact memory).
#[derive(Debug, Clone, PartialEq)]
pub struct Packing {
    pub radii: Vec<f64>,
    pub positions: Vec<Vector3<f64>>,
    pub cell: LeesEdwardsBox,
    /// Relaxation steps the overlap removal took.
    pub relaxation_steps: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PackingError {
    #[error("{field}: {value} is outside {range}")]
    Parameter {
        field: &'static str,
        value: f64,
        range: &'static str,
    },
    #[error(
        "overlaps were not removed within {steps} relaxation steps (min reduced gap {min_gap:.4}, {contacts_per_particle:.3} contacts per particle): phi is too high for a random start"
    )]
    NotRelaxed {
        steps: usize,
        min_gap: f64,
        contacts_per_particle: f64,
    },
    /// The stop flag was raised (a cancel, a shutdown) after `steps` relaxation steps.
    #[error("stopped after {steps} relaxation steps")]
    Stopped { steps: usize },
}

/// Numbers of small and large particles: N_small = round(N λ³ / (1 + λ³)) (equal volumes).
pub fn composition(n: usize, size_ratio: f64) -> (usize, usize) {
    let l3 = size_ratio.powi(3);
    let small = ((n as f64) * l3 / (1.0 + l3)).round() as usize;
    (small, n - small)
}

/// Side of the cubic box holding `n` particles at volume fraction `phi`.
pub fn box_side(n: usize, size_ratio: f64, phi: f64) -> f64 {
    let (small, large) = composition(n, size_ratio);
    let volume =
        4.0 / 3.0 * std::f64::consts::PI * (small as f64 + size_ratio.powi(3) * large as f64) / phi;
    volume.cbrt()
}

const INFLATION: f64 = 1.01;
const MAX_DISPLACEMENT: f64 = 5e-3;
const MAX_STEPS: usize = 200_000;

/// Generate a packing. Small particles come first in the arrays.
pub fn generate(n: usize, size_ratio: f64, phi: f64, seed: u64) -> Result<Packing, PackingError> {
    generate_until(n, size_ratio, phi, seed, &AtomicBool::new(false))
}

/// [`generate`], looking at `stop` before every relaxation step (a large packing relaxes
/// for minutes): once it is raised, [`PackingError::Stopped`].
pub fn generate_until(
    n: usize,
    size_ratio: f64,
    phi: f64,
    seed: u64,
    stop: &AtomicBool,
) -> Result<Packing, PackingError> {
    if !(2..=1_000_000).contains(&n) {
        return Err(PackingError::Parameter {
            field: "n",
            value: n as f64,
            range: "[2, 1e6]",
        });
    }
    if !(1.0..=2.0).contains(&size_ratio) {
        return Err(PackingError::Parameter {
            field: "size_ratio",
            value: size_ratio,
            range: "[1, 2]",
        });
    }
    if !(phi > 0.0 && phi < 0.7) {
        return Err(PackingError::Parameter {
            field: "phi",
            value: phi,
            range: "(0, 0.7)",
        });
    }
    let (small, _) = composition(n, size_ratio);
    let radii: Vec<f64> = (0..n)
        .map(|k| if k < small { 1.0 } else { size_ratio })
        .collect();
    let side = box_side(n, size_ratio, phi);
    let cell = LeesEdwardsBox::new(Vector3::new(side, side, side));
    let mut rng = Rng::new(seed);
    let mut positions: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            Vector3::new(
                rng.uniform() * side,
                rng.uniform() * side,
                rng.uniform() * side,
            )
        })
        .collect();
    let inflated: Vec<f64> = radii.iter().map(|a| a * INFLATION).collect();
    let range = 2.0 * size_ratio * INFLATION;
    let mut forces = vec![Vector3::zeros(); n];
    for step in 0..MAX_STEPS {
        if stop.load(Ordering::Relaxed) {
            return Err(PackingError::Stopped { steps: step });
        }
        let pairs = neighbours(&cell, &positions, range);
        forces.iter_mut().for_each(|f| *f = Vector3::zeros());
        let (mut contacts, mut min_gap) = (0usize, f64::INFINITY);
        for p in &pairs {
            let mean = 0.5 * (inflated[p.i] + inflated[p.j]);
            let r = p.separation.norm();
            let gap = r / mean - 2.0;
            min_gap = min_gap.min(gap);
            if gap < 0.0 {
                contacts += 1;
                // Normal spring kn ā² ξ n on i (kn = 1), pushing the pair apart.
                let f = p.separation * (mean * mean * gap / r.max(1e-12));
                forces[p.i] += f;
                forces[p.j] -= f;
            }
        }
        if contacts as f64 <= 0.05 * n as f64 || min_gap >= -0.01 {
            return Ok(Packing {
                radii,
                positions,
                cell,
                relaxation_steps: step,
            });
        }
        // Overdamped with Stokes drag a_i (simulation units): v = F / a.
        let vmax = forces
            .iter()
            .zip(&radii)
            .map(|(f, a)| f.norm() / a)
            .fold(0.0, f64::max);
        let dt = MAX_DISPLACEMENT / vmax.max(1e-300);
        for ((x, f), a) in positions.iter_mut().zip(&forces).zip(&radii) {
            *x = cell.wrap_position(&(*x + f * (dt / a))).0;
        }
    }
    let pairs = neighbours(&cell, &positions, range);
    let (contacts, min_gap) = pairs.iter().fold((0usize, f64::INFINITY), |(c, m), p| {
        let gap = p.separation.norm() / (0.5 * (inflated[p.i] + inflated[p.j])) - 2.0;
        (c + usize::from(gap < 0.0), m.min(gap))
    });
    Err(PackingError::NotRelaxed {
        steps: MAX_STEPS,
        min_gap,
        contacts_per_particle: contacts as f64 / n as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::cells::brute_force;

    #[test]
    fn composition_and_box_match_the_method_document() {
        assert_eq!(composition(2000, 1.4), (1466, 534));
        assert_eq!(composition(200, 1.4), (147, 53));
        for (phi, side) in [(0.45, 30.11), (0.55, 28.16), (0.57, 27.82)] {
            assert!((box_side(2000, 1.4, phi) - side).abs() < 5e-3, "phi {phi}");
        }
        assert!((box_side(200, 1.4, 0.45) - 13.9626).abs() < 5e-4);
    }

    #[test]
    fn a_packing_is_reproducible_inside_the_box_and_nearly_overlap_free() {
        let a = generate(200, 1.4, 0.45, 11).unwrap();
        let b = generate(200, 1.4, 0.45, 11).unwrap();
        assert_eq!(a, b, "same seed, same packing");
        let c = generate(200, 1.4, 0.45, 12).unwrap();
        assert_ne!(a.positions, c.positions);
        let side = a.cell.lengths.x;
        assert!(
            a.positions
                .iter()
                .all(|x| (0..3).all(|k| x[k] >= 0.0 && x[k] < side))
        );
        // With the true radii (1 % smaller than during relaxation) overlaps are gone or tiny.
        let pairs = brute_force(&a.cell, &a.positions, 2.8);
        let overlapping = pairs
            .iter()
            .filter(|p| p.separation.norm() / (0.5 * (a.radii[p.i] + a.radii[p.j])) - 2.0 < -0.01)
            .count();
        assert!(
            overlapping as f64 <= 0.05 * 200.0,
            "{overlapping} pairs overlap by more than 1 %"
        );
    }

    #[test]
    fn a_dense_packing_of_2000_relaxes() {
        let p = generate(2000, 1.4, 0.57, 3).unwrap();
        assert_eq!(p.radii.iter().filter(|a| **a == 1.0).count(), 1466);
        assert!(p.relaxation_steps > 0);
    }

    #[test]
    fn a_raised_stop_flag_stops_the_packing_before_its_first_step() {
        // 100 000 particles would relax for minutes; the flag is seen before any step.
        let stop = AtomicBool::new(true);
        let e = generate_until(100_000, 1.4, 0.55, 1, &stop).unwrap_err();
        assert_eq!(e, PackingError::Stopped { steps: 0 });
        // Unraised, the same call is the plain generation.
        let go = AtomicBool::new(false);
        assert_eq!(
            generate_until(200, 1.4, 0.45, 11, &go).unwrap(),
            generate(200, 1.4, 0.45, 11).unwrap()
        );
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = generate(1, 1.4, 0.45, 0).unwrap_err();
        assert!(e.to_string().starts_with("n: 1 is outside"));
        let e = generate(10, 3.0, 0.45, 0).unwrap_err();
        assert!(e.to_string().starts_with("size_ratio: 3 is outside"));
        let e = generate(10, 1.4, 0.8, 0).unwrap_err();
        assert!(e.to_string().starts_with("phi: 0.8 is outside"));
    }
}
