//! Compat mode against LF_DEM's own output (tests/data/lfdem/README.md).

use shearlab::dem::contact::ContactLaw;
use shearlab::dem::lfdem;
use shearlab::dem::resistance::{ContactDamping, Hydrodynamics, LinearSolver};
use shearlab::dem::simulation::{CrossingVelocity, DashpotRhs, Numerics, Simulation};
use shearlab::dem::stress::RotationalStresslet;

fn reference(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|t| t.parse().unwrap()).collect())
        .collect()
}

#[test]
fn diag() {
    let solver = match std::env::var("SOLVER").as_deref() {
        Ok("chol") => LinearSolver::Cholesky,
        _ => LinearSolver::Pcg { rel_tol: None },
    };
    let c = lfdem::parse(include_str!(
        "data/lfdem/D3N500VF0.55Bidi1.4_0.5Cubic_1.dat"
    ))
    .unwrap();
    let rows = reference(include_str!(
        "data/lfdem/lfdem_output_N500_phi0.55_fresh_0.2strain.dat"
    ));
    let hydro = Hydrodynamics {
        damping: ContactDamping::RelaxationTime {
            tau_n: 1e-3,
            kn: 1e4,
        },
        ..Hydrodynamics::default()
    };
    let numerics = Numerics {
        solver,
        stresslet: RotationalStresslet::LfDem,
        dashpot_rhs: DashpotRhs::LfDem,
        crossing: if std::env::var("CONSISTENT").is_ok() {
            CrossingVelocity::Consistent
        } else {
            CrossingVelocity::LfDem
        },
        ..Numerics::default()
    };
    let law = ContactLaw {
        kn: 1e4,
        kt: 5e3,
        mu: 0.5,
    };
    let mut sim = Simulation::new(c.radii, c.positions, c.cell, hydro, law, numerics).unwrap();
    let t = std::time::Instant::now();
    let mut steps = 0;
    for (k, r) in rows.iter().enumerate() {
        let strain = 0.01 * k as f64;
        let o = sim.advance_to(strain).unwrap();
        let n = sim.steps - steps;
        steps = sim.steps;
        eprintln!(
            "{strain:.2} eta {:.6} {:.6} rel {:+.2e} | c {:.6}/{:.6} h {:.6}/{:.6} | gap {:.6}/{:.6} Z {:.3}/{:.3} steps {} lf {:.1}",
            r[3],
            o.eta12,
            (o.eta12 - r[3]) / r[3],
            r[4] + r[5],
            o.eta12_c,
            r[6],
            o.eta12_h,
            r[14],
            o.min_gap,
            r[17],
            2.0 * o.contacts as f64 / 500.0,
            n,
            if k == 0 { 1.0 } else { 0.01 / r[22] + 1.0 }
        );
    }
    eprintln!("{:?}", t.elapsed());
}
