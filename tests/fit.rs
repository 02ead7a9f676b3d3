//! Fit jobs through a real server on port 0: synthetic experiments made from GW runs with
//! known parameters plus seeded noise, uploaded as files in dimensional units (N, ms), then
//! fitted: recovery within 3 standard errors with χ²/dof ≈ 1, errors that double with the
//! noise, a wrongly fixed parameter that the residual map localises, bounds, a start in a
//! jamming region, a fit to a DEM job by its error bars, and every validation rule.

mod common;

use serde_json::{Value, json};

use common::Server;
use shearlab::api::auth::AuthMode;
use shearlab::engine::{self, NullSink, Report};

const ETA0: f64 = 38.4;
const AREA: f64 = 1.2e-3;
const RATE: f64 = 0.4;

/// xorshift64* and Box–Muller: reproducible noise.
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

/// Force in newtons of a viscosity in units of η0.
fn force(eta: f64) -> f64 {
    eta * ETA0 * AREA * RATE
}

fn gw_run(phi: f64, gw: &Value, thetas: &[f64], strains: &[f64]) -> Report {
    let spec = json!({"kind": "gw", "phi": phi, "gw": gw,
        "protocol": {"theta_deg": thetas, "strain": strains.last().unwrap()},
        "output": {"strains": strains}});
    let job = shearlab::job::parse(&spec.to_string()).unwrap();
    engine::run(&job, &mut NullSink).unwrap()
}

/// An experiment job whose files are a GW run at `gw` with noise `rel`·η12_SS on every force
/// sample: 10 ms sampling at 0.4/s (strain step 0.004) to strain 2, 4 s of preshear rows.
async fn synthetic(s: &Server, phi: f64, gw: Value, thetas: &[f64], rel: f64, seed: u64) -> String {
    let dt = 0.01;
    let strains: Vec<f64> = (0..=500).map(|k| RATE * dt * k as f64).collect();
    let truth = gw_run(phi, &gw, thetas, &strains);
    let ss = truth.eta12_ss.unwrap();
    let sigma = rel * ss;
    let spec = json!({"kind": "experiment", "phi": phi, "label": "synthetic",
        "protocol": {"preshear": {"strain": 10}, "theta_deg": thetas, "strain": 2, "rate": RATE},
        "instrument": {"plate_area_m2": AREA},
        "sample": {"eta0_pa_s": ETA0}});
    let id = s.submit(&spec).await["id"].as_str().unwrap().to_string();
    let mut rng = Noise(seed);
    for a in &truth.angles {
        let mut csv = String::from("time,F_parallel,F_perp\nms,mN,mN\n");
        for k in (1..=400).rev() {
            let (f12, f32) = (
                force(ss + sigma * rng.normal()),
                force(sigma * rng.normal()),
            );
            csv.push_str(&format!(
                "{},{},{}\n",
                -dt * k as f64 * 1e3,
                f12 * 1e3,
                f32 * 1e3
            ));
        }
        for p in &a.points {
            let f12 = force(p.eta12 + sigma * rng.normal());
            let f32 = force(p.eta32 + sigma * rng.normal());
            csv.push_str(&format!(
                "{},{},{}\n",
                p.strain / RATE * 1e3,
                f12 * 1e3,
                f32 * 1e3
            ));
        }
        let r = s
            .http
            .post(s.url(&format!("/api/v1/jobs/{id}/data?theta_deg={}", a.theta_deg)))
            .header("content-type", "text/plain")
            .body(csv)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201, "{:?}", r.text().await);
    }
    id
}

async fn fit_job(s: &Server, target: &str, fit: Value) -> Value {
    let mut f = fit;
    f["target"] = json!(target);
    let job = s
        .submit(&json!({"kind": "fit", "label": "fit", "fit": f}))
        .await;
    s.wait(job["id"].as_str().unwrap()).await
}

async fn result(s: &Server, id: &str) -> Value {
    let r = s.get(&format!("/api/v1/jobs/{id}/summary")).await;
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    v["accuracy"]["fit"].clone()
}

fn param<'a>(fit: &'a Value, name: &str) -> &'a Value {
    fit["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap()
}

const THETAS: [f64; 5] = [60.0, 90.0, 120.0, 150.0, 180.0];

fn free_beta_chi0() -> Value {
    json!({"parameters": {"beta": {"start": 4, "min": 0.5, "max": 40},
                          "chi0": {"start": 4, "min": 0.1, "max": 20}}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fit_recovers_the_parameters_and_its_errors_double_with_the_noise() {
    let s = Server::start(1).await;
    let truth = json!({"beta": 7.0, "chi0": 2.3});
    let mut errors = Vec::new();
    for (rel, seed) in [(0.002, 21), (0.004, 21)] {
        let target = synthetic(&s, 0.5, truth.clone(), &THETAS, rel, seed).await;
        // In units of η0: normalised, each angle's η12_SS estimated from 100 preshear samples
        // would be a common factor with an error of σ/10 that the fit does not propagate
        // (docs/fit.md), comparable to the errors of parameters fixed by 2500 values.
        let mut spec = free_beta_chi0();
        spec["fit_to"] = json!({"normalised": false});
        let job = fit_job(&s, &target, spec).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        let id = job["id"].as_str().unwrap();
        let fit = result(&s, id).await;
        assert_eq!(fit["status"], "converged", "{fit}");
        assert_eq!(fit["weighting"]["kind"], "errors");
        for (name, want) in [("beta", 7.0), ("chi0", 2.3)] {
            let p = param(&fit, name);
            let (v, e) = (p["value"].as_f64().unwrap(), p["stderr"].as_f64().unwrap());
            assert!(
                (v - want).abs() < 3.0 * e,
                "{name}: {v} ± {e} (truth {want})"
            );
        }
        // ≈ 2500 values: χ²/dof = 1 ± 0.03 at 1σ; the noise level is the service's estimate.
        let chi2_dof = fit["chi2_dof"].as_f64().unwrap();
        assert!((chi2_dof - 1.0).abs() < 0.15, "{chi2_dof}");
        errors.push([
            param(&fit, "beta")["stderr"].as_f64().unwrap(),
            param(&fit, "chi0")["stderr"].as_f64().unwrap(),
        ]);
        // The fit job's series is a GW series at the target's strains: the other routes work.
        let job = s.job(id).await;
        assert_eq!(job["spec"]["protocol"]["theta_deg"], json!(THETAS));
        let csv = s.series_csv(id).await;
        let rows = csv.lines().count() - 1;
        // Strains from the instrument's first usable strain (0.01) to 2: 498 per angle.
        assert_eq!(rows, 5 * 498, "{}", &csv[..200]);
        let summary: Value = s
            .get(&format!("/api/v1/jobs/{id}/summary"))
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(summary["summary"]["angles"].as_array().unwrap().len(), 5);
        for fig in ["polar-residual", "eta12", "polar-eta12"] {
            let r = s.get(&format!("/api/v1/jobs/{id}/figures/{fig}.svg")).await;
            assert_eq!(r.status(), 200, "{fig}");
            assert!(r.text().await.unwrap().contains("<svg"));
        }
        let r = s
            .get(&format!(
                "/api/v1/compare?phi=0.5&theta_deg=90&experiment={target}&gw={id}"
            ))
            .await;
        assert_eq!(r.status(), 200);
        let c: Value = r.json().await.unwrap();
        assert_eq!(c["sources"].as_array().map(Vec::len), Some(2), "{c}");
    }
    for (k, (a, b)) in errors[0].iter().zip(&errors[1]).enumerate() {
        let ratio = b / a;
        assert!((ratio / 2.0 - 1.0).abs() < 0.3, "{k}: {ratio}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_parameter_fixed_at_a_wrong_value_shows_in_chi2_and_the_residual_map() {
    let s = Server::start(1).await;
    let target = synthetic(&s, 0.5, json!({"beta": 7.0}), &THETAS, 0.003, 5).await;
    // β held at 3 (where η32(0⁺) vanishes at every angle); χ0 cannot make up for it.
    let spec = json!({"kind": "fit", "gw": {"beta": 3.0},
        "fit": {"target": target, "parameters": {"chi0": {"start": 2.3, "min": 0.1, "max": 20}}}});
    let job = s.submit(&spec).await;
    let job = s.wait(job["id"].as_str().unwrap()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let id = job["id"].as_str().unwrap();
    let bad = result(&s, id).await;
    assert_eq!(bad["fixed"]["beta"], 3.0);
    let chi2_dof = bad["chi2_dof"].as_f64().unwrap();
    assert!(chi2_dof > 5.0, "{chi2_dof}");
    // Where: the residuals of η32 are large right after the rotation and small once the
    // fabric has turned (both steady states are normalised to the same η12_SS).
    let rms = |lo: f64, hi: f64| {
        let (mut sum, mut n) = (0.0, 0);
        for a in bad["residuals"].as_array().unwrap() {
            let strain = a["strain"].as_array().unwrap();
            for (g, r) in strain.iter().zip(a["eta32"].as_array().unwrap()) {
                let g = g.as_f64().unwrap();
                if g >= lo && g < hi {
                    sum += r.as_f64().unwrap().powi(2);
                    n += 1;
                }
            }
        }
        (sum / n as f64).sqrt()
    };
    let (early, late) = (rms(0.0, 0.5), rms(1.5, 2.1));
    assert!(
        early > 1.5 * late && early > 5.0,
        "early {early}, late {late}"
    );
    // The worst point of the map is right after the rotation.
    let mut worst = (0.0, f64::NAN);
    for a in bad["residuals"].as_array().unwrap() {
        for (g, r) in a["strain"]
            .as_array()
            .unwrap()
            .iter()
            .zip(a["eta32"].as_array().unwrap())
        {
            let r = r.as_f64().unwrap().abs();
            if r > worst.0 {
                worst = (r, g.as_f64().unwrap());
            }
        }
    }
    assert!(worst.1 < 0.5, "{worst:?}");
    // The map is served; with β free the same data fit to χ²/dof ≈ 1.
    let r = s
        .get(&format!("/api/v1/jobs/{id}/figures/polar-residual.svg"))
        .await;
    assert_eq!(r.status(), 200);
    let good = fit_job(&s, &target, free_beta_chi0()).await;
    let good = result(&s, good["id"].as_str().unwrap()).await;
    assert!(
        good["chi2_dof"].as_f64().unwrap() < 1.2,
        "{}",
        good["chi2_dof"]
    );
    assert!(chi2_dof > 5.0 * good["chi2_dof"].as_f64().unwrap());
    // The map of a job that is not a fit is a 409 saying so.
    let r = s
        .get(&format!("/api/v1/jobs/{target}/figures/polar-residual.svg"))
        .await;
    assert_eq!(r.status(), 409);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bounds_hold_and_a_start_that_jams_is_steered_out() {
    let s = Server::start(1).await;
    let target = synthetic(&s, 0.5, json!({"beta": 7.0}), &THETAS, 0.003, 9).await;
    let job = fit_job(
        &s,
        &target,
        json!({"parameters": {"beta": {"start": 2, "min": 1, "max": 5}}}),
    )
    .await;
    let fit = result(&s, job["id"].as_str().unwrap()).await;
    for it in fit["iterations"].as_array().unwrap() {
        let b = it["parameters"]["beta"].as_f64().unwrap();
        assert!((1.0..=5.0).contains(&b), "{b}");
    }
    let beta = param(&fit, "beta");
    assert_eq!(beta["at_bound"], true, "{beta}");
    assert!((beta["value"].as_f64().unwrap() - 5.0).abs() < 1e-5);

    // φ = 0.55 with φ_J = 0.58; a start at φ_J = 0.556 jams after the reversal. A local
    // search, so that the iterations are those from this start.
    let target = synthetic(&s, 0.55, json!({}), &[90.0, 180.0], 0.003, 13).await;
    let start = json!({"phi_j": {"start": 0.556, "min": 0.551, "max": 0.65}});
    let job = fit_job(&s, &target, json!({"parameters": start, "search": "local"})).await;
    let id = job["id"].as_str().unwrap();
    if job["status"] == "succeeded" {
        let fit = result(&s, id).await;
        let first = fit["iterations"][0]["chi2"].as_f64().unwrap();
        // The start was in the jamming region: its cost carries the penalty.
        assert!(first > 1e6, "{first}");
        let p = param(&fit, "phi_j");
        let (v, e) = (p["value"].as_f64().unwrap(), p["stderr"].as_f64().unwrap());
        assert!((v - 0.58).abs() < 3.0 * e, "{v} ± {e}");
    } else {
        let m = job["error"]["message"].as_str().unwrap();
        assert!(m.contains("jamming region") && m.contains("phi_j"), "{m}");
    }
    s.stop().await;
}

async fn series_json(s: &Server, id: &str) -> Value {
    let r = s
        .get(&format!("/api/v1/jobs/{id}/series?format=json"))
        .await;
    r.json::<Value>().await.unwrap()
}

async fn summary_ss(s: &Server, id: &str) -> f64 {
    let v: Value = s
        .get(&format!("/api/v1/jobs/{id}/summary"))
        .await
        .json()
        .await
        .unwrap();
    v["summary"]["eta12_ss"].as_f64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fit_to_a_dem_job_weights_by_its_error_bars() {
    let s = Server::start(1).await;
    let dem = json!({"kind": "dem", "phi": 0.4,
        "protocol": {"preshear": {"strain": 0.1}, "theta_deg": [0, 180], "strain": 0.1},
        "dem": {"n": 60, "seed": 3, "replicas": 2}});
    let dem = s.submit(&dem).await;
    let dem_id = dem["id"].as_str().unwrap().to_string();
    assert_eq!(s.wait(&dem_id).await["status"], "succeeded");
    let job = fit_job(
        &s,
        &dem_id,
        json!({"parameters": {"beta": {"start": 7, "min": 0.5, "max": 100}},
               "fit_to": {"quantities": ["eta12"]}}),
    )
    .await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let id = job["id"].as_str().unwrap();
    let fit = result(&s, id).await;
    assert_eq!(fit["weighting"]["kind"], "errors", "{}", fit["weighting"]);
    // χ² again, from the two stored series: Σ ((η12/η12_SS)_DEM − (η12/η12_SS)_fit)² / σ²,
    // σ the DEM's eta12_err / η12_SS, from strain 0.02 on.
    let (dem_ss, fit_ss) = (summary_ss(&s, &dem_id).await, summary_ss(&s, id).await);
    let (d, f) = (series_json(&s, &dem_id).await, series_json(&s, id).await);
    // Rows in column order: theta_deg, strain, eta12, …, eta12_err (10th).
    let rows = |v: &Value| -> Vec<(f64, f64, f64, Option<f64>)> {
        v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r[0].as_f64().unwrap(),
                    r[1].as_f64().unwrap(),
                    r[2].as_f64().unwrap(),
                    r[9].as_f64(),
                )
            })
            .collect()
    };
    let (d, f) = (rows(&d), rows(&f));
    let mut chi2 = 0.0;
    let mut used = 0;
    for (t, g, e12, err) in &d {
        if *g < 0.02 - 1e-9 {
            continue;
        }
        let m = f
            .iter()
            .find(|(tf, gf, _, _)| tf == t && gf == g)
            .unwrap_or_else(|| panic!("no fitted point at θ = {t}, γ = {g}"));
        let sigma = err.unwrap() / dem_ss;
        chi2 += ((e12 / dem_ss - m.2 / fit_ss) / sigma).powi(2);
        used += 1;
    }
    assert_eq!(fit["values"].as_u64().unwrap(), used);
    let got = fit["chi2"].as_f64().unwrap();
    assert!((got / chi2 - 1.0).abs() < 1e-6, "{got} vs {chi2}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_field_of_a_fit_is_named() {
    let s = Server::start_with(1, AuthMode::Token).await;
    let store = shearlab::store::Store::open(&s.db()).await.unwrap();
    let mut tokens = Vec::new();
    for lab in ["alpha", "beta"] {
        store.create_lab(lab).await.unwrap();
        let t = store
            .create_token(&shearlab::store::NewToken {
                lab: lab.into(),
                scope: shearlab::auth::Scope::Write,
                label: None,
                expires_at: None,
                limits: shearlab::auth::TokenLimits::default(),
            })
            .await
            .unwrap()
            .1;
        tokens.push(t);
    }
    let post = |token: &str, spec: Value| {
        let req = s
            .http
            .post(s.url("/api/v1/jobs"))
            .bearer_auth(token)
            .json(&spec);
        async move {
            let r = req.send().await.unwrap();
            let status = r.status().as_u16();
            (status, r.json::<Value>().await.unwrap())
        }
    };
    let fields = |p: &Value| -> Vec<(String, String)> {
        p["errors"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|e| {
                        (
                            e["field"].as_str().unwrap().to_string(),
                            e["message"].as_str().unwrap().to_string(),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    let fit = |target: &str, parameters: Value| json!({"kind": "fit", "fit": {"target": target, "parameters": parameters}});
    let beta = json!({"beta": {"start": 7, "min": 1, "max": 20}});
    // Unknown target.
    let (st, p) = post(&tokens[0], fit("nope", beta.clone())).await;
    assert_eq!(st, 422);
    assert_eq!(fields(&p)[0].0, "fit.target", "{p}");
    // An experiment of lab alpha without data; from lab beta it does not exist.
    let exp = json!({"kind": "experiment", "phi": 0.5,
        "protocol": {"preshear": {"strain": 10}, "theta_deg": [90], "strain": 2, "rate": RATE},
        "instrument": {"plate_area_m2": AREA}, "sample": {"eta0_pa_s": ETA0}});
    let (st, e) = post(&tokens[0], exp).await;
    assert_eq!(st, 201, "{e}");
    let exp_id = e["id"].as_str().unwrap().to_string();
    let (_, p) = post(&tokens[0], fit(&exp_id, beta.clone())).await;
    let f = fields(&p);
    assert_eq!(f[0].0, "fit.target");
    assert!(f[0].1.contains("no data"), "{f:?}");
    let (_, p) = post(&tokens[1], fit(&exp_id, beta.clone())).await;
    let f = fields(&p);
    assert!(f[0].0 == "fit.target" && f[0].1.contains("no job"), "{f:?}");
    // A GW job is no target.
    let gw = json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": 90, "strain": 1}});
    let (_, g) = post(&tokens[0], gw).await;
    let (_, p) = post(&tokens[0], fit(g["id"].as_str().unwrap(), beta.clone())).await;
    assert!(fields(&p)[0].1.contains("is a gw job"), "{p}");
    s.stop().await;
}

/// The rules that need no store, on a target with data (through the API, no tokens).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_parameter_rules_name_each_field() {
    let s = Server::start(1).await;
    let target = synthetic(&s, 0.5, json!({}), &[90.0], 0.003, 1).await;
    let refused = |parameters: Value, gw: Value| {
        let spec =
            json!({"kind": "fit", "gw": gw, "fit": {"target": target, "parameters": parameters}});
        let req = s.http.post(s.url("/api/v1/jobs")).json(&spec);
        async move {
            let r = req.send().await.unwrap();
            assert_eq!(r.status(), 422);
            let p: Value = r.json().await.unwrap();
            p["errors"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| {
                    format!(
                        "{}: {}",
                        e["field"].as_str().unwrap(),
                        e["message"].as_str().unwrap()
                    )
                })
                .collect::<Vec<_>>()
        }
    };
    let e = refused(json!({}), json!({})).await;
    assert!(e[0].starts_with("fit.parameters: is empty"), "{e:?}");
    let e = refused(
        json!({"gamma": {"start": 1, "min": 0, "max": 2}}),
        json!({}),
    )
    .await;
    assert!(
        e[0].starts_with("fit.parameters.gamma: unknown parameter"),
        "{e:?}"
    );
    let e = refused(
        json!({"beta": {"start": 7, "min": 0, "max": 20}}),
        json!({}),
    )
    .await;
    assert!(
        e[0].starts_with("fit.parameters.beta.min: 0 is outside the model's domain"),
        "{e:?}"
    );
    let e = refused(
        json!({"beta": {"start": 30, "min": 1, "max": 20}}),
        json!({}),
    )
    .await;
    assert!(
        e[0].starts_with("fit.parameters.beta.start: 30 is outside the bounds"),
        "{e:?}"
    );
    // φ of the target (0.5) at or above φ_J: in the bounds of a freed φ_J, or a fixed one.
    let e = refused(
        json!({"phi_j": {"start": 0.55, "min": 0.5, "max": 0.6}}),
        json!({}),
    )
    .await;
    assert!(
        e[0].starts_with("fit.parameters.phi_j.min: 0.5 is outside the model's domain"),
        "{e:?}"
    );
    let e = refused(json!({"beta": {}}), json!({"phi_j": 0.48})).await;
    assert!(
        e[0].starts_with("gw.phi_j: 0.48 (held fixed) is not above the target's phi"),
        "{e:?}"
    );
    // A strain window that is not a number, or the wrong way round, names its edge (the
    // target's points are read before the schema's rules run).
    let window = |to: Value| {
        let spec = json!({"kind": "fit", "fit": {"target": target, "parameters": {"beta": {}}, "fit_to": to}});
        let req = s.http.post(s.url("/api/v1/jobs")).json(&spec);
        async move {
            let r = req.send().await.unwrap();
            assert_eq!(r.status(), 422);
            let p: Value = r.json().await.unwrap();
            p["errors"][0]["field"].as_str().unwrap().to_string()
        }
    };
    assert_eq!(
        window(json!({"strain_min": "small"})).await,
        "fit.fit_to.strain_min"
    );
    assert_eq!(
        window(json!({"strain_min": 1.5, "strain_max": 0.05})).await,
        "fit.fit_to.strain_max"
    );
    // A window in order that misses the data (beyond its end, before its start) names the
    // edge that put it there, not the target.
    assert_eq!(
        window(json!({"strain_min": 50.0})).await,
        "fit.fit_to.strain_min"
    );
    assert_eq!(
        window(json!({"strain_min": 1e-7, "strain_max": 1e-6})).await,
        "fit.fit_to.strain_max"
    );
    assert_eq!(
        window(json!({"strain_min": 40.0, "strain_max": 50.0})).await,
        "fit.fit_to.strain_min"
    );
    // Several at once, each named.
    let e = refused(
        json!({"beta": {"start": 30, "min": 1, "max": 20}, "x": {}, "chi0": {"min": -1}}),
        json!({}),
    )
    .await;
    assert_eq!(e.len(), 3, "{e:?}");
    s.stop().await;
}

/// `shearlab fit` on a series file (`shearlab run`'s CSV, no error columns: unweighted) and
/// on a rheometer file with its experiment job.
#[test]
fn the_cli_fits_a_series_file_and_an_upload_file() {
    let dir = tempfile::tempdir().unwrap();
    let strains: Vec<f64> = (1..=50).map(|k| 0.04 * k as f64).collect();
    let spec = json!({"kind": "gw", "phi": 0.5, "gw": {"beta": 9.0},
        "protocol": {"theta_deg": [90, 180], "strain": 2}, "output": {"strains": strains}});
    std::fs::write(dir.path().join("series.csv"), common::cli_csv(&spec)).unwrap();
    let ss = gw_run(0.5, &json!({"beta": 9.0}), &[90.0], &strains)
        .eta12_ss
        .unwrap();
    let fit = json!({"kind": "fit", "phi": 0.5,
        "fit": {"target": "series.csv", "parameters": {"beta": {"start": 5, "min": 1, "max": 30}}}});
    let path = dir.path().join("fit.json");
    std::fs::write(&path, fit.to_string()).unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_shearlab"))
            .arg("fit")
            .arg(&path)
            .args(extra)
            .output()
            .unwrap()
    };
    // A series file does not carry η12_SS.
    let out = run(&[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--eta12-ss"));
    let out = run(&["--eta12-ss", &ss.to_string()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let fit = &doc["fit"];
    assert_eq!(fit["weighting"]["kind"], "unweighted");
    let beta = param(fit, "beta")["value"].as_f64().unwrap();
    // Noise-free data from the same model: β to the digits the CSV keeps.
    assert!((beta - 9.0).abs() < 1e-6, "{beta}");
    assert!(fit["chi2"].as_f64().unwrap() < 1e-20, "{}", fit["chi2"]);

    // A rheometer file (N and ms) for an experiment job.
    let exp = json!({"kind": "experiment", "phi": 0.5,
        "protocol": {"preshear": {"strain": 10}, "theta_deg": [180], "strain": 2, "rate": RATE},
        "instrument": {"plate_area_m2": AREA}, "sample": {"eta0_pa_s": ETA0}});
    std::fs::write(dir.path().join("exp.json"), exp.to_string()).unwrap();
    let fine: Vec<f64> = (0..=500).map(|k| 0.004 * k as f64).collect();
    let truth = gw_run(0.5, &json!({"beta": 9.0}), &[180.0], &fine);
    let ss = truth.eta12_ss.unwrap();
    let mut rng = Noise(77);
    let sigma = 0.003 * ss;
    let mut csv = String::from("time,F_parallel,F_perp\nms,mN,mN\n");
    for k in (1..=400).rev() {
        let (f12, f32) = (
            force(ss + sigma * rng.normal()),
            force(sigma * rng.normal()),
        );
        csv.push_str(&format!(
            "{},{},{}\n",
            -10.0 * k as f64,
            f12 * 1e3,
            f32 * 1e3
        ));
    }
    for p in &truth.angles[0].points {
        let (f12, f32) = (
            force(p.eta12 + sigma * rng.normal()),
            force(p.eta32 + sigma * rng.normal()),
        );
        csv.push_str(&format!(
            "{},{},{}\n",
            p.strain / RATE * 1e3,
            f12 * 1e3,
            f32 * 1e3
        ));
    }
    std::fs::write(dir.path().join("run180.csv"), csv).unwrap();
    let exp_path = dir.path().join("exp.json");
    let target = dir.path().join("run180.csv");
    let out = run(&[
        "--target",
        target.to_str().unwrap(),
        "--experiment",
        exp_path.to_str().unwrap(),
        "--theta-deg",
        "180",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let fit = &doc["fit"];
    assert_eq!(fit["weighting"]["kind"], "errors");
    let p = param(fit, "beta");
    let (v, e) = (p["value"].as_f64().unwrap(), p["stderr"].as_f64().unwrap());
    assert!((v - 9.0).abs() < 3.0 * e, "{v} ± {e}");
    // CSV: the fitted series with the columns of a GW job.
    let out = run(&[
        "--target",
        target.to_str().unwrap(),
        "--experiment",
        exp_path.to_str().unwrap(),
        "--theta-deg",
        "180",
        "--format",
        "csv",
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with("theta_deg,strain,eta12,eta32,eta12_h"),
        "{}",
        &text[..80]
    );
}

/// Issue 31's case through the API: an experiment from a GW run with seeded noise
/// (φ = 0.45, θ = 90° and 180°, errors from the files), β and α0 freed from β = 3, α0 = 2.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_global_fit_finds_the_minimum_a_local_one_misses_and_says_so() {
    let s = Server::start(1).await;
    let target = synthetic(&s, 0.45, json!({}), &[90.0, 180.0], 0.003, 31).await;
    let parameters = json!({"beta": {"start": 3, "min": 0.5, "max": 50},
                            "alpha0": {"start": 2, "min": 0.5, "max": 20}});
    let job = fit_job(&s, &target, json!({"parameters": parameters})).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let id = job["id"].as_str().unwrap();
    // The search is in the stored spec (and so in its hash).
    let spec_fit = &job["spec"]["fit"];
    assert_eq!(spec_fit["search"], "global", "{job}");
    assert_eq!(spec_fit["starts"], 32);
    assert_eq!(spec_fit["seed"], 1);
    assert!(spec_fit["max_evaluations"].as_u64().unwrap() > 0);
    let global = result(&s, id).await;
    for (name, truth) in [("beta", 7.0), ("alpha0", 2.4)] {
        let p = param(&global, name);
        let (v, e) = (p["value"].as_f64().unwrap(), p["stderr"].as_f64().unwrap());
        assert!((v - truth).abs() < 3.0 * e, "{name}: {v} ± {e}");
    }
    let chi2_dof = global["chi2_dof"].as_f64().unwrap();
    assert!((chi2_dof - 1.0).abs() < 0.3, "{chi2_dof}");
    assert_eq!(global["quality"]["status"], "ok", "{}", global["quality"]);
    assert_eq!(global["search"]["method"], "global");
    assert!(!global["search"]["minima"].as_array().unwrap().is_empty());

    // The local search from the same start: one run, and the report says so. (On these
    // data, cut at the instrument's first usable strain, it happens to reach the same
    // minimum; the unit test `fit::tests::the_reported_case_…` has data where it does not,
    // with its warnings.)
    let local = fit_job(
        &s,
        &target,
        json!({"parameters": parameters, "search": "local"}),
    )
    .await;
    assert!(local["spec"]["fit"]["starts"].is_null(), "{local}");
    let local = result(&s, local["id"].as_str().unwrap()).await;
    assert_eq!(local["search"]["method"], "local");
    assert_eq!(local["search"]["starts_run"], 1);
    assert!(
        local["search"]["summary"]
            .as_str()
            .unwrap()
            .contains("other minima were not looked for")
    );
    // A local search with starts is refused, naming the field.
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(
            &json!({"kind": "fit", "fit": {"target": target, "parameters": parameters,
            "search": "local", "starts": 8}}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    assert!(body.to_string().contains("fit.starts"), "{body}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_series_fit_shares_its_parameters_and_streams_its_progress() {
    // Three experiments at φ = 0.40, 0.45, 0.50 made at β = 5, χ0 = 3, fitted at once.
    let s = Server::start(1).await;
    let truth = json!({"beta": 5.0, "chi0": 3.0});
    let mut ids = Vec::new();
    for (k, phi) in [0.40, 0.45, 0.50].into_iter().enumerate() {
        ids.push(synthetic(&s, phi, truth.clone(), &[90.0, 180.0], 0.003, 50 + k as u64).await);
    }
    let mut fit = free_beta_chi0();
    fit["target"] = json!(ids);
    fit["starts"] = json!(8);
    fit["fit_to"] = json!({"strain_max": 1.2});
    let job = s.submit(&json!({"kind": "fit", "fit": fit})).await;
    let id = job["id"].as_str().unwrap().to_string();
    let job = s.wait(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    // The spec holds every target's φ; its phi is the largest.
    assert_eq!(job["spec"]["phi"], 0.5);
    let members = job["spec"]["fit"]["data"]["targets"].as_array().unwrap();
    let phis: Vec<f64> = members.iter().map(|m| m["phi"].as_f64().unwrap()).collect();
    assert_eq!(phis, [0.40, 0.45, 0.50]);
    let r = result(&s, &id).await;
    // Within 3 errors, and the normalisation's: each angle's η12_SS is the mean of 400
    // preshear rows with 0.3 % noise (1.5e-4 relative), an error the standard errors do not
    // carry (docs/fit.md, "Weights") and which at 6 angles × 300 points (errors of ~1.5e-4
    // relative) is as large; the unit test fits the same series without it, within 3 errors.
    for (name, value) in [("beta", 5.0), ("chi0", 3.0)] {
        let p = param(&r, name);
        let (v, e) = (p["value"].as_f64().unwrap(), p["stderr"].as_f64().unwrap());
        assert!(
            (v - value).abs() < 3.0 * e + 1e-3 * value,
            "{name}: {v} ± {e}"
        );
        assert!(e < 1e-3 * value, "{name}: {v} ± {e}");
    }
    let targets = r["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 3);
    for (t, want) in targets.iter().zip(&ids) {
        assert_eq!(t["target"], json!(want));
        let c = t["chi2_dof"].as_f64().unwrap();
        assert!((c - 1.0).abs() < 0.3, "{t}");
    }
    let checks = r["quality"]["checks"].as_array().unwrap();
    let check = checks.iter().find(|c| c["name"] == "targets").unwrap();
    assert_eq!(check["status"], "ok", "{check}");
    // The progress detail: every start done, and the best χ²/dof so far no worse than the
    // answer's (the best of all runs).
    let view: Value = s
        .get(&format!("/api/v1/jobs/{id}"))
        .await
        .json()
        .await
        .unwrap();
    let detail = &view["progress_detail"]["fit"];
    assert_eq!(detail["search"], "global", "{view}");
    assert_eq!(detail["starts"], 8, "{view}");
    assert_eq!(detail["starts_done"], 8, "{view}");
    let best = detail["best_chi2_dof"].as_f64().unwrap();
    assert!(
        best <= r["chi2_dof"].as_f64().unwrap() * (1.0 + 1e-9),
        "{best} {r}"
    );
    assert!(best > 0.5, "{best}");

    // A list naming a job that is not there names its place; per_target needs a list.
    let mut bad = free_beta_chi0();
    bad["target"] = json!([ids[0], "no-such-job"]);
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(&json!({"kind": "fit", "fit": bad}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    assert!(body.to_string().contains("fit.target[1]"), "{body}");
    let mut bad = free_beta_chi0();
    bad["target"] = json!(ids[0]);
    bad["per_target"] = json!(["beta"]);
    let r = s
        .http
        .post(s.url("/api/v1/jobs"))
        .json(&json!({"kind": "fit", "fit": bad}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    assert!(body.to_string().contains("fit.per_target"), "{body}");
    s.stop().await;
}
