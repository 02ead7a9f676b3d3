//! Figures through a real server on port 0: the polar sector grid (JSON) and the SVG figures.
//! The symmetry-filled map of a half sweep must equal the map of a full sweep that the model
//! computed at every angle (the GW model obeys η12(−θ) = η12(θ), η32(−θ) = −η32(θ) itself).

mod common;

use serde_json::{Value, json};

use common::Server;

fn half_sweep() -> Value {
    json!({"kind": "gw", "phi": 0.5, "label": "half sweep",
        "protocol": {"theta_deg": [0, 30, 60, 90, 120, 150, 180], "strain": 3.0},
        "output": {"points": 120}})
}

fn full_sweep() -> Value {
    let thetas: Vec<f64> = (-5..=6).map(|k| 30.0 * k as f64).collect();
    json!({"kind": "gw", "phi": 0.5, "label": "full sweep",
        "protocol": {"theta_deg": thetas, "strain": 3.0},
        "output": {"points": 120}})
}

async fn finished(s: &Server, spec: &Value) -> String {
    let job = s.submit(spec).await;
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(s.wait(&id).await["status"], "succeeded");
    id
}

async fn json_of(s: &Server, path: &str) -> (u16, String, Value) {
    let r = s.get(path).await;
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    (status, ct, r.json().await.unwrap())
}

async fn svg(s: &Server, path: &str) -> String {
    let r = s.get(path).await;
    assert_eq!(r.status(), 200, "{path}");
    assert_eq!(r.headers()["content-type"], "image/svg+xml");
    r.text().await.unwrap()
}

/// `<polyline>`s with more than two vertices: the data curves (axes, ticks and legend
/// samples are two-point lines).
fn curves(svg: &str) -> Vec<usize> {
    svg.split("<polyline")
        .skip(1)
        .filter_map(|p| {
            let pts = p.split("points=\"").nth(1)?.split('"').next()?;
            let n = pts.split_whitespace().count();
            (n > 2).then_some(n)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn polar_grid_of_a_half_sweep_equals_the_computed_full_sweep() {
    let s = Server::start(1).await;
    let half = finished(&s, &half_sweep()).await;
    let full = finished(&s, &full_sweep()).await;
    for q in ["eta12", "eta32"] {
        let path = |id: &str| format!("/api/v1/jobs/{id}/polar?quantity={q}&rings=12");
        let (status, _, h) = json_of(&s, &path(&half)).await;
        assert_eq!(status, 200, "{h}");
        let (_, _, f) = json_of(&s, &path(&full)).await;
        let hs = h["sectors"].as_array().unwrap();
        let fs = f["sectors"].as_array().unwrap();
        // 0 and 180 are their own mirrors; 30…150 gain −30…−150: 12 angles × 12 rings.
        assert_eq!(hs.len(), 12 * 12);
        assert_eq!(fs.len(), 12 * 12);
        assert_eq!(hs.iter().filter(|x| x["mirrored"] == true).count(), 5 * 12);
        assert!(fs.iter().all(|x| x["mirrored"] == false));
        for (a, b) in hs.iter().zip(fs) {
            for k in ["theta_deg", "theta_from_deg", "theta_to_deg", "strain_from"] {
                assert_eq!(a[k], b[k], "{k}");
            }
            let (va, vb) = (a["value"].as_f64().unwrap(), b["value"].as_f64().unwrap());
            assert!(
                (va - vb).abs() < 1e-9,
                "{q} at θ = {}: {va} vs {vb}",
                a["theta_deg"]
            );
        }
        // Normalised by the summary's η12_SS.
        let (_, _, summary) = json_of(&s, &format!("/api/v1/jobs/{half}/summary")).await;
        assert_eq!(h["eta12_ss"], summary["summary"]["eta12_ss"]);
    }
    // Halves and a strain limit (the compare view's request).
    let (_, _, up) = json_of(
        &s,
        &format!("/api/v1/jobs/{half}/polar?half=upper&rings=10&strain_max=1.5"),
    )
    .await;
    assert_eq!(up["sectors"].as_array().unwrap().len(), 7 * 10);
    assert_eq!(up["strain_max"], 1.5);
    let (_, _, down) = json_of(
        &s,
        &format!("/api/v1/jobs/{half}/polar?half=lower&rings=10"),
    )
    .await;
    let sectors = down["sectors"].as_array().unwrap();
    assert_eq!(sectors.len(), 7 * 10);
    assert!(
        sectors
            .iter()
            .all(|x| x["theta_deg"].as_f64().unwrap() <= 0.0)
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn svg_figures_draw_every_sector_and_curve() {
    let s = Server::start(1).await;
    let id = finished(&s, &half_sweep()).await;
    let base = format!("/api/v1/jobs/{id}/figures");
    // Polar maps: one polygon per sector, default 40 rings, or as asked.
    for q in ["eta12", "eta32"] {
        let map = svg(&s, &format!("{base}/polar-{q}.svg")).await;
        assert!(map.starts_with("<svg"));
        assert_eq!(map.matches("<polygon").count(), 12 * 40);
        let coarse = svg(&s, &format!("{base}/polar-{q}.svg?rings=5")).await;
        assert_eq!(coarse.matches("<polygon").count(), 12 * 5);
        assert!(coarse.contains(&format!("{} / η12_SS", q.replace("eta", "η"))));
    }
    // η against strain: one curve per angle with every point, or downsampled on request.
    let full = svg(&s, &format!("{base}/eta12.svg")).await;
    let lines = curves(&full);
    assert_eq!(lines.len(), 7);
    assert!(lines.iter().all(|n| *n == 121), "{lines:?}");
    assert!(full.contains("strain γ since the rotation (1)") && full.contains("η12 / η0"));
    let thin = curves(&svg(&s, &format!("{base}/eta32.svg?max_points=70")).await);
    // 70 points over 7 angles: every 13th of 121 plus the last, 11 each.
    assert_eq!(thin, vec![11; 7]);
    // Features: one curve of 7 angles per panel; harmonics: two curves.
    let features = svg(&s, &format!("{base}/features.svg")).await;
    assert_eq!(curves(&features), vec![7, 7]);
    assert!(features.contains("rotation angle θ (deg)"));
    let harmonics = svg(&s, &format!("{base}/harmonics.svg")).await;
    assert_eq!(curves(&harmonics).len(), 2);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn figure_errors_are_problems_naming_the_parameter() {
    let s = Server::start(1).await;
    let id = finished(&s, &half_sweep()).await;
    let check = |status: u16, field: &'static str| {
        move |(got, ct, body): (u16, String, Value)| {
            assert_eq!(got, status, "{body}");
            assert_eq!(ct, "application/problem+json");
            assert_eq!(body["status"], status);
            if !field.is_empty() {
                assert_eq!(body["errors"][0]["field"], field, "{body}");
            }
        }
    };
    let base = format!("/api/v1/jobs/{id}");
    check(404, "name")(json_of(&s, &format!("{base}/figures/pie.svg")).await);
    check(404, "name")(json_of(&s, &format!("{base}/figures/eta12.png")).await);
    check(404, "")(json_of(&s, "/api/v1/jobs/nope/figures/eta12.svg").await);
    check(404, "")(json_of(&s, "/api/v1/jobs/nope/polar").await);
    check(400, "rings")(json_of(&s, &format!("{base}/figures/polar-eta12.svg?rings=0")).await);
    check(400, "max_points")(json_of(&s, &format!("{base}/figures/eta12.svg?max_points=x")).await);
    check(400, "colour")(json_of(&s, &format!("{base}/figures/eta12.svg?colour=red")).await);
    check(400, "quantity")(json_of(&s, &format!("{base}/polar?quantity=xi")).await);
    check(400, "half")(json_of(&s, &format!("{base}/polar?half=left")).await);
    check(400, "strain_max")(json_of(&s, &format!("{base}/polar?strain_max=-1")).await);
    // A job without its summary yet (a simulation just submitted) has no normalisation.
    let dem = s
        .submit(&json!({"kind": "dem", "phi": 0.45,
            "protocol": {"preshear": {"strain": 0.05}, "theta_deg": [0], "strain": 0.02},
            "dem": {"n": 100, "seed": 3, "output_every_strain": 0.01}}))
        .await;
    let dem = dem["id"].as_str().unwrap();
    check(409, "")(json_of(&s, &format!("/api/v1/jobs/{dem}/polar")).await);
    check(409, "")(json_of(&s, &format!("/api/v1/jobs/{dem}/figures/features.svg")).await);
    s.wait(dem).await;
    s.stop().await;
}
