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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::fit::{FitAngle, FitData};
    use serde_json::json;

    /// Seeded normals (xorshift64* and Box–Muller).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        }
    }

    /// A GW run at `gw` with noise σ = `rel` η12_SS on every value, as a fit's data.
    fn target(phi: f64, gw: serde_json::Value, thetas: &[f64], rel: f64, seed: u64) -> FitData {
        let strains: Vec<f64> = (1..=100).map(|k| 0.02 * k as f64).collect();
        let spec = json!({"kind": "gw", "phi": phi, "gw": gw,
            "protocol": {"theta_deg": thetas, "strain": 2.0}, "output": {"strains": strains}});
        let job = crate::job::from_value(spec).unwrap();
        let report = crate::engine::run(&job, &mut crate::engine::NullSink).unwrap();
        let ss = report.eta12_ss.unwrap();
        let mut rng = Noise(seed);
        let sigma = rel * ss;
        FitData {
            source: "experiment".into(),
            angles: report
                .angles
                .iter()
                .map(|a| FitAngle {
                    theta_deg: a.theta_deg,
                    eta12_ss: ss,
                    strain: a.points.iter().map(|p| p.strain).collect(),
                    eta12: a
                        .points
                        .iter()
                        .map(|p| p.eta12 + sigma * rng.normal())
                        .collect(),
                    eta32: a
                        .points
                        .iter()
                        .map(|p| p.eta32 + sigma * rng.normal())
                        .collect(),
                    eta12_err: Some(vec![sigma; a.points.len()]),
                    eta32_err: Some(vec![sigma; a.points.len()]),
                })
                .collect(),
        }
    }

    fn plan(
        phi: f64,
        data: FitData,
        parameters: serde_json::Value,
        gw: serde_json::Value,
    ) -> FitPlan {
        let thetas: Vec<f64> = data.angles.iter().map(|a| a.theta_deg).collect();
        let spec = json!({"kind": "fit", "phi": phi, "gw": gw,
            "protocol": {"theta_deg": thetas, "strain": 2.0},
            "fit": {"target": "test", "parameters": parameters, "data": data}});
        let job = crate::job::from_value(spec).unwrap();
        job.plan().fit().unwrap().clone()
    }

    fn run(plan: &FitPlan) -> FitResult {
        fit(plan, &mut |_| ControlFlow::Continue(()))
            .unwrap()
            .result
    }

    const THETAS: [f64; 5] = [60.0, 90.0, 120.0, 150.0, 180.0];

    #[test]
    fn recovers_known_parameters_within_three_errors_with_chi2_near_one() {
        let data = target(0.5, json!({"beta": 7.0, "chi0": 2.3}), &THETAS, 0.003, 7);
        let p = plan(
            0.5,
            data,
            json!({"beta": {"start": 3.5, "min": 0.5, "max": 40}, "chi0": {"start": 4.0, "min": 0.1, "max": 20}}),
            json!({}),
        );
        let r = run(&p);
        assert_eq!(r.status, "converged", "{r:?}");
        for (name, truth) in [("beta", 7.0), ("chi0", 2.3)] {
            let q = r.parameters.iter().find(|q| q.name == name).unwrap();
            let e = q.stderr.unwrap();
            assert!(
                (q.value - truth).abs() < 3.0 * e,
                "{name} {} ± {e}",
                q.value
            );
            assert!(e < 0.1 * truth, "{name} error {e}");
        }
        // 1000 values: χ²/dof is 1 ± 0.045 at 1σ.
        assert!((r.chi2_dof - 1.0).abs() < 0.15, "{}", r.chi2_dof);
        assert_eq!(r.weighting.kind, "errors");
        // The iterations lower the cost and end at the reported χ².
        assert!(r.iterations.windows(2).all(|w| w[1].chi2 < w[0].chi2));
        assert!((r.iterations.last().unwrap().chi2 / r.chi2 - 1.0).abs() < 1e-9);
    }

    #[test]
    fn doubling_the_noise_doubles_the_errors() {
        let errors = |rel: f64| {
            let data = target(0.5, json!({}), &THETAS, rel, 11);
            let p = plan(
                0.5,
                data,
                json!({"beta": {"start": 5.0, "min": 0.5, "max": 40}, "chi0": {"start": 3.0, "min": 0.1, "max": 20}}),
                json!({}),
            );
            let r = run(&p);
            r.parameters
                .iter()
                .map(|q| q.stderr.unwrap())
                .collect::<Vec<_>>()
        };
        let (one, two) = (errors(0.002), errors(0.004));
        for (a, b) in one.iter().zip(&two) {
            assert!((b / a / 2.0 - 1.0).abs() < 0.3, "{a} -> {b}");
        }
    }

    #[test]
    fn alpha0_and_phi_rcp_are_flagged_and_the_combination_fixed_is_alpha() {
        // At one φ only α(φ) = α0 / (1 − φ/φ_rcp)² enters the model: the data fix that
        // combination and nothing else. In δ ln p: δ ln α = δ ln α0 − k δ ln φ_rcp with
        // k = 2 (φ/φ_rcp) / (1 − φ/φ_rcp), 4.5 at φ = 0.45, φ_rcp = 0.65.
        let data = target(0.45, json!({}), &THETAS, 0.003, 5);
        let p = plan(
            0.45,
            data,
            json!({"alpha0": {"start": 2.0, "min": 0.01, "max": 100}, "phi_rcp": {"start": 0.65, "min": 0.5, "max": 0.9}}),
            json!({}),
        );
        let r = run(&p);
        assert!(!r.identifiability.identified, "{:?}", r.identifiability);
        let flagged = &r.identifiability.flags;
        assert!(
            flagged.iter().any(|f| f.parameters.len() == 2)
                || r.parameters
                    .iter()
                    .any(|q| q.stderr.is_none_or(|e| e > q.max - q.min)),
            "{flagged:?}"
        );
        // The best-fixed direction: ∝ (1, −k) in (ln α0, ln φ_rcp) at the fitted values.
        let phi_rcp = r.parameters[1].value;
        let x = 0.45 / phi_rcp;
        let k = 2.0 * x / (1.0 - x);
        let want = format!("alpha0^-{:.2} · phi_rcp", 1.0 / k);
        assert_eq!(
            r.identifiability.best_fixed, want,
            "{:?}",
            r.identifiability
        );
        // And the fitted α(φ) is the true one, whatever the split.
        let alpha = r.parameters[0].value / (1.0 - x).powi(2);
        let truth = 2.4 / (1.0f64 - 0.45 / 0.65).powi(2);
        assert!((alpha / truth - 1.0).abs() < 0.02, "{alpha} vs {truth}");
    }

    #[test]
    fn bounds_are_honoured_by_every_iterate() {
        let data = target(0.5, json!({}), &THETAS, 0.003, 3);
        let p = plan(
            0.5,
            data,
            json!({"beta": {"start": 2.0, "min": 1.0, "max": 5.0}}),
            json!({}),
        );
        let r = run(&p);
        for it in &r.iterations {
            let b = it.parameters["beta"];
            assert!((1.0..=5.0).contains(&b), "{b}");
        }
        let beta = &r.parameters[0];
        assert!(beta.at_bound && (beta.value - 5.0).abs() < 1e-5, "{beta:?}");
    }
}
