//! GW flow programs (`protocol.programs`) against independent truth: a fixed-step RK4 solve
//! of the fabric equation in the lab frame, written here (the velocity gradient of each
//! segment built from its direction, force control from the lab-frame traction σ·e2 solved by
//! bisection), the θ job a one-segment program spells, exact compositions of turns, the
//! mirror symmetry and the steady state under force control.

use nalgebra::Matrix3;
use serde_json::{Value, json};

use shearlab::engine::{self, NullSink, Report};
use shearlab::job::{self, GwParams, JobError};
use shearlab::model::gw::GwModel;
use shearlab::model::tensor::StrainRate;
use shearlab::series::Point;

fn run(spec: Value) -> Report {
    let job = job::from_value(spec).expect("valid job");
    engine::run(&job, &mut NullSink).expect("engine runs")
}

fn programs_job(phi: f64, programs: Value, output: Value) -> Value {
    json!({"kind": "gw", "phi": phi,
           "protocol": {"preshear": "steady", "programs": programs},
           "output": output})
}

/// The velocity gradient of shear along direction ψ (degrees): L = u e2ᵀ, u = cos ψ e1 − sin ψ e3.
fn shear_gradient(psi_deg: f64) -> Matrix3<f64> {
    let (s, c) = psi_deg.to_radians().sin_cos();
    let mut l = Matrix3::zeros();
    l[(0, 1)] = c;
    l[(2, 1)] = -s;
    l
}

/// A fixed-step RK4 solve of dA/dγ = F(A, L(γ, A)) in the lab frame from `a0`, returning the
/// fabric at each of `at` (which must be multiples of the step).
fn rk4(
    model: &GwModel,
    a0: Matrix3<f64>,
    strain: f64,
    steps: usize,
    flow: &dyn Fn(f64, &Matrix3<f64>) -> Matrix3<f64>,
) -> Vec<Matrix3<f64>> {
    let h = strain / steps as f64;
    let f = |g: f64, a: &Matrix3<f64>| {
        let rate = StrainRate::from_gradient(flow(g, a));
        model.fabric_rate(a, &rate)
    };
    let mut a = a0;
    let mut out = vec![a];
    for k in 0..steps {
        let g = k as f64 * h;
        let k1 = f(g, &a);
        let k2 = f(g + h / 2.0, &(a + k1 * (h / 2.0)));
        let k3 = f(g + h / 2.0, &(a + k2 * (h / 2.0)));
        let k4 = f(g + h, &(a + k3 * h));
        a += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        out.push(a);
    }
    out
}

/// η12 and η32 of lab fabric `a` under shear along ψ, from the lab-frame stress σ·e2
/// projected on u(ψ) and e3'(ψ) (not from the engine's rotated viscosities).
fn lab_viscosities(model: &GwModel, a: &Matrix3<f64>, psi_deg: f64) -> (f64, f64) {
    let rate = StrainRate::from_gradient(shear_gradient(psi_deg));
    let st = model.stress(a, &rate).expect("not jammed");
    let sigma = st.hydrodynamic + st.contact;
    let (s, c) = psi_deg.to_radians().sin_cos();
    let t = (sigma[(0, 1)], sigma[(2, 1)]);
    // u = (cos ψ, −sin ψ) and e3' = (sin ψ, cos ψ) in (e1, e3) components.
    (t.0 * c - t.1 * s, t.0 * s + t.1 * c)
}

fn steady(model: &GwModel) -> Matrix3<f64> {
    model.steady_shear_fabric_closed_form()
}

fn model(phi: f64) -> GwModel {
    GwModel::new(phi, GwParams::default()).unwrap()
}

fn program_points(r: &Report, k: usize) -> &[Point] {
    &r.programs[k].points
}

fn at(p: &Point) -> shearlab::series::ProgramAt {
    p.program.expect("a program point")
}

#[test]
fn a_one_segment_program_is_the_theta_job_it_spells() {
    let thetas = [0.0, 30.0, 90.0, 150.0, -60.0, 180.0];
    let theta = run(json!({"kind": "gw", "phi": 0.5,
        "protocol": {"theta_deg": thetas, "strain": 5.0}, "output": {"points": 40}}));
    let programs: Vec<Value> = thetas
        .iter()
        .map(|t| json!({"segments": [{"shear": {"direction_deg": t, "strain": 5.0}}]}))
        .collect();
    let prog = run(programs_job(0.5, json!(programs), json!({"points": 40})));
    assert_eq!(prog.eta12_ss, theta.eta12_ss);
    for (k, angle) in theta.angles.iter().enumerate() {
        let points = program_points(&prog, k);
        assert_eq!(points.len(), angle.points.len());
        for (p, q) in points.iter().zip(&angle.points) {
            assert_eq!(p.strain, q.strain);
            assert_eq!(at(p).segment_strain, q.strain);
            assert_eq!(at(p).direction_deg, Some(angle.theta_deg));
            assert_eq!(at(p).program as usize, k);
            let scale = q.eta12.abs();
            for (x, y) in [(p.eta12, q.eta12), (p.eta32, q.eta32), (p.xi, q.xi)] {
                assert!(
                    (x - y).abs() <= 1e-13 * scale,
                    "θ {}: {x} vs {y}",
                    angle.theta_deg
                );
            }
            for (x, y) in p.fabric.iter().zip(&q.fabric) {
                assert!(
                    (x - y).abs() <= 1e-15,
                    "θ {}: fabric {x} vs {y}",
                    angle.theta_deg
                );
            }
        }
    }
}

#[test]
fn two_shear_segments_follow_the_lab_frame_rk4_solution() {
    let phi = 0.52;
    let m = model(phi);
    let r = run(programs_job(
        phi,
        json!([{"label": "two quarter turns", "segments": [
            {"shear": {"direction_deg": 90, "strain": 0.5}},
            {"shear": {"direction_deg": 180, "strain": 1.0}}]}]),
        json!({"points": 10}),
    ));
    // RK4 segment by segment in steps of 1e-3 (each output strain is a step boundary).
    let first = rk4(&m, steady(&m), 0.5, 500, &|_, _| shear_gradient(90.0));
    let second = rk4(&m, first[500], 1.0, 1000, &|_, _| shear_gradient(180.0));
    let points = program_points(&r, 0);
    // Each segment reports its 0⁺ and 10 points.
    assert_eq!(points.len(), 22);
    for p in points {
        let a = at(p);
        let psi = if a.segment == 0 { 90.0 } else { 180.0 };
        assert_eq!(a.direction_deg, Some(psi));
        let k = (a.segment_strain * 1000.0).round() as usize;
        let truth = if a.segment == 0 {
            &first[k]
        } else {
            &second[k]
        };
        let (eta12, eta32) = lab_viscosities(&m, truth, psi);
        assert!((p.eta12 - eta12).abs() < 1e-9 * eta12, "{p:?} vs {eta12}");
        assert!((p.eta32 - eta32).abs() < 1e-9 * eta12, "{p:?} vs {eta32}");
    }
    // η12 jumps down at each direction change and η32 is not zero there.
    let zero_plus: Vec<&Point> = points
        .iter()
        .filter(|p| at(p).segment_strain == 0.0)
        .collect();
    assert!(zero_plus[0].eta12 < r.eta12_ss.unwrap());
    assert!(zero_plus[1].eta32.abs() > 1e-3);
}

#[test]
fn a_circle_of_the_plate_follows_the_lab_frame_rk4_solution() {
    let phi = 0.55;
    let m = model(phi);
    let two_pi = std::f64::consts::TAU;
    let r = run(programs_job(
        phi,
        json!([{"label": "a circle", "segments": [
            {"turn": {"from_deg": 0, "to_deg": 360, "strain": two_pi}}]}]),
        json!({"points": 8}),
    ));
    let steps = 8000;
    let truth = rk4(&m, steady(&m), two_pi, steps, &|g, _| {
        shear_gradient(360.0 * g / two_pi)
    });
    let points = program_points(&r, 0);
    assert_eq!(points.len(), 9);
    for (k, p) in points.iter().enumerate() {
        let psi = 45.0 * k as f64;
        let direction = at(p).direction_deg.unwrap();
        assert!((direction - psi).abs() < 1e-12, "{direction} vs {psi}");
        let (eta12, eta32) = lab_viscosities(&m, &truth[k * steps / 8], psi);
        assert!(
            (p.eta12 - eta12).abs() < 1e-9 * eta12,
            "k {k}: {} vs {eta12}",
            p.eta12
        );
        assert!(
            (p.eta32 - eta32).abs() < 1e-9 * eta12,
            "k {k}: {} vs {eta32}",
            p.eta32
        );
    }
    // A continuous turn is not a sudden one: η32 at 0⁺ is the steady state's, zero.
    assert!(points[0].eta32.abs() < 1e-14);
}

#[test]
fn two_turns_at_one_rate_compose_into_one_turn_and_a_vanishing_turn_is_a_jump() {
    let phi = 0.5;
    let end = |r: &Report| *program_points(r, 0).last().unwrap();
    let two = run(programs_job(
        phi,
        json!([{"segments": [
            {"turn": {"from_deg": 0, "to_deg": 90, "strain": 1.0}},
            {"turn": {"from_deg": 90, "to_deg": 180, "strain": 1.0}}]}]),
        json!({"points": 4}),
    ));
    let one = run(programs_job(
        phi,
        json!([{"segments": [{"turn": {"from_deg": 0, "to_deg": 180, "strain": 2.0}}]}]),
        json!({"points": 8}),
    ));
    let (a, b) = (end(&two), end(&one));
    assert_eq!(a.strain, 2.0);
    assert!((a.eta12 - b.eta12).abs() < 1e-12 * b.eta12);
    assert!((a.eta32 - b.eta32).abs() < 1e-12 * b.eta12);
    // A first turn of 90° over a vanishing strain ε is a sudden 90° turn: the difference to
    // the program without it shrinks in proportion to ε.
    let jump = run(programs_job(
        phi,
        json!([{"segments": [{"turn": {"from_deg": 90, "to_deg": 180, "strain": 1.0}}]}]),
        json!({"points": 4}),
    ));
    let target = end(&jump);
    let gap = |eps: f64| {
        let r = run(programs_job(
            phi,
            json!([{"segments": [
                {"turn": {"from_deg": 0, "to_deg": 90, "strain": eps}},
                {"turn": {"from_deg": 90, "to_deg": 180, "strain": 1.0}}]}]),
            json!({"points": 4}),
        ));
        (end(&r).eta12 - target.eta12).abs()
    };
    let (g3, g5) = (gap(1e-3), gap(1e-5));
    assert!(g3 > 0.0 && g5 < 2e-2 * g3, "{g3} {g5}");
}

#[test]
fn a_turn_whose_ends_are_equal_is_a_shear() {
    let r = run(programs_job(
        0.55,
        json!([
            {"segments": [{"turn": {"from_deg": 40, "to_deg": 40, "strain": 3.0}}]},
            {"segments": [{"shear": {"direction_deg": 40, "strain": 3.0}}]}]),
        json!({"points": 30}),
    ));
    for (p, q) in program_points(&r, 0).iter().zip(program_points(&r, 1)) {
        assert!((p.eta12 - q.eta12).abs() <= 1e-13 * q.eta12);
        assert!((p.eta32 - q.eta32).abs() <= 1e-13 * q.eta12);
        assert_eq!(at(p).direction_deg, Some(40.0));
    }
}

#[test]
fn force_along_the_preshear_stays_steady() {
    let r = run(programs_job(
        0.55,
        json!([{"segments": [{"force": {"direction_deg": 0, "strain": 3.0}}]}]),
        json!({"points": 30}),
    ));
    let ss = r.eta12_ss.unwrap();
    for p in program_points(&r, 0) {
        let psi = at(p).direction_deg.unwrap();
        assert!(psi.abs() < 1e-10, "ψ = {psi}");
        assert!((p.eta12 - ss).abs() < 1e-10 * ss);
        assert!(p.eta32.abs() < 1e-10 * ss);
    }
}

/// ψ for lab fabric `a` under force along d, by bisection on the lab-frame traction's
/// component along e3'(d) (positive at d − 90°, negative at d + 90°).
fn force_direction(m: &GwModel, a: &Matrix3<f64>, d: f64) -> f64 {
    let sideways = |psi: f64| {
        let (eta12, eta32) = lab_viscosities(m, a, psi);
        let (s, c) = (d - psi).to_radians().sin_cos();
        eta12 * s + eta32 * c
    };
    let (mut lo, mut hi) = (d - 89.0, d + 89.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if sideways(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn force_control_follows_an_rk4_solve_of_the_traction_condition() {
    for phi in [0.45, 0.56] {
        let m = model(phi);
        let d = 30.0;
        let r = run(programs_job(
            phi,
            json!([{"label": "force at 30°", "segments": [
                {"force": {"direction_deg": d, "strain": 2.0}}]}]),
            json!({"points": 8}),
        ));
        let steps = 2000;
        let truth = rk4(&m, steady(&m), 2.0, steps, &|_, a| {
            shear_gradient(force_direction(&m, a, d))
        });
        let points = program_points(&r, 0);
        assert_eq!(points.len(), 9);
        for (k, p) in points.iter().enumerate() {
            let a = &truth[k * steps / 8];
            let psi = force_direction(&m, a, d);
            let got = at(p).direction_deg.unwrap();
            assert!((got - psi).abs() < 1e-6, "φ {phi} k {k}: ψ {got} vs {psi}");
            let (eta12, _) = lab_viscosities(&m, a, psi);
            assert!((p.eta12 - eta12).abs() < 1e-7 * eta12, "φ {phi} k {k}");
            // The traction is along the force: the sideways traction vanishes.
            let (s, c) = (d - got).to_radians().sin_cos();
            assert!((p.eta12 * s + p.eta32 * c).abs() < 1e-9 * p.eta12);
        }
        // After the sudden change of the force's direction the velocity lags behind the
        // force, and relaxes towards it as the fabric turns (steady shear has η32 = 0).
        let first = at(&points[0]).direction_deg.unwrap() - d;
        let last = at(points.last().unwrap()).direction_deg.unwrap() - d;
        assert!(first.abs() > 1e-3, "φ {phi}: ψ − d = {first}");
        assert!(last.abs() < first.abs(), "φ {phi}: {first} → {last}");
        let f = r.program_summary.as_ref().unwrap()[0].segments[0]
            .force
            .expect("force features");
        assert_eq!(f.deviation_0_deg, first);
        assert!(f.max_deviation_deg.abs() >= first.abs());
    }
}

#[test]
fn mirrored_programs_give_mirrored_series() {
    let path = |s: f64| {
        json!({"segments": [
            {"turn": {"from_deg": 0, "to_deg": s * 120.0, "strain": 1.5}},
            {"shear": {"direction_deg": s * 45.0, "strain": 0.7}},
            {"force": {"direction_deg": s * 100.0, "strain": 1.0}}]})
    };
    // Both solved (the mirror rule off), so the symmetry is the physics', not the rule's.
    let mut spec = programs_job(0.54, json!([path(1.0), path(-1.0)]), json!({"points": 12}));
    spec["protocol"]["mirror"] = json!(false);
    let r = run(spec);
    let reused = r.accuracy.gw().unwrap().reused.as_ref().unwrap();
    assert!(reused.mirrored_programs.is_empty());
    let (a, b) = (program_points(&r, 0), program_points(&r, 1));
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        let (pd, qd) = (at(p).direction_deg.unwrap(), at(q).direction_deg.unwrap());
        assert!((pd + qd).abs() < 1e-9, "ψ {pd} vs {qd}");
        assert!((p.eta12 - q.eta12).abs() < 1e-9 * p.eta12);
        assert!((p.eta32 + q.eta32).abs() < 1e-9 * p.eta12);
    }
}

#[test]
fn the_mirror_rule_derives_a_mirrored_program_as_the_solve_gives_it() {
    let path = |s: f64| {
        json!({"segments": [
            {"shear": {"direction_deg": s * 60.0, "strain": 1.0}},
            {"force": {"direction_deg": s * 150.0, "strain": 1.0}},
            {"flow": {"velocity_gradient": [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, s * 0.5, 0.0]],
                      "strain": 0.5}}]})
    };
    let programs = json!([path(1.0), path(-1.0), path(1.0)]);
    let derived = run(programs_job(0.5, programs.clone(), json!({"points": 6})));
    let mut spec = programs_job(0.5, programs, json!({"points": 6}));
    spec["protocol"]["mirror"] = json!(false);
    let solved = run(spec);
    let reused = derived.accuracy.gw().unwrap().reused.as_ref().unwrap();
    assert_eq!(reused.mirrored_programs.len(), 1);
    assert_eq!(
        (
            reused.mirrored_programs[0].program,
            reused.mirrored_programs[0].from_program
        ),
        (1, 0)
    );
    for k in 0..3 {
        let (a, b) = (program_points(&derived, k), program_points(&solved, k));
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(b) {
            assert_eq!(at(p).program as usize, k);
            assert_eq!(p.seq, q.seq);
            let scale = q.eta12.abs().max(1.0);
            assert!(
                (p.eta32 - q.eta32).abs() < 1e-8 * scale,
                "program {k}: {p:?} {q:?}"
            );
            let (pd, qd) = (at(p).direction_deg, at(q).direction_deg);
            assert_eq!(pd.is_some(), qd.is_some());
            if let (Some(x), Some(y)) = (pd, qd) {
                assert!((x - y).abs() < 1e-8);
            }
            if let (Some(x), Some(y)) = (at(p).stress, at(q).stress) {
                for (u, v) in x.iter().zip(y) {
                    assert!((u - v).abs() < 1e-8 * scale);
                }
            }
        }
    }
}

#[test]
fn the_adaptive_method_agrees_with_the_exact_segments() {
    let programs = json!([{"segments": [
        {"shear": {"direction_deg": 135, "strain": 0.8}},
        {"turn": {"from_deg": 135, "to_deg": -45, "strain": 2.0}},
        {"flow": {"velocity_gradient": [[0.5, 1.0, 0.0], [0.0, -0.25, 0.0], [0.0, 0.3, -0.25]],
                  "strain": 0.6}}]}]);
    let exact = run(programs_job(0.53, programs.clone(), json!({"points": 10})));
    let mut spec = programs_job(0.53, programs, json!({"points": 10}));
    spec["gw"] = json!({"method": "adaptive"});
    spec["tolerance"] = json!(1e-11);
    let adaptive = run(spec);
    let (a, b) = (program_points(&exact, 0), program_points(&adaptive, 0));
    // Mixed extension and shear at φ = 0.53 jams in the flow segment: both methods find it.
    let (je, ja) = (
        exact.programs[0].jam.unwrap(),
        adaptive.programs[0].jam.unwrap(),
    );
    assert_eq!((je.segment, ja.segment), (2, 2));
    assert!((je.segment_strain - ja.segment_strain).abs() < 1e-8);
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        assert!(
            (p.eta12 - q.eta12).abs() < 1e-8 * p.eta12.abs().max(1.0),
            "{p:?} {q:?}"
        );
        assert!((p.eta32 - q.eta32).abs() < 1e-8 * p.eta12.abs().max(1.0));
    }
}

#[test]
fn simple_shear_given_as_a_flow_is_a_shear_segment_with_its_stress() {
    let r = run(programs_job(
        0.5,
        json!([
            {"segments": [{"flow": {"velocity_gradient": [[0, 2, 0], [0, 0, 0], [0, 0, 0]],
                                    "strain": 2.0}}]},
            {"segments": [{"shear": {"direction_deg": 0, "strain": 2.0}}]}]),
        json!({"points": 5}),
    ));
    for (p, q) in program_points(&r, 0).iter().zip(program_points(&r, 1)) {
        let s = at(p).stress.expect("a flow point has its stress");
        assert!(at(p).direction_deg.is_none());
        assert!(at(q).stress.is_none());
        assert!((p.eta12 - q.eta12).abs() < 1e-13 * q.eta12);
        assert_eq!(s[3], p.eta12);
        // Simple shear from the steady state: the state stays steady, and the normal
        // stress differences of the model are those of its steady fabric.
        assert!((p.eta12 - r.eta12_ss.unwrap()).abs() < 1e-12 * q.eta12);
    }
}

#[test]
fn uniaxial_extension_reaches_the_fixed_point_of_its_flow() {
    // At φ = 0.45 uniaxial extension jams (two compressional axes load the contacts more
    // than shear does); at 0.3 it reaches a steady state.
    let m = model(0.3);
    let l = [[1.0, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, -0.5]];
    let r = run(programs_job(
        0.3,
        json!([{"segments": [{"flow": {"velocity_gradient": l, "strain": 40.0}}]}]),
        json!({"points": 4}),
    ));
    assert!(r.programs[0].jam.is_none());
    let last = program_points(&r, 0).last().unwrap();
    assert_eq!(last.strain, 40.0);
    // The steady state under extension, by RK4 from the shear steady state, normalised by
    // the rate √(2 E:E) = √1.5.
    let rate = 1.5f64.sqrt();
    let lm = Matrix3::from_fn(|a, b| l[a][b] / rate);
    let truth = rk4(&m, steady(&m), 40.0, 40_000, &|_, _| lm);
    let a = truth.last().unwrap();
    let fabric = [
        a[(0, 0)],
        a[(1, 1)],
        a[(2, 2)],
        a[(0, 1)],
        a[(0, 2)],
        a[(1, 2)],
    ];
    for (x, y) in last.fabric.iter().zip(fabric) {
        assert!((x - y).abs() < 1e-10, "{x} vs {y}");
    }
    // Axisymmetric about e1: a22 = a33, and the extensional stress s11 − s22 is positive.
    assert!((last.fabric[1] - last.fabric[2]).abs() < 1e-9);
    let s = at(last).stress.unwrap();
    assert!(s[0] - s[1] > 0.0);
}

#[test]
fn a_jam_inside_a_segment_names_the_program_segment_and_strain() {
    // Close to φ_J a quarter turn drives ξ to ξ_J within a strain of order 1.
    let r = run(programs_job(
        0.5795,
        json!([{"segments": [
            {"shear": {"direction_deg": 0, "strain": 1.0}},
            {"shear": {"direction_deg": 90, "strain": 5.0}}]}]),
        json!({"points": 100}),
    ));
    let jam = r.programs[0].jam.expect("jams");
    assert_eq!(jam.segment, 1);
    assert!(jam.segment_strain > 0.0 && jam.segment_strain < 5.0);
    assert_eq!(jam.strain, 1.0 + jam.segment_strain);
    let points = program_points(&r, 0);
    assert!(points.iter().all(|p| p.strain < jam.strain));
    // The θ job of the same turn jams at the same strain after the turn.
    let theta = run(json!({"kind": "gw", "phi": 0.5795,
        "protocol": {"theta_deg": [90], "strain": 5.0}, "output": {"points": 100}}));
    let j = theta.angles[0].jam.unwrap();
    assert!((j.strain - jam.segment_strain).abs() < 1e-9 * j.strain);
}

fn errors(spec: Value) -> Vec<(String, String)> {
    match job::from_value(spec) {
        Err(JobError::Invalid(e)) => e.into_iter().map(|e| (e.path, e.message)).collect(),
        Err(other) => panic!("not a validation error: {other}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn bad_programs_are_refused_with_their_field_paths() {
    let e = errors(programs_job(
        0.5,
        json!([
            {"segments": [{"shear": {"direction_deg": 10, "strain": 1}}]},
            {"segments": [{"turn": {"from_deg": 0, "to_deg": 1e9, "strain": 1}},
                          {"force": {"direction_deg": 0, "strain": -1}}]},
            {"segments": []},
            {"segments": [{"flow": {"velocity_gradient": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                                    "strain": 1}}]},
            {"segments": [{"flow": {"velocity_gradient": [[0, 1, 0], [-1, 0, 0], [0, 0, 0]],
                                    "strain": 1}}]}]),
        json!({}),
    ));
    let paths: Vec<&str> = e.iter().map(|(p, _)| p.as_str()).collect();
    assert_eq!(
        paths,
        [
            "protocol.programs[1].segments[0].turn.to_deg",
            "protocol.programs[1].segments[1].force.strain",
            "protocol.programs[2].segments",
            "protocol.programs[3].segments[0].flow.velocity_gradient",
            "protocol.programs[4].segments[0].flow.velocity_gradient",
        ],
        "{e:?}"
    );
    assert!(e[3].1.contains("trace"), "{}", e[3].1);
    assert!(e[4].1.contains("rotation"), "{}", e[4].1);
    // θ and programs together, a strain beside programs, and a general flow on a simulation.
    let e = errors(
        json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": [90],
        "strain": 2, "programs": [{"segments": [{"shear": {"direction_deg": 9, "strain": 1}}]}]}}),
    );
    let paths: Vec<&str> = e.iter().map(|(p, _)| p.as_str()).collect();
    assert_eq!(paths, ["protocol.theta_deg", "protocol.strain"]);
    let e = errors(
        json!({"kind": "dem", "phi": 0.5, "protocol": {"preshear": {"strain": 1},
        "programs": [{"segments": [{"flow": {"velocity_gradient":
            [[1, 0, 0], [0, -1, 0], [0, 0, 0]], "strain": 1}}]}]}}),
    );
    assert_eq!(e.len(), 1, "{e:?}");
    assert!(
        e.iter()
            .any(|(p, m)| p == "protocol.programs[0].segments[0].flow"
                && m.contains("boundary conditions")),
        "{e:?}"
    );
    // Too many programs, and an unknown segment kind.
    let many: Vec<Value> = (0..65)
        .map(|_| json!({"segments": [{"shear": {"direction_deg": 0, "strain": 1}}]}))
        .collect();
    let e = errors(programs_job(0.5, json!(many), json!({})));
    assert_eq!(e[0].0, "protocol.programs");
    let err = job::from_value(programs_job(
        0.5,
        json!([{"segments": [{"spin": {}}]}]),
        json!({}),
    ))
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("protocol.programs[0].segments[0]") && err.contains("spin"),
        "{err}"
    );
    // A θ job without its strain says what is missing.
    let e = errors(json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": [90]}}));
    assert_eq!(e[0].0, "protocol.strain");
}

#[test]
fn a_program_job_s_csv_has_the_program_columns() {
    let job = job::from_value(programs_job(
        0.5,
        json!([{"segments": [
            {"shear": {"direction_deg": 90, "strain": 1}},
            {"flow": {"velocity_gradient": [[0, 1, 0], [0, 0, 0], [0, 0, 0]], "strain": 1}}]}]),
        json!({"strains": [0.5, 1.0]}),
    ))
    .unwrap();
    let mut out = Vec::new();
    shearlab::output::stream_csv(&job, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "program,segment,strain,segment_strain,direction_deg,eta12,eta32,eta12_h,eta12_c,\
         eta32_h,eta32_c,xi,eta12_err,eta32_err,a11,a22,a33,a12,a13,a23,s11,s22,s33,s12,s13,s23"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 0⁺, 0.5 and 1 in each segment.
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| r.len() == 26));
    assert_eq!(&rows[0][..5], ["0", "0", "0.0", "0.0", "90.0"]);
    assert_eq!(&rows[4][..5], ["0", "1", "1.5", "0.5", ""]);
    // The stress columns are filled for the flow segment only.
    assert!(rows[0][20..].iter().all(|c| c.is_empty()));
    assert!(rows[4][20..].iter().all(|c| c.parse::<f64>().is_ok()));
}
