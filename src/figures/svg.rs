//! SVG charts of a job, drawn with plotters' SVG backend (no bitmap backend, no font files:
//! labels are SVG `<text>` for the viewer's sans-serif font; plotters only estimates their
//! size for the layout). Every axis names its quantity and unit.
//!
//! Colours are colour-blind safe and the same for every job: a curve's colour is a function of
//! its θ alone (viridis from |θ| = 0°, dark purple, to 180°, yellow-green; [`theta_colour`]);
//! η12 maps in viridis; η32 maps in ColorBrewer's diverging PuOr centred on 0 (purple
//! negative, orange positive). The dashboard uses the same stops. Polar maps hatch the angles
//! without data and outline in white the sectors that follow by symmetry.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::polar::{PolarGrid, Quantity};
use super::{Curve, Features};

#[derive(Debug, thiserror::Error)]
#[error("cannot draw the figure: {0}")]
pub struct FigureError(String);

fn err<E: std::fmt::Debug>(e: E) -> FigureError {
    FigureError(format!("{e:?}"))
}

/// Viridis, by its five quartile stops.
pub const VIRIDIS: [(u8, u8, u8); 5] = [
    (0x44, 0x01, 0x54),
    (0x3b, 0x52, 0x8b),
    (0x21, 0x91, 0x8c),
    (0x5e, 0xc9, 0x62),
    (0xfd, 0xe7, 0x25),
];

/// ColorBrewer PuOr from −1 (purple) through white to +1 (orange-brown).
pub const PUOR: [(u8, u8, u8); 5] = [
    (0x2d, 0x00, 0x4b),
    (0x80, 0x73, 0xac),
    (0xf7, 0xf7, 0xf7),
    (0xe0, 0x82, 0x14),
    (0x7f, 0x3b, 0x08),
];

/// ColorBrewer RdBu from −1 (blue: the data below the model) through white to +1 (red: above),
/// for residuals (data − model)/σ.
pub const RDBU: [(u8, u8, u8); 5] = [
    (0x21, 0x66, 0xac),
    (0x92, 0xc5, 0xde),
    (0xf7, 0xf7, 0xf7),
    (0xf4, 0xa5, 0x82),
    (0xb2, 0x18, 0x2b),
];

/// Okabe–Ito qualitative palette (black left out: it is the axes' colour).
pub const OKABE_ITO: [(u8, u8, u8); 7] = [
    (0xe6, 0x9f, 0x00),
    (0x56, 0xb4, 0xe9),
    (0x00, 0x9e, 0x73),
    (0xd5, 0x5e, 0x00),
    (0x00, 0x72, 0xb2),
    (0xcc, 0x79, 0xa7),
    (0xf0, 0xe4, 0x42),
];

/// Piecewise-linear colour through equally spaced stops, `t` in [0, 1].
pub fn ramp(stops: &[(u8, u8, u8)], t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.5
    };
    let x = t * (stops.len() - 1) as f64;
    let k = (x.floor() as usize).min(stops.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (stops[k], stops[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Colour of the angle θ (degrees), the same in every job: viridis over |θ| ∈ [0°, 180°]
/// (η12 is even in θ), stopping short of viridis' pale yellow end, which vanishes on white.
pub fn theta_colour(theta_deg: f64) -> RGBColor {
    let t = theta_deg.abs().min(180.0) / 180.0;
    ramp(&VIRIDIS, 0.9 * t)
}

/// A short number for labels.
pub fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e4).contains(&a) {
        return format!("{v:.2e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// A tick label: [`short`], with the rounding residue of a tick at zero (−5.55e-17) shown as
/// the 0 it is.
fn tick(v: f64) -> String {
    short(if v.abs() < 1e-12 { 0.0 } else { v })
}

fn font(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

fn centred(size: u32) -> TextStyle<'static> {
    font(size).pos(Pos::new(HPos::Center, VPos::Center))
}

/// Range of values with a margin (a flat curve still gets a visible axis).
fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.05 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart on `area` over the given ranges, its axes described with quantity and unit.
fn axes<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    caption: Option<&str>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, 'b>, FigureError> {
    let mut builder = ChartBuilder::on(area);
    if let Some(c) = caption {
        builder.caption(c, font(18));
    }
    let mut chart = builder
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    mesh(&mut chart, x_desc, y_desc)?;
    Ok(chart)
}

/// How a line figure shows the points' standard errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorStyle {
    /// Not drawn.
    Hidden,
    /// A vertical bar of ± one error at each point (DEM replicas).
    Bars,
    /// A translucent band of ± one error along the line (an experiment's noise level).
    Band,
}

/// What a figure of η against strain draws: the dashboard's chart options.
#[derive(Debug, Clone, Copy)]
pub struct LineFigure<'a> {
    pub quantity: Quantity,
    pub title: &'a str,
    /// The y axis' text with its unit ("η12 / η12_SS (1)" or "η12 / η0").
    pub y_label: &'a str,
    /// A logarithmic strain axis (curves hold only their points at γ > 0).
    pub log_strain: bool,
    pub errors: ErrorStyle,
}

/// Line pattern of an angle: θ < 0 dashed, so that θ and −θ (one colour) are told apart.
pub fn dashed(theta_deg: f64) -> bool {
    theta_deg < 0.0
}

/// Up to this many angles get a legend row each; more get a θ colour bar.
pub const LEGEND_ROWS: usize = 12;

/// Width of the key beside the plot: the legend never covers the data.
const KEY_WIDTH: u32 = 190;

/// η12 or η32 against strain, one line per θ in the order given (callers sort by θ), θ < 0
/// dashed, errors as bars or bands; a legend (≤ [`LEGEND_ROWS`] angles) or a θ colour bar
/// beside the plot area.
pub fn eta_vs_strain(curves: &[Curve], fig: &LineFigure<'_>) -> Result<String, FigureError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (980, 580)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (head, body) = root.split_vertically(36);
        head.draw(&Text::new(fig.title.to_string(), (490, 18), centred(17)))
            .map_err(err)?;
        let (plot, key) = body.split_horizontally(980 - KEY_WIDTH);
        let q = fig.quantity;
        let shows_errors = fig.errors != ErrorStyle::Hidden;
        let (x_lo, x_hi) = curves
            .iter()
            .flat_map(|c| c.strain.iter().copied())
            .filter(|x| x.is_finite() && (!fig.log_strain || *x > 0.0))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
        let (y0, y1) = span(curves.iter().flat_map(|c| {
            q.values(c).iter().zip(q.errors(c)).flat_map(move |(v, e)| {
                let e = if shows_errors { e.unwrap_or(0.0) } else { 0.0 };
                [v - e, v + e]
            })
        }));
        let x_desc = "strain γ since the rotation (1)";
        let mut builder = ChartBuilder::on(&plot);
        builder
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(72);
        if fig.log_strain {
            let (x0, x1) = if x_lo.is_finite() && x_hi > x_lo {
                (x_lo, x_hi)
            } else {
                (1e-3, 1.0)
            };
            let mut chart = builder
                .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                .map_err(err)?;
            mesh(&mut chart, &format!("{x_desc}, log scale"), fig.y_label)?;
            draw_curves(&mut chart, curves, fig)?;
        } else {
            let x1 = if x_hi.is_finite() { x_hi } else { 0.0 };
            let mut chart = builder
                .build_cartesian_2d(0.0..x1.max(f64::MIN_POSITIVE), y0..y1)
                .map_err(err)?;
            mesh(&mut chart, x_desc, fig.y_label)?;
            draw_curves(&mut chart, curves, fig)?;
        }
        draw_theta_key(&key, curves, fig)?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

/// The axes' mesh, quantity and unit on each axis.
fn mesh<X>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), FigureError>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .axis_desc_style(font(15))
        .label_style(font(12))
        // Only the major grid: a log axis' minor lines crowd into a grey band.
        .light_line_style(TRANSPARENT)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(err)
}

/// Each curve as a line (dashed for θ < 0) with its errors as asked.
fn draw_curves<X: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    curves: &[Curve],
    fig: &LineFigure<'_>,
) -> Result<(), FigureError> {
    let q = fig.quantity;
    for c in curves {
        let colour = theta_colour(c.theta_deg);
        let points: Vec<(f64, f64, Option<f64>)> = c
            .strain
            .iter()
            .zip(q.values(c))
            .zip(q.errors(c))
            .map(|((x, y), e)| (*x, *y, *e))
            .filter(|(x, y, _)| x.is_finite() && y.is_finite())
            .collect();
        match fig.errors {
            ErrorStyle::Band => {
                // One polygon per run of points with an error: upper edge out, lower back.
                for run in points.split(|p| p.2.is_none()).filter(|r| r.len() > 1) {
                    let mut edge: Vec<(f64, f64)> = run
                        .iter()
                        .map(|(x, y, e)| (*x, y + e.unwrap_or(0.0)))
                        .collect();
                    edge.extend(run.iter().rev().map(|(x, y, e)| (*x, y - e.unwrap_or(0.0))));
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            edge,
                            colour.mix(0.22).filled(),
                        )))
                        .map_err(err)?;
                }
            }
            ErrorStyle::Bars => {
                chart
                    .draw_series(points.iter().filter_map(|(x, y, e)| {
                        let e = (*e)?;
                        Some(PathElement::new(
                            vec![(*x, y - e), (*x, y + e)],
                            colour.stroke_width(1),
                        ))
                    }))
                    .map_err(err)?;
            }
            ErrorStyle::Hidden => {}
        }
        let line = points.iter().map(|(x, y, _)| (*x, *y));
        if dashed(c.theta_deg) {
            chart
                .draw_series(DashedLineSeries::new(line, 8, 5, colour.stroke_width(2)))
                .map_err(err)?;
        } else {
            chart
                .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// A 24 px sample of an angle's line at (x, y) on the key.
fn line_sample(area: &Area<'_>, (x, y): (i32, i32), theta_deg: f64) -> Result<(), FigureError> {
    let style = theta_colour(theta_deg).stroke_width(2);
    let pieces: Vec<(i32, i32)> = if dashed(theta_deg) {
        vec![(0, 8), (13, 21)]
    } else {
        vec![(0, 24)]
    };
    for (a, b) in pieces {
        area.draw(&PathElement::new(vec![(x + a, y), (x + b, y)], style))
            .map_err(err)?;
    }
    Ok(())
}

/// Beside the plot: a legend row per angle, or for many angles a θ colour bar (|θ| from 0°
/// to 180°) with the range and the line-style rule.
fn draw_theta_key(
    key: &Area<'_>,
    curves: &[Curve],
    fig: &LineFigure<'_>,
) -> Result<(), FigureError> {
    let left = 8;
    let mut y = 30;
    let text = |area: &Area<'_>, s: String, at: (i32, i32)| {
        area.draw(&Text::new(
            s,
            at,
            font(12).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(err)
    };
    if curves.len() <= LEGEND_ROWS {
        for c in curves {
            line_sample(key, (left, y), c.theta_deg)?;
            text(key, format!("θ = {}°", short(c.theta_deg)), (left + 32, y))?;
            y += 20;
        }
    } else {
        text(key, "|θ| (deg), colour".into(), (left, y))?;
        let (top, height, steps) = (y + 16, 260, 90);
        for k in 0..steps {
            let t = 180.0 * (k as f64 + 0.5) / steps as f64;
            let y0 = top + (height * k) / steps;
            let y1 = top + (height * (k + 1)) / steps;
            key.draw(&Rectangle::new(
                [(left, y0), (left + 18, y1)],
                theta_colour(t).filled(),
            ))
            .map_err(err)?;
        }
        for k in 0..=4 {
            let y0 = top + height * k / 4;
            text(key, format!("{}°", 45 * k), (left + 24, y0))?;
        }
        y = top + height + 24;
        let first = curves.first().map_or(0.0, |c| c.theta_deg);
        let last = curves.last().map_or(0.0, |c| c.theta_deg);
        text(key, format!("{} angles,", curves.len()), (left, y))?;
        text(
            key,
            format!("θ = {}° … {}°", short(first), short(last)),
            (left, y + 16),
        )?;
        y += 40;
    }
    if curves.iter().any(|c| dashed(c.theta_deg)) {
        y += 8;
        line_sample(key, (left, y), 0.0)?;
        text(key, "solid: θ ≥ 0".into(), (left + 32, y))?;
        line_sample(key, (left, y + 18), -1.0)?;
        text(key, "dashed: θ < 0".into(), (left + 32, y + 18))?;
        y += 36;
    }
    let note = match fig.errors {
        ErrorStyle::Bars => Some("bars: ± one standard error"),
        ErrorStyle::Band => Some("band: ± the noise level"),
        ErrorStyle::Hidden => None,
    };
    if let Some(note) = note.filter(|_| {
        curves
            .iter()
            .any(|c| fig.quantity.errors(c).iter().any(Option::is_some))
    }) {
        text(key, note.into(), (left, y + 8))?;
    }
    Ok(())
}

/// Screen point of polar (θ in degrees, radius in pixels): 0° to the right, counter-clockwise.
fn polar_xy(centre: (f64, f64), theta_deg: f64, r: f64) -> (i32, i32) {
    let t = theta_deg.to_radians();
    (
        (centre.0 + r * t.cos()).round() as i32,
        (centre.1 - r * t.sin()).round() as i32,
    )
}

/// Colour of a map value: viridis over [min, max] (η12), PuOr symmetric about 0 (η32).
pub fn map_colour(grid: &PolarGrid, v: f64) -> RGBColor {
    if grid.residual {
        let m = grid.value_max.abs().max(grid.value_min.abs());
        return ramp(&RDBU, if m > 0.0 { 0.5 + 0.5 * v / m } else { 0.5 });
    }
    match grid.quantity {
        Quantity::Eta12 => {
            let w = grid.value_max - grid.value_min;
            ramp(
                &VIRIDIS,
                if w > 0.0 {
                    (v - grid.value_min) / w
                } else {
                    0.5
                },
            )
        }
        Quantity::Eta32 => {
            let m = grid.value_max.abs().max(grid.value_min.abs());
            ramp(&PUOR, if m > 0.0 { 0.5 + 0.5 * v / m } else { 0.5 })
        }
    }
}

/// The polar sector map: one `<polygon>` per sector, nothing else drawn as a polygon.
pub fn polar(grid: &PolarGrid, title: &str) -> Result<String, FigureError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (760, 670)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let disc = Disc {
            centre: (320.0, 330.0),
            radius: 230.0,
        };
        root.draw(&Text::new(title.to_string(), (380, 24), centred(17)))
            .map_err(err)?;
        draw_hatched_disc(&root, disc)?;
        draw_sectors(&root, grid, disc)?;
        draw_mirrored_outlines(&root, grid, disc)?;
        draw_disc_axes(&root, grid, disc)?;
        draw_colour_bar(&root, grid)?;
        draw_map_legend(&root, grid)?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

/// Where the polar map's disc is drawn.
#[derive(Debug, Clone, Copy)]
struct Disc {
    centre: (f64, f64),
    radius: f64,
}

/// The SVG drawing area of a figure.
type Area<'b> = DrawingArea<SVGBackend<'b>, plotters::coord::Shift>;

/// Each sector of the grid as a filled ring segment.
fn draw_sectors(root: &Area<'_>, grid: &PolarGrid, disc: Disc) -> Result<(), FigureError> {
    let Disc { centre, radius } = disc;
    let scale = if grid.strain_max > 0.0 {
        radius / grid.strain_max
    } else {
        0.0
    };
    for s in &grid.sectors {
        let (r1, r2) = (s.strain_from * scale, s.strain_to * scale);
        let steps = (((s.theta_to_deg - s.theta_from_deg) / 2.0).ceil() as usize).max(2);
        let at = |k: usize| {
            s.theta_from_deg + (s.theta_to_deg - s.theta_from_deg) * k as f64 / steps as f64
        };
        let mut pts: Vec<(i32, i32)> = (0..=steps).map(|k| polar_xy(centre, at(k), r2)).collect();
        if r1 > 0.0 {
            pts.extend((0..=steps).rev().map(|k| polar_xy(centre, at(k), r1)));
        } else {
            pts.push(polar_xy(centre, 0.0, 0.0));
        }
        root.draw(&Polygon::new(pts, map_colour(grid, s.value).filled()))
            .map_err(err)?;
    }
    Ok(())
}

/// Grey of the "no data" hatching.
const HATCH: RGBColor = RGBColor(150, 150, 150);

/// The whole disc light grey with diagonal hatching, under the sectors: whatever no sector
/// covers (angles without data, rings past a jam) shows as hatched, never as a colour.
fn draw_hatched_disc(root: &Area<'_>, disc: Disc) -> Result<(), FigureError> {
    let Disc { centre, radius } = disc;
    root.draw(&Circle::new(
        (centre.0 as i32, centre.1 as i32),
        radius.round() as i32,
        RGBColor(238, 238, 238).filled(),
    ))
    .map_err(err)?;
    // Chords along (1, 1)/√2 every 9 px across the disc (two-point paths, no polygons).
    let (u, n) = (
        (0.5f64.sqrt(), -(0.5f64.sqrt())),
        (0.5f64.sqrt(), 0.5f64.sqrt()),
    );
    let steps = (radius / 9.0).floor() as i32;
    for k in -steps..=steps {
        let d = 9.0 * k as f64;
        let h = (radius * radius - d * d).max(0.0).sqrt();
        let p = |s: f64| {
            (
                (centre.0 + d * n.0 + s * u.0).round() as i32,
                (centre.1 + d * n.1 + s * u.1).round() as i32,
            )
        };
        root.draw(&PathElement::new(vec![p(-h), p(h)], HATCH.stroke_width(1)))
            .map_err(err)?;
    }
    Ok(())
}

/// A white outline around each angle filled by symmetry (its whole radius).
fn draw_mirrored_outlines(
    root: &Area<'_>,
    grid: &PolarGrid,
    disc: Disc,
) -> Result<(), FigureError> {
    let Disc { centre, radius } = disc;
    let scale = if grid.strain_max > 0.0 {
        radius / grid.strain_max
    } else {
        0.0
    };
    let mut done: Vec<f64> = Vec::new();
    for s in grid.sectors.iter().filter(|s| s.mirrored) {
        if done.contains(&s.theta_deg) {
            continue;
        }
        done.push(s.theta_deg);
        let outer = grid
            .sectors
            .iter()
            .filter(|x| x.theta_deg == s.theta_deg)
            .map(|x| x.strain_to)
            .fold(0.0f64, f64::max)
            * scale;
        let steps = (((s.theta_to_deg - s.theta_from_deg) / 2.0).ceil() as usize).max(2);
        let at = |k: usize| {
            s.theta_from_deg + (s.theta_to_deg - s.theta_from_deg) * k as f64 / steps as f64
        };
        let mut pts = vec![polar_xy(centre, 0.0, 0.0)];
        pts.extend((0..=steps).map(|k| polar_xy(centre, at(k), outer)));
        pts.push(polar_xy(centre, 0.0, 0.0));
        root.draw(&PathElement::new(pts, WHITE.stroke_width(2)))
            .map_err(err)?;
    }
    Ok(())
}

/// What the hatching and the outlines mean, under the colour bar.
fn draw_map_legend(root: &Area<'_>, grid: &PolarGrid) -> Result<(), FigureError> {
    let (x, y) = (40, 622);
    root.draw(&Rectangle::new(
        [(x, y), (x + 16, y + 12)],
        RGBColor(238, 238, 238).filled(),
    ))
    .map_err(err)?;
    root.draw(&PathElement::new(
        vec![(x, y + 12), (x + 12, y)],
        HATCH.stroke_width(1),
    ))
    .map_err(err)?;
    let hatched = if grid.residual {
        "hatched: not fitted (outside the fitted window or angles)"
    } else {
        "hatched: not measured"
    };
    root.draw(&Text::new(hatched, (x + 22, y), font(12)))
        .map_err(err)?;
    if grid.sectors.iter().any(|s| s.mirrored) {
        let rule = match grid.quantity {
            Quantity::Eta12 => "white outline: by symmetry η12(−θ) = η12(θ)",
            Quantity::Eta32 => "white outline: by symmetry η32(−θ) = −η32(θ)",
        };
        root.draw(&Text::new(rule, (x + 22, y + 20), font(12)))
            .map_err(err)?;
    }
    Ok(())
}

/// Angle labels around the disc, strain rings and their labels.
fn draw_disc_axes(root: &Area<'_>, grid: &PolarGrid, disc: Disc) -> Result<(), FigureError> {
    let Disc { centre, radius } = disc;
    for k in -3..=4 {
        let t = 45.0 * k as f64;
        let label = if k == 4 {
            "±180°".to_string()
        } else {
            format!("{}°", k * 45)
        };
        root.draw(&Text::new(
            label,
            polar_xy(centre, t, radius + 24.0),
            centred(13),
        ))
        .map_err(err)?;
    }
    // Rings at round strains, and the outer edge (the radius) where it is not one of them.
    let mut rings: Vec<f64> = grid.ring_labels.clone();
    if rings
        .last()
        .is_none_or(|l| *l < grid.strain_max * (1.0 - 1e-9))
    {
        rings.push(grid.strain_max);
    }
    for g in rings.into_iter().filter(|g| *g > 0.0) {
        let r = radius * g / grid.strain_max;
        root.draw(&Circle::new(
            (centre.0 as i32, centre.1 as i32),
            r.round() as i32,
            RGBColor(120, 120, 120).stroke_width(1),
        ))
        .map_err(err)?;
        let (x, y) = polar_xy(centre, -90.0, r);
        root.draw(&Text::new(
            format!("γ {}", short(g)),
            (x + 4, y - 8),
            font(11),
        ))
        .map_err(err)?;
    }
    root.draw(&Text::new(
        "radius: strain γ since the rotation (1); angle: θ",
        (40, 600),
        font(12),
    ))
    .map_err(err)?;
    Ok(())
}

/// The colour bar beside the disc, with its scale and the quantity's name.
fn draw_colour_bar(root: &Area<'_>, grid: &PolarGrid) -> Result<(), FigureError> {
    let (bx, by, bh) = (640, 110, 400);
    let bars = 100;
    let (lo, hi) = match grid.quantity {
        Quantity::Eta12 if !grid.residual => (grid.value_min, grid.value_max),
        _ => {
            let m = grid.value_max.abs().max(grid.value_min.abs());
            (-m, m)
        }
    };
    for k in 0..bars {
        let v = lo + (hi - lo) * (k as f64 + 0.5) / bars as f64;
        let y_top = by + bh - (k + 1) * bh / bars;
        let y_bottom = by + bh - k * bh / bars;
        root.draw(&Rectangle::new(
            [(bx, y_top), (bx + 22, y_bottom)],
            map_colour(grid, v).filled(),
        ))
        .map_err(err)?;
    }
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        let y = by + bh - k * bh / 4;
        root.draw(&Text::new(
            short(v),
            (bx + 28, y),
            font(12).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(err)?;
    }
    let what = match (grid.residual, grid.quantity) {
        (true, Quantity::Eta12) => "η12: (data − model)/σ",
        (true, Quantity::Eta32) => "η32: (data − model)/σ",
        (false, Quantity::Eta12) => "η12 / η12_SS",
        (false, Quantity::Eta32) => "η32 / η12_SS",
    };
    root.draw(&Text::new(what, (bx + 11, by - 22), centred(14)))
        .map_err(err)?;
    Ok(())
}

/// Per-θ features: η12_min/η12_SS and η32(0⁺)/η12_SS against θ (Fig. 2(b, c)).
pub fn features(f: &Features, title: &str) -> Result<String, FigureError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (1000, 460)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (head, body) = root.split_vertically(36);
        head.draw(&Text::new(title.to_string(), (500, 18), centred(17)))
            .map_err(err)?;
        let panels = body.split_evenly((1, 2));
        type Pick = fn(&(f64, Option<f64>, Option<f64>)) -> Option<f64>;
        let picks: [(Pick, &str); 2] = [
            (|a| a.1, "η12_min / η12_SS (1)"),
            (|a| a.2, "η32(0⁺) / η12_SS (1)"),
        ];
        for (panel, (pick, label)) in panels.iter().zip(picks) {
            let pts: Vec<(f64, f64)> = f
                .angles
                .iter()
                .filter_map(|a| pick(a).map(|v| (a.0, v)))
                .collect();
            let (x0, x1) = span(pts.iter().map(|p| p.0));
            let (y0, y1) = span(pts.iter().map(|p| p.1));
            let mut chart = axes(
                panel,
                None,
                (x0, x1),
                (y0, y1),
                "rotation angle θ (deg)",
                label,
            )?;
            let colour = RGBColor(0x00, 0x72, 0xb2);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(err)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(out)
}

/// Sine harmonics of η32(θ) against strain: a1 (sin θ) and a2 (sin 2θ), divided by η12_SS.
pub fn harmonics(f: &Features, title: &str) -> Result<String, FigureError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = span(f.harmonics.iter().map(|h| h.0));
        let (y0, y1) = span(f.harmonics.iter().flat_map(|h| [h.1, h.2]));
        let mut chart = axes(
            &root,
            Some(title),
            (x0.max(0.0), x1),
            (y0, y1),
            "strain γ since the rotation (1)",
            "amplitude / η12_SS (1)",
        )?;
        type Pick = fn(&(f64, f64, f64)) -> f64;
        let series: [(Pick, &str, usize); 2] =
            [(|h| h.1, "a1 (sin θ)", 4), (|h| h.2, "a2 (sin 2θ)", 3)];
        for (pick, name, c) in series {
            let (r, g, b) = OKABE_ITO[c];
            let colour = RGBColor(r, g, b);
            chart
                .draw_series(LineSeries::new(
                    f.harmonics.iter().map(|h| (h.0, pick(h))),
                    colour.stroke_width(2),
                ))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font(font(12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::figures::{Curve, Half, polar_grid};

    /// A residual map: RdBu centred on 0 whatever the range, its colour bar named
    /// (data − model)/σ, rings at round strains short of the radius, the hatching "not fitted".
    #[test]
    fn a_residual_map_is_diverging_about_zero_and_says_what_it_shows() {
        let mut c = Curve::new(90.0);
        for k in 0..=100 {
            let g = 0.05 + 1.387 * f64::from(k) / 100.0;
            // Skewed residuals: −1 … 3, so a scale over the values would not be centred.
            c.push(g, 0.0, -1.0 + 4.0 * f64::from(k) / 100.0);
        }
        let grid = polar_grid(&[c], Quantity::Eta32, Half::Upper, 1.0, 20, None).of_residuals();
        assert!(grid.residual);
        assert!((grid.strain_max - 1.437).abs() < 1e-12);
        assert_eq!(grid.ring_labels, vec![0.5, 1.0]);
        let m = grid.value_max.abs().max(grid.value_min.abs());
        assert_eq!(map_colour(&grid, 0.0), RGBColor(0xf7, 0xf7, 0xf7));
        assert_eq!(map_colour(&grid, m), RGBColor(0xb2, 0x18, 0x2b));
        assert_eq!(map_colour(&grid, -m), RGBColor(0x21, 0x66, 0xac));
        let svg = polar(&grid, "η32 residuals").unwrap();
        assert!(svg.contains("η32: (data − model)/σ"));
        assert!(svg.contains("hatched: not fitted"));
        for ring in ["γ 0.5", "γ 1", "γ 1.437"] {
            assert!(svg.contains(ring), "{ring}");
        }
        assert!(!svg.contains("γ 0.3592"));
        // The same values as η/η12_SS keep PuOr and their own words.
        let plain = polar_grid(&grid_curve(), Quantity::Eta32, Half::Upper, 1.0, 20, None);
        assert!(!plain.residual);
        assert!(polar(&plain, "η32").unwrap().contains("η32 / η12_SS"));
    }

    fn grid_curve() -> Vec<Curve> {
        let mut c = Curve::new(90.0);
        c.push(0.0, 1.0, 0.1);
        c.push(1.0, 1.0, -0.1);
        vec![c]
    }
}
