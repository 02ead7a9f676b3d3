//! Runs a validated job with the physics its kind selects, numbers its points, hands them to a
//! [`Sink`] in batches as they are produced, and reports the analysis, timing and accuracy.
//! The service and the CLI both call [`run`]; the engines never know who listens. A model
//! job whose consumer needs each angle once, in order (the CLI's CSV), can instead be
//! streamed with [`stream_model`], which keeps no series.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::Serialize;

use crate::analysis::{self, Summary};
use crate::dem::job::{DemError, ViscosityParts};
use crate::job::{Job, Kind, Plan};
use crate::model::{self, Jam, ModelError};
use crate::series::Point;

/// Strain after the rotation from which a simulation's features are taken.
pub const DEM_FIRST_USABLE_STRAIN: f64 = 0.02;

/// Points are handed over in batches of at most this many.
pub const BATCH: usize = 512;

/// Where points go while a job runs (a store, a WebSocket broadcast, nothing).
pub trait Sink {
    /// Consecutive points of one angle. `Break` stops the job (cancellation).
    fn points(&mut self, batch: &[Point]) -> ControlFlow<()>;
    /// Fraction of the job done, in [0, 1]. `Break` stops the job here too (long engines
    /// report progress between output points).
    fn progress(&mut self, _fraction: f64) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Progress with what the job says beside the fraction (a fit's starts done and best
    /// χ²/dof, as JSON); by default the fraction alone.
    fn progress_detail(&mut self, fraction: f64, _detail: serde_json::Value) -> ControlFlow<()> {
        self.progress(fraction)
    }
    /// The latest checkpoint of one track of a long run (replaces that track's previous
    /// one); keep it to resume after a crash with [`run_resuming`].
    fn checkpoint(&mut self, _track: &str, _strain: f64, _data: Vec<u8>) {}
    /// A simulation replica's finished preshear state (checkpoint format), under the content
    /// hash of what determines it, with its time steps: keep it for later jobs with the
    /// same preshear, which start from it when it is given back in `resume` under the
    /// track `replica{r}/preshear` ([`crate::job::reuse`]).
    fn preshear_state(&mut self, _replica: u32, _state_hash: &str, _steps: u64, _data: Vec<u8>) {}
    /// A simulation's preshear finished on every replica: η12 against preshear strain, and
    /// η12_SS with its window (the points that follow are normalised by it).
    fn preshear(&mut self, _series: &crate::dem::job::PreshearSeries) {}
}

/// Numbers a simulation's points and hands them to the sink as they come.
struct DemObserver<'a> {
    sink: &'a mut dyn Sink,
    angles: &'a mut Vec<AngleSeries>,
    seq: &'a mut u64,
    stopped: &'a mut bool,
}

impl crate::dem::job::Observer for DemObserver<'_> {
    fn point(&mut self, angle: usize, mut p: Point) -> ControlFlow<()> {
        p.seq = *self.seq;
        *self.seq += 1;
        self.angles[angle].points.push(p);
        let flow = self.sink.points(std::slice::from_ref(&p));
        if flow.is_break() {
            *self.stopped = true;
        }
        flow
    }

    fn progress(&mut self, fraction: f64) -> ControlFlow<()> {
        // A Break here makes the run report itself stopped.
        self.sink.progress(fraction)
    }

    fn checkpoint(&mut self, track: &str, strain: f64, data: Vec<u8>) {
        self.sink.checkpoint(track, strain, data);
    }

    fn preshear_state(&mut self, replica: u32, state_hash: &str, steps: u64, data: Vec<u8>) {
        self.sink.preshear_state(replica, state_hash, steps, data);
    }

    fn preshear(&mut self, series: &crate::dem::job::PreshearSeries) {
        self.sink.preshear(series);
    }
}

/// A sink that keeps nothing (the report has the points anyway).
pub struct NullSink;

impl Sink for NullSink {
    fn points(&mut self, _batch: &[Point]) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

/// One angle of a finished (or stopped) job.
#[derive(Debug, Clone, Serialize)]
pub struct AngleSeries {
    pub theta_deg: f64,
    /// Where ξ reached ξ_J, if it did; the series stops before it.
    pub jam: Option<Jam>,
    #[serde(skip)]
    pub points: Vec<Point>,
}

/// One program of a program job (`protocol.programs`) when finished (or stopped).
#[derive(Debug, Clone, Serialize)]
pub struct ProgramSeries {
    /// Its index in `protocol.programs`.
    pub program: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Where it jammed, if it did; the series stops before it.
    pub jam: Option<model::program::ProgramJam>,
    #[serde(skip)]
    pub points: Vec<Point>,
}

/// Wall and CPU time of the computation (not of writing the output).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Timing {
    pub wall_s: f64,
    pub cpu_s: f64,
    pub points: usize,
}

/// Everything a job produced.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub kind: Kind,
    pub spec_hash: String,
    pub eta12_ss: Option<f64>,
    /// Hydrodynamic and contact parts of η12_SS, where the source splits it (DEM).
    pub eta12_ss_parts: Option<ViscosityParts>,
    pub angles: Vec<AngleSeries>,
    /// A program job's series, one per program (`angles` is then empty).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub programs: Vec<ProgramSeries>,
    /// The series' features; `None` when the caller said it would not read them
    /// ([`Needs::summary`], e.g. `shearlab run` writing CSV).
    pub summary: Option<Summary>,
    /// A program job's features, per program and segment ([`analysis::program`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub program_summary: Option<Vec<analysis::program::ProgramFeatures>>,
    pub accuracy: Accuracy,
    pub timing: Timing,
    /// The sink stopped the job before every angle was done.
    pub stopped: bool,
}

impl Report {
    /// Angles that jammed.
    pub fn jammed(&self) -> impl Iterator<Item = (f64, Jam)> + '_ {
        self.angles
            .iter()
            .filter_map(|a| a.jam.map(|j| (a.theta_deg, j)))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A simulation stopped: a singular state (overlap blow-up, failed solve) with where it
    /// happened, or bad parameters.
    #[error("simulation: {0}")]
    Dem(#[from] DemError),
    /// An experiment has no engine: its data are uploaded (`POST /api/v1/jobs/{id}/data`,
    /// or `shearlab convert` locally).
    #[error("kind \"experiment\" has no engine: upload its data files instead")]
    NoEngine,
    /// A fit ended without a result (its best parameters jam, the model refused them).
    #[error("fit: {0}")]
    Fit(#[from] crate::fit::FitError),
}

/// How accurate a result is, as its physics can say.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Accuracy {
    Gw(crate::model::solve::Accuracy),
    Dem(crate::dem::job::DemAccuracy),
    /// A fit's whole result: parameters, errors, correlations, χ²/dof, residuals,
    /// iterations, identifiability (`{"fit": {...}}`).
    Fit {
        fit: Box<crate::fit::FitResult>,
    },
}

impl Accuracy {
    /// The GW part, for GW jobs.
    pub fn gw(&self) -> Option<&crate::model::solve::Accuracy> {
        match self {
            Accuracy::Gw(a) => Some(a),
            Accuracy::Dem(_) | Accuracy::Fit { .. } => None,
        }
    }

    /// The result of a fit.
    pub fn fit(&self) -> Option<&crate::fit::FitResult> {
        match self {
            Accuracy::Fit { fit } => Some(fit),
            _ => None,
        }
    }
}

/// Run `job` (validated by [`crate::job::parse`]) and stream its points into `sink`.
pub fn run(job: &Job, sink: &mut dyn Sink) -> Result<Report, EngineError> {
    run_resuming(job, sink, &HashMap::new())
}

/// What the caller will read of a [`Report`] beyond its series, so that a run computes only
/// that. The series, the accuracy and the timing are always there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Needs {
    /// The features and harmonics ([`Report::summary`]). A CSV of the series does not show
    /// them; skipping them saves ≈ 7 % of a 37-angle model sweep's instructions (issue 15
    /// item 7, docs/benchmarks.md).
    pub summary: bool,
}

impl Needs {
    /// Everything a report can hold (the service, JSON output, fits).
    pub const EVERYTHING: Needs = Needs { summary: true };
    /// The series only (a CSV).
    pub const SERIES: Needs = Needs { summary: false };
}

/// [`run`], restoring a simulation's tracks from the checkpoints `resume` (track → bytes,
/// as an earlier run of the same spec gave them to [`Sink::checkpoint`]). The points are
/// the same as those of an uninterrupted run, sequence numbers included.
pub fn run_resuming(
    job: &Job,
    sink: &mut dyn Sink,
    resume: &HashMap<String, Vec<u8>>,
) -> Result<Report, EngineError> {
    run_until(job, sink, resume, &AtomicBool::new(false))
}

/// [`run_resuming`] until `stop` is raised (a cancel, a shutdown; from any thread): the
/// engines look at it inside their long phases — a simulation before every packing
/// relaxation step and every time step of every track, a model between angles, a fit
/// between iterations — so the run ends within about one step, whatever the size of the
/// system, and reports itself [`Report::stopped`] with what it had produced (a
/// [`Sink::points`] or [`Sink::progress`] `Break` still stops it too).
pub fn run_until(
    job: &Job,
    sink: &mut dyn Sink,
    resume: &HashMap<String, Vec<u8>>,
    stop: &AtomicBool,
) -> Result<Report, EngineError> {
    run_needing(job, sink, resume, stop, Needs::EVERYTHING)
}

/// [`run_until`], computing of the report only what `needs` asks beyond the series.
pub fn run_needing(
    job: &Job,
    sink: &mut dyn Sink,
    resume: &HashMap<String, Vec<u8>>,
    stop: &AtomicBool,
    needs: Needs,
) -> Result<Report, EngineError> {
    let wall = Instant::now();
    let cpu = cpu_time::ProcessTime::try_now().ok();
    let ran = match job.plan() {
        Plan::Gw(plan) if !plan.programs.is_empty() => run_programs(plan, sink, stop)?,
        Plan::Gw(plan) => run_model(plan, job.protocol.theta_deg.0.len().max(1), sink, stop)?,
        Plan::Experiment(_) => return Err(EngineError::NoEngine),
        Plan::Dem(plan) => run_simulation(plan, job.hash(), sink, resume, stop)?,
        Plan::Fit(plan) => run_fit(plan, sink, stop)?,
    };
    let timing = Timing {
        wall_s: wall.elapsed().as_secs_f64(),
        cpu_s: cpu
            .and_then(|c| c.try_elapsed().ok())
            .map_or(0.0, |d| d.as_secs_f64()),
        points: ran.angles.iter().map(|a| a.points.len()).sum::<usize>()
            + ran.programs.iter().map(|p| p.points.len()).sum::<usize>(),
    };
    Ok(report_of(job, ran, timing, needs))
}

/// A model job for a consumer that needs each angle once, in the job's order, in its own
/// form (`shearlab run` writing CSV), with the memory of a few angles' output whatever the
/// job's size and no series at all: `consumer` takes each angle's points on the thread that
/// solves it, as they are computed, and `take` gets what it made of each angle on this
/// thread in the order of the job's angles, each as soon as it and those before it are done
/// ([`model::solve_streaming`]; `index` in [`model::AngleConsumer::open`] is the angle's
/// index in the job).
///
/// An angle the mirror rule derives is its source solved again and mirrored point by point
/// ([`crate::job::reuse::mirror_point`]) in its own turn: holding the source's output until
/// then would hold half of an ascending symmetric sweep (−90 … 90), and the model is a small
/// part of a streamed angle's time. So a stream computes every angle, and its report's
/// `accuracy.reused` lists no mirrored angle.
///
/// The points are those of [`run`] bit for bit (not numbered: `seq` is 0). The report holds
/// every angle's θ and jam with no points, and no summary. A failure comes after the angles
/// before the failing one were taken. `None` for any other kind than a model job (run those
/// with [`run_needing`]).
pub fn stream_model<C: model::AngleConsumer>(
    job: &Job,
    consumer: &C,
    take: &mut dyn FnMut(C::Done) -> ControlFlow<()>,
) -> Option<Result<Report, EngineError>> {
    let Plan::Gw(plan) = job.plan() else {
        return None;
    };
    let wall = Instant::now();
    let cpu = cpu_time::ProcessTime::try_now().ok();
    // Every angle of the job, in its order, a derived one at its source's θ.
    let solved = crate::job::GwPlan {
        theta_deg: (0..plan.theta_deg.len())
            .map(|i| plan.theta_deg[plan.mirror_of[i].unwrap_or(i)])
            .collect(),
        mirror_of: vec![None; plan.theta_deg.len()],
        ..plan.clone()
    };
    let mirrored = Mirrored {
        inner: consumer,
        theta_deg: &plan.theta_deg,
        derived: &plan.mirror_of,
    };
    let mut angles = empty_angles(&plan.theta_deg);
    let mut taken = 0usize;
    let mut points = 0usize;
    let mut take_stopped = false;
    let outcome = model::solve_streaming(&solved, &mirrored, &mut |(jam, count, done)| {
        angles[taken].jam = jam;
        points += count;
        taken += 1;
        let flow = take(done);
        take_stopped = flow.is_break();
        flow
    });
    let outcome = match outcome {
        Ok(outcome) => outcome,
        Err(e) => return Some(Err(e.into())),
    };
    let mut accuracy = outcome.accuracy;
    accuracy.reused = Some(crate::job::reuse::Reused::of_mirror(
        &plan.theta_deg,
        &solved.mirror_of,
        plan.mirror,
        1,
    ));
    let timing = Timing {
        wall_s: wall.elapsed().as_secs_f64(),
        cpu_s: cpu
            .and_then(|c| c.try_elapsed().ok())
            .map_or(0.0, |d| d.as_secs_f64()),
        points,
    };
    let ran = Ran {
        angles,
        programs: Vec::new(),
        eta12_ss: outcome.eta12_ss,
        eta12_ss_parts: None,
        accuracy: Accuracy::Gw(accuracy),
        stopped: outcome.stopped || take_stopped,
        replicas: None,
    };
    Some(Ok(report_of(job, ran, timing, Needs::SERIES)))
}

/// A consumer of a stream's angles that mirrors the points of every angle the job derives by
/// the mirror rule (solved at its source's θ) and counts each angle's points.
struct Mirrored<'a, C> {
    inner: &'a C,
    /// The job's angles.
    theta_deg: &'a [f64],
    /// The job's mirror rule: the source of each derived angle.
    derived: &'a [Option<usize>],
}

impl<C: model::AngleConsumer> model::AngleConsumer for Mirrored<'_, C> {
    /// The inner consumer's angle, whether it is mirrored, its points so far.
    type Open = (C::Open, bool, usize);
    type Done = (Option<Jam>, usize, C::Done);

    fn open(&self, index: usize, _solved_at: f64, capacity: usize) -> Self::Open {
        let open = self.inner.open(index, self.theta_deg[index], capacity);
        (open, self.derived[index].is_some(), 0)
    }

    fn point(&self, (open, mirrored, count): &mut Self::Open, point: &Point) {
        *count += 1;
        if *mirrored {
            // At −θ of the source: the derived angle's own θ.
            self.inner
                .point(open, &crate::job::reuse::mirror_point(point));
        } else {
            self.inner.point(open, point);
        }
    }

    fn close(&self, (open, _, count): Self::Open, jam: Option<Jam>) -> Self::Done {
        (jam, count, self.inner.close(open, jam))
    }
}

/// The job's angles not derived by the mirror rule (their indices in the job), and the plan
/// that solves only those.
fn solved_angles(plan: &crate::job::GwPlan) -> (Vec<usize>, crate::job::GwPlan) {
    let computed: Vec<usize> = (0..plan.theta_deg.len())
        .filter(|&i| plan.mirror_of[i].is_none())
        .collect();
    let solved = crate::job::GwPlan {
        theta_deg: computed.iter().map(|&i| plan.theta_deg[i]).collect(),
        mirror_of: vec![None; computed.len()],
        ..plan.clone()
    };
    (computed, solved)
}

/// One series per angle, with no points yet.
fn empty_angles(theta_deg: &[f64]) -> Vec<AngleSeries> {
    theta_deg
        .iter()
        .map(|&theta_deg| AngleSeries {
            theta_deg,
            jam: None,
            points: Vec::new(),
        })
        .collect()
}

/// What an engine produced: the series of each angle and the run's own results.
struct Ran {
    angles: Vec<AngleSeries>,
    programs: Vec<ProgramSeries>,
    eta12_ss: Option<f64>,
    eta12_ss_parts: Option<ViscosityParts>,
    accuracy: Accuracy,
    /// Stopped early, by the engine or by the sink.
    stopped: bool,
    /// A simulation's replicas, for its features' errors.
    replicas: Option<analysis::simulated::Ensemble>,
}

/// The GW model, angle by angle, each angle's points numbered and handed over as it ends.
/// Angles derived by the mirror rule are not solved: each is its source angle's series
/// mirrored ([`crate::job::reuse::mirror_point`]), handed over in the job's angle order.
fn run_model(
    plan: &crate::job::GwPlan,
    total_angles: usize,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
) -> Result<Ran, EngineError> {
    let (computed, solved) = solved_angles(plan);
    let mut ready: Vec<Option<model::solve::AngleRun>> = vec![None; plan.theta_deg.len()];
    let mut delivered = 0usize;
    let mut solved_count = 0usize;
    let mut angles: Vec<AngleSeries> = Vec::with_capacity(total_angles);
    let mut seq = 0u64;
    let mut sink_stopped = false;
    let outcome = model::solve(&solved, &mut |run| {
        let index = computed[solved_count];
        solved_count += 1;
        for (i, source) in plan.mirror_of.iter().enumerate() {
            if *source == Some(index) {
                ready[i] = Some(model::solve::AngleRun {
                    theta_deg: plan.theta_deg[i],
                    points: run
                        .points
                        .iter()
                        .map(crate::job::reuse::mirror_point)
                        .collect(),
                    jam: run.jam,
                });
            }
        }
        ready[index] = Some(run);
        // Hand over every angle that is ready, in the job's order.
        while let Some(mut run) = ready.get_mut(delivered).and_then(Option::take) {
            delivered += 1;
            for p in &mut run.points {
                p.seq = seq;
                seq += 1;
            }
            for batch in run.points.chunks(BATCH) {
                if sink.points(batch).is_break() {
                    sink_stopped = true;
                }
            }
            angles.push(AngleSeries {
                theta_deg: run.theta_deg,
                jam: run.jam,
                points: run.points,
            });
            if sink
                .progress(angles.len() as f64 / total_angles as f64)
                .is_break()
            {
                sink_stopped = true;
            }
            if stop.load(Ordering::Relaxed) {
                sink_stopped = true;
            }
            if sink_stopped {
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    })?;
    let mut accuracy = outcome.accuracy;
    accuracy.reused = Some(crate::job::reuse::Reused::of_mirror(
        &plan.theta_deg,
        &plan.mirror_of,
        plan.mirror,
        1,
    ));
    Ok(Ran {
        angles,
        programs: Vec::new(),
        eta12_ss: outcome.eta12_ss,
        eta12_ss_parts: None,
        accuracy: Accuracy::Gw(accuracy),
        stopped: outcome.stopped || sink_stopped,
        replicas: None,
    })
}

/// A GW program job: the programs solved (in parallel) and handed over in the job's order,
/// each program's points numbered and given to the sink in batches. A program the mirror rule
/// derives is not solved: it is its source's series mirrored point by point
/// ([`crate::job::reuse::mirror_program_point`]).
fn run_programs(
    plan: &crate::job::GwPlan,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
) -> Result<Ran, EngineError> {
    use crate::job::reuse::{MirroredProgram, Reused, mirror_program_point};
    let total = plan.programs.len().max(1);
    let computed: Vec<usize> = (0..plan.programs.len())
        .filter(|&i| plan.program_mirror_of.get(i).copied().flatten().is_none())
        .collect();
    let solved = crate::job::GwPlan {
        programs: computed.iter().map(|&i| plan.programs[i].clone()).collect(),
        program_mirror_of: vec![None; computed.len()],
        ..plan.clone()
    };
    let mut ready: Vec<Option<model::program::ProgramRun>> = vec![None; plan.programs.len()];
    let mut programs = Vec::with_capacity(total);
    let mut seq = 0u64;
    let mut sink_stopped = false;
    let outcome = model::program::solve_programs(&solved, &mut |k, run| {
        let index = computed[k];
        let placed = |run: &model::program::ProgramRun, at: usize, mirrored: bool| {
            let points = run
                .points
                .iter()
                .map(|p| {
                    let mut q = if mirrored {
                        mirror_program_point(p)
                    } else {
                        *p
                    };
                    if let Some(a) = &mut q.program {
                        a.program = at as u32;
                    }
                    q
                })
                .collect();
            model::program::ProgramRun {
                points,
                jam: run.jam,
            }
        };
        for (i, source) in plan.program_mirror_of.iter().enumerate() {
            if *source == Some(index) {
                ready[i] = Some(placed(&run, i, true));
            }
        }
        ready[index] = Some(placed(&run, index, false));
        // Hand over every program that is ready, in the job's order.
        while let Some(mut run) = ready.get_mut(programs.len()).and_then(Option::take) {
            for p in &mut run.points {
                p.seq = seq;
                seq += 1;
            }
            for batch in run.points.chunks(BATCH) {
                if sink.points(batch).is_break() {
                    sink_stopped = true;
                    break;
                }
            }
            let i = programs.len();
            programs.push(ProgramSeries {
                program: i,
                label: plan.programs[i].label.clone(),
                jam: run.jam,
                points: run.points,
            });
            if sink
                .progress(programs.len() as f64 / total as f64)
                .is_break()
                || stop.load(Ordering::Relaxed)
            {
                sink_stopped = true;
            }
            if sink_stopped {
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    })?;
    let mut accuracy = outcome.accuracy;
    let mut reused = Reused::of_mirror(&[], &[], plan.mirror, 1);
    reused.mirrored_programs = plan
        .program_mirror_of
        .iter()
        .enumerate()
        .filter_map(|(program, s)| {
            s.map(|from_program| MirroredProgram {
                program,
                from_program,
            })
        })
        .collect();
    accuracy.reused = Some(reused);
    Ok(Ran {
        angles: Vec::new(),
        programs,
        eta12_ss: outcome.eta12_ss,
        eta12_ss_parts: None,
        accuracy: Accuracy::Gw(accuracy),
        stopped: outcome.stopped || sink_stopped,
        replicas: None,
    })
}

/// A particle simulation, its points numbered and handed over as they come, resumed from
/// the checkpoints `resume`.
fn run_simulation(
    plan: &crate::job::DemPlan,
    hash: &str,
    sink: &mut dyn Sink,
    resume: &HashMap<String, Vec<u8>>,
    stop: &AtomicBool,
) -> Result<Ran, EngineError> {
    let mut angles = empty_angles(&plan.theta_deg);
    let mut seq = 0u64;
    let mut sink_stopped = false;
    let mut observer = DemObserver {
        sink,
        angles: &mut angles,
        seq: &mut seq,
        stopped: &mut sink_stopped,
    };
    let outcome = crate::dem::job::solve(plan, hash, &mut observer, resume, stop)?;
    // A program job's branches are its programs.
    let programs = match &plan.programs {
        Some(ps) => std::mem::take(&mut angles)
            .into_iter()
            .zip(ps)
            .enumerate()
            .map(|(program, (a, p))| ProgramSeries {
                program,
                label: p.program.label.clone(),
                jam: None,
                points: a.points,
            })
            .collect(),
        None => Vec::new(),
    };
    Ok(Ran {
        angles,
        programs,
        eta12_ss: outcome.eta12_ss,
        eta12_ss_parts: outcome.eta12_ss_parts,
        accuracy: Accuracy::Dem(outcome.accuracy),
        stopped: outcome.stopped || sink_stopped,
        replicas: Some(outcome.ensemble),
    })
}

/// A fit: progress per iteration (local) or per chunk of starts (global), then the model at
/// the best parameters handed over as a GW job's series would be.
fn run_fit(
    plan: &crate::job::FitPlan,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
) -> Result<Ran, EngineError> {
    let mut sink_stopped = false;
    let outcome = crate::fit::fit(plan, stop, &mut |p| {
        // Local: the fraction of the iteration cap (an upper bound on what is left);
        // global: of the starts.
        let detail = serde_json::json!({"fit": {
            "search": if plan.search.global { "global" } else { "local" },
            "starts_done": p.starts_done,
            "starts": p.starts,
            "best_chi2_dof": p.best_chi2_dof.is_finite().then_some(p.best_chi2_dof),
        }});
        let flow = sink.progress_detail(p.fraction.min(0.99), detail);
        if flow.is_break() {
            sink_stopped = true;
        }
        flow
    })?;
    let mut angles = Vec::with_capacity(outcome.series.len());
    let mut programs = Vec::new();
    let mut seq = 0u64;
    for (i, mut run) in outcome.series.into_iter().enumerate() {
        for p in &mut run.points {
            p.seq = seq;
            seq += 1;
        }
        if !sink_stopped {
            for batch in run.points.chunks(BATCH) {
                if sink.points(batch).is_break() {
                    sink_stopped = true;
                }
            }
        }
        // Along a program the fitted model is a program's series, as a GW program job's.
        if let Some(program) = plan.programs.get(i) {
            programs.push(ProgramSeries {
                program: plan.data.angles[i].program.unwrap_or(0) as usize,
                label: program.label.clone(),
                // (A fit whose best parameters jam fails: this is for completeness.)
                jam: run.jam.map(|j| {
                    let mut offset = 0.0;
                    let mut segment = 0;
                    for (k, s) in program.segments.iter().enumerate() {
                        segment = k;
                        if j.strain < offset + s.segment.strain() {
                            break;
                        }
                        offset += s.segment.strain();
                    }
                    model::program::ProgramJam {
                        phase: j.phase,
                        segment,
                        segment_strain: j.strain - offset,
                        strain: j.strain,
                    }
                }),
                points: run.points,
            });
            continue;
        }
        angles.push(AngleSeries {
            theta_deg: run.theta_deg,
            jam: run.jam,
            points: run.points,
        });
    }
    Ok(Ran {
        angles,
        programs,
        eta12_ss: outcome.eta12_ss,
        eta12_ss_parts: None,
        accuracy: Accuracy::Fit {
            fit: Box::new(outcome.result),
        },
        stopped: outcome.stopped || sink_stopped,
        replicas: None,
    })
}

/// The report of a run: its series, their analysis (if `needs.summary`), accuracy and timing.
fn report_of(job: &Job, ran: Ran, timing: Timing, needs: Needs) -> Report {
    let series: Vec<(f64, &[Point])> = ran
        .angles
        .iter()
        .map(|a| (a.theta_deg, a.points.as_slice()))
        .collect();
    // A simulation's contact springs carry their preshear load for ≈ 0.01–0.02 strain after
    // the turn (dem-method.md §10): its features (the value "at 0⁺" and the minimum) are taken
    // from the first usable strain on; the 0⁺ point stays in the series.
    let first_usable = match job.kind {
        Kind::Dem => DEM_FIRST_USABLE_STRAIN,
        _ => 0.0,
    };
    // A simulation's features are those of noisy data, with errors from its replicas or
    // from block averaging of its one trajectory (analysis::simulated).
    let summary = needs.summary.then(|| match &ran.replicas {
        Some(replicas) => {
            analysis::simulated::summarize(&series, ran.eta12_ss, first_usable, replicas)
        }
        None => analysis::summarize(&series, ran.eta12_ss, first_usable),
    });
    let program_summary = (needs.summary && !ran.programs.is_empty()).then(|| {
        let plans: Vec<crate::job::program::ProgramPlan> = match job.plan() {
            Plan::Gw(g) => g.programs.clone(),
            Plan::Dem(d) => d
                .programs
                .iter()
                .flatten()
                .map(|p| crate::job::program::ProgramPlan {
                    label: p.program.label.clone(),
                    segments: p
                        .program
                        .segments
                        .iter()
                        .map(|s| crate::job::program::SegmentPlan {
                            segment: s.clone(),
                            outputs: Vec::new(),
                        })
                        .collect(),
                })
                .collect(),
            Plan::Fit(f) => f.programs.clone(),
            _ => Vec::new(),
        };
        ran.programs
            .iter()
            .zip(&plans)
            .map(|(run, plan)| analysis::program::features(plan, &run.points, ran.eta12_ss))
            .collect()
    });
    // A program job's θ summary has nothing to summarise.
    let summary = summary.filter(|_| ran.programs.is_empty());
    Report {
        kind: job.kind,
        spec_hash: job.hash().to_string(),
        eta12_ss: ran.eta12_ss,
        eta12_ss_parts: ran.eta12_ss_parts,
        summary,
        program_summary,
        programs: ran.programs,
        accuracy: ran.accuracy,
        timing,
        stopped: ran.stopped,
        angles: ran.angles,
    }
}
