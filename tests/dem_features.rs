//! DEM features with their standard errors (docs/analysis.md, `analysis::simulated`): what
//! symmetry says of them holds within the reported errors, and the reported errors are as
//! large as the spread of the features over independent replicas.
//!
//! These are statistical tests on deterministic runs (seeded packings): each judges a
//! deviation against the Student-t quantile of its error's degrees of freedom at 99.5 %
//! two-sided, so that a correct error fails one check in 200 by chance, and the runs are
//! small (n = 60, φ = 0.45–0.5, a few tenths of strain) so that the file takes about two CPU
//! minutes in a release build.

use serde_json::json;

use shearlab::analysis::simulated::{self, Ensemble, ReplicaSeries};
use shearlab::analysis::{AngleFeatures, statistics::mean_and_standard_error};
use shearlab::engine::{self, NullSink, Report};
use shearlab::job;
use shearlab::series::Point;

/// Student's t at 99.5 % two-sided (0.9975 one-sided) for 1…10 degrees of freedom.
fn t_quantile(dof: usize) -> f64 {
    [
        127.32, 14.089, 7.453, 5.598, 4.773, 4.317, 4.029, 3.833, 3.690, 3.581,
    ][dof.clamp(1, 10) - 1]
}

fn run(spec: serde_json::Value) -> Report {
    engine::run(&job::from_value(spec).unwrap(), &mut NullSink).unwrap()
}

fn angle(r: &Report, theta: f64) -> &AngleFeatures {
    r.summary
        .as_ref()
        .unwrap()
        .angles
        .iter()
        .find(|a| a.theta_deg == theta)
        .unwrap()
}

/// Within `t` errors of `expected`.
fn consistent(name: &str, value: f64, err: f64, expected: f64, t: f64) {
    assert!(
        (value - expected).abs() <= t * err,
        "{name} = {value} ± {err}: not within {t} errors of {expected}"
    );
}

const REPLICAS: usize = 9;

/// θ = 0 jobs of 9 replicas (n = 60, φ = 0.45, preshear 1 strain, then 0.3 strain) from
/// three seeds. Nothing turns: η12_min/η12_SS is 1 and η32 at the first usable strain is 0 in
/// expectation. The minimum is located on 3 replicas and read on 6 (its error has 5 degrees
/// of freedom), η32 uses all 9 (8).
#[test]
fn theta_zero_gives_no_minimum_and_no_eta32_within_the_errors() {
    for seed in [3, 40, 77] {
        let r = run(json!({"kind": "dem", "phi": 0.45,
            "protocol": {"preshear": {"strain": 1.0}, "theta_deg": [0], "strain": 0.3},
            "dem": {"n": 60, "seed": seed, "replicas": REPLICAS}}));
        let errors = r.summary.as_ref().unwrap().feature_errors.as_ref().unwrap();
        assert_eq!((errors.method, errors.replicas), ("replicas", REPLICAS));
        let zero = angle(&r, 0.0);
        let read = REPLICAS - REPLICAS.div_ceil(3);
        consistent(
            &format!("seed {seed}: eta12_min_ratio at 0°"),
            zero.eta12_min_ratio.unwrap(),
            zero.eta12_min_ratio_err.unwrap(),
            1.0,
            t_quantile(read - 1),
        );
        consistent(
            &format!("seed {seed}: eta32_0_ratio at 0°"),
            zero.eta32_0_ratio.unwrap(),
            zero.eta32_0_ratio_err.unwrap(),
            0.0,
            t_quantile(REPLICAS - 1),
        );
    }
}

/// ±90° from the same 9 replicas (n = 60, φ = 0.5, preshear 0.5 strain, 0.08 after the turn)
/// are mirror images in expectation: η32 at the first usable strain has opposite signs, its
/// antisymmetric part (η32(+90°) − η32(−90°))/2 is resolved in the summary's own sense
/// (more than `RESOLUTION` = 2 errors; measured 2.6 and ≈ 6 for these seeds) and the
/// symmetric part (the sum) is consistent with 0 within the t quantile, each error from both
/// angles' as if they were independent; two seeds. (At φ = 0.45 and n = 60, η32 there is
/// ≈ 2 errors of 9 replicas: φ = 0.5 doubles the signal for the same noise.)
#[test]
fn plus_and_minus_theta_give_eta32_of_opposite_sign_within_the_errors() {
    let t = t_quantile(REPLICAS - 1);
    for seed in [3, 40] {
        let r = run(json!({"kind": "dem", "phi": 0.5,
            "protocol": {"preshear": {"strain": 0.5}, "theta_deg": [90, -90], "strain": 0.08},
            "dem": {"n": 60, "seed": seed, "replicas": REPLICAS}}));
        let (plus, minus) = (angle(&r, 90.0), angle(&r, -90.0));
        let (p, pe) = (plus.eta32_0_ratio.unwrap(), plus.eta32_0_ratio_err.unwrap());
        let (m, me) = (
            minus.eta32_0_ratio.unwrap(),
            minus.eta32_0_ratio_err.unwrap(),
        );
        let both = (pe * pe + me * me).sqrt();
        assert!(
            p > 0.0 && m < 0.0,
            "seed {seed}: {p} ± {pe} at +90°, {m} ± {me} at −90°"
        );
        assert!(
            (p - m) / 2.0 > simulated::RESOLUTION * both / 2.0,
            "seed {seed}: antisymmetric part {} ± {}",
            (p - m) / 2.0,
            both / 2.0
        );
        consistent(
            &format!("seed {seed}: eta32_0 at +90° plus at −90°"),
            p + m,
            both,
            0.0,
            t,
        );
    }
}

/// One replica's series at θ = 90° and its η12_SS, from a one-replica job of that seed.
fn replica(seed: u64) -> (ReplicaSeries, Vec<Point>) {
    let r = run(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.3}, "theta_deg": [90], "strain": 0.08},
        "dem": {"n": 60, "seed": seed}}));
    let points = r.angles[0].points.clone();
    (
        ReplicaSeries {
            eta12_ss: r.eta12_ss.unwrap(),
            tail_eta12: Vec::new(),
            tail_eta32: Vec::new(),
            eta12: vec![points.iter().map(|p| p.eta12).collect()],
            eta32: vec![points.iter().map(|p| p.eta32).collect()],
        },
        points,
    )
}

/// The features a two-replica job of these replicas reports: their mean points and the
/// replicas, as `dem::job` gives them to `analysis::simulated` (checked against a real
/// two-replica job below).
fn pair(a: &(ReplicaSeries, Vec<Point>), b: &(ReplicaSeries, Vec<Point>)) -> AngleFeatures {
    let points: Vec<Point> =
        a.1.iter()
            .zip(&b.1)
            .map(|(x, y)| Point {
                eta12: mean_and_standard_error(&[x.eta12, y.eta12]).0,
                eta32: mean_and_standard_error(&[x.eta32, y.eta32]).0,
                ..*x
            })
            .collect();
    let ss = mean_and_standard_error(&[a.0.eta12_ss, b.0.eta12_ss]).0;
    let ensemble = Ensemble {
        replicas: vec![a.0.clone(), b.0.clone()],
        output_every_strain: 0.01,
    };
    let s = simulated::summarize(&[(90.0, &points)], Some(ss), 0.02, &ensemble);
    s.angles[0].clone()
}

/// Calibration: 96 one-replica runs (seeds 1000…1095, n = 60, φ = 0.45, 0.3 strain of
/// preshear, 0.08 after a 90° turn) make 48 independent two-replica jobs. The RMS of the 48
/// reported errors of η12 and η32 at the first usable strain (over η12_SS) is compared with
/// the standard deviation of the 48 features: each is known to ±10 % (48 values; 48
/// one-degree-of-freedom variances), so their ratio to ±15 %, and it must lie within a
/// factor 1.5 (2.7 of those standard deviations). A real two-replica job of the first pair
/// gives the features the composition gives.
#[test]
fn reported_errors_agree_with_the_spread_over_independent_replicas() {
    let runs: Vec<(ReplicaSeries, Vec<Point>)> = (1000..1096).map(replica).collect();
    let jobs: Vec<AngleFeatures> = runs.chunks(2).map(|c| pair(&c[0], &c[1])).collect();
    let real = run(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.3}, "theta_deg": [90], "strain": 0.08},
        "dem": {"n": 60, "seed": 1000, "replicas": 2}}));
    let (f, g) = (&real.summary.as_ref().unwrap().angles[0], &jobs[0]);
    for (x, y) in [
        (f.eta32_0_ratio, g.eta32_0_ratio),
        (f.eta32_0_ratio_err, g.eta32_0_ratio_err),
        (f.eta12_0_ratio_err, g.eta12_0_ratio_err),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!((x - y).abs() <= 1e-9 * x.abs().max(1e-3), "{x} vs {y}");
    }
    let check = |name: &str, value: fn(&AngleFeatures) -> (f64, f64)| {
        let (values, errors): (Vec<f64>, Vec<f64>) = jobs.iter().map(value).unzip();
        let (_, se) = mean_and_standard_error(&values);
        let spread = se.unwrap() * (values.len() as f64).sqrt();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        let q = rms / spread;
        assert!(
            (1.0 / 1.5..=1.5).contains(&q),
            "{name}: reported {rms} against a spread of {spread} over {} jobs",
            jobs.len()
        );
    };
    check("eta32_0_ratio", |f| {
        (f.eta32_0_ratio.unwrap(), f.eta32_0_ratio_err.unwrap())
    });
    check("eta12_0_ratio", |f| {
        (f.eta12_0_ratio.unwrap(), f.eta12_0_ratio_err.unwrap())
    });
}
