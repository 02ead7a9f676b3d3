//! How a simulation's flow is driven from step to step: held along a direction (rate
//! control, a θ branch or a `shear` segment), turning with strain (a `turn` segment), or with
//! the traction on the plate held (force control, a `force` segment; docs/programs.md).
//!
//! Force control uses the resistance problem's linearity: at a given configuration, with
//! the contacts' stretches as they are, the particles' velocities, and with them the stress,
//! are affine in the imposed rate vector v = γ̇ u(ψ) (the hydrodynamic forces, the dashpots
//! and the solvent are linear in it; the springs do not depend on it). Three solves with one
//! matrix (springs alone, unit rate along x̂, unit rate along u(90°) = −ẑ) give the plate's
//! traction as t(v) = t_s + v₁ t₁ + v₂ t₂, and one 2 × 2 solve gives the v whose traction is
//! the one held. Its size is the rate, its direction ψ the plate's; the combination of the
//! three solutions is the step's predictor guess.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::{Geometry, Simulation, SimulationError, Velocities};
use crate::dem::solver::Role;
use crate::dem::stress::{lubrication_stresslets_with, solvent};

/// Rates (over γ̇0) beyond which force control reports the response as singular: the held
/// traction would need a plate that does not move, or one that runs away.
const RATE_RANGE: (f64, f64) = (1e-9, 1e6);

/// How the flow is driven ([`Simulation::set_control`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FlowControl {
    /// The flow held along its current direction at rate 1.
    Rate,
    /// The direction turning linearly with strain, at rate 1.
    Turning(Turning),
    /// The traction on the plate held at `magnitude` (units of η0 γ̇0) along
    /// u(`direction_deg`); the rate vector is solved at every step.
    Force { direction_deg: f64, magnitude: f64 },
}

/// A direction turning linearly with strain: ψ(γ) = `from_deg` + `deg_per_strain` (γ − `start_strain`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Turning {
    pub start_strain: f64,
    pub from_deg: f64,
    pub deg_per_strain: f64,
}

impl Turning {
    /// The direction at the simulation's strain `strain`, degrees.
    pub fn direction_at(&self, strain: f64) -> f64 {
        self.from_deg + self.deg_per_strain * (strain - self.start_strain)
    }
}

/// The rate vector v (components along x̂ and along −ẑ) whose traction
/// `springs + v₁ unit_x + v₂ unit_z` is `target` (all in-plane (x, z) components of Σ·ŷ),
/// or why there is none.
pub fn rate_for_traction(
    springs: Vector2<f64>,
    unit_x: Vector2<f64>,
    unit_z: Vector2<f64>,
    target: Vector2<f64>,
) -> Result<Vector2<f64>, String> {
    let response = Matrix2::from_columns(&[unit_x, unit_z]);
    let scale = response.norm();
    let det = response.determinant();
    if !(scale.is_finite() && springs.iter().all(|x| x.is_finite())) {
        return Err("the traction's response to the rate is not finite".into());
    }
    // The response is the suspension's viscous resistance: for any real packing it is
    // well conditioned; a near-zero determinant means the plate could move at no force.
    if det.abs() <= 1e-12 * scale * scale {
        return Err(format!(
            "the traction's response to the rate is singular (determinant {det:e} for a \
             response of size {scale:e})"
        ));
    }
    let v = response
        .try_inverse()
        .map(|inv| inv * (target - springs))
        .ok_or_else(|| "the traction's response to the rate cannot be inverted".to_string())?;
    let rate = v.norm();
    if !(RATE_RANGE.0..=RATE_RANGE.1).contains(&rate) {
        return Err(format!(
            "the held traction needs a shear rate of {rate:e} γ̇0, outside [{:e}, {:e}]: the \
             contact network alone carries it (the plate stops) or nothing resists it",
            RATE_RANGE.0, RATE_RANGE.1
        ));
    }
    Ok(v)
}

/// `a − b` wrapped into (−180, 180] degrees.
fn wrapped_difference_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

impl Simulation {
    /// The plate's traction (x and z components of Σ·ŷ, units of η0 γ̇0) for non-affine
    /// velocities `u` under the current flow and rate.
    fn plate_traction(
        &self,
        positions: &[Vector3<f64>],
        geometry: &[Geometry],
        pair_geometry: &[crate::dem::resistance::PairGeometry],
        u: &Velocities,
    ) -> Vector2<f64> {
        let e = self.strain_rate();
        let l = &self.cell.lengths;
        let volume = l.x * l.y * l.z;
        let mut stress = solvent(&e) * volume
            + lubrication_stresslets_with(
                &self.coefficients,
                &self.radii,
                pair_geometry,
                &self.hydro,
                u,
                &e,
                self.numerics.stresslet,
            );
        self.add_contact_stress(positions, geometry, pair_geometry, u, &mut stress);
        let to_units = 6.0 * std::f64::consts::PI / volume;
        Vector2::new(stress[(0, 1)], stress[(2, 1)]) * to_units
    }

    /// Force control at this configuration: set the flow's direction and rate so that the
    /// plate's traction is `magnitude` along u(`direction_deg`) (module doc), and return
    /// the non-affine velocities that go with them (the predictor's initial guess).
    pub(super) fn impose_force(
        &mut self,
        positions: &[Vector3<f64>],
        geometry: &[Geometry],
        direction_deg: f64,
        magnitude: f64,
    ) -> Result<Velocities, SimulationError> {
        let basis = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 0.0, -1.0)];
        let mut responses = Vec::with_capacity(2);
        let mut springs = None;
        // The last step's solutions are close to this one's: its guesses.
        let [mut guess_x, mut guess_z, mut guess_s] = match self.force_warm.take() {
            Some(w) => {
                let [a, b, c] = *w;
                [Some(a), Some(b), Some(c)]
            }
            None => [None, None, None],
        };
        for (k, flow) in basis.into_iter().enumerate() {
            self.flow = flow;
            self.rate = 1.0;
            let guess = if k == 0 {
                guess_x.take()
            } else {
                guess_z.take()
            };
            let (u, pair_geometry, m) = self.solve(geometry, guess, Role::Group)?;
            if springs.is_none() {
                let f = self.groups.springs.clone();
                let u_s = self.solve_group_from(&m, &f, guess_s.take())?;
                // The springs' traction, with no imposed flow.
                self.rate = 0.0;
                let t_s = self.plate_traction(positions, geometry, &pair_geometry, &u_s);
                self.rate = 1.0;
                springs = Some((u_s, t_s));
            }
            let t = self.plate_traction(positions, geometry, &pair_geometry, &u);
            responses.push((u, t));
            self.spare_matrix = m;
            self.spare_pair_geometry = pair_geometry;
        }
        let (u_s, t_s) = springs.expect("the first basis flow solved the springs");
        let (s, c) = crate::angle::sin_cos_deg(direction_deg);
        let target = Vector2::new(c, -s) * magnitude;
        let v = rate_for_traction(t_s, responses[0].1 - t_s, responses[1].1 - t_s, target)
            .map_err(|reason| SimulationError::ForceControl {
                strain: self.strain,
                reason,
            })?;
        let rate = v.norm();
        let psi = v.y.atan2(v.x).to_degrees();
        // ψ counted near d, as the program counts directions.
        let psi = direction_deg + wrapped_difference_deg(psi, direction_deg);
        self.flow = Vector3::new(v.x, 0.0, -v.y) / rate;
        self.rate = rate;
        self.direction_deg = psi;
        let (u_x, u_z) = (&responses[0].0, &responses[1].0);
        let guess = (0..u_s.len())
            .map(|k| u_s[k] + (u_x[k] - u_s[k]) * v.x + (u_z[k] - u_s[k]) * v.y)
            .collect();
        let mut responses = responses.into_iter().map(|(u, _)| u);
        let (u_x, u_z) = (responses.next(), responses.next());
        if let (Some(u_x), Some(u_z)) = (u_x, u_z) {
            self.force_warm = Some(Box::new([u_x, u_z, u_s]));
        }
        Ok(guess)
    }

    /// Force control's last solutions, as a track checkpoint keeps them (6 numbers per
    /// particle, x̂, −ẑ, springs).
    pub fn force_warm_start(&self) -> Option<Vec<Vec<[f64; 6]>>> {
        self.force_warm.as_ref().map(|w| {
            w.iter()
                .map(|u| {
                    u.iter()
                        .map(|v| [v[0], v[1], v[2], v[3], v[4], v[5]])
                        .collect()
                })
                .collect()
        })
    }

    /// Give back [`Self::force_warm_start`] after a restore (ignored unless it has three
    /// solutions of this many particles).
    pub fn set_force_warm_start(&mut self, warm: Option<&[Vec<[f64; 6]>]>) {
        let n = self.radii.len();
        self.force_warm = warm
            .filter(|w| w.len() == 3 && w.iter().all(|u| u.len() == n))
            .map(|w| {
                let u = |k: usize| -> Velocities {
                    w[k].iter()
                        .map(|v| nalgebra::Vector6::from_column_slice(v))
                        .collect()
                };
                Box::new([u(0), u(1), u(2)])
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::packing::generate;
    use crate::dem::resistance::{Hydrodynamics, LinearSolver};
    use crate::dem::simulation::Numerics;

    /// A sheared packing with a contact network (solves far below the checks' tolerance).
    fn sheared(phi: f64, seed: u64) -> Simulation {
        let p = generate(200, 1.4, phi, seed).unwrap();
        let mut sim = Simulation::new(
            p.radii,
            p.positions,
            p.cell,
            Hydrodynamics::default(),
            crate::dem::simulation::PAPER_CONTACTS,
            Numerics {
                solver: LinearSolver::Pcg {
                    rel_tol: Some(1e-13),
                    preconditioner: Default::default(),
                },
                ..Numerics::default()
            },
        )
        .unwrap();
        sim.advance_to(0.3).unwrap();
        assert!(
            sim.pairs.iter().any(|p| p.contact.is_some()),
            "no contact network"
        );
        sim
    }

    /// The plate's traction (x, z) of an observation.
    fn traction(o: &crate::dem::simulation::Observation) -> Vector2<f64> {
        Vector2::new(o.stress[(0, 1)], o.stress[(2, 1)])
    }

    #[test]
    fn the_solved_rate_vector_driven_as_rate_control_gives_the_held_traction() {
        // The second method: one rate-controlled solve at the rate vector force control
        // found (flow along ψ at rate λ) must give the traction held, although force
        // control never solved that problem itself (it combined three others).
        for (d, magnitude) in [(60.0, 1.0), (-135.0, 3.0), (0.0, 0.5)] {
            let mut sim = sheared(0.5, 4);
            let strain = sim.strain;
            sim.set_control(FlowControl::Force {
                direction_deg: d,
                magnitude,
            });
            let o = sim.advance_to(strain).unwrap();
            let (s, c) = crate::angle::sin_cos_deg(d);
            let held = Vector2::new(c, -s) * magnitude;
            assert!(
                (traction(&o) - held).norm() < 1e-9 * magnitude,
                "{d}: {}",
                traction(&o)
            );
            let mut rate_controlled = sim.clone();
            rate_controlled.control = FlowControl::Rate;
            let o2 = rate_controlled.advance_to(strain).unwrap();
            assert!(
                (traction(&o2) - held).norm() < 1e-9 * magnitude,
                "{d}: rate control at the solved rate vector gives {} for {held}",
                traction(&o2)
            );
            // The viscosities are in the velocity's frame, per unit rate: the traction's
            // size is λ √(η12² + η32²).
            let size = sim.rate() * (o.eta12 * o.eta12 + o.eta32 * o.eta32).sqrt();
            assert!((size - magnitude).abs() < 1e-9 * magnitude, "{size}");
            // ψ − d in (−180, 180].
            assert!((sim.direction_deg() - d).abs() <= 180.0);
        }
    }

    #[test]
    fn force_control_advances_strain_at_the_rate_it_solves() {
        let mut sim = sheared(0.45, 2);
        let start = sim.strain;
        let o = sim.advance_to(start).unwrap();
        // Pushed twice as hard as the plate's current traction, in the same direction.
        let magnitude = 2.0 * traction(&o).norm();
        sim.set_control(FlowControl::Force {
            direction_deg: 0.0,
            magnitude,
        });
        let o = sim.advance_to(start + 0.05).unwrap();
        assert!((sim.strain - (start + 0.05)).abs() < 1e-8);
        assert!(
            sim.rate() > 1.0,
            "a harder push shears faster: {}",
            sim.rate()
        );
        assert!((traction(&o).norm() - magnitude).abs() < 1e-9 * magnitude);
        assert!(o.eta12 > 0.0);
    }

    #[test]
    fn the_rate_vector_reproduces_the_held_traction() {
        let springs = Vector2::new(0.7, -0.1);
        let (ux, uz) = (Vector2::new(0.3, 0.02), Vector2::new(-0.01, 0.28));
        let target = Vector2::new(0.2, -1.0);
        let v = rate_for_traction(springs, ux, uz, target).unwrap();
        let t = springs + ux * v.x + uz * v.y;
        assert!((t - target).norm() < 1e-14, "{t} vs {target}");
    }

    #[test]
    fn a_response_that_cannot_resist_is_reported() {
        let z = Vector2::zeros();
        let e = rate_for_traction(z, Vector2::new(1.0, 0.0), Vector2::new(2.0, 0.0), z);
        assert!(e.unwrap_err().contains("singular"));
        let stuck = rate_for_traction(
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
            Vector2::new(1.0, 0.0),
        );
        assert!(stuck.unwrap_err().contains("plate stops"));
    }

    #[test]
    fn directions_are_wrapped_near_the_held_one() {
        assert_eq!(wrapped_difference_deg(350.0, 10.0), -20.0);
        assert_eq!(wrapped_difference_deg(-170.0, 170.0), 20.0);
        assert_eq!(wrapped_difference_deg(180.0, 0.0), 180.0);
    }
}
