//! The analysis on GW series: the parabola-refined minimum of a coarse series agrees with a
//! fine one, and the harmonics reproduce η32 at 0⁺ from the closed form's θ dependence.

use serde_json::json;

use shearlab::engine::{self, NullSink, Report};
use shearlab::job;

fn run(spec: serde_json::Value) -> Report {
    engine::run(&job::from_value(spec).unwrap(), &mut NullSink).unwrap()
}

#[test]
fn a_coarse_minimum_refined_by_a_parabola_matches_a_fine_series() {
    let spec = |points: u64| {
        json!({"kind": "gw", "phi": 0.45,
        "protocol": {"theta_deg": [90, 180], "strain": 2.0}, "output": {"points": points}})
    };
    let coarse = run(spec(40));
    let fine = run(spec(20000));
    for (c, f) in coarse
        .summary
        .as_ref()
        .unwrap()
        .angles
        .iter()
        .zip(&fine.summary.as_ref().unwrap().angles)
    {
        assert!(!c.min_at_boundary);
        let (gc, gf) = (c.gamma_min.unwrap(), f.gamma_min.unwrap());
        assert!(
            (gc - gf).abs() < 2e-3,
            "theta {}: {gc} vs {gf}",
            c.theta_deg
        );
        let (mc, mf) = (c.eta12_min_ratio.unwrap(), f.eta12_min_ratio.unwrap());
        assert!((mc - mf).abs() < 1e-5);
    }
    // Reversal lowers η12 more, and later, than a quarter turn.
    let a = &fine.summary.as_ref().unwrap().angles;
    assert!(a[1].eta12_min_ratio.unwrap() < a[0].eta12_min_ratio.unwrap());
    assert!(a[1].gamma_min.unwrap() > a[0].gamma_min.unwrap());
}

#[test]
fn harmonics_at_zero_plus_follow_the_closed_form_theta_dependence() {
    // At 0⁺, η32_H ∝ sin 2θ exactly; η32_C is not a pure two-harmonic function of θ (χ(ξ)
    // depends on θ), so fit only the hydrodynamic part through a full sweep and compare.
    let thetas: Vec<f64> = (-17..=18).map(|k| 10.0 * k as f64).collect();
    let r = run(json!({"kind": "gw", "phi": 0.5,
        "protocol": {"theta_deg": thetas, "strain": 1.0}, "output": {"points": 1}}));
    let angles: Vec<f64> = r.angles.iter().map(|a| a.theta_deg).collect();
    let h: Vec<f64> = r.angles.iter().map(|a| a.points[0].eta32_h).collect();
    let (a1, a2, rms) = shearlab::analysis::sine_harmonics(&angles, &h).unwrap();
    assert!(a1.abs() < 1e-13 && rms < 1e-13, "{a1} {rms}");
    let at40 = r
        .angles
        .iter()
        .find(|a| a.theta_deg == 40.0)
        .unwrap()
        .points[0]
        .eta32_h;
    assert!((a2 * (80.0f64).to_radians().sin() - at40).abs() < 1e-13);
    assert_eq!(r.summary.as_ref().unwrap().harmonics.len(), 2);
}

#[test]
fn a_run_asked_for_its_series_only_has_the_same_series_and_no_summary() {
    let job = job::from_value(json!({"kind": "gw", "phi": 0.5,
        "protocol": {"theta_deg": [0, 45, 90, 180], "strain": 2.0}, "output": {"points": 200}}))
    .unwrap();
    let never = std::sync::atomic::AtomicBool::new(false);
    let resume = std::collections::HashMap::new();
    let all = engine::run_needing(
        &job,
        &mut NullSink,
        &resume,
        &never,
        engine::Needs::EVERYTHING,
    )
    .unwrap();
    let series =
        engine::run_needing(&job, &mut NullSink, &resume, &never, engine::Needs::SERIES).unwrap();
    assert!(all.summary.is_some());
    assert!(series.summary.is_none());
    assert_eq!(all.angles.len(), series.angles.len());
    for (a, b) in all.angles.iter().zip(&series.angles) {
        assert_eq!(a.theta_deg, b.theta_deg);
        assert_eq!(a.points, b.points, "theta {}", a.theta_deg);
    }
    assert_eq!(all.eta12_ss, series.eta12_ss);
}
