//! Example requests in the OpenAPI document: a valid job spec per kind (a θ sweep and a flow
//! program for the GW model, a simulation at a fixed and at an automatic size, an
//! experiment, a fit) on `POST /api/v1/jobs` and `POST /api/v1/estimate`, and a small cross
//! rheometer file on the uploads. A client sees what a request looks like; the fuzzer starts
//! from requests the server takes; tests/contract_limits.rs probes every bound of the schema
//! from them. Kept small: each runs in well under a second.

use serde_json::{Value, json};

/// The job examples: name, summary, body. Each is valid (a unit test parses it), except that
/// the fit's target must be the id of one of the lab's experiments or DEM jobs.
pub fn jobs() -> Vec<(&'static str, &'static str, Value)> {
    vec![
        (
            "gw_sweep",
            "GW model: three rotation angles after a finite preshear, a log grid",
            json!({
                "kind": "gw", "label": "sweep at φ = 0.45", "tags": ["example"], "phi": 0.45,
                "protocol": {"preshear": {"strain": 5}, "theta_deg": [0, 90, 180], "strain": 2},
                "gw": {"alpha0": 2.4, "chi0": 2.3, "beta": 7, "phi_rcp": 0.65, "phi_j": 0.58,
                       "method": "adaptive"},
                "output": {"points": 20, "spacing": "log", "first_strain": 0.001},
                "tolerance": 1e-9
            }),
        ),
        (
            "gw_strains",
            "GW model at listed strains after a reversal",
            json!({
                "kind": "gw", "phi": 0.45,
                "protocol": {"theta_deg": 180, "strain": 2},
                "output": {"strains": [0, 0.1, 0.5, 2]}
            }),
        ),
        (
            "gw_program",
            "GW model along a flow program: shear, a turn, force control, a general flow",
            json!({
                "kind": "gw", "phi": 0.45,
                "protocol": {"preshear": "steady", "programs": [{"label": "four segments", "segments": [
                    {"shear": {"direction_deg": 0, "strain": 1}},
                    {"turn": {"from_deg": 0, "to_deg": 90, "strain": 1}},
                    {"force": {"direction_deg": 90, "strain": 1}},
                    {"flow": {"velocity_gradient": [[0, 1, 0], [0, 0, 0], [0, 0, 0]], "strain": 1}}
                ]}]},
                "output": {"points": 10}
            }),
        ),
        (
            "dem",
            "Particle simulation: 50 particles, a reversal and a continued shear",
            json!({
                "kind": "dem", "label": "small reversal", "tags": ["example"], "phi": 0.5,
                "protocol": {"preshear": {"strain": 1}, "theta_deg": [0, 180], "strain": 0.5, "rate": 1},
                "dem": {"n": 50, "size_ratio": 1.4, "mu": 0.5, "seed": 1, "replicas": 1,
                        "max_replicas": 16, "lubrication": "full", "kn": 10000, "kt": 5000,
                        "max_displacement": 0.001, "output_every_strain": 0.01,
                        "contact_damping": {"relaxation_time": 0.001},
                        "checkpoint_every_strain": 1}
            }),
        ),
        (
            "dem_auto",
            "Particle simulation grown from 50 particles until the finite-size shift meets the tolerance",
            json!({
                "kind": "dem", "phi": 0.5,
                "protocol": {"preshear": {"strain": 1}, "theta_deg": 180, "strain": 0.5},
                "dem": {"n": "auto", "n_start": 50, "max_n": 100, "kn": "auto", "kt": "auto",
                        "max_replicas": 2},
                "tolerance": 0.05
            }),
        ),
        (
            "experiment",
            "A cross rheometer experiment awaiting its files",
            json!({
                "kind": "experiment", "label": "cornstarch φ = 0.45", "tags": ["example"], "phi": 0.45,
                "protocol": {"preshear": {"strain": 5}, "theta_deg": [90], "strain": 5, "rate": 1},
                "instrument": {"plate_area_m2": 0.0004, "gap_m": 0.001, "stroke_m": 0.05,
                               "first_usable_strain": 0.05},
                "sample": {"eta0_pa_s": 0.1, "particle_diameter_m": 1e-5, "fluid": "glycerol",
                           "temperature_c": 20},
                "operator": "A. Lab", "date": "2026-12-24", "notes": "example"
            }),
        ),
        (
            "fit",
            "GW parameters fitted to a job (the target: one of the lab's experiments or DEM jobs)",
            json!({
                "kind": "fit",
                "fit": {"target": "00000000-0000-0000-0000-000000000000",
                        "parameters": {"beta": {"start": 7, "min": 0.5, "max": 50}}}
            }),
        ),
    ]
}

/// A small cross rheometer file for the experiment example (one angle, 90°): the preshear
/// before t = 0 (the default time of the rotation), then the rotated shear; time in s,
/// forces in N.
pub fn upload_csv() -> String {
    let mut csv = String::from("time,F_parallel,F_perp\ns,N,N\n");
    for k in -20..=20 {
        let t = f64::from(k) * 0.25;
        let f = if t < 0.0 {
            1e-3 * (1.0 - (-(t + 5.0)).exp())
        } else {
            1e-3 * (0.6 + 0.4 * (1.0 - (-t).exp()))
        };
        csv.push_str(&format!("{t},{f:.6},{:.6}\n", 0.1 * f));
    }
    csv
}

/// Write the examples into the document (JSON, before utoipa reads it back).
pub fn apply(doc: &mut Value) {
    let examples: serde_json::Map<String, Value> = jobs()
        .into_iter()
        .map(|(name, summary, value)| {
            (
                name.to_string(),
                json!({"summary": summary, "value": value}),
            )
        })
        .collect();
    for path in ["/api/v1/jobs", "/api/v1/estimate"] {
        let at = format!(
            "/paths/{}/post/requestBody/content/application~1json",
            path.replace('/', "~1")
        );
        if let Some(Value::Object(media)) = doc.pointer_mut(&at) {
            media.insert("examples".into(), Value::Object(examples.clone()));
        }
    }
    for path in ["/api/v1/jobs/{id}/data", "/api/v1/jobs/{id}/data/preview"] {
        let at = format!(
            "/paths/{}/post/requestBody/content/text~1csv",
            path.replace('/', "~1")
        );
        if let Some(Value::Object(media)) = doc.pointer_mut(&at) {
            media.insert(
                "examples".into(),
                json!({"cross": {"summary": "a cross rheometer file: time and two forces", "value": upload_csv()}}),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_example_is_a_valid_spec() {
        for (name, _, value) in jobs() {
            if name == "fit" {
                // Its φ and protocol come from its target (`api::fit`).
                continue;
            }
            if let Err(e) = crate::job::from_value(value) {
                panic!("{name}: {e}");
            }
        }
    }

    #[test]
    fn the_examples_are_in_the_document() {
        let doc = serde_json::to_value(super::super::openapi::document()).unwrap();
        let media =
            &doc["paths"]["/api/v1/jobs"]["post"]["requestBody"]["content"]["application/json"];
        assert_eq!(media["examples"].as_object().unwrap().len(), jobs().len());
        let csv =
            &doc["paths"]["/api/v1/jobs/{id}/data"]["post"]["requestBody"]["content"]["text/csv"];
        assert!(
            csv["examples"]["cross"]["value"]
                .as_str()
                .unwrap()
                .starts_with("time,")
        );
    }
}
