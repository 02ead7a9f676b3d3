//! Fitting the GW model to a target's data: weighted least squares over the freed
//! parameters, each evaluation an exact GW solution at the target's own angles and strains.
//!
//! Pure and synchronous. The pieces (`docs/fit.md` states the method):
//!
//! - [`lm`]: Levenberg–Marquardt on nalgebra (why not a crate: see there);
//! - [`bounds`]: the sine transform that keeps every parameter inside its bounds;
//! - [`residuals`]: the residual vector of a parameter set (weights, normalisation, the
//!   jamming penalty) and its finite-difference Jacobian;
//! - [`report`]: standard errors, correlations, χ²/dof and the identifiability words.

pub mod bounds;
pub mod lm;
pub mod report;
pub mod residuals;
pub mod target;

use std::ops::ControlFlow;

use nalgebra::DVector;
use serde::Serialize;

use crate::job::FitPlan;
use crate::model::AngleRun;

pub use report::{FitResult, IterationLog};
use residuals::Evaluator;

/// Why a fit could not give a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The best parameters found still jam inside the data (every step out of the jamming
    /// region failed): where, and at which parameters.
    #[error("the fit ended in a jamming region: {0}")]
    Jammed(String),
    /// The model refused a parameter set inside the bounds.
    #[error("the model failed at {at}: {message}")]
    Model { at: String, message: String },
}

/// A finished (or stopped) fit.
#[derive(Debug, Clone)]
pub struct FitOutcome {
    pub result: FitResult,
    /// The model at the best parameters, at the target's angles and strains.
    pub series: Vec<AngleRun>,
    /// η12_SS of the model at the best parameters.
    pub eta12_ss: Option<f64>,
    /// Stopped by the caller.
    pub stopped: bool,
}

/// What the caller hears after every accepted iteration.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Progress {
    pub iteration: u32,
    pub max_iterations: u32,
    pub chi2: f64,
}

/// Fit `plan`; `on_iteration` hears each accepted iteration and may stop the fit.
pub fn fit(
    plan: &FitPlan,
    on_iteration: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<FitOutcome, FitError> {
    let mut eval = Evaluator::new(plan);
    let transform = bounds::Transform::new(&plan.freed);
    let u0 = transform.to_u(&plan.freed.iter().map(|f| f.start).collect::<Vec<_>>());
    let settings = lm::Settings {
        max_iterations: plan.max_iterations,
        ..lm::Settings::default()
    };
    let mut log: Vec<IterationLog> = Vec::new();
    let mut problem = residuals::InU {
        eval: &mut eval,
        transform: &transform,
    };
    let out = lm::minimize(&mut problem, DVector::from_vec(u0), settings, &mut |it| {
        let p = transform.to_p(it.u.as_slice());
        log.push(IterationLog {
            iteration: it.iteration,
            chi2: it.chi2,
            lambda: (it.iteration > 0).then_some(it.lambda),
            parameters: plan
                .freed
                .iter()
                .zip(&p)
                .map(|(f, v)| (f.name.to_string(), *v))
                .collect(),
        });
        on_iteration(Progress {
            iteration: it.iteration,
            max_iterations: plan.max_iterations,
            chi2: it.chi2,
        })
    });
    let best = transform.to_p(out.u.as_slice());
    let at = eval.describe(&best);
    let final_eval = eval.evaluate(&best);
    if let Some(message) = &final_eval.model_error {
        return Err(FitError::Model {
            at,
            message: message.clone(),
        });
    }
    if let Some(jam) = final_eval.first_jam() {
        return Err(FitError::Jammed(format!(
            "at {at}, {jam}; every step out of it raised the cost. Start elsewhere or narrow \
             the bounds (a lower phi_j or chi0 jams sooner)"
        )));
    }
    let stopped = out.termination == lm::Termination::Stopped;
    let result = report::build(plan, &mut eval, &best, &final_eval, &out, log);
    Ok(FitOutcome {
        result,
        eta12_ss: final_eval.eta12_ss,
        series: final_eval.runs,
        stopped,
    })
}
