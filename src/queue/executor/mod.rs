//! Executors: where a claimed job runs. `local` is the worker pool of this process
//! ([`super::worker`], the default); `slurm` ([`slurm`]) runs simulations as Slurm job arrays
//! and ingests their points from a shared folder into the same store and streams.
//!
//! Which jobs go where is a policy, not a per-job flag ([`Executor::priority`]): models and
//! experiments always stay local, in the fast lane when their estimate is short; with the Slurm executor a simulation goes to the cluster
//! unless it is small — fewer estimated particle-steps ([`particle_steps`]) than
//! `local_below` — or needs what a task cannot do alone (a `tolerance`, whose replica count
//! is decided mid-run, or a `dem.initial` file, whose path is the server's). The lane is the
//! job's priority: the local workers claim priorities 0 and 1, the cluster driver only
//! [`PRIORITY_CLUSTER`]; queued jobs are re-routed at start, so a restart with another
//! executor does not strand them.

pub mod slurm;

use std::path::PathBuf;
use std::time::Duration;

use crate::job::plan::{DemPlan, Packing};
use crate::job::{Job, Plan};

/// Priority of simulations the cluster runs (a lane of its own: no local worker claims it).
pub const PRIORITY_CLUSTER: i64 = 2;

/// Default of `--slurm-local-below`: about ten seconds of one core at ≈ 10 µs per
/// particle-step (docs/benchmarks.md: 5 CPU ms per step at N = 500).
pub const DEFAULT_LOCAL_BELOW: f64 = 1e6;

/// Where simulations run.
#[derive(Debug, Clone, Default)]
pub enum Executor {
    /// This process's worker pool.
    #[default]
    Local,
    /// A Slurm cluster reached with sbatch, squeue, scancel (and scontrol) from this host.
    Slurm(SlurmConfig),
}

/// `serve --executor slurm`'s settings.
#[derive(Debug, Clone)]
pub struct SlurmConfig {
    /// The folder the server and the compute nodes share (`DIR/jobs/<id>/…`).
    pub dir: PathBuf,
    pub partition: Option<String>,
    pub account: Option<String>,
    /// Time limit of each task (`--time`), e.g. `02:00:00`.
    pub time: Option<String>,
    pub cpus_per_task: u32,
    /// Attempts per track: a task lost (node failure, time limit, preemption, killed) is
    /// resubmitted from its checkpoint until this many were lost.
    pub max_attempts: u32,
    /// More `sbatch` arguments, verbatim (`--qos=long`, `--constraint=avx2`).
    pub sbatch_args: Vec<String>,
    /// Shell lines put before the track command in every batch script (module loads).
    pub prologue: Option<String>,
    /// The shearlab binary as the nodes see it.
    pub binary: PathBuf,
    /// Simulations estimated below this many particle-steps run locally.
    pub local_below: f64,
    /// How often squeue is asked and the folder read.
    pub poll: Duration,
}

impl SlurmConfig {
    /// Defaults for a shared folder: this binary, one CPU per task, three attempts.
    pub fn new(dir: PathBuf) -> SlurmConfig {
        SlurmConfig {
            dir,
            partition: None,
            account: None,
            time: None,
            cpus_per_task: 1,
            max_attempts: 3,
            sbatch_args: Vec::new(),
            prologue: None,
            binary: std::env::current_exe().unwrap_or_else(|_| PathBuf::from("shearlab")),
            local_below: DEFAULT_LOCAL_BELOW,
            poll: Duration::from_millis(1000),
        }
    }
}

/// Estimated particle-steps of a simulation: particles × replicas × strain of all its
/// tracks (one preshear plus one branch per angle) ÷ the step's strain. A step moves the
/// fastest particle by at most `max_displacement` radii and, at unit shear rate, the fastest
/// particles move about one radius per unit strain, so a step is ≈ `max_displacement` strain.
pub fn particle_steps(plan: &DemPlan) -> f64 {
    let n = match plan.packing {
        Packing::Generated { n, .. } => n as f64,
        // A file's size is known only once read; such jobs stay local anyway.
        Packing::File(_) => 0.0,
    };
    let strain = plan.preshear_strain
        + (0..plan.theta_deg.len())
            .map(|a| plan.branch_strain(a))
            .sum::<f64>();
    n * f64::from(plan.replicas.asked) * strain / plan.numerics.disp_max.max(1e-12)
}

impl Executor {
    /// The lane of a job, from its kind only where the kind decides where it runs (a
    /// simulation this executor sends to the cluster: [`PRIORITY_CLUSTER`]) and otherwise
    /// from its cost: [`super::PRIORITY_CHEAP`] (the fast lane, any worker) when its
    /// expected wall time `expected_wall_s` is at most [`crate::job::cost::FAST_LANE_MAX_S`],
    /// [`super::PRIORITY_EXPENSIVE`] (the general workers) else. A long model run is not
    /// cheap because it is a model, nor a tiny simulation expensive because it is one.
    pub fn priority(&self, job: &Job, expected_wall_s: f64) -> i64 {
        if let (Plan::Dem(plan), Executor::Slurm(c)) = (job.plan(), self)
            && Self::cluster_can_run(plan)
            && particle_steps(plan) >= c.local_below
        {
            return PRIORITY_CLUSTER;
        }
        if matches!(job.plan(), Plan::Experiment(_)) {
            // Never claimed: it waits for its data.
            return super::PRIORITY_EXPENSIVE;
        }
        if expected_wall_s <= crate::job::cost::FAST_LANE_MAX_S {
            super::PRIORITY_CHEAP
        } else {
            super::PRIORITY_EXPENSIVE
        }
    }

    /// A simulation a set of independent tasks can run: a fixed number of replicas from
    /// generated packings.
    fn cluster_can_run(plan: &DemPlan) -> bool {
        plan.replicas.tolerance.is_none() && matches!(plan.packing, Packing::Generated { .. })
    }

    pub fn slurm(&self) -> Option<&SlurmConfig> {
        match self {
            Executor::Slurm(c) => Some(c),
            Executor::Local => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(extra: serde_json::Value) -> Job {
        let mut s = serde_json::json!({"kind": "dem", "phi": 0.4,
            "protocol": {"preshear": {"strain": 0.5}, "theta_deg": [0, 90, 180], "strain": 0.5},
            "dem": {"n": 100, "replicas": 2}});
        for (k, v) in extra.as_object().unwrap() {
            s["dem"][k] = v.clone();
        }
        crate::job::from_value(s).unwrap()
    }

    /// An expected wall time well past the fast lane's.
    const LONG: f64 = 10.0 * crate::job::cost::FAST_LANE_MAX_S;

    #[test]
    fn simulations_go_to_the_cluster_above_the_threshold_only() {
        let j = job(serde_json::json!({}));
        // 100 particles × 2 replicas × (0.5 + 3 × 0.5) strain / 1e-3.
        let steps = particle_steps(j.plan().dem().unwrap());
        assert!((steps - 100.0 * 2.0 * 2.0 / 1e-3).abs() < 1e-6, "{steps}");
        assert_eq!(
            Executor::Local.priority(&j, LONG),
            super::super::PRIORITY_EXPENSIVE
        );
        let mut c = SlurmConfig::new("/tmp".into());
        c.local_below = steps;
        assert_eq!(
            Executor::Slurm(c.clone()).priority(&j, LONG),
            PRIORITY_CLUSTER
        );
        c.local_below = steps * 1.01;
        assert_eq!(
            Executor::Slurm(c.clone()).priority(&j, LONG),
            super::super::PRIORITY_EXPENSIVE
        );
        // A tolerance decides its replicas mid-run: local.
        c.local_below = 0.0;
        let mut s = serde_json::to_value(j.spec()).unwrap();
        s["tolerance"] = serde_json::json!(0.05);
        let t = crate::job::from_value(s).unwrap();
        assert_eq!(
            Executor::Slurm(c.clone()).priority(&t, LONG),
            super::super::PRIORITY_EXPENSIVE
        );
        // Models never leave the server.
        let gw = crate::job::from_value(serde_json::json!({"kind": "gw", "phi": 0.5,
            "protocol": {"theta_deg": [90], "strain": 1}}))
        .unwrap();
        assert_eq!(
            Executor::Slurm(c).priority(&gw, 0.01),
            super::super::PRIORITY_CHEAP
        );
    }

    #[test]
    fn the_fast_lane_is_chosen_by_the_estimate_not_the_kind() {
        let fast = crate::job::cost::FAST_LANE_MAX_S;
        let gw = crate::job::from_value(serde_json::json!({"kind": "gw", "phi": 0.5,
            "protocol": {"theta_deg": [90], "strain": 1}}))
        .unwrap();
        let dem = job(serde_json::json!({}));
        for j in [&gw, &dem] {
            assert_eq!(
                Executor::Local.priority(j, fast),
                super::super::PRIORITY_CHEAP
            );
            assert_eq!(
                Executor::Local.priority(j, fast * 1.01),
                super::super::PRIORITY_EXPENSIVE
            );
        }
    }
}
