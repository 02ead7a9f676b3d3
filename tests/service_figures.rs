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

/// The contents of the SVG's `<text>` elements, trimmed.
fn texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            Some(
                t.split_once('>')?
                    .1
                    .split("</text>")
                    .next()?
                    .trim()
                    .to_string(),
            )
        })
        .collect()
}

/// The `<polygon>`s of an SVG map as lists of screen points.
fn polygons(svg: &str) -> Vec<Vec<(f64, f64)>> {
    svg.split("<polygon")
        .skip(1)
        .filter_map(|p| {
            let pts = p.split("points=\"").nth(1)?.split('"').next()?;
            Some(
                pts.split_whitespace()
                    .filter_map(|xy| {
                        let (x, y) = xy.split_once(',')?;
                        Some((x.parse().ok()?, y.parse().ok()?))
                    })
                    .collect(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_one_angle_job_leaves_the_other_sectors_empty_in_json_and_svg() {
    let s = Server::start(1).await;
    let id = finished(
        &s,
        &json!({"kind": "gw", "phi": 0.5, "label": "one angle",
            "protocol": {"theta_deg": [90], "strain": 3.0}, "output": {"points": 60}}),
    )
    .await;
    let (status, _, g) = json_of(&s, &format!("/api/v1/jobs/{id}/polar?rings=6")).await;
    assert_eq!(status, 200, "{g}");
    // 90° as computed, −90° by η12(−θ) = η12(θ); each ±15°, nothing anywhere else.
    let sectors = g["sectors"].as_array().unwrap();
    assert_eq!(sectors.len(), 2 * 6);
    for x in sectors {
        let t = x["theta_deg"].as_f64().unwrap();
        assert_eq!(x["mirrored"], t < 0.0);
        let (from, to) = (
            x["theta_from_deg"].as_f64().unwrap(),
            x["theta_to_deg"].as_f64().unwrap(),
        );
        assert_eq!((from, to), (t - 15.0, t + 15.0));
    }
    let empty: Vec<(f64, f64)> = g["empty"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["theta_from_deg"].as_f64().unwrap(),
                e["theta_to_deg"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(empty, vec![(-75.0, 75.0), (105.0, 255.0)]);
    // The upper half of the compare view: 90° only, the rest of [0°, 180°] empty.
    let (_, _, up) = json_of(&s, &format!("/api/v1/jobs/{id}/polar?half=upper&rings=6")).await;
    assert_eq!(up["sectors"].as_array().unwrap().len(), 6);
    assert_eq!(up["empty"].as_array().unwrap().len(), 2);
    // The SVG map: every sector's corners lie within 15° of ±90° (0° to the right,
    // counter-clockwise, screen y down), measured from the disc's centre; the rest is hatched.
    let map = svg(
        &s,
        &format!("/api/v1/jobs/{id}/figures/polar-eta12.svg?rings=6"),
    )
    .await;
    let shapes = polygons(&map);
    assert_eq!(shapes.len(), 2 * 6);
    let centre = (320.0, 330.0);
    for shape in &shapes {
        for &(x, y) in shape {
            let (dx, dy) = (x - centre.0, centre.1 - y);
            if dx.hypot(dy) < 2.0 {
                continue; // the apex
            }
            let angle = dy.atan2(dx).to_degrees().abs();
            assert!((74.0..=106.0).contains(&angle), "a corner at {angle}°");
        }
    }
    assert!(map.contains("hatched: not measured"));
    assert!(map.contains("by symmetry η12(−θ) = η12(θ)"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn svg_polar_maps_stop_at_the_transient_unless_strain_max_says_otherwise() {
    let s = Server::start(1).await;
    // Close to φ_J: 20°, 90° and 180° jam during the rotation, each at its own strain below 5,
    // so the number of rings with data depends on the outer radius.
    let id = finished(
        &s,
        &json!({"kind": "gw", "phi": 0.5795, "label": "jams",
            "protocol": {"theta_deg": [0, 20, 90, 180], "strain": 5.0},
            "output": {"points": 200}}),
    )
    .await;
    let count = |strain_max: Option<f64>| {
        let s = &s;
        let id = id.clone();
        async move {
            let q = strain_max.map_or(String::new(), |x| format!("&strain_max={x}"));
            let (status, _, g) = json_of(s, &format!("/api/v1/jobs/{id}/polar?rings=20{q}")).await;
            assert_eq!(status, 200, "{g}");
            (
                g["sectors"].as_array().unwrap().len(),
                g["strain_max"].as_f64().unwrap(),
            )
        }
    };
    let (at_2, r2) = count(Some(2.0)).await;
    let (at_1, r1) = count(Some(1.0)).await;
    let (whole, r5) = count(None).await;
    assert_eq!((r1, r2, r5), (1.0, 2.0, 5.0));
    assert!(at_1 != at_2 && at_2 != whole, "{at_1} {at_2} {whole}");
    let base = format!("/api/v1/jobs/{id}/figures/polar-eta12.svg?rings=20");
    // Default: out to γ = 2, as the JSON grid with strain_max=2 (the outer ring label is 2).
    let default = svg(&s, &base).await;
    assert_eq!(default.matches("<polygon").count(), at_2);
    let one = svg(&s, &format!("{base}&strain_max=1")).await;
    assert_eq!(one.matches("<polygon").count(), at_1);
    let all = svg(&s, &format!("{base}&strain_max=5")).await;
    assert_eq!(all.matches("<polygon").count(), whole);
    // Ring labels: round strains (1, 2 or 5 × 10ᵏ apart, at most four) and the radius.
    let has = |svg: &str, label: &str| texts(svg).iter().any(|t| t == label);
    assert!(has(&default, "γ 1.5") && has(&default, "γ 2") && !has(&default, "γ 3"));
    assert!(has(&all, "γ 2") && has(&all, "γ 4") && has(&all, "γ 5") && !has(&all, "γ 3.75"));
    // Line figures stop at strain_max: every curve's points have strain ≤ 1, so the 0° curve
    // (200 outputs over 5 strain units) keeps 41 points.
    let lines = svg(
        &s,
        &format!("/api/v1/jobs/{id}/figures/eta12.svg?strain_max=1"),
    )
    .await;
    assert_eq!(curves(&lines).first().copied(), Some(41));
    let (status, _, body) = json_of(&s, &format!("{base}&strain_max=0")).await;
    assert_eq!(
        (status, body["errors"][0]["field"].as_str()),
        (400, Some("strain_max"))
    );
    s.stop().await;
}

/// `<text x=".." y="..">label</text>` of an SVG: (x, y, label), and whether it is anchored at
/// its end (the y axis' tick labels are).
fn placed_texts(svg: &str) -> Vec<(f64, f64, String, bool)> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let (attrs, rest) = t.split_once('>')?;
            let attr = |name: &str| -> Option<f64> {
                attrs
                    .split(&format!(" {name}=\""))
                    .nth(1)?
                    .split('"')
                    .next()?
                    .parse()
                    .ok()
            };
            let label = rest.split("</text>").next()?.trim().to_string();
            let end = attrs.contains("text-anchor=\"end\"");
            Some((attr("x")?, attr("y")?, label, end))
        })
        .collect()
}

/// The vertices of every `<polyline>` (data curves, error bars, axis ticks, legend samples).
fn polylines(svg: &str) -> Vec<Vec<(f64, f64)>> {
    svg.split("<polyline")
        .skip(1)
        .filter_map(|p| {
            let pts = p.split("points=\"").nth(1)?.split('"').next()?;
            Some(
                pts.split_whitespace()
                    .filter_map(|xy| {
                        let (x, y) = xy.split_once(',')?;
                        Some((x.parse().ok()?, y.parse().ok()?))
                    })
                    .collect(),
            )
        })
        .collect()
}

/// The y axis of a line figure as a map from screen y to value, fitted by least squares to
/// its numeric tick labels (left of the plot area, anchored at their end).
fn y_axis(svg: &str) -> impl Fn(f64) -> f64 {
    let ticks: Vec<(f64, f64)> = placed_texts(svg)
        .into_iter()
        .filter(|(x, _, _, end)| *x < 90.0 && *end)
        .filter_map(|(_, y, label, _)| Some((y, label.parse::<f64>().ok()?)))
        .collect();
    assert!(ticks.len() >= 3, "y tick labels: {ticks:?}");
    let n = ticks.len() as f64;
    let (my, mv) = (
        ticks.iter().map(|t| t.0).sum::<f64>() / n,
        ticks.iter().map(|t| t.1).sum::<f64>() / n,
    );
    let slope = ticks.iter().map(|t| (t.0 - my) * (t.1 - mv)).sum::<f64>()
        / ticks.iter().map(|t| (t.0 - my).powi(2)).sum::<f64>();
    move |y| mv + slope * (y - my)
}

fn sweep_with_negative_angles() -> Value {
    // Out of θ order on purpose: the figure orders its angles by θ.
    json!({"kind": "gw", "phi": 0.5, "label": "signed angles",
        "protocol": {"theta_deg": [90, 0, -90, 30], "strain": 3.0},
        "output": {"points": 60}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn line_figures_draw_the_chosen_angles_normalised_in_theta_order_with_the_legend_outside() {
    let s = Server::start(1).await;
    let id = finished(&s, &sweep_with_negative_angles()).await;
    let base = format!("/api/v1/jobs/{id}/figures");
    let (_, _, summary) = json_of(&s, &format!("/api/v1/jobs/{id}/summary")).await;
    let ss = summary["summary"]["eta12_ss"].as_f64().unwrap();
    let (_, _, series) = json_of(
        &s,
        &format!("/api/v1/jobs/{id}/series?format=json&theta_deg=90"),
    )
    .await;
    let cols: Vec<&str> = series["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    let (at_s, at_e) = (
        cols.iter().position(|c| *c == "strain").unwrap(),
        cols.iter().position(|c| *c == "eta12").unwrap(),
    );
    let truth: Vec<(f64, f64)> = series["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[at_s].as_f64().unwrap(), r[at_e].as_f64().unwrap()))
        .collect();

    // θ = 90° alone, normalised: one curve whose every vertex, read back through the y
    // axis' tick labels, is the series' η12 divided by the summary's η12_SS.
    let one = svg(
        &s,
        &format!("{base}/eta12.svg?normalised=true&theta_deg=90"),
    )
    .await;
    assert!(
        one.contains("η12 / η12_SS (1)"),
        "y axis says the normalisation"
    );
    let lines: Vec<Vec<(f64, f64)>> = polylines(&one)
        .into_iter()
        .filter(|p| p.len() > 2)
        .collect();
    assert_eq!(lines.len(), 1);
    assert_eq!(lines[0].len(), truth.len());
    let value = y_axis(&one);
    let (lo, hi) = truth
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1 / ss), b.max(p.1 / ss))
        });
    // One screen pixel of the plot's height (about 460 px for 1.1 × the data's range);
    // plotters rounds every vertex to a whole pixel.
    let pixel = 1.1 * (hi - lo) / 440.0;
    for ((_, y), (_, eta)) in lines[0].iter().zip(&truth) {
        assert!(
            (value(*y) - eta / ss).abs() < 1.5 * pixel,
            "{} drawn for {}",
            value(*y),
            eta / ss
        );
    }
    // Unnormalised, the same curve reads as η/η0: the values are ss times larger.
    let raw = svg(&s, &format!("{base}/eta12.svg?theta_deg=90")).await;
    assert!(raw.contains("η12 / η0"));
    let raw_value = y_axis(&raw);
    let raw_line = polylines(&raw).into_iter().find(|p| p.len() > 2).unwrap();
    let last = raw_value(raw_line.last().unwrap().1);
    assert!(
        (last - truth.last().unwrap().1).abs() < 1.5 * pixel * ss,
        "{last}"
    );

    // Every angle: legend rows in θ order, all right of the plot area (x > 790 of 980).
    let all = svg(&s, &format!("{base}/eta12.svg")).await;
    let legend: Vec<(f64, String)> = placed_texts(&all)
        .into_iter()
        .filter(|(_, _, t, _)| t.starts_with("θ = "))
        .map(|(x, _, t, _)| (x, t))
        .collect();
    let labels: Vec<&str> = legend.iter().map(|(_, t)| t.as_str()).collect();
    assert_eq!(labels, ["θ = -90°", "θ = 0°", "θ = 30°", "θ = 90°"]);
    assert!(legend.iter().all(|(x, _)| *x > 790.0), "{legend:?}");
    // θ = −90° is dashed: three solid curves of every point, and the dashes of the fourth
    // (short polylines, none of them the whole curve).
    let whole = |svg: &str| curves(svg).into_iter().filter(|n| *n == 61).count();
    assert_eq!(whole(&all), 3);
    // (SVG text escapes the <.)
    assert!(all.contains("dashed: θ &lt; 0"));
    let only_negative = svg(&s, &format!("{base}/eta32.svg?theta_deg=-90")).await;
    assert_eq!(whole(&only_negative), 0);
    assert!(
        polylines(&only_negative).len() > 20,
        "dashes of the −90° curve"
    );

    // Log strain: the γ = 0 point is left out of every curve.
    let log = svg(
        &s,
        &format!("{base}/eta12.svg?log_strain=true&theta_deg=0,30,90"),
    )
    .await;
    assert!(log.contains("strain γ since the rotation (1), log scale"));
    assert_eq!(curves(&log), vec![60; 3]);

    // Bad choices name the parameter.
    for (query, field) in [
        ("theta_deg=45", "theta_deg"),
        ("theta_deg=0,x", "theta_deg"),
        ("normalised=yes", "normalised"),
        ("log_strain=2", "log_strain"),
        ("errors=maybe", "errors"),
    ] {
        let (status, _, body) = json_of(&s, &format!("{base}/eta12.svg?{query}")).await;
        assert_eq!(status, 400, "{query}: {body}");
        assert_eq!(body["errors"][0]["field"], field, "{body}");
    }
    let (_, _, body) = json_of(&s, &format!("{base}/eta12.svg?theta_deg=45")).await;
    let message = body["errors"][0]["message"].as_str().unwrap();
    assert!(
        message.contains("45") && message.contains("-90, 0, 30, 90"),
        "{message}"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn many_angles_get_a_colour_bar_and_replicas_their_error_bars() {
    let s = Server::start(1).await;
    let thetas: Vec<f64> = (-18..=18).map(|k| 10.0 * k as f64).collect();
    let id = finished(
        &s,
        &json!({"kind": "gw", "phi": 0.5, "protocol": {"theta_deg": thetas, "strain": 1.0},
            "output": {"points": 20}}),
    )
    .await;
    let many = svg(&s, &format!("/api/v1/jobs/{id}/figures/eta32.svg")).await;
    let t = texts(&many);
    assert!(t.iter().any(|x| x == "|θ| (deg), colour"), "{t:?}");
    assert!(t.iter().any(|x| x == "θ = -180° … 180°"));
    assert!(!t.iter().any(|x| x.starts_with("θ = ") && !x.contains('…')));
    assert_eq!(
        curves(&many).into_iter().filter(|n| *n == 21).count(),
        19,
        "0° … 180° solid (the 18 negative dashed)"
    );

    // A DEM job with two replicas: one vertical bar per point with an error, none on request.
    let dem = finished(
        &s,
        &json!({"kind": "dem", "phi": 0.45,
            "protocol": {"preshear": {"strain": 0.05}, "theta_deg": [0], "strain": 0.03},
            "dem": {"n": 100, "seed": 3, "replicas": 2, "output_every_strain": 0.01}}),
    )
    .await;
    let (_, _, series) = json_of(&s, &format!("/api/v1/jobs/{dem}/series?format=json")).await;
    let col = series["columns"]
        .as_array()
        .unwrap()
        .iter()
        .position(|c| c["name"] == "eta12_err")
        .unwrap();
    let with_err = series["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r[col].as_f64().is_some_and(f64::is_finite))
        .count();
    assert!(with_err > 0);
    let vertical = |svg: &str| {
        polylines(svg)
            .iter()
            .filter(|p| p.len() == 2 && p[0].0 == p[1].0)
            .count()
    };
    let base = format!("/api/v1/jobs/{dem}/figures/eta12.svg");
    let bars = svg(&s, &base).await;
    let none = svg(&s, &format!("{base}?errors=false")).await;
    assert_eq!(vertical(&bars) - vertical(&none), with_err);
    assert!(
        texts(&bars)
            .iter()
            .any(|x| x == "bars: ± one standard error")
    );
    s.stop().await;
}
