//! Where a result comes from: the build (version, git commit), the host, and every engine
//! constant a job ran with beyond its spec (the spec itself is stored with defaults filled in).

use serde::Serialize;
use serde_json::{Value, json};

use crate::job::{JobSpec, Kind, Stiffness};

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

/// The engine constants a job of this spec runs with that its spec does not state.
pub fn engine_parameters(spec: &JobSpec) -> Value {
    match spec.kind {
        Kind::Gw => json!({
            "engine": "gw",
            "method": spec.gw.as_ref().map(|g| g.method),
            "tolerance": spec.gw_tolerance(),
            "jam_strain_rtol": crate::model::exact::JAM_STRAIN_RTOL,
        }),
        Kind::Dem => {
            let d = spec.dem_params();
            let hydro = crate::dem::resistance::Hydrodynamics::default();
            let numerics = crate::dem::simulation::Numerics::default();
            let lfdem = d.compat.is_some();
            json!({
                "engine": "dem",
                "lubrication_regularisation": hydro.regularisation,
                "lubrication_max_gap": hydro.max_gap,
                "solver": match numerics.solver {
                    crate::dem::resistance::LinearSolver::Pcg { .. } =>
                        "block-Jacobi preconditioned conjugate gradient, warm-started",
                    crate::dem::resistance::LinearSolver::Cholesky =>
                        "sparse Cholesky (faer, AMD ordering)",
                },
                "solver_rtol": match numerics.solver {
                    crate::dem::resistance::LinearSolver::Pcg { rel_tol } => Some(
                        rel_tol.unwrap_or(crate::dem::resistance::step_tolerance(d.max_displacement)),
                    ),
                    crate::dem::resistance::LinearSolver::Cholesky => None,
                },
                "rotational_stresslet": if lfdem { "lfdem (Y^M)" } else { "jeffrey-onishi (Y^H)" },
                "dashpot_rhs": if lfdem { "lfdem" } else { "block product" },
                "contact_relaxation_time": if lfdem { Some(1e-3) } else { None },
                "min_reduced_gap": crate::dem::simulation::MIN_REDUCED_GAP,
                "fabric_gap": crate::dem::job::FABRIC_GAP,
                "eta12_ss": "mean of the last quarter of the preshear outputs",
                "stiffness_tuning": (d.kn == Stiffness::Auto || d.kt == Stiffness::Auto).then(|| {
                    use crate::dem::stiffness::*;
                    json!({"target": TARGET, "memory": MEMORY, "relaxation": RELAXATION,
                           "start_strain": START_STRAIN, "range": RANGE})
                }),
            })
        }
        // Uploads carry their own provenance (file, sha256, conversion constants).
        Kind::Experiment => json!({
            "engine": "experiment",
            "conversion": "gamma = rate t (or displacement / gap), eta = F / (S rate), relative to eta0",
        }),
    }
}
