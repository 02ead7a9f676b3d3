//! Flow programs on the DEM (docs/programs.md): a one-segment program is the θ job it
//! spells, a turn whose ends are equal is a shear, segments follow one another from the state
//! the one before left, force control holds the traction where the program puts it, and the
//! mirror rule derives a mirrored program as the mirrored packing's run gives it.

use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report};
use shearlab::job;
use shearlab::series::Point;

fn dem(programs: Value, extra: Value) -> Value {
    let mut spec = json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.04}, "programs": programs},
        "dem": {"n": 60, "seed": 5}});
    if let Value::Object(m) = extra {
        for (k, v) in m {
            match (spec.get_mut(&k), v) {
                (Some(Value::Object(old)), Value::Object(new)) => old.extend(new),
                (_, v) => spec[k] = v,
            }
        }
    }
    spec
}

fn run(spec: Value) -> Report {
    engine::run(&job::from_value(spec).unwrap(), &mut NullSink).unwrap()
}

/// Everything a point carries, bit for bit, but its place in a program.
fn values(p: &Point) -> (u64, u64, Vec<u64>) {
    let v = [
        p.eta12, p.eta32, p.eta12_h, p.eta12_c, p.eta32_h, p.eta32_c, p.xi,
    ];
    (
        p.strain.to_bits(),
        p.theta_deg.to_bits(),
        v.iter().chain(&p.fabric).map(|x| x.to_bits()).collect(),
    )
}

#[test]
fn a_one_segment_program_is_the_theta_job_it_spells() {
    let theta = run(json!({"kind": "dem", "phi": 0.45,
        "protocol": {"preshear": {"strain": 0.04}, "theta_deg": [90], "strain": 0.02},
        "dem": {"n": 60, "seed": 5}}));
    let program = run(dem(
        json!([{"segments": [{"shear": {"direction_deg": 90, "strain": 0.02}}]}]),
        json!({}),
    ));
    assert!(program.angles.is_empty());
    let (a, b) = (&theta.angles[0].points, &program.programs[0].points);
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        assert_eq!(values(p), values(q));
        let at = q.program.expect("a program point");
        assert_eq!((at.program, at.segment), (0, 0));
        assert_eq!(at.segment_strain, q.strain);
        assert_eq!(at.direction_deg, Some(90.0));
    }
    assert_eq!(theta.eta12_ss, program.eta12_ss);
}

#[test]
fn a_turn_whose_ends_are_equal_is_a_shear_and_segments_chain() {
    let r = run(dem(
        json!([
            {"segments": [{"shear": {"direction_deg": 30, "strain": 0.02}},
                          {"shear": {"direction_deg": 120, "strain": 0.02}}]},
            {"segments": [{"turn": {"from_deg": 30, "to_deg": 30, "strain": 0.02}},
                          {"shear": {"direction_deg": 120, "strain": 0.02}}]},
            {"segments": [{"shear": {"direction_deg": 30, "strain": 0.04}}]},
        ]),
        json!({}),
    ));
    let (shear, turn, long) = (
        &r.programs[0].points,
        &r.programs[1].points,
        &r.programs[2].points,
    );
    // Outputs every 0.01 of each segment, 0⁺ included: 3 + 3.
    assert_eq!(shear.len(), 6);
    for (p, q) in shear.iter().zip(turn) {
        assert_eq!(values(p), values(q));
    }
    // The first segment of the two-segment program is the one-segment program's start,
    // bit for bit (the same state, the same control).
    for (p, q) in shear[..3].iter().zip(&long[..3]) {
        assert_eq!(values(p), values(q));
    }
    // The second segment starts from the state the first left: its 0⁺ has the fabric of
    // the first segment's end (seen in the new direction's frame), at the same strain.
    let (end, next) = (&shear[2], &shear[3]);
    assert_eq!(end.strain, next.strain);
    let at = next.program.unwrap();
    assert_eq!(
        (at.segment, at.segment_strain, at.direction_deg),
        (1, 0.0, Some(120.0))
    );
    // a22 is the gradient component: frame independent.
    assert!((end.fabric[1] - next.fabric[1]).abs() < 1e-12);
    // Trace of the fabric, frame independent.
    let tr = |p: &Point| p.fabric[0] + p.fabric[1] + p.fabric[2];
    assert!((tr(end) - tr(next)).abs() < 1e-12);
    // The sudden turn by 90° changes the stress.
    assert_ne!(end.eta12, next.eta12);
}

#[test]
fn a_turning_plate_reports_its_direction_along_the_path() {
    let r = run(dem(
        json!([{"segments": [{"turn": {"from_deg": 0, "to_deg": 90, "strain": 0.04}}]}]),
        json!({}),
    ));
    for p in &r.programs[0].points {
        let at = p.program.unwrap();
        let expected = 90.0 * at.segment_strain / 0.04;
        let psi = at.direction_deg.unwrap();
        assert!((psi - expected).abs() < 1e-9, "{psi} vs {expected}");
        assert_eq!(p.theta_deg, psi);
    }
}

#[test]
fn force_control_holds_the_traction_along_the_force() {
    // Two replicas, so that ψ is a mean with an error.
    let r = run(dem(
        json!([{"label": "force at 50°", "segments": [
            {"force": {"direction_deg": 50, "strain": 0.03}}]}]),
        json!({"dem": {"replicas": 2}}),
    ));
    let points = &r.programs[0].points;
    assert_eq!(points.len(), 4);
    for p in points {
        let at = p.program.unwrap();
        let psi = at.direction_deg.unwrap();
        assert!(psi.is_finite() && (psi - 50.0).abs() < 90.0, "ψ = {psi}");
        // Each replica's traction is along the force, so the traction's component along
        // e3'(d) vanishes for each: with η in the velocity's frame, that is
        // η12 sin(d − ψ) + η32 cos(d − ψ) = 0 for each replica. The point is their mean
        // over replicas with different ψ, so it holds only to the spread of ψ; with one
        // replica it holds to rounding (the next test).
        assert!(p.eta12 > 0.0);
    }
    let summary = r.program_summary.as_ref().expect("program features");
    let json = serde_json::to_value(summary).unwrap();
    assert!(json[0]["segments"][0]["force"].is_object(), "{json}");
}

#[test]
fn with_one_replica_the_sideways_traction_vanishes_at_every_output() {
    let r = run(dem(
        json!([
            {"segments": [{"shear": {"direction_deg": 0, "strain": 0.02}},
                          {"force": {"direction_deg": -70, "strain": 0.02}}]},
        ]),
        json!({}),
    ));
    for p in &r.programs[0].points[3..] {
        let at = p.program.unwrap();
        assert_eq!(at.segment, 1);
        let psi = at.direction_deg.unwrap();
        let delta = (-70.0 - psi).to_radians();
        let sideways = p.eta12 * delta.sin() + p.eta32 * delta.cos();
        // To the linear solves' accuracy: PCG to its step tolerance 10 disp_max² = 1e-5
        // (relative residual) in each of force control's three solves.
        let size = p.eta12.hypot(p.eta32);
        assert!(
            sideways.abs() < 1e-4 * size,
            "sideways {sideways} at ψ = {psi} for a traction of {size}"
        );
        // Along the force the traction pushes the plate forward.
        assert!(p.eta12 * delta.cos() - p.eta32 * delta.sin() > 0.0);
    }
}

#[test]
fn the_mirror_rule_derives_a_mirrored_program() {
    let programs = json!([
        {"segments": [{"shear": {"direction_deg": 40, "strain": 0.02}},
                      {"force": {"direction_deg": 100, "strain": 0.02}}]},
        {"segments": [{"shear": {"direction_deg": -40, "strain": 0.02}},
                      {"force": {"direction_deg": -100, "strain": 0.02}}]},
    ]);
    let derived = run(dem(programs.clone(), json!({})));
    let reused = serde_json::to_value(&derived.accuracy).unwrap();
    assert_eq!(
        reused["reused"]["mirrored_programs"],
        json!([{"program": 1, "from_program": 0}]),
        "{reused}"
    );
    assert_eq!(reused["reused"]["tracks_derived"], json!(1));
    let (a, b) = (&derived.programs[0].points, &derived.programs[1].points);
    for (p, q) in a.iter().zip(b) {
        let (pa, qa) = (p.program.unwrap(), q.program.unwrap());
        assert_eq!(qa.direction_deg.unwrap(), -pa.direction_deg.unwrap());
        assert_eq!(q.eta32, -p.eta32);
        assert_eq!(q.eta12, p.eta12);
        assert_eq!((qa.program, qa.segment), (1, pa.segment));
    }
}

#[test]
fn dem_programs_are_refused_where_the_dem_cannot_run_them() {
    let err = job::from_value(dem(
        json!([{"segments": [{"flow": {"velocity_gradient":
            [[0, 1, 0], [0, 0, 0], [0, 0, 0]], "strain": 1}}]}]),
        json!({}),
    ))
    .expect_err("refused");
    assert!(
        err.errors()
            .iter()
            .any(|e| e.path == "protocol.programs[0].segments[0].flow"
                && e.message.contains("boundary conditions")),
        "{err}"
    );
    let mut with_theta = dem(
        json!([{"segments": [{"shear": {"direction_deg": 0, "strain": 0.02}}]}]),
        json!({}),
    );
    with_theta["protocol"]["theta_deg"] = json!([0]);
    assert!(job::from_value(with_theta).is_err());
}

/// Every sample and checkpoint of one track.
#[derive(Default)]
struct Kept {
    samples: Vec<shearlab::dem::job::Sample>,
    checkpoints: Vec<Vec<u8>>,
}

impl shearlab::dem::job::TrackSink for Kept {
    fn sample(&mut self, _index: usize, sample: shearlab::dem::job::Sample) {
        self.samples.push(sample);
    }
    fn overlap(&mut self, _overlap: f64) {}
    fn checkpoint(&mut self, _strain: f64, data: Vec<u8>) {
        self.checkpoints.push(data);
    }
}

#[test]
fn a_program_branch_restored_inside_a_segment_goes_on_with_the_same_bits() {
    use shearlab::dem::job::{Start, TrackContext, run_track};
    use shearlab::job::plan::{Plan, Track};
    use std::sync::atomic::AtomicBool;

    // A checkpoint at every output: restore inside the turn and inside force control.
    let job = job::from_value(dem(
        json!([{"segments": [
            {"turn": {"from_deg": 10, "to_deg": 70, "strain": 0.03}},
            {"force": {"direction_deg": 160, "strain": 0.03}}]}]),
        json!({"dem": {"checkpoint_every_strain": 0.01}}),
    ))
    .unwrap();
    let Plan::Dem(plan) = job.plan() else {
        panic!("a DEM plan")
    };
    let context = TrackContext::new(plan, job.hash()).unwrap();
    let go = AtomicBool::new(false);
    let mut pre = Kept::default();
    let end = run_track(
        &context,
        Track::Preshear { replica: 0 },
        Start::Packing,
        None,
        &mut pre,
        &go,
    )
    .unwrap()
    .unwrap();
    let branch = Track::Branch {
        replica: 0,
        angle: 0,
    };
    let mut whole = Kept::default();
    run_track(
        &context,
        branch,
        Start::Presheared(&end.state),
        None,
        &mut whole,
        &go,
    )
    .unwrap()
    .unwrap();
    assert_eq!(whole.samples.len(), 8);
    // Checkpoint k is taken after output k: 1 and 2 are inside the turn, 5 and 6 inside
    // force control (4 is its 0⁺).
    for k in [1, 2, 5, 6] {
        let mut resumed = Kept::default();
        let end = run_track(
            &context,
            branch,
            Start::Presheared(&end.state),
            Some(&whole.checkpoints[k]),
            &mut resumed,
            &go,
        )
        .unwrap()
        .unwrap();
        assert!(end.resumed);
        let bits = |s: &[shearlab::dem::job::Sample]| -> Vec<Vec<u64>> {
            s.iter()
                .map(|x| {
                    [x.eta12, x.eta32, x.eta12_c, x.xi, x.direction_deg]
                        .iter()
                        .chain(&x.fabric)
                        .map(|v| v.to_bits())
                        .collect()
                })
                .collect()
        };
        assert_eq!(
            bits(&resumed.samples),
            bits(&whole.samples),
            "from checkpoint {k}"
        );
    }
}

#[test]
fn pushed_sideways_after_a_dense_preshear_the_plate_turns_to_larger_angles() {
    // φ = 0.56 (the paper's 0.55–0.57): after the steady preshear along 0, the force is
    // turned to 90°. The contacts still carry the preshear's stress along the old direction;
    // to hold the traction along the force the plate must move against it, so its velocity
    // turns beyond the force: ψ − d > 0 at 0⁺, in every replica, as the paper reports for
    // these φ. Its mirror image (d = −90°) turns the other way.
    let r = run(json!({"kind": "dem", "phi": 0.56,
        "protocol": {"preshear": {"strain": 0.5}, "mirror": false, "programs": [
            {"segments": [{"force": {"direction_deg": 90, "strain": 0.02}}]},
            {"segments": [{"force": {"direction_deg": -90, "strain": 0.02}}]}]},
        "dem": {"n": 100, "seed": 7, "replicas": 2, "output_every_strain": 0.01}}));
    let summary = serde_json::to_value(r.program_summary.as_ref().unwrap()).unwrap();
    let deviation = |k: usize| summary[k]["segments"][0]["force"]["deviation_0_deg"].as_f64();
    let (up, down) = (deviation(0).unwrap(), deviation(1).unwrap());
    assert!(up > 1.0, "ψ − d at 0⁺ = {up}° for d = 90°");
    assert!(down < -1.0, "ψ − d at 0⁺ = {down}° for d = −90°");
    for p in &r.programs[0].points {
        let psi = p.program.unwrap().direction_deg.unwrap();
        assert!(psi > 90.0, "ψ = {psi} at {}", p.strain);
    }
}
