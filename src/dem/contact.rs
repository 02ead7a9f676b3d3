//! Frictional contacts (dem-method.md §3): a normal spring on the overlap, a tangential
//! spring on the accumulated tangential stretch, Coulomb's limit by spring truncation.
//! Forces are given on particle i (by j); j receives the opposite force.

use nalgebra::Vector3;

/// Contact stiffnesses (units F0/a) and friction coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    pub kn: f64,
    pub kt: f64,
    pub mu: f64,
}

/// The memory of one contact: its tangential stretch d (a vector ⟂ n).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactState {
    pub stretch: Vector3<f64>,
    /// The last update truncated the spring (the contact slides).
    pub sliding: bool,
}

/// Force and torques of a contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForce {
    /// Total spring force on i (normal + tangential); j gets −force.
    pub force: Vector3<f64>,
    /// Normal part on i.
    pub normal: Vector3<f64>,
    pub torque_i: Vector3<f64>,
    pub torque_j: Vector3<f64>,
}

/// What moves a contact's stretch over one (sub)step: the relative velocity at the contact
/// point and the normal at the start of the step (the stretch increment uses those, §3),
/// the normal after it (the stretch is projected on its plane), and the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StretchIncrement {
    pub relative_velocity: Vector3<f64>,
    pub old_normal: Vector3<f64>,
    pub new_normal: Vector3<f64>,
    pub dt: f64,
}

impl ContactLaw {
    /// F_n,i = kn ā² ξ n (ξ < 0 pushes i away from j); its magnitude is the normal load.
    pub fn normal_force(
        &self,
        mean_radius: f64,
        reduced_gap: f64,
        n: &Vector3<f64>,
    ) -> Vector3<f64> {
        n * (self.kn * mean_radius * mean_radius * reduced_gap.min(0.0))
    }

    /// Advance the stretch by the tangential relative velocity over dt, project it on the
    /// plane of the new normal, then apply Coulomb: |kt ā d| ≤ μ f_n (spring truncation).
    pub fn update(
        &self,
        state: &mut ContactState,
        step: &StretchIncrement,
        mean_radius: f64,
        normal_load: f64,
    ) {
        let v = &step.relative_velocity;
        let vt = v - step.old_normal * v.dot(&step.old_normal);
        let mut d = state.stretch + vt * step.dt;
        d -= step.new_normal * d.dot(&step.new_normal);
        let limit = self.mu * normal_load;
        let spring = self.kt * mean_radius * d.norm();
        state.sliding = spring > limit;
        if state.sliding {
            d *= limit / spring;
        }
        state.stretch = d;
    }

    /// Spring force and torques of a contact between radii a_i, a_j with normal n (i → j).
    pub fn forces(
        &self,
        state: &ContactState,
        a_i: f64,
        a_j: f64,
        reduced_gap: f64,
        n: &Vector3<f64>,
    ) -> ContactForce {
        let mean = 0.5 * (a_i + a_j);
        let normal = self.normal_force(mean, reduced_gap, n);
        let tangential = state.stretch * (self.kt * mean);
        // Contact point at a_i n from i and −a_j n from j: both torques carry the same sign.
        let lever = n.cross(&tangential);
        ContactForce {
            force: normal + tangential,
            normal,
            torque_i: lever * a_i,
            torque_j: lever * a_j,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::resistance::{ContactDamping, Hydrodynamics, PairGeometry, assemble};
    use nalgebra::Vector6;

    #[test]
    fn coulomb_truncation_saturates_the_tangential_force() {
        // §9.6: a pressed contact (fixed normal load) driven tangentially at speed v.
        let law = ContactLaw {
            kn: 1e4,
            kt: 5e3,
            mu: 0.5,
        };
        let n = Vector3::new(0.0, 0.0, 1.0);
        let (mean, gap) = (1.0, -0.01);
        let load = law.normal_force(mean, gap, &n).norm();
        assert!((load - 100.0).abs() < 1e-9);
        let v = Vector3::new(0.3, 0.0, 0.2); // its normal part must not count
        let dt = 1e-4;
        let mut state = ContactState::default();
        let cap = law.mu * load / (law.kt * mean);
        let increment = StretchIncrement {
            relative_velocity: v,
            old_normal: n,
            new_normal: n,
            dt,
        };
        for step in 1..=2000 {
            law.update(&mut state, &increment, mean, load);
            let ft = law.forces(&state, 1.0, 1.0, gap, &n).force - law.normal_force(mean, gap, &n);
            let t = step as f64 * dt;
            let free = law.kt * mean * 0.3 * t;
            if free < law.mu * load {
                assert!(
                    (ft.norm() - free).abs() < 1e-9 * free.max(1.0),
                    "step {step}"
                );
                assert!(!state.sliding);
            } else {
                assert!((ft.norm() - law.mu * load).abs() < 1e-9);
            }
            assert!(state.stretch.norm() <= cap * (1.0 + 1e-12));
            assert!(state.stretch.dot(&n).abs() < 1e-15);
        }
        assert!(state.sliding);
        // Torques: same sign on both, proportional to the radii.
        let f = law.forces(&state, 1.0, 1.4, gap, &n);
        assert!((f.torque_j - f.torque_i * 1.4).norm() < 1e-12);
    }

    #[test]
    fn an_overlap_relaxes_with_the_documented_time_constant() {
        // §9.5: two equal spheres at ξ0 < 0, no flow, no friction, dashpot c_n = 4 kn τ_n:
        // h(t) ∝ exp(−t/τ) with τ = τ_n + 0.5/kn.
        let (kn, tau_n) = (1e4, 1e-3);
        let law = ContactLaw {
            kn,
            kt: 0.0,
            mu: 0.0,
        };
        let h = Hydrodynamics {
            damping: ContactDamping::RelaxationTime { tau_n, kn },
            ..Hydrodynamics::default()
        };
        let tau = tau_n + 0.5 / kn;
        let n = Vector3::new(1.0, 0.0, 0.0);
        let radii = vec![1.0, 1.0];
        let xi0 = -0.02;
        let mut xi = xi0;
        let dt = tau / 2000.0;
        let steps = 2000;
        for _ in 0..steps {
            let pair = PairGeometry {
                i: 0,
                j: 1,
                normal: n,
                reduced_gap: xi,
            };
            let m = assemble(&radii, &[pair], &h);
            let f = law.forces(&ContactState::default(), 1.0, 1.0, xi, &n).force;
            let rhs = vec![
                Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0),
                Vector6::new(-f.x, -f.y, -f.z, 0.0, 0.0, 0.0),
            ];
            let mut u = vec![Vector6::zeros(); 2];
            m.solve_pcg(&rhs, &mut u, 1e-14, 100).unwrap();
            let opening = n.dot(&(u[1].fixed_rows::<3>(0) - u[0].fixed_rows::<3>(0)));
            // h = ā ξ with ā = 1.
            xi += opening * dt;
        }
        let t = steps as f64 * dt;
        let measured = -t / (xi / xi0).ln();
        // Explicit Euler with dt = τ/2000 is first order: agreement to ~1e-3.
        assert!((measured - tau).abs() < 1e-3 * tau, "{measured} vs {tau}");
    }
}
