//! Computing only what a question needs (issue 19, `job::reuse`): angles derived by the
//! mirror symmetry, and preshear states reused across jobs (`accuracy.reused`).

mod common;

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report};
use shearlab::job;

fn run(spec: Value) -> Report {
    engine::run(&job::from_value(spec).unwrap(), &mut NullSink).unwrap()
}

fn gw(method: &str, mirror: bool) -> Value {
    json!({"kind": "gw", "phi": 0.55, "gw": {"method": method},
        "protocol": {"theta_deg": [30, -30, -90, 90], "strain": 3, "mirror": mirror},
        "output": {"points": 60}})
}

fn reused(r: &Report) -> Value {
    serde_json::to_value(&r.accuracy).unwrap()["reused"].clone()
}

#[test]
fn a_gw_job_with_mirrored_angles_is_the_full_computation_bit_for_bit() {
    for method in ["exact", "adaptive"] {
        let derived = run(gw(method, true));
        let full = run(gw(method, false));
        assert_eq!(derived.angles.len(), 4);
        for (d, f) in derived.angles.iter().zip(&full.angles) {
            assert_eq!(d.theta_deg, f.theta_deg);
            assert_eq!(d.points.len(), f.points.len());
            // Point's PartialEq compares every f64 exactly; bits make -0 vs 0 count too.
            for (a, b) in d.points.iter().zip(&f.points) {
                assert_eq!(a, b, "{method} θ = {}", d.theta_deg);
                assert_eq!(a.eta32.to_bits(), b.eta32.to_bits());
                assert_eq!(a.fabric.map(f64::to_bits), b.fabric.map(f64::to_bits));
            }
        }
        // The mirror symmetry is real, not an artefact: η32 is odd and far from zero.
        let at = |t: f64| derived.angles.iter().find(|a| a.theta_deg == t).unwrap();
        let (p, m) = (at(30.0).points[5], at(-30.0).points[5]);
        assert!(p.eta32.abs() > 0.1 && m.eta32 == -p.eta32 && m.eta12 == p.eta12);
        assert_eq!(derived.summary, full.summary);
        // Half the angles computed, and the report says which were derived from which.
        let r = reused(&derived);
        assert_eq!(r["mirror"], true);
        assert_eq!((&r["tracks_simulated"], &r["tracks_derived"]), (&json!(2), &json!(2)));
        assert_eq!(
            r["mirrored_angles"],
            json!([{"theta_deg": -30.0, "from_theta_deg": 30.0},
                   {"theta_deg": -90.0, "from_theta_deg": 90.0}])
        );
        let r = reused(&full);
        assert_eq!((&r["tracks_simulated"], &r["tracks_derived"]), (&json!(4), &json!(0)));
        if method == "adaptive" {
            // The adaptive integrator took steps for half the angles only.
            let steps = |r: &Report| r.accuracy.gw().unwrap().adaptive_steps.unwrap();
            assert!(steps(&derived) * 2 <= steps(&full) + 2, "{} vs {}", steps(&derived), steps(&full));
        }
    }
}

#[test]
fn the_mirror_rule_is_in_the_schema() {
    // `true` is the default and canonical form (absent: the hash of existing jobs stays).
    let on = job::from_value(gw("exact", true)).unwrap();
    let mut absent = gw("exact", true);
    absent["protocol"].as_object_mut().unwrap().remove("mirror");
    assert_eq!(on.hash(), job::from_value(absent).unwrap().hash());
    assert!(on.spec().protocol.mirror.is_none());
    let off = job::from_value(gw("exact", false)).unwrap();
    assert_ne!(on.hash(), off.hash());
    // ±180 is one rotation and 0 the preshear continued: never derived.
    let mut s = gw("exact", true);
    s["protocol"]["theta_deg"] = json!([180, -180, 0, 45]);
    let r = run(s);
    assert_eq!(reused(&r)["tracks_derived"], 0);
    // An experiment has nothing to mirror: the field is refused by name.
    let e = job::from_value(json!({"kind": "experiment", "phi": 0.5,
        "protocol": {"preshear": {"strain": 5}, "theta_deg": [90], "strain": 1, "rate": 1,
                     "mirror": false},
        "instrument": {"plate_area_m2": 1e-3, "gap_m": 1e-3},
        "sample": {"eta0_pa_s": 1.0}}))
    .expect_err("refused");
    assert!(
        e.errors().iter().any(|f| f.path == "protocol.mirror"),
        "{e}"
    );
}
