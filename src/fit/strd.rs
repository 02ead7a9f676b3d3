//! The global search against NIST's StRD nonlinear regression problems known to defeat
//! local minimisers from their first start (MGH09, Eckerle4, BoxBOD): the design, the parallel
//! starts under a budget, Levenberg–Marquardt in the bounded coordinates and the distinct
//! minima, composed as [`super::fit`] composes them, must reach the certified values.
//! Data and certified values: `tests/data/nist/strd_nls.json` (cited there).

use std::ops::ControlFlow;

use nalgebra::{DMatrix, DVector};
use serde::Deserialize;

use super::bounds::Transform;
use super::lm::{self, Problem};
use super::{design, search};
use crate::job::plan::Freed;

#[derive(Deserialize)]
struct Fixture {
    problems: Vec<Strd>,
}

#[derive(Deserialize, Clone)]
struct Strd {
    name: String,
    x: Vec<f64>,
    y: Vec<f64>,
    start1: Vec<f64>,
    certified: Vec<f64>,
    certified_sd: Vec<f64>,
    rss: f64,
    bounds: Vec<[f64; 2]>,
}

fn model(name: &str, x: f64, b: &[f64]) -> f64 {
    match name {
        "MGH09" => b[0] * (x * x + x * b[1]) / (x * x + x * b[2] + b[3]),
        "Eckerle4" => (b[0] / b[1]) * (-0.5 * ((x - b[2]) / b[1]).powi(2)).exp(),
        "BoxBOD" => b[0] * (1.0 - (-b[1] * x).exp()),
        other => panic!("no model {other}"),
    }
}

/// Residuals in the bounded coordinates u, forward-difference Jacobian (as a fit's).
struct InU<'a> {
    strd: &'a Strd,
    transform: &'a Transform,
    evaluations: u64,
}

impl InU<'_> {
    fn at_p(&mut self, p: &[f64]) -> DVector<f64> {
        self.evaluations += 1;
        let s = self.strd;
        DVector::from_iterator(
            s.x.len(),
            s.x.iter().zip(&s.y).map(|(x, y)| model(&s.name, *x, p) - y),
        )
    }
}

impl Problem for InU<'_> {
    fn residuals(&mut self, u: &DVector<f64>) -> DVector<f64> {
        let p = self.transform.to_p(u.as_slice());
        self.at_p(&p)
    }
    fn jacobian(&mut self, u: &DVector<f64>, r: &DVector<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(r.len(), u.len());
        for k in 0..u.len() {
            let h = 1e-7 * u[k].abs().max(1.0);
            let mut v = u.clone();
            v[k] += h;
            let rk = self.residuals(&v);
            j.set_column(k, &((rk - r) / h));
        }
        j
    }
    fn evaluations(&self) -> u64 {
        self.evaluations
    }
}

struct Local {
    p: Vec<f64>,
    rss: f64,
    converged: bool,
    evaluations: u64,
}

#[test]
fn the_global_search_reaches_the_certified_values_from_start_1() {
    let fixture: Fixture =
        serde_json::from_str(include_str!("../../tests/data/nist/strd_nls.json")).unwrap();
    assert_eq!(fixture.problems.len(), 3);
    for strd in &fixture.problems {
        let names = ["b1", "b2", "b3", "b4"];
        let freed: Vec<Freed> = strd
            .bounds
            .iter()
            .zip(&strd.start1)
            .zip(names)
            .map(|((b, s), name)| Freed {
                name,
                start: *s,
                min: b[0],
                max: b[1],
                target: None,
            })
            .collect();
        let transform = Transform::new(&freed);
        let local_from = |p0: &[f64], cap: u64| {
            let mut problem = InU {
                strd,
                transform: &transform,
                evaluations: 0,
            };
            let settings = lm::Settings {
                max_iterations: 500,
                max_evaluations: cap,
                ..lm::Settings::default()
            };
            let u0 = DVector::from_vec(transform.to_u(p0));
            let out = lm::minimize(&mut problem, u0, settings, &mut |_| {
                ControlFlow::Continue(())
            });
            Local {
                p: transform.to_p(out.u.as_slice()),
                rss: out.chi2,
                converged: out.termination.converged(),
                evaluations: problem.evaluations,
            }
        };
        // MGH09 from start 1 alone follows the valley to its minimum at infinity (here: b3
        // settles on its upper bound) with an RSS 800 times the certified one. Eckerle4 and
        // BoxBOD, whose start 1 defeats unbounded minimisers, are reached from it inside
        // these bounds (the sine transform damps the first steps); the search must still
        // find them when start 1 is one of many.
        let alone = local_from(&strd.start1, u64::MAX);
        if strd.name == "MGH09" {
            assert!(alone.rss > 100.0 * strd.rss, "MGH09 alone: {}", alone.rss);
            assert!(transform.at_bound(2, alone.p[2]), "{:?}", alone.p);
        }
        // … the default design around it does.
        let k = freed.len();
        let count = crate::job::fit::default_starts(k) as usize;
        let starts = design::starts(&freed, count, 1);
        let runs = search::run_starts(
            &starts,
            200_000,
            &|_, p0, cap| local_from(p0, cap),
            &|r: &Local| r.evaluations,
            &mut |_, _| ControlFlow::Continue(()),
        );
        assert_eq!(runs.skipped, 0, "{}", strd.name);
        let candidates: Vec<search::Candidate> = runs
            .results
            .iter()
            .filter(|r| r.converged)
            .map(|r| search::Candidate {
                p: r.p.clone(),
                chi2: r.rss,
            })
            .collect();
        let ranges: Vec<f64> = freed.iter().map(|f| f.max - f.min).collect();
        let dof = (strd.x.len() - k) as f64;
        let clusters = search::distinct(&candidates, &ranges, &mut |i| {
            // Standard errors as NIST certifies them: (JᵀJ)⁻¹ · RSS/(n − p), J in p.
            let c = &candidates[i];
            let mut problem = InU {
                strd,
                transform: &transform,
                evaluations: 0,
            };
            let r = problem.at_p(&c.p);
            let mut j = DMatrix::zeros(r.len(), k);
            for q in 0..k {
                let h = 1e-7 * c.p[q].abs().max(1e-6);
                let mut p = c.p.clone();
                p[q] += h;
                j.set_column(q, &((problem.at_p(&p) - &r) / h));
            }
            let (cov, _, _) = lm::covariance(&j, 1e-14);
            (0..k)
                .map(|q| Some((cov[(q, q)] * c.chi2 / dof).sqrt()))
                .collect()
        });
        let best = &candidates[clusters[0].best];
        assert!(
            (best.chi2 / strd.rss - 1.0).abs() < 1e-7,
            "{}: RSS {} vs certified {}",
            strd.name,
            best.chi2,
            strd.rss
        );
        for q in 0..k {
            // Within a thousandth of the certified standard deviation, and the error itself
            // as certified to 1e-3.
            let (v, c, sd) = (best.p[q], strd.certified[q], strd.certified_sd[q]);
            assert!(
                (v - c).abs() < 1e-3 * sd,
                "{} b{}: {v} vs {c}",
                strd.name,
                q + 1
            );
            let e = clusters[0].stderr[q].unwrap();
            assert!(
                (e / sd - 1.0).abs() < 1e-3,
                "{} sd b{}: {e} vs {sd}",
                strd.name,
                q + 1
            );
        }
    }
}
