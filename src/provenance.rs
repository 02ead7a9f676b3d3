//! Where a result comes from: the build (version, git commit), the host, and every engine
//! constant a job ran with beyond its spec (the spec itself is stored with defaults filled in).

use serde::Serialize;
use serde_json::{Value, json};

use crate::job::{Job, Plan};

/// The software that computed a result.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct Software {
    pub name: &'static str,
    pub version: &'static str,
    /// Commit the binary was built from (`-dirty`: with uncommitted changes; `unknown`
    /// outside a git checkout unless `SHEARLAB_GIT_COMMIT` was set at build).
    pub git_commit: &'static str,
}

pub const SOFTWARE: Software = Software {
    name: "shearlab",
    version: env!("CARGO_PKG_VERSION"),
    git_commit: env!("SHEARLAB_GIT_COMMIT"),
};

/// This machine's host name.
pub fn host() -> String {
    ["/proc/sys/kernel/hostname", "/etc/hostname"]
        .iter()
        .find_map(|p| std::fs::read_to_string(p).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "localhost".into())
}

/// The engine constants a job runs with that its spec does not state, read from its plan.
pub fn engine_parameters(job: &Job) -> Value {
    match job.plan() {
        Plan::Gw(p) => json!({
            "engine": "gw",
            "method": p.params.method,
            "tolerance": p.tolerance,
            "jam_strain_rtol": crate::model::exact::JAM_STRAIN_RTOL,
        }),
        Plan::Dem(p) => {
            use crate::dem::resistance::{
                ContactDamping, LinearSolver, Preconditioner, step_tolerance,
            };
            use crate::dem::simulation::{CrossingVelocity, DashpotRhs, PairList};
            use crate::dem::stress::RotationalStresslet;
            let (hydro, numerics) = (&p.hydrodynamics, &p.numerics);
            json!({
                "engine": "dem",
                "lubrication_regularisation": hydro.regularisation,
                "lubrication_max_gap": hydro.max_gap,
                "solver": match numerics.solver {
                    LinearSolver::Pcg { preconditioner: Preconditioner::BlockJacobi, .. } =>
                        "block-Jacobi preconditioned conjugate gradient, warm-started".to_string(),
                    LinearSolver::Pcg { preconditioner: Preconditioner::Ssor { omega }, .. } =>
                        format!("block SSOR (omega {omega}) preconditioned conjugate gradient, warm-started"),
                    LinearSolver::Pcg { preconditioner: Preconditioner::DomainSsor { omega, domains }, .. } =>
                        format!("block SSOR (omega {omega}) within {domains} domains of particles, block-Jacobi between them, preconditioned conjugate gradient, warm-started"),
                    LinearSolver::Cholesky => "sparse Cholesky (faer, AMD ordering)".to_string(),
                },
                "solver_rtol": match numerics.solver {
                    LinearSolver::Pcg { rel_tol, .. } =>
                        Some(rel_tol.unwrap_or(step_tolerance(numerics.disp_max))),
                    LinearSolver::Cholesky => None,
                },
                "rotational_stresslet": match numerics.stresslet {
                    RotationalStresslet::LfDem => "lfdem (Y^M)",
                    RotationalStresslet::JeffreyOnishi => "jeffrey-onishi (Y^H)",
                },
                "dashpot_rhs": match numerics.dashpot_rhs {
                    DashpotRhs::LfDem => "lfdem",
                    DashpotRhs::BlockProduct => "block product",
                },
                "crossing_velocity": match numerics.crossing {
                    CrossingVelocity::LfDem =>
                        "lfdem (shifted by the crossing, with the image index of the sub-step's start)",
                    CrossingVelocity::Consistent =>
                        "consistent (the frame of the sub-step's start)",
                },
                "pair_list": match numerics.pair_list {
                    PairList::LfDem =>
                        "lfdem (a deleted pair's slot takes the last pair, re-initialised and skipped for that update; new pairs appended in (i, j) order)",
                    PairList::Stable => "stable (pairs removed in place)",
                },
                "step_sliding_speed":
                    "a contact that has just (re)formed brings the sliding speed stored from its pair's previous contact episode (zero for a new pair)",
                "feature_errors": "replicas (spread / sqrt(R)) when R >= 2, else block averaging of the preshear tail (Wolff's block length, AR(1) correlation); unresolved below 2 standard errors",
                "contact_relaxation_time": match hydro.damping {
                    ContactDamping::RelaxationTime { tau_n, .. } => Some(tau_n),
                    ContactDamping::FrozenLubrication => None,
                },
                "min_reduced_gap": crate::dem::simulation::MIN_REDUCED_GAP,
                "fabric_gap": crate::dem::job::FABRIC_GAP,
                "eta12_ss": "mean of the last quarter of the preshear outputs",
                "stiffness_tuning": p.tuning.any().then(|| {
                    use crate::dem::stiffness::*;
                    json!({"target": TARGET, "memory": MEMORY, "relaxation": RELAXATION,
                           "start_strain": START_STRAIN, "range": RANGE})
                }),
            })
        }
        Plan::Fit(p) => json!({
            "engine": "fit",
            "model": "gw (exact propagator)",
            "minimiser": "Levenberg–Marquardt (src/fit/lm.rs), Nielsen's damping",
            "bounds": "p = a + (b - a)(1 + sin u)/2",
            "jacobian": "forward differences",
            "fd_step": crate::fit::residuals::FD_STEP,
            "jam_penalty": crate::fit::residuals::JAM_PENALTY,
            "correlation_flag": crate::fit::report::CORRELATION_FLAG,
            "rcond": crate::fit::report::RCOND,
            "max_iterations": p.max_iterations,
        }),
        // Uploads carry their own provenance (file, sha256, conversion constants).
        Plan::Experiment(_) => json!({
            "engine": "experiment",
            "conversion": "gamma = rate t (or displacement / gap), eta = F / (S rate), relative to eta0",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dem(extra: Value) -> Value {
        let mut s = json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.04}, "theta_deg": [0], "strain": 0.02},
            "dem": {"n": 60}});
        for (k, v) in extra.as_object().unwrap() {
            s["dem"][k] = v.clone();
        }
        engine_parameters(&crate::job::from_value(s).unwrap())
    }

    /// The provenance states the dashpot the simulation runs with: the spec's relaxation
    /// time whenever one is given (LF_DEM mode or not), LF_DEM's 1e-3 in that mode otherwise.
    #[test]
    fn provenance_names_the_contact_damping_the_spec_resolves_to() {
        assert_eq!(dem(json!({}))["contact_relaxation_time"], Value::Null);
        assert_eq!(
            dem(json!({"compat": "lfdem"}))["contact_relaxation_time"],
            1e-3
        );
        let tau = json!({"contact_damping": {"relaxation_time": 0.02}});
        assert_eq!(dem(tau.clone())["contact_relaxation_time"], 0.02);
        let mut both = tau;
        both["compat"] = json!("lfdem");
        let p = dem(both);
        assert_eq!(p["contact_relaxation_time"], 0.02);
        assert_eq!(p["rotational_stresslet"], "lfdem (Y^M)");
        // Both compat choices of the pair list and the step's sliding speed are named.
        assert!(p["pair_list"].as_str().unwrap().starts_with("lfdem"));
        assert!(
            p["crossing_velocity"]
                .as_str()
                .unwrap()
                .starts_with("lfdem")
        );
        assert!(
            dem(json!({}))["pair_list"]
                .as_str()
                .unwrap()
                .starts_with("stable")
        );
        assert!(
            p["step_sliding_speed"]
                .as_str()
                .unwrap()
                .contains("previous contact")
        );
        assert_eq!(p["stiffness_tuning"], Value::Null);
        assert!(dem(json!({"kt": "auto"}))["stiffness_tuning"].is_object());
        // PCG's tolerance follows the step: 10·(max_displacement)² by default (issue 14
        // part 4, docs/dem-engine.md), (max_displacement)² in compatibility mode.
        let d = 2e-3;
        assert_eq!(
            dem(json!({"max_displacement": d}))["solver_rtol"],
            10.0 * d * d
        );
        assert_eq!(
            dem(json!({"max_displacement": d, "compat": "lfdem"}))["solver_rtol"],
            d * d
        );
    }
}
