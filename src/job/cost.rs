//! What a job will cost, estimated from its plan alone (no I/O): the work of a simulation in
//! particle·strain units (particles × replicas × total strain sheared, summed over the
//! preshear and every angle's branch), its peak memory, and the points it will store. The
//! service refuses a job above its configured limits at submission (422 stating the
//! estimate); a cost preview can reuse the same function.
//!
//! The memory figure is a deliberately rough upper bound: per particle and replica,
//! positions and velocities, ≈ 10 lubrication neighbours with their 12×12 blocks of f64
//! (1.2 KB each) and the factorisation's fill-in (× 1.3): 16 KiB.

use super::plan::{Packing, Plan};

/// Bytes per particle of one resident replica (see the module documentation).
pub const BYTES_PER_PARTICLE: f64 = 16.0 * 1024.0;

/// The estimate of one job.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost {
    /// Particles × replicas × strain (preshear plus every branch); 0 for non-simulations.
    pub particle_strain: f64,
    /// Peak memory of the replicas held at once, bytes (0 for non-simulations).
    pub memory_bytes: f64,
    /// Points the job stores (every angle's outputs, the preshear's for a simulation).
    pub points: f64,
}

/// Estimate a plan's cost. `file_particles` is the particle count of a `dem.initial` file
/// (unknown to the plan), if the caller read it; 0 is assumed otherwise.
pub fn estimate(plan: &Plan, file_particles: Option<usize>) -> Cost {
    match plan {
        Plan::Gw(g) => Cost {
            particle_strain: 0.0,
            memory_bytes: 0.0,
            points: (g.theta_deg.len() * g.output_strains.len()) as f64,
        },
        Plan::Dem(d) => {
            let n = match d.packing {
                Packing::Generated { n, .. } => n,
                Packing::File(_) => file_particles.unwrap_or(0),
            } as f64;
            // A tolerance may add replicas up to its maximum: count the maximum.
            let replicas = f64::from(d.replicas.asked.max(d.replicas.pilot()).max(
                if d.replicas.tolerance.is_some() {
                    d.replicas.max
                } else {
                    0
                },
            ));
            let angles = d.theta_deg.len() as f64;
            let strain = d.preshear_strain + angles * d.strain;
            Cost {
                particle_strain: n * replicas * strain,
                memory_bytes: n * replicas * BYTES_PER_PARTICLE,
                points: d.preshear_outputs.len() as f64 + angles * d.branch_outputs.len() as f64,
            }
        }
        // A fit stores its fitted series on the target's own strains and angles.
        Plan::Fit(f) => Cost {
            particle_strain: 0.0,
            memory_bytes: 0.0,
            points: f.data.angles.iter().map(|a| a.strain.len()).sum::<usize>() as f64,
        },
        Plan::Experiment(_) => Cost {
            particle_strain: 0.0,
            memory_bytes: 0.0,
            points: 0.0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(json: serde_json::Value) -> Plan {
        crate::job::from_value(json).unwrap().into_plan()
    }

    #[test]
    fn simulation_work_is_particles_times_replicas_times_strain() {
        let c = estimate(
            &plan(serde_json::json!({"kind": "dem", "phi": 0.4,
                "protocol": {"preshear": {"strain": 2.0}, "theta_deg": [0, 90, 180], "strain": 1.0},
                "dem": {"n": 100, "replicas": 4}})),
            None,
        );
        // 100 particles × 4 replicas × (2 + 3 × 1) strain.
        assert_eq!(c.particle_strain, 2000.0);
        assert_eq!(c.memory_bytes, 400.0 * BYTES_PER_PARTICLE);
        // Doubling the particles doubles work and memory, not the points.
        let d = estimate(
            &plan(serde_json::json!({"kind": "dem", "phi": 0.4,
                "protocol": {"preshear": {"strain": 2.0}, "theta_deg": [0, 90, 180], "strain": 1.0},
                "dem": {"n": 200, "replicas": 4}})),
            None,
        );
        assert_eq!(d.particle_strain, 2.0 * c.particle_strain);
        assert_eq!(d.memory_bytes, 2.0 * c.memory_bytes);
        assert_eq!(d.points, c.points);
    }

    #[test]
    fn a_model_costs_its_points() {
        let c = estimate(
            &plan(serde_json::json!({"kind": "gw", "phi": 0.5,
                "protocol": {"theta_deg": [0, 45, 90, 135], "strain": 5.0},
                "output": {"points": 99}})),
            None,
        );
        // 0⁺ and 99 strains per angle.
        assert_eq!(c.points, 400.0);
        assert_eq!(c.particle_strain, 0.0);
    }
}
