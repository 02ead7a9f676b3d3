//! Figures of a job: `GET /api/v1/jobs/{id}/polar` (the polar sector grid as JSON, which the
//! dashboard draws) and `GET /api/v1/jobs/{id}/figures/{name}.svg` (server-side SVG for curl
//! users and exports). Both read the stored series; the drawing is in [`crate::figures`].

use std::collections::HashMap;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::AppState;
use super::error::{ApiError, rejection};
use super::query::{Choice, Flag, Int, OneOf, Positive, Query};
use crate::figures::svg::{ErrorStyle, LineFigure};
use crate::figures::{self, Curve, Features, Half, PolarGrid, Quantity, polar_grid, svg};
use crate::store::SeriesFilter;

/// `Half` as a query parameter (an alias: the document derives from it).
type HalfWord = OneOf<Half>;
/// `Quantity` as a query parameter (an alias: the document derives from it).
type QuantityWord = OneOf<Quantity>;

/// Points read per database page.
const PAGE: i64 = 5000;
/// Points of the response budget one sector of a polar grid weighs: its JSON is ≈ 170
/// bytes, twenty times the 8 bytes of a point's value read for it.
const SECTOR_POINTS: u64 = 20;

/// Default and largest number of rings of a polar map.
const RINGS: usize = 40;
const MAX_RINGS: usize = 400;
/// Default outer radius of the SVG polar maps, in strain: the transient after a rotation is
/// over by γ ≈ 2 (the paper's maps stop there), and beyond it the rings only repeat η_SS.
pub const TRANSIENT_STRAIN: f64 = 2.0;

/// The figures `figures/{name}.svg` knows.
pub const FIGURES: [&str; 7] = [
    "polar-residual",
    "polar-eta12",
    "polar-eta32",
    "eta12",
    "eta32",
    "features",
    "harmonics",
];

/// A job's series as one curve per angle (in the order the angles first appear), once the
/// response budget allows reading them: a figure reads every stored point of the job.
async fn curves(state: &AppState, id: &str) -> Result<Vec<Curve>, ApiError> {
    let counts = state
        .store
        .count_points(id, &SeriesFilter::default())
        .await?;
    let stored: i64 = counts.iter().map(|(_, n)| n).sum();
    super::budget::check(
        "id",
        u64::try_from(stored).unwrap_or(0),
        state.limits.max_response_points,
        &format!(
            "every stored point of job {id}, over {} angle(s), is read to draw it; \
             its series can be downloaded in full (streamed) from /series",
            counts.len()
        ),
    )?;
    let mut out: Vec<Curve> = Vec::new();
    let mut index: HashMap<u64, usize> = HashMap::new();
    let mut after = -1;
    loop {
        let page = state
            .store
            .points_page(id, after, &SeriesFilter::default(), PAGE)
            .await?;
        let Some(last) = page.last() else { break };
        after = last.seq as i64;
        for p in &page {
            let k = *index.entry(p.theta_deg.to_bits()).or_insert_with(|| {
                out.push(Curve::new(p.theta_deg));
                out.len() - 1
            });
            out[k].push_with_errors(p.strain, (p.eta12, p.eta12_err), (p.eta32, p.eta32_err));
        }
    }
    Ok(out)
}

/// The stored summary's features (409 until the job has a summary).
async fn features_of(state: &AppState, id: &str) -> Result<Features, ApiError> {
    match state.store.summary(id).await? {
        Some((summary, accuracy, _)) => {
            Ok(Features::from_summary(&summary).with_accuracy(&accuracy))
        }
        None => {
            let job = state.store.job(id).await?;
            Err(ApiError::Conflict(format!(
                "the job has no summary (η12_SS) yet (status {}): this figure needs it",
                job.status.as_str()
            )))
        }
    }
}

fn eta12_ss(f: &Features) -> Result<f64, ApiError> {
    f.eta12_ss
        .filter(|v| v.is_finite() && *v != 0.0)
        .ok_or_else(|| ApiError::Conflict("the summary has no η12_SS to normalise by".into()))
}

/// Strain rings of a polar map.
type Rings = Int<1, { MAX_RINGS as i64 }>;

fn rings(rings: Option<Rings>) -> usize {
    rings.map_or(RINGS, Int::count)
}

impl Choice for Quantity {
    const NAMES: &'static [&'static str] = &["eta12", "eta32"];
    fn choose(word: &str) -> Option<Self> {
        Quantity::parse(word)
    }
}

impl Choice for Half {
    const NAMES: &'static [&'static str] = &["full", "upper", "lower"];
    fn choose(word: &str) -> Option<Self> {
        Half::parse(word)
    }
}

/// The query of `GET /api/v1/jobs/{id}/polar`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PolarParams {
    /// eta12 (default) or eta32
    #[param(inline)]
    quantity: Option<QuantityWord>,
    /// full (default), upper (θ in [0, 180]) or lower (θ in [-180, 0])
    #[param(inline)]
    half: Option<HalfWord>,
    /// Equal strain rings, 1..=400, default 40
    #[param(inline)]
    rings: Option<Rings>,
    /// Outer radius in strain (at most the data's; to put two sources on one strain axis)
    #[param(inline)]
    strain_max: Option<Positive>,
    /// A fit job: the map of its residuals (data − model)/σ at the fitted points (`residual` true, the radius the fitted window's end, θ ≥ 0 only when every fitted angle is) instead of its model's η/η12_SS; default false
    #[param(inline)]
    residuals: Option<Flag>,
}

/// The query of `GET /api/v1/jobs/{id}/figures/{name}`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct FigureParams {
    /// Downsample line figures (each angle an equal share); omit for full resolution
    #[param(inline)]
    max_points: Option<Int<2, { i64::MAX }>>,
    /// Strain rings of polar maps, 1..=400, default 40
    #[param(inline)]
    rings: Option<Rings>,
    /// Polar maps: outer radius in strain (default 2, where the transient is over; at most the data's). Line figures eta12, eta32: the last strain drawn (default all)
    #[param(inline)]
    strain_max: Option<Positive>,
    /// Line figures: each angle divided by its η12_SS (an experiment's angles each by their own; needs the summary), else η/η0 (default false)
    #[param(inline)]
    normalised: Option<Flag>,
    /// Line figures: a logarithmic strain axis (the point at γ = 0 left out; default false)
    #[param(inline)]
    log_strain: Option<Flag>,
    /// Line figures: only these angles, comma-separated degrees (0,90,-90); each must have data. Default every angle
    #[param(inline)]
    theta_deg: Option<Angles>,
    /// Line figures: the points' standard errors drawn, as bars (simulations) or a band (an experiment's noise level); default true
    #[param(inline)]
    errors: Option<Flag>,
    /// polar-residual: the residuals of eta12 or eta32 (default eta12 when the fit fitted it)
    #[param(inline)]
    quantity: Option<QuantityWord>,
}

/// A comma-separated list of angles in degrees (`0,90,-90`).
#[derive(Debug, Clone, PartialEq)]
pub struct Angles(pub Vec<f64>);

impl utoipa::PartialSchema for Angles {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::schema::ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::Type::String)
            .pattern(Some(ANGLES_PATTERN))
            .into()
    }
}
impl utoipa::ToSchema for Angles {}

/// The text [`Angles`] reads: finite numbers separated by commas.
const ANGLES_PATTERN: &str = r"^\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*(,\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*)*$";

impl<'de> Deserialize<'de> for Angles {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.split(',')
            .map(|part| match part.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(serde::de::Error::custom(format!(
                    "{part:?} is not an angle in degrees (a comma-separated list, such as 0,90,-90)"
                ))),
            })
            .collect::<Result<Vec<f64>, D::Error>>()
            .map(Angles)
    }
}

/// What a line figure (`eta12`, `eta32`) is asked to draw: the dashboard's chart options.
#[derive(Debug, Clone, Default)]
struct LineChoices {
    normalised: bool,
    log_strain: bool,
    theta_deg: Option<Vec<f64>>,
    errors: bool,
    max_points: Option<usize>,
    strain_max: Option<f64>,
}

impl LineChoices {
    fn of(q: &FigureParams) -> LineChoices {
        let flag = |f: Option<Flag>, default: bool| f.map_or(default, |Flag(b)| b);
        LineChoices {
            normalised: flag(q.normalised, false),
            log_strain: flag(q.log_strain, false),
            theta_deg: q.theta_deg.clone().map(|Angles(v)| v),
            errors: flag(q.errors, true),
            max_points: q.max_points.map(Int::count),
            strain_max: q.strain_max.map(|Positive(x)| x),
        }
    }
}

/// The curves a line figure draws, in θ order: the chosen angles (each must have data),
/// divided by their η12_SS when normalised, at γ > 0 on a log axis, up to `strain_max`, then
/// downsampled to `max_points`.
fn line_curves(
    mut all: Vec<Curve>,
    choices: &LineChoices,
    features: Option<&Features>,
) -> Result<Vec<Curve>, ApiError> {
    all.sort_by(|a, b| a.theta_deg.total_cmp(&b.theta_deg));
    if let Some(wanted) = &choices.theta_deg {
        if let Some(missing) = wanted
            .iter()
            .find(|t| !all.iter().any(|c| c.theta_deg == **t))
        {
            let have: Vec<String> = all.iter().map(|c| svg::short(c.theta_deg)).collect();
            return Err(ApiError::parameter(
                "theta_deg",
                format!(
                    "θ = {}° has no data in this job; its angles are {}",
                    svg::short(*missing),
                    if have.is_empty() {
                        "none yet".to_string()
                    } else {
                        have.join(", ")
                    }
                ),
            ));
        }
        all.retain(|c| wanted.contains(&c.theta_deg));
    }
    if let Some(f) = features {
        all = all
            .iter()
            .map(|c| {
                f.eta12_ss_at(c.theta_deg)
                    .map(|ss| c.scaled(ss))
                    .ok_or_else(|| {
                        ApiError::Conflict(format!(
                            "the summary has no η12_SS for θ = {}° to normalise by",
                            svg::short(c.theta_deg)
                        ))
                    })
            })
            .collect::<Result<_, _>>()?;
    }
    let cut = |c: &Curve| {
        let c = choices
            .strain_max
            .map_or_else(|| c.clone(), |limit| c.until(limit));
        if choices.log_strain {
            c.positive_strain()
        } else {
            c
        }
    };
    let all: Vec<Curve> = all.iter().map(cut).collect();
    Ok(figures::downsample(&all, choices.max_points))
}

/// The polar sector grid of η12 or η32 over (γ, θ), normalised by η12_SS, with angles the
/// job did not compute filled by the symmetries η12(−θ) = η12(θ), η32(−θ) = −η32(θ).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/polar", tag = "figures",
    params(PolarParams,
        ("id" = String, Path),
    ),
    responses(
        (status = 200, body = PolarGrid),
        (status = 400, body = super::error::Problem, content_type = "application/problem+json"),
        (status = 404, body = super::error::Problem, content_type = "application/problem+json"),
        (status = 409, description = "No summary (η12_SS) yet", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "The job has more stored points than one response may read, or the grid asked (angles × rings, a sector weighing 20 points) more than one response may hold (--max-response-points); `errors[0].field` is id or rings", body = super::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_polar(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<PolarParams>,
) -> Result<Json<PolarGrid>, ApiError> {
    let quantity = q.quantity.map_or(Quantity::Eta12, |OneOf(v)| v);
    let half = q.half.map_or(Half::Full, |OneOf(v)| v);
    let (rings, limit) = (rings(q.rings), q.strain_max.map(|Positive(x)| x));
    state.store.job(&id).await?;
    if q.residuals.is_some_and(|Flag(b)| b) {
        let (curves, quantity, upper) =
            super::fit::residual_curves(&state, &id, q.quantity.map(|OneOf(v)| v)).await?;
        let half = if upper { Half::Upper } else { half };
        let grid =
            off_runtime(move || polar_grid(&curves, quantity, half, 1.0, rings, limit)).await?;
        return Ok(Json(grid.of_residuals()));
    }
    let ss = eta12_ss(&features_of(&state, &id).await?)?;
    let curves = curves(&state, &id).await?;
    check_grid(&state, &curves, half, rings)?;
    // Binning up to the budget's points is CPU work: off the async runtime.
    let grid = off_runtime(move || polar_grid(&curves, quantity, half, ss, rings, limit)).await?;
    Ok(Json(grid))
}

/// A polar map's answer counts in the response budget as well as the points it reads:
/// each sector is about 170 bytes of JSON (more as SVG) and its binning a pass over its
/// points, so it weighs [`SECTOR_POINTS`] points; past the budget the 422 names `rings`.
fn check_grid(
    state: &AppState,
    curves: &[Curve],
    half: Half,
    rings: usize,
) -> Result<(), ApiError> {
    let read: usize = curves.iter().map(|c| c.strain.len()).sum();
    let sectors = figures::polar::sector_count(curves, half, rings);
    super::budget::check(
        "rings",
        (read as u64).saturating_add((sectors as u64).saturating_mul(SECTOR_POINTS)),
        state.limits.max_response_points,
        &format!(
            "{read} stored points read and {sectors} sectors answered ({} angles × {rings} \
             rings), a sector counting as {SECTOR_POINTS} points",
            sectors / rings.max(1)
        ),
    )
}

/// Run `work` on the blocking pool (drawing and binning many points is CPU work).
async fn off_runtime<T: Send + 'static>(
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(work)
        .await
        .map_err(|e| ApiError::Internal(format!("drawing failed: {e}")))
}

/// A figure as SVG: `polar-eta12`, `polar-eta32` (sector maps, `rings`, out to `strain_max`,
/// default γ = 2; angles without data hatched, angles following by symmetry outlined), `eta12`, `eta32`
/// (against strain, one line per θ in θ order, θ < 0 dashed, errors as bars or a band, the legend
/// or a θ colour bar beside the plot; full resolution unless `max_points`; the dashboard's
/// options `normalised`, `log_strain`, `theta_deg`, `errors`), `features`
/// (η12_min/η12_SS and η32(0⁺)/η12_SS against θ) and `harmonics` (of η32 against strain).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/figures/{name}", tag = "figures",
    params(FigureParams,
        ("id" = String, Path),
        ("name" = String, Path, description = "polar-eta12.svg, polar-eta32.svg, eta12.svg, eta32.svg, features.svg, harmonics.svg, or polar-residual.svg (a fit's residuals)"),
    ),
    responses(
        (status = 200, description = "The figure", content_type = "image/svg+xml"),
        (status = 400, body = super::error::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job or figure", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 409, description = "The figure needs the summary, which the job has not got yet", body = super::error::Problem, content_type = "application/problem+json"),
        (status = 422, description = "The job has more stored points than one response may read to draw (--max-response-points); `errors[0].field` is id", body = super::error::Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_figure(
    State(state): State<AppState>,
    Path((id, name)): Path<(String, String)>,
    // Read after the figure's name: an unknown figure is a 404 whatever the query says.
    query: Result<Query<FigureParams>, ApiError>,
) -> Result<Response, ApiError> {
    let Some(figure) = name.strip_suffix(".svg").filter(|n| FIGURES.contains(n)) else {
        return Ok(rejection(
            StatusCode::NOT_FOUND,
            "name",
            format!(
                "no figure {name:?}; figures are {}",
                FIGURES.map(|f| format!("{f}.svg")).join(", ")
            ),
        ));
    };
    let Query(q) = query?;
    let rings = rings(q.rings);
    let strain_max = q.strain_max.map(|Positive(x)| x);
    let job = state.store.job(&id).await?;
    let name_of = job.label.clone().unwrap_or_else(|| {
        format!(
            "{} job {}",
            job.kind,
            job.id.chars().take(8).collect::<String>()
        )
    });
    let title = |what: &str| format!("{what} — {name_of}, φ = {}", job.phi);
    let drawn = match figure {
        "eta12" | "eta32" => {
            let quantity = if figure == "eta12" {
                Quantity::Eta12
            } else {
                Quantity::Eta32
            };
            let choices = LineChoices::of(&q);
            let features = if choices.normalised {
                Some(features_of(&state, &id).await?)
            } else {
                None
            };
            let all = curves(&state, &id).await?;
            let title = title(&format!("{} against strain", quantity.symbol()));
            let errors = match (choices.errors, job.kind.as_str()) {
                (false, _) => ErrorStyle::Hidden,
                (true, "experiment") => ErrorStyle::Band,
                (true, _) => ErrorStyle::Bars,
            };
            let drawn = off_runtime(move || {
                let shown = line_curves(all, &choices, features.as_ref())?;
                let y_label = if choices.normalised {
                    format!("{} / η12_SS (1)", quantity.symbol())
                } else {
                    quantity.label().to_string()
                };
                svg::eta_vs_strain(
                    &shown,
                    &LineFigure {
                        quantity,
                        title: &title,
                        y_label: &y_label,
                        log_strain: choices.log_strain,
                        errors,
                    },
                )
                .map_err(|e| ApiError::Internal(e.to_string()))
            })
            .await??;
            Ok(drawn)
        }
        "polar-eta12" | "polar-eta32" => {
            let q = if figure == "polar-eta12" {
                Quantity::Eta12
            } else {
                Quantity::Eta32
            };
            let ss = eta12_ss(&features_of(&state, &id).await?)?;
            let limit = strain_max.unwrap_or(TRANSIENT_STRAIN);
            let curves = curves(&state, &id).await?;
            check_grid(&state, &curves, Half::Full, rings)?;
            let what = if figure == "polar-eta12" {
                "η12(γ, θ) / η12_SS"
            } else {
                "η32(γ, θ) / η12_SS"
            };
            let title = title(what);
            off_runtime(move || {
                let grid = polar_grid(&curves, q, Half::Full, ss, rings, Some(limit));
                svg::polar(&grid, &title)
            })
            .await?
        }
        "polar-residual" => {
            let (curves, quantity, upper) =
                super::fit::residual_curves(&state, &id, q.quantity.map(|OneOf(v)| v)).await?;
            let half = if upper { Half::Upper } else { Half::Full };
            let grid = polar_grid(&curves, quantity, half, 1.0, rings, strain_max).of_residuals();
            // A title that fits the 760 px figure: the job's name cut to 32 characters.
            let name: String = if name_of.chars().count() > 32 {
                format!("{}…", name_of.chars().take(31).collect::<String>())
            } else {
                name_of.clone()
            };
            svg::polar(
                &grid,
                &format!("{} residuals (data − model)/σ — {name}", quantity.symbol()),
            )
        }
        "features" => svg::features(
            &features_of(&state, &id).await?,
            &title("per-angle features"),
        ),
        _ => svg::harmonics(
            &features_of(&state, &id).await?,
            &title("sine harmonics of η32(θ)"),
        ),
    };
    let body = drawn.map_err(|e| ApiError::Internal(e.to_string()))?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml".to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("inline; filename=\"{}-{name}\"", job.id),
            ),
        ],
        body,
    )
        .into_response())
}
