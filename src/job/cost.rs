//! What a job will cost, estimated from its plan before anything runs (no I/O): for a
//! simulation the time steps and particle-steps of every track, CPU hours, peak memory and
//! wall time on this server (and on the Slurm cluster when that is the executor); for the
//! GW model and fits their (small) CPU time; for every kind the points it will store. The
//! service refuses a job above its configured limits at submission (422 stating the
//! estimate and the limit), shows the estimate in the 201 response and the job record, and
//! answers `POST /api/v1/estimate` with it while a form is being filled in.
//!
//! # The model
//!
//! A track (one replica's preshear, or one angle's branch) of strain γ at `max_displacement`
//! δ takes `γ · S` steps, with
//!
//! `S = S₀ · (10⁻³/δ) · ((φ_J − 0.55) / (φ_J − φ))^p · (min(N, 500)/500)^q`
//!
//! (a step moves the fastest particle by at most δ radii; how fast the fastest moves per
//! unit strain grows towards jamming and, by extreme-value statistics, with N up to a few
//! hundred particles), and a step of N particles costs `c · (N/1000)^b` CPU milliseconds.
//! S₀, φ_J, p, q, c and b are [`CALIBRATION`], fitted to what `shearlab bench dem` and
//! fresh packings sheared with `shearlab run` printed (docs/benchmarks.md, "DEM step cost"
//! and "Cost estimate"): they are a constant table in the code, not a file the server reads, so that an
//! estimate is reproducible from the binary alone (its date and the bench's output are beside
//! it in the docs; re-running the bench and editing the table is a reviewed change).
//! `shearlab bench dem --estimate` runs the bench's small jobs whole and prints estimate
//! against measurement (the check: within a factor 2).
//!
//! Wall time on this server: the engine runs a job's tracks in parallel on every core
//! (preshears first, then all branches), so a round of R replicas and A angles takes
//! `⌈R/C⌉·t_preshear + ⌈A·R/C⌉·t_branch` on C cores, the job alone; with every worker busy
//! a job has about C/W cores (`wall_s_busy`). On the cluster every track is an array task
//! (no array throttle in `serve --executor slurm`: all of a wave run at once unless
//! [`Cluster::array_parallelism`] says otherwise), plus the measured ≈ 2 s of overhead per
//! task; the solver runs serially below ≈ 4000 particles, so `--slurm-cpus-per-task` does not
//! shorten a track, it only multiplies the core-hours billed.
//!
//! Worst case and expectation: a `tolerance` may add replicas up to `dem.max_replicas`, and
//! `dem.n: "auto"` may grow N up to `dem.max_n`; [`Estimate::expected`] counts what runs
//! first (the pilot, the first two sizes), [`Estimate::bound`] the most the job can take,
//! which is what the server's limits are checked against.
//!
//! The memory figure is a deliberately rough upper bound: per particle and replica,
//! positions and velocities, ≈ 10 lubrication neighbours with their 12×12 blocks of f64
//! (1.2 KB each) and the factorisation's fill-in (× 1.3): 16 KiB; every replica's preshear
//! state is held while the branches run.

use serde::Serialize;
use utoipa::ToSchema;

use super::plan::{DemPlan, Packing, Plan};
use crate::dem::resistance::LinearSolver;

/// Bytes per particle of one resident replica (see the module documentation).
pub const BYTES_PER_PARTICLE: f64 = 16.0 * 1024.0;

/// The cost of a DEM step, as `shearlab bench dem` measured it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// When and with what it was measured.
    pub measured: &'static str,
    /// Steps per strain unit at `max_displacement` 1e-3, φ = 0.55, N ≥ 500.
    pub steps_per_strain: f64,
    /// Its growth towards jamming, ((φ_J − 0.55)/(φ_J − φ))^p (φ taken at most
    /// `phi_cap`), and below `n_full` particles, (N/n_full)^q.
    pub phi_j: f64,
    pub phi_exponent: f64,
    pub phi_cap: f64,
    pub n_full: f64,
    pub n_exponent: f64,
    /// CPU ms per step at N = 1000 and the exponent b of `c · (N/1000)^b`: the default
    /// conjugate gradient, and the sparse Cholesky factorisation.
    pub pcg_ms_at_1000: f64,
    pub pcg_exponent: f64,
    pub cholesky_ms_at_1000: f64,
    pub cholesky_exponent: f64,
    /// Slurm's overhead per task (sbatch to start, dependency release, poll), seconds.
    pub slurm_task_overhead_s: f64,
    /// CPU seconds of the GW model per stored point (exact method), and of a fit per value
    /// and evaluation, with the evaluations a fit takes per freed parameter.
    pub gw_s_per_point: f64,
    pub fit_s_per_value_evaluation: f64,
    pub fit_evaluations_per_parameter: f64,
    /// The GW model's adaptive integrator (Dormand–Prince 5(4)): CPU seconds of one
    /// accepted step (its share of rejected ones included), and its steps over a track of
    /// strain γ: `a · γ` once the fabric is steady (the explicit method's stability bound,
    /// whatever the tolerance) plus the transient's `T · min(1, γ/γ_T)` with
    /// `T = k · rtol^(−1/5)` (the error control's step for a fifth-order method).
    pub gw_adaptive_s_per_step: f64,
    pub gw_adaptive_steps_per_strain: f64,
    pub gw_adaptive_transient_k: f64,
    pub gw_adaptive_transient_strain: f64,
    /// Wall seconds the worker spends storing one point (a row of `points` and its share
    /// of the batch's transaction and fsync): what a long model run mostly does.
    pub store_s_per_point: f64,
}

/// The table (docs/benchmarks.md, "DEM step cost" and "Cost estimate"). The default solver
/// (block SSOR, ε = 10·δ², issue 14 part 4), re-measured with session 9's build on a quiet
/// machine (2026-12-22): one thread, CPU ms per step 1.4, 3.2, 7.6 at N = 500, 1000, 2000
/// in sheared states (`shearlab bench dem`), and 0.27, 0.55, 1.21 at N = 100, 200, 400 as
/// whole jobs' CPU per step (`shearlab bench cost`), fitted together by 3.3 · (N/1000)^1.11
/// (every point within 10 %; the bench's sheared states alone would give N^1.22, which
/// under-estimates the small jobs, whose fixed costs per step the power law must carry).
/// Cholesky (2026-12-16): 35.1, 151.3, 781.7 ms at N = 500, 1000, 2000, exponent 2.24.
/// Steps per strain 9,300–10,600 at δ = 1e-3 in those sheared states; at N = 100 from fresh packings, strain
/// 0.5–1: 2,180 (φ = 0.3), 3,020 (0.45), 4,780 (0.5), 7,180 (0.55), fitted by φ_J = 0.6,
/// p = 0.6 (within 10 %) and q = 0.26 (6,700 at N = 100 against 10,100 at N ≥ 500); GW 3.38 ms for 37,037 points; fits ≈ 1.7 ms
/// per evaluation of 2000 values, 15/35/51 evaluations for 1/2/3 parameters; Slurm ≈ 1.5–2.5 s
/// per task.
pub const CALIBRATION: Calibration = Calibration {
    measured: "shearlab bench dem, bench cost and bench gw, 2026-12-16 and 2026-12-22 (DEM step: session 9), 2-core x86-64 VM (docs/benchmarks.md)",
    steps_per_strain: 10_100.0,
    phi_j: 0.6,
    phi_exponent: 0.6,
    phi_cap: 0.58,
    n_full: 500.0,
    n_exponent: 0.26,
    pcg_ms_at_1000: 3.3,
    pcg_exponent: 1.11,
    cholesky_ms_at_1000: 151.3,
    cholesky_exponent: 2.24,
    slurm_task_overhead_s: 2.0,
    gw_s_per_point: 9.1e-8,
    fit_s_per_value_evaluation: 8.5e-7,
    fit_evaluations_per_parameter: 17.0,
    gw_adaptive_s_per_step: 1.5e-5,
    gw_adaptive_steps_per_strain: 0.52,
    gw_adaptive_transient_k: 1.41,
    gw_adaptive_transient_strain: 4.0,
    store_s_per_point: 1.5e-5,
};

/// Wall seconds above which a job leaves the fast lane (its expected `wall_s`): the fast
/// lane is for jobs that cannot hold it long, whatever their kind.
pub const FAST_LANE_MAX_S: f64 = 2.0;

/// Where the job would run: this server's cores and workers, and the cluster if the
/// executor is Slurm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Machine {
    pub cores: usize,
    pub workers: usize,
    pub cluster: Option<Cluster>,
}

impl Machine {
    /// This process's cores, one worker per core, no cluster (the CLI's view).
    pub fn here() -> Machine {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Machine {
            cores,
            workers: cores,
            cluster: None,
        }
    }
}

/// The Slurm executor's settings that change the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cluster {
    pub cpus_per_task: u32,
    /// Tasks of one array that run at once (`None`: all of them).
    pub array_parallelism: Option<u32>,
}

/// What a job does not compute because it is derived or stored (issue 19's mirror rule
/// and preshear cache): the estimate leaves those tracks out. Default: nothing reused.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reuse {
    /// Angles derived from another angle's run (−θ from θ), per replica.
    pub derived_angles: usize,
    /// Replicas whose preshear state is taken from the store.
    pub stored_preshears: u32,
}

impl Reuse {
    /// What the plan itself says is not computed: a simulation's angles derived by the
    /// mirror rule (`protocol.mirror`, [`super::reuse::mirror_sources`]). Stored preshear
    /// states are a fact of the store, not of the plan: none here.
    pub fn of_plan(plan: &Plan) -> Reuse {
        Reuse {
            derived_angles: plan
                .dem()
                .map_or(0, |d| d.mirror_of.iter().filter(|m| m.is_some()).count()),
            stored_preshears: 0,
        }
    }
}

/// The work of one scenario (expected or worst case).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Work {
    /// Particle counts run, in order (one unless `dem.n` is `"auto"`; empty for models).
    pub particles: Vec<usize>,
    /// Replicas per size.
    pub replicas: u32,
    /// Tracks simulated (preshears and branches, over every size).
    pub tracks: usize,
    /// Time steps over every track.
    pub steps: f64,
    /// Σ particles × steps.
    pub particle_steps: f64,
    /// Σ particles × strain (the unit of `serve --max-job-particle-strain`).
    pub particle_strain: f64,
    /// CPU time over every core, hours.
    pub cpu_hours: f64,
    /// Peak memory of the replicas held at once, bytes.
    pub memory_bytes: f64,
    /// On this server, the job alone on every core, seconds.
    pub wall_s: f64,
    /// On this server with every worker busy (about cores/workers cores for this job).
    pub wall_s_busy: f64,
    /// On the Slurm cluster (executor slurm only), seconds, and the core-hours billed
    /// (cpus-per-task × the tasks' time).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cluster_wall_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cluster_core_hours: Option<f64>,
}

/// The estimate of one job.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Estimate {
    /// Points the job stores (every angle's outputs, the preshear's for a simulation).
    pub points: f64,
    /// What runs first: the replicas asked (or a tolerance's pilot), the first two sizes of
    /// `dem.n: "auto"`.
    pub expected: Work,
    /// The most the job can take (a tolerance's `max_replicas`, `"auto"`'s `max_n`): the
    /// server's limits are checked against it.
    pub bound: Work,
    /// Tracks left out because they are derived or reused (`accuracy.reused` says which).
    pub reused_tracks: usize,
    /// The calibration the figures come from.
    pub calibration: String,
}

impl Estimate {
    /// The figures the limits are checked against.
    pub fn particle_strain(&self) -> f64 {
        self.bound.particle_strain
    }

    pub fn memory_bytes(&self) -> f64 {
        self.bound.memory_bytes
    }
}

/// Estimate a plan's cost on `machine`. `file_particles` is the particle count of a
/// `dem.initial` file (unknown to the plan), if the caller read it; 0 is assumed otherwise.
pub fn estimate(
    plan: &Plan,
    file_particles: Option<usize>,
    machine: &Machine,
    reuse: &Reuse,
) -> Estimate {
    let cal = &CALIBRATION;
    let calibration = cal.measured.to_string();
    let model = |cpu_s: f64| Work {
        particles: Vec::new(),
        replicas: 0,
        tracks: 0,
        steps: 0.0,
        particle_steps: 0.0,
        particle_strain: 0.0,
        cpu_hours: cpu_s / 3600.0,
        memory_bytes: 0.0,
        wall_s: cpu_s,
        wall_s_busy: cpu_s,
        cluster_wall_s: None,
        cluster_core_hours: None,
    };
    match plan {
        Plan::Gw(g) => {
            // A program job by its points too (force control's root solves not calibrated
            // yet: docs/programs.md).
            let points = (g.theta_deg.len() * g.output_strains.len()
                + g.programs.iter().map(|p| p.points()).sum::<usize>())
                as f64;
            let w = stored(model(gw_cpu_s(g, points)), points);
            Estimate {
                points,
                expected: w.clone(),
                bound: w,
                reused_tracks: 0,
                calibration,
            }
        }
        Plan::Dem(d) => {
            let n = match d.packing {
                Packing::Generated { n, .. } => n,
                Packing::File(_) => file_particles.unwrap_or(0),
            };
            let sizes = d.auto_size.map_or(vec![n], |a| a.sizes());
            let pilot = d.replicas.pilot();
            let most = if d.replicas.tolerance.is_some() {
                d.replicas.max.max(pilot)
            } else {
                pilot
            };
            let expected_sizes = &sizes[..sizes.len().min(2)];
            let points = d.preshear_outputs.len() as f64
                + (0..d.theta_deg.len())
                    .map(|a| d.outputs_of(a).len() as f64)
                    .sum::<f64>();
            let expected = stored(
                simulation(d, expected_sizes, &[pilot], machine, reuse),
                points,
            );
            // The worst case: the pilot, then the rest up to the cap, at every size.
            let rounds: Vec<u32> = if most > pilot {
                vec![pilot, most]
            } else {
                vec![pilot]
            };
            let bound = stored(simulation(d, &sizes, &rounds, machine, reuse), points);
            let derived = reuse.derived_angles.min(d.theta_deg.len());
            Estimate {
                points,
                reused_tracks: derived * most as usize + reuse.stored_preshears.min(most) as usize,
                expected,
                bound,
                calibration,
            }
        }
        // A fit stores its fitted series on the target's own strains and angles; each of
        // its evaluations solves the model on every value, and a global search runs a
        // local minimisation from each of its starts.
        Plan::Fit(f) => {
            let values: usize = f.data.angles.iter().map(|a| a.strain.len()).sum();
            let freed = f.freed.len().max(1) as f64;
            let quantities = f.quantities.len().max(1) as f64;
            let per_evaluation = values as f64 * quantities * cal.fit_s_per_value_evaluation;
            let starts = f64::from(f.search.starts.max(1));
            let expected = stored(
                model(starts * cal.fit_evaluations_per_parameter * freed * per_evaluation),
                values as f64,
            );
            // At most the search's budget, plus one iteration (a Jacobian) of each start
            // past it.
            let bound = stored(
                model((f.search.max_evaluations as f64 + starts * (freed + 2.0)) * per_evaluation),
                values as f64,
            );
            Estimate {
                points: values as f64,
                expected,
                bound,
                reused_tracks: 0,
                calibration,
            }
        }
        // An experiment's cost is its upload's conversion, not a computation.
        Plan::Experiment(_) => Estimate {
            points: 0.0,
            expected: model(0.0),
            bound: model(0.0),
            reused_tracks: 0,
            calibration,
        },
    }
}

/// `w` with the time to store `points` added to its wall times: the worker stores every
/// point (one row, its share of a batch's transaction and fsync), and for a model with a
/// long series that is most of the run.
fn stored(mut w: Work, points: f64) -> Work {
    let s = points * CALIBRATION.store_s_per_point;
    w.wall_s += s;
    w.wall_s_busy += s;
    w
}

/// CPU seconds of a GW job: the exact propagator costs its outputs; the adaptive
/// integrator its steps over every strain it integrates (the preshear's and each computed
/// program's), more of them the tighter the tolerance.
pub fn gw_cpu_s(g: &super::plan::GwPlan, points: f64) -> f64 {
    let cal = &CALIBRATION;
    let outputs = points * cal.gw_s_per_point;
    match g.params.method {
        crate::job::GwMethod::Exact => outputs,
        crate::job::GwMethod::Adaptive => {
            let preshear = match g.preshear {
                crate::job::Preshear::Steady => 0.0,
                crate::job::Preshear::Strain(s) => s,
            };
            // Angles (programs) derived by the mirror rule are not integrated.
            let derived = if g.programs.is_empty() {
                &g.mirror_of
            } else {
                &g.program_mirror_of
            };
            let tracks = g
                .spelled_programs()
                .iter()
                .enumerate()
                .filter(|(k, _)| derived.get(*k).is_none_or(|m| m.is_none()))
                .map(|(_, p)| {
                    gw_adaptive_steps(
                        p.segments.iter().map(|s| s.segment.strain()).sum(),
                        g.tolerance,
                    )
                })
                .sum::<f64>();
            outputs
                + (gw_adaptive_steps(preshear, g.tolerance) + tracks) * cal.gw_adaptive_s_per_step
        }
    }
}

/// Accepted steps of the adaptive integrator over a track of `strain` from a fresh start at
/// relative tolerance `rtol` (the model of [`Calibration::gw_adaptive_s_per_step`]).
pub fn gw_adaptive_steps(strain: f64, rtol: f64) -> f64 {
    let cal = &CALIBRATION;
    if strain <= 0.0 {
        return 0.0;
    }
    let transient = cal.gw_adaptive_transient_k * rtol.max(1e-300).powf(-0.2);
    cal.gw_adaptive_steps_per_strain * strain
        + transient * (strain / cal.gw_adaptive_transient_strain).min(1.0)
}

/// CPU seconds of one step of `n` particles with the plan's linear solver.
pub fn cpu_s_per_step(plan: &DemPlan, n: usize) -> f64 {
    let cal = &CALIBRATION;
    let (c, b) = match plan.numerics.solver {
        LinearSolver::Cholesky => (cal.cholesky_ms_at_1000, cal.cholesky_exponent),
        LinearSolver::Pcg { .. } => (cal.pcg_ms_at_1000, cal.pcg_exponent),
    };
    c * (n as f64 / 1000.0).powf(b) / 1e3
}

/// Steps per strain unit of `n` particles at the plan's φ and `max_displacement`.
pub fn steps_per_strain(plan: &DemPlan, n: usize) -> f64 {
    let cal = &CALIBRATION;
    let phi = plan.phi.min(cal.phi_cap);
    let jamming = ((cal.phi_j - 0.55) / (cal.phi_j - phi)).powf(cal.phi_exponent);
    let size = (n as f64 / cal.n_full).min(1.0).powf(cal.n_exponent);
    cal.steps_per_strain * 1e-3 / plan.numerics.disp_max.max(1e-12) * jamming * size
}

/// The work of running `sizes` one after the other, each in rounds of replicas
/// (`rounds[k]` is the replica count after round k: the pilot, then the total).
fn simulation(
    plan: &DemPlan,
    sizes: &[usize],
    rounds: &[u32],
    machine: &Machine,
    reuse: &Reuse,
) -> Work {
    let cores = machine.cores.max(1) as f64;
    let angles = plan.theta_deg.len().saturating_sub(reuse.derived_angles);
    let replicas = rounds.last().copied().unwrap_or(0);
    let mut w = Work {
        particles: sizes.to_vec(),
        replicas,
        tracks: 0,
        steps: 0.0,
        particle_steps: 0.0,
        particle_strain: 0.0,
        cpu_hours: 0.0,
        memory_bytes: 0.0,
        wall_s: 0.0,
        wall_s_busy: 0.0,
        cluster_wall_s: machine.cluster.map(|_| 0.0),
        cluster_core_hours: machine.cluster.map(|_| 0.0),
    };
    let mut cpu_s = 0.0;
    for &n in sizes {
        let per_strain = steps_per_strain(plan, n);
        let step = cpu_s_per_step(plan, n);
        let t_pre = plan.preshear_strain * per_strain * step;
        // A branch's strain, with a force-controlled segment's steps weighed by their cost.
        let branch_strain = plan.mean_branch_work_strain();
        let t_branch = branch_strain * per_strain * step;
        let mut before = 0u32;
        for &total in rounds {
            let r = total.saturating_sub(before);
            // Replicas 0..stored_preshears branch from a stored state.
            let stored = total.min(reuse.stored_preshears) - before.min(reuse.stored_preshears);
            before = total;
            let (pre, branches) = ((r - stored) as usize, angles * r as usize);
            w.tracks += pre + branches;
            let strain = pre as f64 * plan.preshear_strain + branches as f64 * branch_strain;
            w.steps += strain * per_strain;
            w.particle_steps += n as f64 * strain * per_strain;
            w.particle_strain += n as f64 * strain;
            cpu_s += pre as f64 * t_pre + branches as f64 * t_branch;
            let waves = |tracks: usize, width: f64| (tracks as f64 / width).ceil();
            w.wall_s += waves(pre, cores) * t_pre + waves(branches, cores) * t_branch;
            if let (Some(c), Some(wall), Some(core_h)) = (
                machine.cluster,
                w.cluster_wall_s.as_mut(),
                w.cluster_core_hours.as_mut(),
            ) {
                let width = f64::from(c.array_parallelism.unwrap_or(u32::MAX).max(1));
                let overhead = CALIBRATION.slurm_task_overhead_s;
                *wall += waves(pre, width) * (t_pre + overhead)
                    + waves(branches, width) * (t_branch + overhead);
                *core_h += f64::from(c.cpus_per_task)
                    * (pre as f64 * (t_pre + overhead) + branches as f64 * (t_branch + overhead))
                    / 3600.0;
            }
        }
        w.memory_bytes = w
            .memory_bytes
            .max(n as f64 * f64::from(replicas) * BYTES_PER_PARTICLE);
    }
    w.cpu_hours = cpu_s / 3600.0;
    let share = (cores / machine.workers.max(1) as f64).clamp(1.0, cores);
    w.wall_s_busy = w.wall_s.max(cpu_s / share);
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(json: serde_json::Value) -> Plan {
        crate::job::from_value(json).unwrap().into_plan()
    }

    fn dem(n: usize, replicas: u32, angles: usize, strain: f64) -> Plan {
        let thetas: Vec<f64> = (0..angles).map(|k| 30.0 * k as f64).collect();
        plan(serde_json::json!({"kind": "dem", "phi": 0.55,
            "protocol": {"preshear": {"strain": 2.0 * strain}, "theta_deg": thetas, "strain": strain},
            "dem": {"n": n, "replicas": replicas}}))
    }

    fn one_core() -> Machine {
        Machine {
            cores: 1,
            workers: 1,
            cluster: None,
        }
    }

    fn cost(p: &Plan) -> Estimate {
        estimate(p, None, &one_core(), &Reuse::default())
    }

    #[test]
    fn simulation_work_is_particles_times_replicas_times_strain() {
        let c = cost(&dem(500, 4, 3, 1.0));
        // 500 particles × 4 replicas × (2 + 3 × 1) strain.
        assert_eq!(c.bound.particle_strain, 10_000.0);
        assert_eq!(c.bound.memory_bytes, 2000.0 * BYTES_PER_PARTICLE);
        assert_eq!(c.bound.tracks, 4 + 12);
        // Steps: strain × steps per strain (the calibration's own at φ = 0.55, N ≥ 500);
        // particle-steps: × N.
        let per = CALIBRATION.steps_per_strain;
        assert!((c.bound.steps - 4.0 * 5.0 * per).abs() < 1e-6);
        assert!((c.bound.particle_steps - 500.0 * c.bound.steps).abs() < 1e-3);
        // Doubling the particles doubles strain-work and memory, not the points.
        let d = cost(&dem(1000, 4, 3, 1.0));
        assert_eq!(d.bound.particle_strain, 2.0 * c.bound.particle_strain);
        assert_eq!(d.bound.memory_bytes, 2.0 * c.bound.memory_bytes);
        assert_eq!(d.points, c.points);
        // CPU grows like N^b per step, so N^(1+b)... per particle-step like N^b.
        let ratio = d.bound.cpu_hours / c.bound.cpu_hours;
        assert!(
            (ratio - 2f64.powf(CALIBRATION.pcg_exponent)).abs() < 1e-9,
            "{ratio}"
        );
    }

    /// The wall time of a bound less the time to store the points: the computation's.
    fn computing(e: &Estimate) -> Work {
        let mut w = e.bound.clone();
        w.wall_s -= e.points * CALIBRATION.store_s_per_point;
        w.wall_s_busy -= e.points * CALIBRATION.store_s_per_point;
        w
    }

    #[test]
    fn cost_is_linear_in_replicas_and_strain() {
        let base = computing(&cost(&dem(300, 2, 2, 1.0)));
        let replicas = computing(&cost(&dem(300, 6, 2, 1.0)));
        let strain = computing(&cost(&dem(300, 2, 2, 3.0)));
        // Memory and strain-work are linear in N at any size.
        let twice = cost(&dem(600, 2, 2, 1.0)).bound;
        assert_eq!(twice.memory_bytes, 2.0 * base.memory_bytes);
        assert_eq!(twice.particle_strain, 2.0 * base.particle_strain);
        for (w, k) in [(&replicas, 3.0), (&strain, 3.0)] {
            for (a, b) in [
                (w.steps, base.steps),
                (w.particle_steps, base.particle_steps),
                (w.cpu_hours, base.cpu_hours),
                // One core: every track runs after the other.
                (w.wall_s, base.wall_s),
            ] {
                assert!((a / b - k).abs() < 1e-12, "{a} / {b} ≠ {k}");
            }
        }
        // Memory is per replica held, not per strain.
        assert_eq!(strain.memory_bytes, base.memory_bytes);
        assert_eq!(replicas.memory_bytes, 3.0 * base.memory_bytes);
    }

    #[test]
    fn cores_shorten_the_wall_time_not_the_cpu() {
        let p = dem(300, 2, 3, 1.0);
        let one = computing(&cost(&p));
        let two = computing(&estimate(
            &p,
            None,
            &Machine {
                cores: 2,
                workers: 2,
                cluster: None,
            },
            &Reuse::default(),
        ));
        assert_eq!(one.cpu_hours, two.cpu_hours);
        // 2 preshears and 6 branches on two cores: half the waves.
        assert!((two.wall_s - one.wall_s / 2.0).abs() < 1e-9);
        // Every worker busy: one core each, as slow as the one-core server.
        assert!((two.wall_s_busy - one.wall_s).abs() < 1e-9);
        // A cluster with no throttle runs each wave at once: one preshear then one branch.
        let c = estimate(
            &p,
            None,
            &Machine {
                cores: 2,
                workers: 2,
                cluster: Some(Cluster {
                    cpus_per_task: 4,
                    array_parallelism: None,
                }),
            },
            &Reuse::default(),
        )
        .bound;
        let step = cpu_s_per_step(p.dem().unwrap(), 300) * steps_per_strain(p.dem().unwrap(), 300);
        let overhead = CALIBRATION.slurm_task_overhead_s;
        let wall = c.cluster_wall_s.unwrap();
        assert!((wall - (2.0 * step + overhead + step + overhead)).abs() < 1e-9);
        let core_h = c.cluster_core_hours.unwrap();
        assert!((core_h - 4.0 * (one.cpu_hours + 8.0 * overhead / 3600.0)).abs() < 1e-12);
    }

    #[test]
    fn a_tolerance_bounds_at_its_max_replicas() {
        let p = plan(
            serde_json::json!({"kind": "dem", "phi": 0.55, "tolerance": 0.01,
            "protocol": {"preshear": {"strain": 1.0}, "theta_deg": [90], "strain": 1.0},
            "dem": {"n": 100, "replicas": 1, "max_replicas": 8}}),
        );
        let c = cost(&p);
        assert_eq!(c.expected.replicas, 2);
        assert_eq!(c.bound.replicas, 8);
        assert!((c.bound.particle_strain / c.expected.particle_strain - 4.0).abs() < 1e-12);
    }

    #[test]
    fn mirrored_angles_cost_what_their_sources_cost_alone() {
        // ±θ with the mirror rule simulates the +θ branches only: the same work as a job
        // asking for the +θ angles alone.
        let job = |theta: serde_json::Value, mirror: bool| {
            plan(serde_json::json!({"kind": "dem", "phi": 0.5,
                "protocol": {"preshear": {"strain": 1.0}, "theta_deg": theta, "strain": 1.0,
                             "mirror": mirror},
                "dem": {"n": 300, "replicas": 2}}))
        };
        let est = |p: &Plan| estimate(p, None, &one_core(), &Reuse::of_plan(p));
        let paired = est(&job(serde_json::json!([90, -90, 30, -30]), true));
        let alone = est(&job(serde_json::json!([90, 30]), true));
        let full = est(&job(serde_json::json!([90, -90, 30, -30]), false));
        assert_eq!(paired.expected.tracks, alone.expected.tracks);
        assert_eq!(
            paired.expected.particle_strain,
            alone.expected.particle_strain
        );
        assert_eq!(paired.reused_tracks, 2 * 2);
        assert_eq!(full.reused_tracks, 0);
        assert_eq!(full.expected.tracks, paired.expected.tracks + 2 * 2);
    }

    #[test]
    fn reused_tracks_are_not_counted() {
        let p = dem(300, 2, 4, 1.0);
        let full = cost(&p);
        let r = estimate(
            &p,
            None,
            &one_core(),
            &Reuse {
                derived_angles: 2,
                stored_preshears: 2,
            },
        );
        // 2 replicas × 2 angles left, no preshear.
        assert_eq!(r.bound.tracks, 4);
        assert_eq!(r.reused_tracks, 2 * 2 + 2);
        assert!((r.bound.particle_strain - 300.0 * 4.0).abs() < 1e-9);
        assert!(r.bound.cpu_hours < full.bound.cpu_hours);
    }

    #[test]
    fn steps_grow_towards_jamming_and_with_small_n_then_stay() {
        let at = |phi: f64, n: usize, dm: f64| {
            let p = plan(serde_json::json!({"kind": "dem", "phi": phi,
                "protocol": {"preshear": {"strain": 1.0}, "theta_deg": [0], "strain": 1.0},
                "dem": {"n": n, "max_displacement": dm}}));
            steps_per_strain(p.dem().unwrap(), n)
        };
        assert!(at(0.3, 500, 1e-3) < at(0.45, 500, 1e-3));
        assert!(at(0.45, 500, 1e-3) < at(0.55, 500, 1e-3));
        assert_eq!(at(0.55, 500, 1e-3), CALIBRATION.steps_per_strain);
        assert_eq!(at(0.55, 2000, 1e-3), at(0.55, 500, 1e-3));
        assert!(at(0.55, 100, 1e-3) < at(0.55, 500, 1e-3));
        // Halving the step size doubles the steps.
        assert!((at(0.45, 200, 5e-4) / at(0.45, 200, 1e-3) - 2.0).abs() < 1e-12);
        // Near and above the cap it stays finite.
        assert!(at(0.63, 500, 1e-3).is_finite());
    }

    #[test]
    fn a_model_costs_its_points() {
        let c = cost(&plan(serde_json::json!({"kind": "gw", "phi": 0.5,
                "protocol": {"theta_deg": [0, 45, 90, 135], "strain": 5.0},
                "output": {"points": 99}})));
        // 0⁺ and 99 strains per angle.
        assert_eq!(c.points, 400.0);
        assert_eq!(c.bound.particle_strain, 0.0);
        assert!(c.bound.cpu_hours > 0.0 && c.bound.wall_s < 1.0);
    }

    fn gw_adaptive(preshear: serde_json::Value, strain: f64, tolerance: f64) -> Plan {
        plan(
            serde_json::json!({"kind": "gw", "phi": 0.5, "tolerance": tolerance,
            "gw": {"method": "adaptive"},
            "protocol": {"preshear": preshear, "theta_deg": [90], "strain": strain},
            "output": {"points": 10}}),
        )
    }

    #[test]
    fn the_adaptive_models_steps_are_the_integrators_own_count() {
        // The second method: the integrator's own count of accepted steps (a steady
        // preshear is not integrated, so the one angle's track is all of it), against the
        // estimate's model, over six decades of strain and eight of tolerance.
        for tolerance in [1e-6, 1e-10, 1e-14] {
            for strain in [1.0, 100.0, 10_000.0] {
                let Plan::Gw(g) = gw_adaptive(serde_json::json!("steady"), strain, tolerance)
                else {
                    unreachable!()
                };
                let run =
                    crate::model::solve::solve(&g, &mut |_| std::ops::ControlFlow::Continue(()))
                        .unwrap();
                let steps = run.accuracy.adaptive_steps.unwrap() as f64;
                let model = gw_adaptive_steps(strain, tolerance);
                assert!(
                    model / steps < 2.0 && steps / model < 2.0,
                    "strain {strain} at {tolerance}: {steps} steps, estimated {model}"
                );
            }
        }
    }

    #[test]
    fn a_long_preshear_and_a_tight_tolerance_make_a_model_long() {
        // Issue 32 §5: a preshear of 1e6 strain at 1e-14 was estimated at 2.7e-7 s and took
        // 11 s; a 2e6-point job at 0.18 s took 31 s, 99 % of it storing.
        let long = cost(&gw_adaptive(serde_json::json!({"strain": 1e6}), 1.0, 1e-14));
        let wall = long.expected.wall_s;
        assert!(wall > 11.0 / 2.0 && wall < 11.0 * 2.0, "{wall}");
        assert!(wall > FAST_LANE_MAX_S);
        let thetas: Vec<f64> = (0..10).map(|k| -180.0 + 36.0 * f64::from(k)).collect();
        let many = cost(&plan(serde_json::json!({"kind": "gw", "phi": 0.5,
            "protocol": {"theta_deg": thetas, "strain": 5.0},
            "output": {"points": 199_999}})));
        assert_eq!(many.points, 2e6);
        let wall = many.expected.wall_s;
        assert!(wall > 31.0 / 2.0 && wall < 31.0 * 2.0, "{wall}");
        // The same points once: a quarter as long, as storing is most of it.
        let quarter = cost(&plan(serde_json::json!({"kind": "gw", "phi": 0.5,
            "protocol": {"theta_deg": [0, 90], "strain": 5.0},
            "output": {"points": 249_999}})));
        assert!((quarter.expected.wall_s * 4.0 - wall).abs() < 1e-9 * wall);
        // The tolerance counts only where the method uses it.
        let exact = |tolerance: f64| {
            cost(&plan(
                serde_json::json!({"kind": "gw", "phi": 0.5, "tolerance": tolerance,
                "protocol": {"preshear": {"strain": 1e6}, "theta_deg": [90], "strain": 1.0},
                "output": {"points": 10}}),
            ))
            .expected
            .wall_s
        };
        assert_eq!(exact(1e-14), exact(1e-6));
        let adaptive = |tolerance: f64| {
            cost(&gw_adaptive(
                serde_json::json!({"strain": 10.0}),
                1.0,
                tolerance,
            ))
            .expected
            .wall_s
        };
        assert!(adaptive(1e-14) > 5.0 * adaptive(1e-6));
    }
}
