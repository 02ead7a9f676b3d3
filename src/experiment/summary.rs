//! The analysis of an experiment: the same [`Summary`] as for models and simulations, with
//! its features taken from local fits (the data are noisy, see
//! [`analysis::noisy`](crate::analysis::noisy)), each angle normalised by its own η12_SS (every
//! angle is a separate run with its own preshear), and their standard errors beside them.

use serde::Serialize;

use super::convert::{AngleMeta, Measured};
use crate::analysis::{self, AngleFeatures, Summary, noisy};

/// Why a rotational rheometer's η32 features are unresolved.
pub const NOT_MEASURED_32: &str = "not measured by a rotational rheometer";

/// Standard errors of one angle's features, and what they were computed from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AngleUncertainty {
    pub theta_deg: f64,
    /// This angle's η12_SS / η0, and where it came from.
    pub eta12_ss: f64,
    pub eta12_ss_source: String,
    /// Noise of one sample, η0.
    pub noise_eta12: Option<f64>,
    pub noise_eta32: Option<f64>,
    pub eta12_min_ratio_err: Option<f64>,
    pub gamma_min_err: Option<f64>,
    pub eta12_0_ratio_err: Option<f64>,
    pub eta32_0_ratio_err: Option<f64>,
    pub min_fit: Option<noisy::Fit>,
}

/// What an experiment's `accuracy` says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentAccuracy {
    pub source: &'static str,
    pub first_usable_strain: f64,
    pub angles: Vec<AngleUncertainty>,
}

/// Ratio v/ss with its error from err(v) and err(ss).
fn ratio(v: f64, v_err: f64, ss: f64, ss_err: f64) -> (f64, f64) {
    let r = v / ss;
    (r, ((v_err / ss).powi(2) + (r * ss_err / ss).powi(2)).sqrt())
}

/// Features of every angle with data; `angles`: (points in strain order, meta). η0 converts
/// the preshear's error from Pa·s.
pub fn summarize(
    angles: &[(&Measured, &AngleMeta)],
    eta0_pa_s: f64,
    first_usable_strain: f64,
) -> (Summary, ExperimentAccuracy) {
    let mut features = Vec::new();
    let mut uncertainties = Vec::new();
    for (points, meta) in angles {
        let from = analysis::usable_threshold_of_strains(
            points.strain.iter().copied(),
            first_usable_strain,
        );
        // The strains increase (the conversion refuses them otherwise): the usable points
        // are a suffix, taken without a copy; else they are picked out.
        let k = points.strain.partition_point(|s| *s < from);
        let picked: Vec<Vec<f64>>;
        let (xs, y12, y32) = if points.strain[k..].iter().all(|s| *s >= from) {
            (&points.strain[k..], &points.eta12[k..], &points.eta32[k..])
        } else {
            let keep = |v: &[f64]| -> Vec<f64> {
                v.iter()
                    .zip(&points.strain)
                    .filter(|(_, s)| **s >= from)
                    .map(|(v, _)| *v)
                    .collect()
            };
            picked = vec![
                keep(&points.strain),
                keep(&points.eta12),
                keep(&points.eta32),
            ];
            (&picked[0][..], &picked[1][..], &picked[2][..])
        };
        let ss = meta.eta12_ss;
        let ss_err = meta.eta12_ss_err_pa_s.map_or(0.0, |e| e / eta0_pa_s);
        let s12 = meta.noise_eta12.unwrap_or(0.0);
        let s32 = meta.noise_eta32.unwrap_or(0.0);
        let min = noisy::minimum(xs, y12, s12);
        let first = xs.first().copied();
        let at0_12 = first.and_then(|x0| noisy::value_at(xs, y12, s12, x0));
        // A rotational rheometer does not measure η32 (its points are NaN).
        let measured32 = y32.iter().any(|v| !v.is_nan());
        let at0_32 = first
            .filter(|_| measured32)
            .and_then(|x0| noisy::value_at(xs, y32, s32, x0));
        let min_r = min.map(|f| ratio(f.value, f.value_err, ss, ss_err));
        let r12 = at0_12.map(|f| ratio(f.value, f.value_err, ss, ss_err));
        let r32 = at0_32.map(|f| ratio(f.value, f.value_err, ss, ss_err));
        features.push(AngleFeatures {
            theta_deg: meta.theta_deg,
            points: points.len(),
            eta12_min_ratio: min_r.map(|r| r.0),
            gamma_min: min.map(|f| f.at),
            min_at_boundary: min.is_some_and(|f| !f.interior),
            first_strain: first,
            eta12_0_ratio: r12.map(|r| r.0),
            eta32_0_ratio: r32.map(|r| r.0),
            eta12_min_ratio_err: min_r.map(|r| r.1),
            gamma_min_err: min.and_then(|f| f.at_err),
            eta12_0_ratio_err: r12.map(|r| r.1),
            eta32_0_ratio_err: r32.map(|r| r.1),
            unresolved: Default::default(),
        });
        if let Some(f) = features.last_mut() {
            analysis::flag_unresolved(f, analysis::simulated::RESOLUTION);
            if !measured32 {
                f.unresolved.insert("eta32_0_ratio", NOT_MEASURED_32.into());
            }
        }
        uncertainties.push(AngleUncertainty {
            theta_deg: meta.theta_deg,
            eta12_ss: ss,
            eta12_ss_source: meta.eta12_ss_source.clone(),
            noise_eta12: meta.noise_eta12,
            noise_eta32: meta.noise_eta32,
            eta12_min_ratio_err: min_r.map(|r| r.1),
            gamma_min_err: min.and_then(|f| f.at_err),
            eta12_0_ratio_err: r12.map(|r| r.1),
            eta32_0_ratio_err: r32.map(|r| r.1),
            min_fit: min,
        });
    }
    // The sweep's harmonics need one η12_SS: the mean of the angles' own.
    let mean_ss =
        analysis::steady_value(&angles.iter().map(|(_, m)| m.eta12_ss).collect::<Vec<_>>());
    let series: Vec<(f64, &[f64], &[f64])> = angles
        .iter()
        .filter(|(p, _)| p.eta32.iter().any(|v| !v.is_nan()))
        .map(|(p, m)| (m.theta_deg, p.strain.as_slice(), p.eta32.as_slice()))
        .collect();
    let summary = Summary {
        eta12_ss: mean_ss,
        angles: features,
        harmonics: analysis::harmonics_of_columns(&series, mean_ss),
        feature_errors: None,
    };
    (
        summary,
        ExperimentAccuracy {
            source: "experiment",
            first_usable_strain,
            angles: uncertainties,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::Point;

    fn point(strain: f64) -> Point {
        Point {
            theta_deg: 90.0,
            seq: 0,
            strain,
            eta12: 1.0 + strain * strain,
            eta32: 0.0,
            eta12_h: f64::NAN,
            eta12_c: f64::NAN,
            eta32_h: f64::NAN,
            eta32_c: f64::NAN,
            xi: f64::NAN,
            eta12_err: None,
            eta32_err: None,
            fabric: [f64::NAN; 6],
            only_totals: true,
            program: None,
        }
    }

    #[test]
    fn the_sample_at_the_first_usable_strain_counts_despite_rounding() {
        // Samples every 0.01 computed as differences: the one meant at 0.01 is 0.00999….
        let strains: Vec<f64> = (0..40).map(|k| 0.01 * f64::from(k + 2) - 0.02).collect();
        assert!(strains[1] < 0.01, "{}", strains[1]);
        let points: Vec<Point> = strains.iter().map(|&g| point(g)).collect();
        let points = Measured::from_points(90.0, &points);
        let meta = AngleMeta {
            theta_deg: 90.0,
            eta12_ss_pa_s: 1.0,
            eta12_ss: 1.0,
            eta12_ss_source: "given".into(),
            eta12_ss_err_pa_s: None,
            preshear_rows: 0,
            preshear_strain: None,
            eta12_ss_window_s: None,
            rows: points.len(),
            lines: [1, 40],
            strain_range: [0.0, 0.39],
            noise_eta12: None,
            noise_eta32: None,
            rotation_at_s: 0.0,
            blocks: vec![1],
            program: None,
        };
        let (summary, _) = summarize(&[(&points, &meta)], 1.0, 0.01);
        assert_eq!(summary.angles[0].first_strain, Some(strains[1]));
        // A strain half a step below is still not usable.
        let (summary, _) = summarize(&[(&points, &meta)], 1.0, 0.015);
        assert_eq!(summary.angles[0].first_strain, Some(strains[2]));
    }
}
