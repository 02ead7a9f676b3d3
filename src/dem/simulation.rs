//! Time stepping of the overdamped suspension (dem-method.md §4): predictor–corrector with
//! the adaptive step dt = disp_max / max(V_na, V_sl, γ̇), Lees–Edwards shift advanced in
//! the predictor, pairs deleted beyond their cutoff at every update and searched for after
//! the corrector, and LF_DEM's output procedure (land exactly on the output strain, then one
//! zero-length step whose solve gives the stress).
//!
//! Scope so far: hydrodynamics and one-body drag. Pairs that come into contact stop the run
//! with [`SimulationError::ContactsNotSupported`] (contact springs and dashpots exist in
//! [`super::contact`] and [`super::resistance`] but are not wired into the step yet).

use nalgebra::{Matrix3, Vector3, Vector6};

use super::cells::neighbours;
use super::lees_edwards::LeesEdwardsBox;
use super::resistance::{Hydrodynamics, PairGeometry, SolveError, assemble, strain_forces};
use super::stress::{RotationalStresslet, lubrication_stresslets, solvent};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Numerics {
    /// Largest displacement per step, in units of the small radius.
    pub disp_max: f64,
    /// Relative residual of the conjugate-gradient solves.
    pub solver_rtol: f64,
    pub stresslet: RotationalStresslet,
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics {
            disp_max: 1e-3,
            solver_rtol: 1e-12,
            stresslet: RotationalStresslet::JeffreyOnishi,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulationError {
    #[error(
        "particles {i} and {j} came into contact at strain {strain}; contacts are not wired into the time step yet"
    )]
    ContactsNotSupported { i: usize, j: usize, strain: f64 },
    #[error("the linear solve failed at strain {strain}: {source}")]
    Solve { strain: f64, source: SolveError },
}

/// Output of one stress evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub strain: f64,
    /// Stress in units of η0 γ̇ (already × 6π).
    pub stress: Matrix3<f64>,
    /// η12 = f·Σ·g / γ̇ in the current shear frame.
    pub eta12: f64,
    /// η32 = w·Σ·g / γ̇ with w = f × g, the current vorticity direction.
    pub eta32: f64,
    pub lubricated_pairs: usize,
    pub max_speed: f64,
    pub max_spin: f64,
    pub min_gap: f64,
}

/// A running simulation (rate γ̇ = 1: time = strain).
#[derive(Debug, Clone)]
pub struct Simulation {
    pub radii: Vec<f64>,
    /// Positions inside the box.
    pub positions: Vec<Vector3<f64>>,
    pub cell: LeesEdwardsBox,
    /// Current flow direction f (unit, in the x–z plane); the gradient is ŷ.
    pub flow: Vector3<f64>,
    pub strain: f64,
    pub steps: u64,
    pairs: Vec<(usize, usize)>,
    hydro: Hydrodynamics,
    numerics: Numerics,
}

/// Velocities from one solve: non-affine (u, ω) per particle.
type Velocities = Vec<Vector6<f64>>;

impl Simulation {
    pub fn new(
        radii: Vec<f64>,
        positions: Vec<Vector3<f64>>,
        cell: LeesEdwardsBox,
        hydro: Hydrodynamics,
        numerics: Numerics,
    ) -> Simulation {
        let mut sim = Simulation {
            radii,
            positions,
            cell,
            flow: Vector3::new(1.0, 0.0, 0.0),
            strain: 0.0,
            steps: 0,
            pairs: Vec::new(),
            hydro,
            numerics,
        };
        sim.search_pairs();
        sim
    }

    /// Turn the shear: flow along cos θ x̂ − sin θ ẑ (θ in degrees from the preshear
    /// direction x̂). Positions, pairs and the accumulated shift are kept; from now on the
    /// shift, the imposed flow and the image velocity follow the new direction.
    pub fn set_flow_angle(&mut self, theta_deg: f64) {
        let (s, c) = crate::angle::sin_cos_deg(theta_deg);
        self.flow = Vector3::new(c, 0.0, -s);
    }

    fn cutoff(&self, i: usize, j: usize) -> f64 {
        (2.0 + self.hydro.max_gap) * 0.5 * (self.radii[i] + self.radii[j])
    }

    fn search_range(&self) -> f64 {
        let a_max = self.radii.iter().copied().fold(0.0, f64::max);
        (2.0 + self.hydro.max_gap) * a_max
    }

    /// All pairs within their lubrication cutoff (after the corrector, and at start).
    fn search_pairs(&mut self) {
        let range = self.search_range();
        self.pairs = neighbours(&self.cell, &self.positions, range)
            .into_iter()
            .filter(|nb| nb.separation.norm() < self.cutoff(nb.i, nb.j))
            .map(|nb| (nb.i, nb.j))
            .collect();
    }

    /// Geometry of the current pairs at `positions`, dropping those beyond their cutoff.
    fn geometry(
        &mut self,
        positions: &[Vector3<f64>],
    ) -> Result<Vec<PairGeometry>, SimulationError> {
        let cell = &self.cell;
        let radii = &self.radii;
        let max_gap = self.hydro.max_gap;
        let mut out = Vec::with_capacity(self.pairs.len());
        let mut keep = Vec::with_capacity(self.pairs.len());
        for &(i, j) in &self.pairs {
            let (r, _) = cell.minimum_image(&(positions[j] - positions[i]));
            let mean = 0.5 * (radii[i] + radii[j]);
            let d = r.norm();
            let gap = d / mean - 2.0;
            if gap >= max_gap {
                continue;
            }
            if gap <= 0.0 {
                return Err(SimulationError::ContactsNotSupported {
                    i,
                    j,
                    strain: self.strain,
                });
            }
            keep.push((i, j));
            out.push(PairGeometry {
                i,
                j,
                normal: r / d,
                reduced_gap: gap,
            });
        }
        self.pairs = keep;
        Ok(out)
    }

    fn strain_rate(&self) -> Matrix3<f64> {
        let g = Vector3::new(0.0, 1.0, 0.0);
        (self.flow * g.transpose() + g * self.flow.transpose()) * 0.5
    }

    fn solve(
        &self,
        pairs: &[PairGeometry],
        warm: Option<&Velocities>,
    ) -> Result<Velocities, SimulationError> {
        let m = assemble(&self.radii, pairs, &self.hydro);
        let f = strain_forces(&self.radii, pairs, &self.hydro, &self.strain_rate());
        let mut u = warm
            .cloned()
            .unwrap_or_else(|| vec![Vector6::zeros(); self.radii.len()]);
        m.solve_pcg(&f, &mut u, self.numerics.solver_rtol, 100_000)
            .map_err(|source| SimulationError::Solve {
                strain: self.strain,
                source,
            })?;
        Ok(u)
    }

    /// Affine velocity U∞(x) = γ̇ (g·x) f, origin on the bottom plane.
    fn affine(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.flow * x.y
    }

    fn observe(&self, pairs: &[PairGeometry], u: &Velocities) -> Observation {
        let e = self.strain_rate();
        let l = &self.cell.lengths;
        let volume = l.x * l.y * l.z;
        let sigma = (solvent(&e)
            + lubrication_stresslets(
                &self.radii,
                pairs,
                &self.hydro,
                u,
                &e,
                self.numerics.stresslet,
            ) / volume)
            * (6.0 * std::f64::consts::PI);
        let g = Vector3::new(0.0, 1.0, 0.0);
        Observation {
            strain: self.strain,
            stress: sigma,
            eta12: self.flow.dot(&(sigma * g)),
            eta32: self.flow.cross(&g).dot(&(sigma * g)),
            lubricated_pairs: pairs.len(),
            max_speed: u
                .iter()
                .map(|v| v.fixed_rows::<3>(0).norm())
                .fold(0.0, f64::max),
            max_spin: u
                .iter()
                .map(|v| v.fixed_rows::<3>(3).norm())
                .fold(0.0, f64::max),
            min_gap: pairs
                .iter()
                .map(|p| p.reduced_gap)
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// One predictor–corrector step of at most `dt_cap`; returns the dt taken and the
    /// predictor's observation (its solve is at the configuration at the step's start).
    fn step(&mut self, dt_cap: f64) -> Result<(f64, Observation), SimulationError> {
        let pairs = self.geometry(&self.positions.clone())?;
        let u_minus = self.solve(&pairs, None)?;
        let observation = self.observe(&pairs, &u_minus);
        let v_na = observation.max_speed;
        let dt = (self.numerics.disp_max / v_na.max(1.0)).min(dt_cap.max(0.0));
        // Predictor: shift first (only here), then move with the total velocities.
        let total_minus: Vec<Vector3<f64>> = self
            .positions
            .iter()
            .zip(&u_minus)
            .map(|(x, u)| u.fixed_rows::<3>(0).into_owned() + self.affine(x))
            .collect();
        self.cell.advance(&self.flow, 1.0, dt);
        let raw: Vec<Vector3<f64>> = self
            .positions
            .iter()
            .zip(&total_minus)
            .map(|(x, v)| x + v * dt)
            .collect();
        let predicted: Vec<Vector3<f64>> =
            raw.iter().map(|x| self.cell.wrap_position(x).0).collect();
        // Corrector at the predicted configuration; the affine part is evaluated at the
        // unwrapped predicted position, continuous across the gradient boundary.
        let pairs = self.geometry(&predicted)?;
        let saved = std::mem::replace(&mut self.positions, predicted);
        let u_plus = self.solve(&pairs, Some(&u_minus));
        self.positions = saved;
        let u_plus = u_plus?;
        let next: Vec<Vector3<f64>> = self
            .positions
            .iter()
            .enumerate()
            .map(|(k, x)| {
                let total_plus = u_plus[k].fixed_rows::<3>(0).into_owned() + self.affine(&raw[k]);
                self.cell
                    .wrap_position(&(x + (total_minus[k] + total_plus) * (0.5 * dt)))
                    .0
            })
            .collect();
        self.positions = next;
        self.strain += dt;
        self.steps += 1;
        self.geometry(&self.positions.clone())?;
        self.search_pairs();
        Ok((dt, observation))
    }

    /// Run to `strain_out` (LF_DEM's output rule) and return the stress there.
    pub fn advance_to(&mut self, strain_out: f64) -> Result<Observation, SimulationError> {
        while self.strain <= strain_out - 1e-8 {
            self.step(strain_out - self.strain)?;
        }
        // The zero-length step: its predictor solve gives the output stress.
        let (_, observation) = self.step(strain_out - self.strain)?;
        Ok(observation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::lfdem;

    #[test]
    fn the_reference_run_matches_lf_dem_over_the_first_strain_steps() {
        // dem-method.md §6: LF_DEM (compatibility stresslet) from this file gives η12 =
        // 5.2027 at strain 0, 5.2009 at 0.01 and 5.22886 at 0.02 (no contacts yet).
        let text = include_str!("../../tests/data/lfdem/D3N200VF0.45Bidi1.4_0.5Cubic_1.dat");
        let c = lfdem::parse(text).unwrap();
        let numerics = Numerics {
            stresslet: RotationalStresslet::LfDem,
            ..Numerics::default()
        };
        let mut sim = Simulation::new(
            c.radii,
            c.positions,
            c.cell,
            Hydrodynamics::default(),
            numerics,
        );
        let o0 = sim.advance_to(0.0).unwrap();
        assert!((o0.eta12 - 5.2027).abs() < 5e-5, "strain 0: {}", o0.eta12);
        let o1 = sim.advance_to(0.01).unwrap();
        assert!(
            (o1.eta12 - 5.2009).abs() < 5e-5,
            "strain 0.01: {}",
            o1.eta12
        );
        let o2 = sim.advance_to(0.02).unwrap();
        // To every digit LF_DEM prints (half a unit of the last one).
        assert!(
            (o2.eta12 - 5.22886).abs() < 5e-6,
            "strain 0.02: {}",
            o2.eta12
        );
        // One zero-length output step per output plus ten steps of disp_max per 0.01.
        assert_eq!(sim.steps, 23);
    }
}

#[cfg(test)]
mod covariance {
    use super::*;
    use crate::dem::packing::generate;
    use crate::model::tensor::shear_frame_deg;

    fn simulation(
        radii: &[f64],
        positions: Vec<Vector3<f64>>,
        cell: &LeesEdwardsBox,
    ) -> Simulation {
        Simulation::new(
            radii.to_vec(),
            positions,
            cell.clone(),
            Hydrodynamics::default(),
            Numerics::default(),
        )
    }

    #[test]
    fn shearing_a_rotated_configuration_along_minus_p2_is_the_rotated_run() {
        // §9.10: run A along p1 from C; run B along R p1 = −p2 from R(C), R = +90° about g.
        // The two-component shift, its wrapping and the oblique images all take part.
        let p = generate(220, 1.4, 0.25, 21).unwrap();
        let r = shear_frame_deg(90.0).transpose(); // maps x̂ to −ẑ, ẑ to x̂
        let rotated: Vec<Vector3<f64>> = p
            .positions
            .iter()
            .map(|x| p.cell.wrap_position(&(r * x)).0)
            .collect();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, rotated, &p.cell);
        b.set_flow_angle(90.0);
        // Over 0.2 strain (more than 200 steps); no contacts form at φ = 0.25 this early.
        assert!((b.flow - r * a.flow).norm() < 1e-15);
        for k in 1..=20 {
            let strain = 0.01 * k as f64;
            let oa = a.advance_to(strain).unwrap();
            let ob = b.advance_to(strain).unwrap();
            let expected = r * oa.stress * r.transpose();
            let scale = oa.stress.amax();
            assert!(
                (ob.stress - expected).amax() < 1e-9 * scale,
                "strain {strain}"
            );
            assert!((ob.eta12 - oa.eta12).abs() < 1e-9 * oa.eta12);
        }
        assert_eq!(a.steps, b.steps);
        // The shift of B has moved along −z only, by the strain times the box height.
        assert!(b.cell.shift.x.abs() < 1e-12);
    }

    #[test]
    fn mirrored_configuration_with_minus_theta_flips_eta32() {
        // §9.10 mirror test: mirror C through the flow–gradient plane, rotate by −θ.
        let p = generate(220, 1.4, 0.3, 8).unwrap();
        let side = p.cell.lengths.z;
        let mirrored: Vec<Vector3<f64>> = p
            .positions
            .iter()
            .map(|x| p.cell.wrap_position(&Vector3::new(x.x, x.y, side - x.z)).0)
            .collect();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, mirrored, &p.cell);
        a.advance_to(0.05).unwrap();
        b.advance_to(0.05).unwrap();
        a.set_flow_angle(60.0);
        b.set_flow_angle(-60.0);
        for k in 1..=5 {
            let strain = 0.05 + 0.01 * k as f64;
            let oa = a.advance_to(strain).unwrap();
            let ob = b.advance_to(strain).unwrap();
            assert!(
                (oa.eta12 - ob.eta12).abs() < 1e-9 * oa.eta12,
                "eta12 at {strain}"
            );
            assert!(
                (oa.eta32 + ob.eta32).abs() < 1e-9 * oa.eta12,
                "eta32 at {strain}"
            );
            assert!(
                oa.eta32.abs() > 1e-6,
                "a rotation by 60° makes an orthogonal stress"
            );
        }
    }

    #[test]
    fn a_zero_rotation_changes_nothing() {
        let p = generate(220, 1.4, 0.3, 4).unwrap();
        let mut a = simulation(&p.radii, p.positions.clone(), &p.cell);
        let mut b = simulation(&p.radii, p.positions.clone(), &p.cell);
        a.advance_to(0.03).unwrap();
        b.advance_to(0.03).unwrap();
        b.set_flow_angle(0.0);
        let (oa, ob) = (a.advance_to(0.06).unwrap(), b.advance_to(0.06).unwrap());
        assert_eq!(oa, ob);
    }
}
