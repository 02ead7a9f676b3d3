//! What the collecting thread of a DEM job knows: every replica's samples, the preshears'
//! end states, and the statistics over replicas (the output points with their standard
//! errors, η12_SS and its errors). Emits points in angle-major order as every replica
//! reaches them.

use super::track::Sample;
use super::{DemError, Observer};
use crate::analysis::statistics::{block_standard_error, mean_and_standard_error};
use crate::dem::simulation::Simulation;
use crate::job::plan::DemPlan;
use crate::series::Point;

/// η12_SS of one replica: the mean of the last quarter of its preshear outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct SteadyState {
    pub mean: f64,
    /// Block-averaging standard error of that mean (none for too short a tail).
    pub block_error: Option<f64>,
    /// Outputs averaged.
    pub samples: usize,
}

/// Hydrodynamic and contact parts of a viscosity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ViscosityParts {
    pub hydrodynamic: f64,
    pub contact: f64,
}

/// The preshear as a series, for judging whether it reached steady state: η12 against the
/// preshear strain (mean over replicas, with its standard error over them when there are
/// several), η12_SS and the strain window it is the mean of (the last quarter).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct PreshearSeries {
    /// Preshear strain of each output.
    pub strain: Vec<f64>,
    /// η12 at each output, mean over replicas.
    pub eta12: Vec<f64>,
    /// Standard error of that mean over replicas (none with one replica).
    pub eta12_err: Vec<Option<f64>>,
    /// η12_SS: the mean of `eta12` over `window` (of each replica, then over replicas).
    pub eta12_ss: f64,
    /// First and last preshear strain of the outputs η12_SS is the mean of.
    pub window: [f64; 2],
    /// Replicas the series is the mean of.
    pub replicas: usize,
}

/// The next point to emit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Cursor {
    angle: usize,
    output: usize,
}

pub(super) struct Ensemble {
    /// Preshear samples per replica, and the preshears' end states.
    pub preshear_samples: Vec<Vec<Sample>>,
    pub preshear_states: Vec<Option<Box<Simulation>>>,
    /// Samples per angle, per replica.
    pub branches: Vec<Vec<Vec<Sample>>>,
    cursor: Cursor,
    pub steps: u64,
    pub max_overlap: f64,
    pub kn_final: f64,
    pub kt_final: f64,
    pub resumed_tracks: usize,
    /// Per replica: its preshear was restored at its end (not computed here), with the
    /// state's time steps.
    pub preshear_restored: Vec<Option<u64>>,
    /// Time steps of the branches a mirrored angle's series was derived from (once per
    /// derived angle): what the mirror rule did not compute.
    pub derived_steps: u64,
    pub max_relative_error: Option<f64>,
    pub stopped: bool,
    pub failure: Option<DemError>,
    /// Emit points as they complete (not in a tolerance's pilot).
    pub live: bool,
    /// Replicas whose finished preshear was announced (`Observer::preshear`).
    pub announced_preshear: usize,
}

/// The last quarter of a preshear's samples, from which η12_SS is taken.
fn steady_tail(samples: &[Sample]) -> &[Sample] {
    &samples[samples.len() - samples.len().div_ceil(4)..]
}

impl Ensemble {
    pub fn new(angles: usize) -> Ensemble {
        Ensemble {
            preshear_samples: Vec::new(),
            preshear_states: Vec::new(),
            branches: vec![Vec::new(); angles],
            cursor: Cursor::default(),
            steps: 0,
            max_overlap: 0.0,
            kn_final: 0.0,
            kt_final: 0.0,
            resumed_tracks: 0,
            preshear_restored: Vec::new(),
            derived_steps: 0,
            max_relative_error: None,
            stopped: false,
            failure: None,
            live: false,
            announced_preshear: 0,
        }
    }

    pub fn grow(&mut self, replicas: usize) {
        self.preshear_samples.resize(replicas, Vec::new());
        self.preshear_states.resize_with(replicas, || None);
        for b in &mut self.branches {
            b.resize(replicas, Vec::new());
        }
    }

    /// Whether the first `replicas` replicas finished their preshears.
    pub fn presheared(&self, plan: &DemPlan, replicas: usize) -> bool {
        self.preshear_samples.len() >= replicas
            && self.preshear_samples[..replicas]
                .iter()
                .all(|e| e.len() == plan.preshear_outputs.len())
    }

    /// η12_SS of each of the first `replicas` replicas.
    pub fn steady(&self, replicas: usize) -> Vec<SteadyState> {
        self.preshear_samples[..replicas]
            .iter()
            .map(|samples| {
                let tail = steady_tail(samples);
                let eta: Vec<f64> = tail.iter().map(|s| s.eta12).collect();
                let (mean, _) = mean_and_standard_error(&eta);
                SteadyState {
                    mean,
                    block_error: block_standard_error(&eta),
                    samples: tail.len(),
                }
            })
            .collect()
    }

    /// Each replica's η12_SS, preshear tail (η12, η32) and branch series (η12, η32 per angle),
    /// as the features' errors need them.
    pub fn replica_series(
        &self,
        replicas: usize,
        output_every_strain: f64,
    ) -> crate::analysis::simulated::Ensemble {
        use crate::analysis::simulated::{Ensemble as Replicas, ReplicaSeries};
        let steady = self.steady(replicas);
        let eta12 = |samples: &[Sample]| samples.iter().map(|s| s.eta12).collect();
        let eta32 = |samples: &[Sample]| samples.iter().map(|s| s.eta32).collect();
        Replicas {
            replicas: (0..replicas)
                .map(|r| {
                    let tail = steady_tail(&self.preshear_samples[r]);
                    ReplicaSeries {
                        eta12_ss: steady[r].mean,
                        tail_eta12: eta12(tail),
                        tail_eta32: eta32(tail),
                        eta12: self.branches.iter().map(|b| eta12(&b[r])).collect(),
                        eta32: self.branches.iter().map(|b| eta32(&b[r])).collect(),
                    }
                })
                .collect(),
            output_every_strain,
        }
    }

    /// Hydrodynamic and contact parts of η12_SS (same tails, mean over replicas).
    pub fn steady_parts(&self, replicas: usize) -> ViscosityParts {
        let mut parts = ViscosityParts {
            hydrodynamic: 0.0,
            contact: 0.0,
        };
        for samples in &self.preshear_samples[..replicas] {
            let tail = steady_tail(samples);
            let n = (tail.len() * replicas) as f64;
            for s in tail {
                parts.hydrodynamic += s.eta12_h / n;
                parts.contact += s.eta12_c / n;
            }
        }
        parts
    }

    /// The preshear of the first `replicas` replicas (all finished) as a series.
    pub fn preshear_series(&self, plan: &DemPlan, replicas: usize) -> PreshearSeries {
        let samples = &self.preshear_samples[..replicas];
        let outputs = samples.iter().map(Vec::len).min().unwrap_or(0);
        let (mut eta12, mut eta12_err) = (Vec::new(), Vec::new());
        for k in 0..outputs {
            let at: Vec<f64> = samples.iter().map(|s| s[k].eta12).collect();
            let (mean, error) = mean_and_standard_error(&at);
            eta12.push(mean);
            eta12_err.push(error.filter(|_| replicas > 1));
        }
        let strain = plan.preshear_outputs[..outputs].to_vec();
        let tail = outputs.div_ceil(4);
        let window = match (strain.get(outputs - tail), strain.last()) {
            (Some(&from), Some(&to)) if tail > 0 => [from, to],
            _ => [0.0, 0.0],
        };
        PreshearSeries {
            strain,
            eta12,
            eta12_err,
            eta12_ss: self.eta12_ss(replicas),
            window,
            replicas,
        }
    }

    fn eta12_ss(&self, replicas: usize) -> f64 {
        let means: Vec<f64> = self.steady(replicas).iter().map(|s| s.mean).collect();
        mean_and_standard_error(&means).0
    }

    /// The point (angle, output k) over the first `replicas` replicas.
    fn point(
        &self,
        plan: &DemPlan,
        angle: usize,
        k: usize,
        replicas: usize,
    ) -> Result<Point, DemError> {
        let samples: Vec<Sample> = self.branches[angle][..replicas]
            .iter()
            .map(|s| s[k])
            .collect();
        ensemble_point(plan, angle, k, &samples)
    }

    /// Largest standard error of η12/η12_SS over every point, with `replicas` replicas.
    pub fn worst_relative_error(&self, plan: &DemPlan, replicas: usize) -> Option<f64> {
        let ss = self.eta12_ss(replicas).abs();
        let mut worst: Option<f64> = None;
        for angle in 0..self.branches.len() {
            for k in 0..plan.outputs_of(angle).len() {
                let p = self.point(plan, angle, k, replicas).ok()?;
                let e = p.eta12_err? / ss;
                worst = Some(worst.map_or(e, |w: f64| w.max(e)));
            }
        }
        worst
    }

    /// Emit every point all `replicas` have reached, in angle-major order.
    pub fn emit_ready(
        &mut self,
        plan: &DemPlan,
        replicas: usize,
        observer: &mut dyn Observer,
    ) -> Result<(), DemError> {
        let ss = self.eta12_ss(replicas).abs();
        while !self.stopped {
            let Cursor { angle, output: k } = self.cursor;
            if angle >= self.branches.len() {
                break;
            }
            if self.branches[angle][..replicas]
                .iter()
                .any(|s| s.len() <= k)
            {
                break;
            }
            let p = self.point(plan, angle, k, replicas)?;
            if let Some(e) = p.eta12_err {
                let rel = e / ss;
                self.max_relative_error = Some(self.max_relative_error.map_or(rel, |w| w.max(rel)));
            }
            if observer.point(angle, p).is_break() {
                self.stopped = true;
            }
            self.cursor = if k + 1 == plan.outputs_of(angle).len() {
                Cursor {
                    angle: angle + 1,
                    output: 0,
                }
            } else {
                Cursor {
                    angle,
                    output: k + 1,
                }
            };
        }
        Ok(())
    }
}

/// The point (angle, output k) of an ensemble: the mean over replicas of their samples at
/// that output (`samples[r]` is replica r's) with the standard errors of η12 and η32. The one
/// place a point is made from samples, whoever ran the tracks (this module's threads, or a
/// cluster's tasks: `queue::executor::slurm`), so both give the same bits.
pub fn ensemble_point(
    plan: &DemPlan,
    angle: usize,
    k: usize,
    samples: &[Sample],
) -> Result<Point, DemError> {
    let over_replicas = |field: &dyn Fn(&Sample) -> f64| {
        let values: Vec<f64> = samples.iter().map(field).collect();
        mean_and_standard_error(&values)
    };
    let (eta12, eta12_err) = over_replicas(&|s| s.eta12);
    let (eta32, eta32_err) = over_replicas(&|s| s.eta32);
    // A program's point: its place in the program, and the direction ψ over replicas (the
    // same for all but under force control); its θ column is ψ, as the model's.
    let program = plan.programs.as_ref().map(|ps| {
        let (segment, segment_strain) = ps[angle].at[k];
        crate::series::ProgramAt {
            program: angle as u32,
            segment: segment as u32,
            segment_strain,
            direction_deg: Some(over_replicas(&|s| s.direction_deg).0),
            stress: None,
        }
    });
    let theta_deg = program
        .and_then(|p| p.direction_deg)
        .unwrap_or(plan.theta_deg[angle]);
    let p = Point {
        theta_deg,
        seq: 0,
        strain: plan.outputs_of(angle)[k],
        eta12,
        eta32,
        eta12_h: over_replicas(&|s| s.eta12_h).0,
        eta12_c: over_replicas(&|s| s.eta12_c).0,
        eta32_h: over_replicas(&|s| s.eta32_h).0,
        eta32_c: over_replicas(&|s| s.eta32_c).0,
        xi: over_replicas(&|s| s.xi).0,
        eta12_err,
        eta32_err,
        fabric: std::array::from_fn(|c| over_replicas(&|s| s.fabric[c]).0),
        only_totals: false,
        program,
    };
    match p.non_finite_field() {
        Some(what) => Err(DemError::NonFinite {
            what,
            theta_deg,
            strain: p.strain,
        }),
        None => Ok(p),
    }
}
