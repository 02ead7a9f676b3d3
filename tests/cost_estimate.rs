//! The cost before the run (issue 19.3) and the size a tolerance needs (19.4): the estimate's
//! steps against the steps the engine counts on a small job; the estimate in the 201
//! response, the job record and `POST /api/v1/estimate`; a job above a limit refused with
//! the estimate and the limit; `dem.n: "auto"` reporting the sizes it ran, its decision
//! checked against the rule from the reported numbers alone.

mod common;

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink};
use shearlab::job::{self, cost};

fn dem(n: usize, replicas: u32) -> Value {
    json!({"kind": "dem", "phi": 0.5,
        "protocol": {"preshear": {"strain": 0.5}, "theta_deg": [0, 90], "strain": 0.25},
        "dem": {"n": n, "seed": 3, "replicas": replicas}})
}

/// The estimate's steps are the calibrated steps per strain × strain; the engine counts
/// the steps it takes. Both are the job's strain ÷ the strain per step (a step moves the
/// fastest particle by at most `max_displacement`), so this compares no timing: only how
/// fast the fastest particle moves per unit strain in this job against the calibration's
/// fit in φ and N (within 10 % at N = 100 on fresh packings). The preshear from rest is
/// slower for its first ≈ 0.25 strain (≈ 0.6 of the rate), so the estimate is expected
/// 1–1.3 × the count for these jobs; a factor 2 either way is the bound.
#[test]
fn the_estimated_steps_match_the_engine_s_own_count_within_its_justified_factor() {
    for (n, replicas) in [(100, 1), (100, 2), (200, 1)] {
        let spec = job::from_value(dem(n, replicas)).unwrap();
        let e = cost::estimate(
            spec.plan(),
            None,
            &cost::Machine::here(),
            &cost::Reuse::default(),
        );
        let report = engine::run(&spec, &mut NullSink).unwrap();
        let a = serde_json::to_value(&report.accuracy).unwrap();
        let steps = a["steps"].as_f64().unwrap();
        let ratio = e.expected.steps / steps;
        assert!(
            (0.5..=2.0).contains(&ratio),
            "N = {n}, {replicas} replicas: estimated {} steps, engine {steps}: ratio {ratio}",
            e.expected.steps
        );
        // Particle-steps are N × steps exactly, in the estimate's own terms.
        assert!((e.expected.particle_steps - n as f64 * e.expected.steps).abs() < 1e-6);
        // Tracks: one preshear per replica, one branch per angle and replica.
        assert_eq!(e.expected.tracks, 3 * replicas as usize);
    }
}

#[tokio::test]
async fn the_estimate_is_in_the_201_the_record_and_the_estimate_endpoint() {
    let s = common::Server::start(1).await;
    let spec = dem(60, 2);
    // The endpoint creates nothing and changes with n.
    let est = |v: Value| {
        let s = &s;
        async move {
            let r = s
                .http
                .post(s.url("/api/v1/estimate"))
                .json(&v)
                .send()
                .await
                .unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    let (st, small) = est(spec.clone()).await;
    assert_eq!(st, 200, "{small}");
    let (_, large) = est(dem(240, 2)).await;
    let ps = |v: &Value| {
        v["estimate"]["expected"]["particle_strain"]
            .as_f64()
            .unwrap()
    };
    assert!((ps(&large) / ps(&small) - 4.0).abs() < 1e-9);
    let steps = |v: &Value| {
        v["estimate"]["expected"]["particle_steps"]
            .as_f64()
            .unwrap()
    };
    assert!(steps(&large) > 4.0 * steps(&small));
    assert!(small["refused"].as_array().unwrap().is_empty());
    assert!(small["estimate"]["expected"]["cpu_hours"].as_f64().unwrap() > 0.0);
    assert!(small["estimate"]["expected"]["wall_s"].as_f64().unwrap() > 0.0);
    let list: Value = s.get("/api/v1/jobs").await.json().await.unwrap();
    assert!(list["jobs"].as_array().unwrap().is_empty());
    // A bad field: 422 naming it, nothing estimated.
    let mut bad = spec.clone();
    bad["dem"]["n"] = json!(3);
    let (st, p) = est(bad).await;
    assert_eq!(st, 422);
    assert_eq!(p["errors"][0]["field"], "dem.n");
    // Submission: the same estimate in the 201 and in the record, with the queued ETA
    // taken from it until the job reports progress.
    let created = s.submit(&spec).await;
    assert_eq!(created["estimate"], small["estimate"]);
    let id = created["id"].as_str().unwrap();
    let record = s.job(id).await;
    assert_eq!(record["estimate"], small["estimate"]);
    let done = s.wait(id).await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["estimate"], small["estimate"]);
    s.stop().await;
}

#[tokio::test]
async fn a_job_above_a_limit_is_refused_naming_the_estimate_and_the_limit() {
    let limits = shearlab::api::Limits {
        max_job_particle_strain: 1e4,
        ..common::Server::limits()
    };
    let s = common::Server::start_limited(1, shearlab::api::auth::AuthMode::None, limits).await;
    // 100000 × 1 × (0.5 + 2 × 0.25) = 1e5: above 1e4.
    let big = dem(100_000, 1);
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(&big)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["limit"]["name"], "max_job_particle_strain");
    assert_eq!(p["limit"]["value"], 1e4);
    let estimated = p["limit"]["estimated"].as_f64().unwrap();
    assert!((estimated - 1e5).abs() < 1e-6, "{estimated}");
    assert_eq!(
        p["estimate"]["bound"]["particle_strain"],
        p["limit"]["estimated"]
    );
    assert_eq!(p["estimate"]["bound"]["particles"], json!([100_000]));
    // The estimate endpoint says the same without refusing to answer.
    let r = s
        .http
        .post(s.url("/api/v1/estimate"))
        .json(&big)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["refused"][0]["name"], "max_job_particle_strain");
    assert_eq!(e["refused"][0]["message"], p["errors"][0]["message"]);
    s.stop().await;
}

#[test]
fn auto_size_without_a_tolerance_is_refused_naming_the_field() {
    let mut spec = dem(60, 1);
    spec["dem"]["n"] = json!("auto");
    let err = job::from_value(spec.clone()).unwrap_err().to_string();
    assert!(err.contains("dem.n: \"auto\" needs a tolerance"), "{err}");
    // n_start and max_n belong to "auto" only; "auto" needs room for two sizes.
    let mut fixed = dem(60, 1);
    fixed["dem"]["max_n"] = json!(500);
    let err = job::from_value(fixed).unwrap_err().to_string();
    assert!(
        err.contains("dem.max_n: only with dem.n: \"auto\""),
        "{err}"
    );
    spec["tolerance"] = json!(0.05);
    spec["dem"]["n_start"] = json!(100);
    spec["dem"]["max_n"] = json!(150);
    let err = job::from_value(spec).unwrap_err().to_string();
    assert!(
        err.contains("dem.max_n: 150 is below twice dem.n_start (100)"),
        "{err}"
    );
    // Not a number, not "auto": a type error at the field.
    let mut word = dem(60, 1);
    word["dem"]["n"] = json!("many");
    let err = job::from_value(word).unwrap_err().to_string();
    assert!(err.contains("dem.n"), "{err}");
}

#[test]
fn auto_size_reports_its_sizes_and_decides_by_the_rule_it_states() {
    let spec = json!({"kind": "dem", "phi": 0.45, "tolerance": 0.02,
        "protocol": {"preshear": {"strain": 0.08}, "theta_deg": [90], "strain": 0.04},
        "dem": {"n": "auto", "n_start": 50, "max_n": 200, "seed": 2, "max_replicas": 2,
                "output_every_strain": 0.02}});
    let job = job::from_value(spec).unwrap();
    // The canonical spec states the sizes.
    let canonical = serde_json::to_value(job.spec()).unwrap();
    assert_eq!(canonical["dem"]["n"], "auto");
    assert_eq!(canonical["dem"]["max_n"], 200);
    let report = engine::run(&job, &mut NullSink).unwrap();
    let a = serde_json::to_value(&report.accuracy).unwrap();
    let size = &a["size"];
    let tol = size["tolerance"].as_f64().unwrap();
    assert_eq!(tol, 0.02);
    let sizes = size["sizes"].as_array().unwrap();
    let comparisons = size["comparisons"].as_array().unwrap();
    // Sizes 50, 100, 200 in order; at least two run, one comparison fewer than sizes.
    let ns: Vec<u64> = sizes.iter().map(|s| s["n"].as_u64().unwrap()).collect();
    assert!(ns.len() >= 2, "{size}");
    assert_eq!(ns, [50, 100, 200][..ns.len()]);
    assert_eq!(comparisons.len(), ns.len() - 1);
    for (k, c) in comparisons.iter().enumerate() {
        let (from, to) = (&sizes[k], &sizes[k + 1]);
        assert_eq!(c["from_n"], from["n"]);
        assert_eq!(c["to_n"], to["n"]);
        // The η12_SS shift from the reported values and errors.
        let (ea, eb) = (
            from["eta12_ss"].as_f64().unwrap(),
            to["eta12_ss"].as_f64().unwrap(),
        );
        let (sa, sb) = (
            from["eta12_ss_err"].as_f64().unwrap(),
            to["eta12_ss_err"].as_f64().unwrap(),
        );
        let diff = (eb - ea).abs() / eb;
        let err = (sa * sa + sb * sb).sqrt() / eb;
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * y.abs().max(1e-12);
        assert!(
            close(c["eta12_ss_difference"].as_f64().unwrap(), diff),
            "{c}"
        );
        assert!(
            close(c["eta12_ss_difference_err"].as_f64().unwrap(), err),
            "{c}"
        );
        let ss_shift = (diff - err).max(0.0);
        assert!(
            close(c["eta12_ss_shift"].as_f64().unwrap(), ss_shift),
            "{c}"
        );
        let shift = ss_shift.max(c["points_shift"].as_f64().unwrap());
        assert!(close(c["shift"].as_f64().unwrap(), shift), "{c}");
        // The rule: grow iff the shift exceeds the tolerance and a larger size is allowed.
        let allowed = 2 * to["n"].as_u64().unwrap() <= 200;
        assert_eq!(c["grew"].as_bool().unwrap(), shift > tol && allowed, "{c}");
        // A size follows exactly when the comparison grew.
        assert_eq!(c["grew"].as_bool().unwrap(), k + 2 < ns.len(), "{size}");
    }
    // The points are of the largest size run, and its particles are the accuracy's.
    let last = *ns.last().unwrap();
    assert_eq!(size["n"].as_u64().unwrap(), last);
    assert_eq!(a["particles"].as_u64().unwrap(), last);
    assert_eq!(
        report.eta12_ss.unwrap(),
        sizes.last().unwrap()["eta12_ss"].as_f64().unwrap()
    );
    // Which of the two limited: the larger of the last shift and the statistical error.
    let last_shift = comparisons.last().unwrap()["shift"].as_f64().unwrap();
    let statistical = sizes.last().unwrap()["max_relative_error"]
        .as_f64()
        .unwrap();
    let expected = if last_shift >= statistical {
        "finite size"
    } else {
        "statistical error"
    };
    assert_eq!(size["limited_by"], expected);
    assert_eq!(
        size["finite_size_met"].as_bool().unwrap(),
        last_shift <= tol
    );
    // Steps are over every size.
    let steps: u64 = sizes.iter().map(|s| s["steps"].as_u64().unwrap()).sum();
    assert_eq!(a["steps"].as_u64().unwrap(), steps);
    // Points: one angle, 0⁺ and two outputs.
    assert_eq!(report.angles[0].points.len(), 3);
}
