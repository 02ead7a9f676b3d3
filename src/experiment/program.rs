//! A flow program's run on the cross rheometer (`protocol.programs`, docs/programs.md): from
//! a file of forces on the stage axes (and optionally the stage positions) to points keyed
//! by (program, segment, segment strain), in the frame of the plate's velocity at each
//! sample.
//!
//! - The file is one program's run: its preshear rows, then the program from the rotation
//!   time on (`rotation_at_s`, as for a θ file). Which program: the `program` parameter, or
//!   the job's only one. A θ-style file (an angle given, or forces already in one angle's
//!   flow frame) is refused: a program's direction changes along the run.
//! - Strain since the program's start is rate · (t − t_rot) (the stages hold the speed,
//!   force control included: only the direction is free); with stage positions, the path
//!   the plate took: the first sample's rate · (t − t_rot), then Σ |Δr| / gap between
//!   samples. A sample at a segment's end is the next segment's 0⁺.
//! - The velocity direction ψ of a sample is the program's (`shear`: d, `turn`: from + (to −
//!   from) · s / strain). With stage positions, the direction of the plate's motion between
//!   its neighbouring samples in the same segment (a chord, which for the arcs of a turn at a
//!   steady rate is the tangent at the middle sample) must agree with it within
//!   [`DIRECTION_TOLERANCE_DEG`]. A `force` segment's ψ is an output: it is the direction
//!   of the positions' chord, so such a segment needs positions.
//! - F∥ = Fx cos ψ − Fz sin ψ, F⊥ = Fx sin ψ + Fz cos ψ (the stage-axis rule of a θ file,
//!   with ψ for θ); η = F / (S · rate) / η0.

use serde::{Deserialize, Serialize};

use super::columns::{Channel, ForceAxes};
use super::convert::{Channels, Measured, Options, ProgramColumns, RawColumns, Segment, Setup};
use super::table::Table;
use super::{DataError, DataErrorKind, Problems, Rejected};
use crate::job::program::{Program, Segment as ProgramSegment};

/// Largest angle between the stages' motion (from their positions) and the program's
/// velocity direction, degrees. Stage positions resolve the direction of a chord between
/// neighbouring samples to about their noise over the chord's length; 5° is well above
/// that for a micrometre-resolved stage at the study's 3e-3 strain resolution and 1 mm gap
/// (0.1 µm / 6 µm ≈ 1°), and well below any direction change a program would make.
pub const DIRECTION_TOLERANCE_DEG: f64 = 5.0;

/// How a program file's velocity directions were found, kept with its provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgramMeta {
    /// Index of the program in `protocol.programs`.
    pub program: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    pub segments: usize,
    /// The program's strain.
    pub strain: f64,
    /// `program` (no positions), or `program, checked against the stage positions`, or,
    /// with force segments, `... ; force segments: the stage positions`.
    pub direction_from: String,
    pub direction_tolerance_deg: f64,
    /// Largest angle between the positions' direction and the program's (shear and turn
    /// segments), degrees; `None` without positions.
    pub max_direction_difference_deg: Option<f64>,
}

/// An angle in (−180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// The velocity direction a segment sets at segment strain `s` (`None`: force control).
pub fn program_direction(segment: &ProgramSegment, s: f64) -> Option<f64> {
    match segment {
        ProgramSegment::Shear(d) => Some(d.direction_deg),
        ProgramSegment::Turn(t) => Some(t.from_deg + (t.to_deg - t.from_deg) * s / t.strain),
        ProgramSegment::Force(_) | ProgramSegment::Flow(_) => None,
    }
}

/// Which program a file is, and refusal of a θ-style file, every problem at once.
pub fn which(
    table: &Table,
    ch: &Channels,
    setup: &Setup,
    opts: &Options,
    choices: &mut Vec<String>,
) -> Result<usize, Rejected> {
    let mut problems = Problems::default();
    let hl = table.header_line();
    let field_of = |c: Channel| ch.get(c).map(|a| table.columns[a.column].field);
    let theta_meta = table.blocks.iter().find(|b| {
        b.meta
            .iter()
            .any(|(k, _)| Channel::of(k) == Some(Channel::Theta))
    });
    if ch.get(Channel::Theta).is_some() || !opts.theta_deg.is_empty() || theta_meta.is_some() {
        let line = theta_meta.map_or(hl, |b| b.line);
        problems.push(
            DataError::new(
                DataErrorKind::Protocol,
                "a θ-style file for a program job: the job runs protocol.programs, whose \
                 velocity direction is set by each segment (and read from the stage \
                 positions), not one angle per file; leave theta_deg out and pass program=K",
            )
            .at(line, field_of(Channel::Theta))
            .field("theta_deg"),
        );
    }
    if ch.get(Channel::FParallel).is_some() || ch.get(Channel::FPerp).is_some() {
        problems.push(
            DataError::new(
                DataErrorKind::Column,
                "forces as F_parallel/F_perp are in the flow frame of one angle; a program's \
                 direction changes along the run: give the sensor's Fx and Fz with \
                 force_axes=stage (x along the preshear direction, z along its vorticity)",
            )
            .at(
                hl,
                field_of(Channel::FParallel).or(field_of(Channel::FPerp)),
            )
            .field("F_parallel"),
        );
    } else if ch.force_axes == Some(ForceAxes::Flow) {
        problems.push(
            DataError::new(
                DataErrorKind::Protocol,
                "force_axes=flow puts Fx/Fz in the frame of one angle; a program job's forces \
                 are on the stage axes: force_axes=stage",
            )
            .at(hl, field_of(Channel::Fx))
            .field("force_axes"),
        );
    }
    let n = setup.programs.len();
    let k = match opts.program {
        Some(k) if k < n => Some(k),
        Some(k) => {
            problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!("program {k} is not in the job: it has {n} (0 to {})", n - 1),
                )
                .field("program"),
            );
            None
        }
        None if n == 1 => {
            choices.push("program 0: the job's only program".into());
            Some(0)
        }
        None => {
            problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!("which program? The job has {n}: pass program=K (from 0)"),
                )
                .field("program"),
            );
            None
        }
    };
    match (problems.rejected(), k) {
        (Some(r), _) => Err(r),
        (None, Some(k)) => Ok(k),
        (None, None) => Err(DataError::new(DataErrorKind::Protocol, "no program").into()),
    }
}

/// Where a sample lies in its program: segment index and segment strain.
fn locate(starts: &[f64], strain: f64, tol: f64) -> (usize, f64) {
    let j = starts
        .partition_point(|s| *s <= strain + tol)
        .saturating_sub(1);
    (j, (strain - starts[j]).max(0.0))
}

/// The points of one program's run (`seg`: its preshear and post-rotation rows), with their
/// raw channels and how their directions were found.
pub fn points(
    table: &Table,
    seg: &Segment<'_>,
    ch: &Channels,
    setup: &Setup,
    to_pa_s: f64,
    k: usize,
) -> Result<(Measured, RawColumns, ProgramMeta), DataError> {
    let program: &Program = &setup.programs[k];
    let (post, t_rot) = (seg.post, seg.t_rot);
    let time_field = ch.get(Channel::Time).map(|a| table.columns[a.column].field);
    let mut starts = Vec::with_capacity(program.segments.len());
    let mut total = 0.0;
    for s in &program.segments {
        starts.push(total);
        total += s.strain();
    }
    let tol = 1e-3 * setup.rate * super::convert::median_step(ch, post);
    let n = post.len();
    // Stage positions, m, when the file has them.
    let positions: Option<Vec<(f64, f64)>> =
        ch.get(Channel::X).zip(ch.get(Channel::Z)).map(|(x, z)| {
            post.iter()
                .map(|r| (r.values[x.column] * x.factor, r.values[z.column] * z.factor))
                .collect()
        });
    let x_field = ch.get(Channel::X).map(|a| table.columns[a.column].field);
    // With positions, the strain is the path the plate took: the first sample's nominal
    // strain, then ∫ |dr| / gap along the stages' positions (the motion made, not the one
    // asked for: a stage that runs slow gives less strain than rate × time).
    let path: Option<Vec<f64>> = match &positions {
        None => None,
        Some(pos) => {
            let mut out = Vec::with_capacity(n);
            let mut g = setup.rate * (ch.time(&post.get(0)) - t_rot);
            for i in 0..n {
                if i > 0 {
                    let (dx, dz) = (pos[i].0 - pos[i - 1].0, pos[i].1 - pos[i - 1].1);
                    g += dx.hypot(dz) / setup.gap_m;
                }
                if !g.is_finite() {
                    return Err(DataError::new(
                        DataErrorKind::Value,
                        "a stage position is empty or not a number: the strain along the path \
                         cannot be read",
                    )
                    .at(post.get(i).line, x_field)
                    .field("x"));
                }
                out.push(g);
            }
            Some(out)
        }
    };
    let mut strain = Vec::with_capacity(n);
    let mut place = Vec::with_capacity(n);
    for (i, r) in post.iter().enumerate() {
        let g = match &path {
            Some(p) => p[i],
            None => setup.rate * (ch.time(&r) - t_rot),
        };
        if g > 1.05 * total + 0.01 {
            return Err(DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "program {k}: strain {g} after the program's start at t = {t_rot} s, \
                     beyond the program's {total}: does the file start with the preshear? \
                     Pass rotation_at_s"
                ),
            )
            .at(r.line, time_field)
            .field("rotation_at_s"));
        }
        strain.push(g);
        place.push(locate(&starts, g, tol));
    }
    // The direction of the chord between sample i's neighbours in its segment.
    let chord = |pos: &[(f64, f64)], i: usize| -> Option<f64> {
        let lo = if i > 0 && place[i - 1].0 == place[i].0 {
            i - 1
        } else {
            i
        };
        let hi = if i + 1 < n && place[i + 1].0 == place[i].0 {
            i + 1
        } else {
            i
        };
        let (dx, dz) = (pos[hi].0 - pos[lo].0, pos[hi].1 - pos[lo].1);
        // u(ψ) = (cos ψ, −sin ψ) on (x, z).
        (dx != 0.0 || dz != 0.0).then(|| (-dz).atan2(dx).to_degrees())
    };
    let mut m = Measured::with_capacity(k as f64, n);
    m.program = Some(ProgramColumns {
        program: k as u32,
        segment: Vec::with_capacity(n),
        segment_strain: Vec::with_capacity(n),
        direction_deg: Vec::with_capacity(n),
    });
    let mut raw = RawColumns::for_table(table, n);
    let mut worst: Option<f64> = None;
    let mut forced = false;
    for (i, r) in post.iter().enumerate() {
        let (j, s) = place[i];
        let segment = &program.segments[j];
        let at = format!(
            "program {k}, segment {j} ({}) at segment strain {s:.6}",
            segment.name()
        );
        let moved = positions.as_deref().map(|p| chord(p, i));
        let psi = match (program_direction(segment, s), moved) {
            (Some(d), None) | (Some(d), Some(None)) => d,
            (Some(d), Some(Some(p))) => {
                let diff = wrap_deg(p - d);
                if diff.abs() > DIRECTION_TOLERANCE_DEG {
                    return Err(DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "{at}: the stage positions move along {p:.3}°, the program's \
                             velocity is along {d:.3}°: {:.3}° apart, beyond the tolerance of \
                             {DIRECTION_TOLERANCE_DEG}° (are x and z the stages' positions, in \
                             the job's axes: x along the preshear, z along its vorticity?)",
                            diff.abs()
                        ),
                    )
                    .at(r.line, x_field)
                    .field("x"));
                }
                worst = Some(worst.map_or(diff.abs(), |w: f64| w.max(diff.abs())));
                d
            }
            (None, None) => {
                return Err(DataError::new(
                    DataErrorKind::Column,
                    format!(
                        "{at}: force control, whose velocity direction ψ is an output: it \
                         comes from the stage positions, and the file has no x and z columns"
                    ),
                )
                .at(r.line, None)
                .field("x"));
            }
            (None, Some(None)) => {
                return Err(DataError::new(
                    DataErrorKind::Value,
                    format!(
                        "{at}: the stages do not move between this sample's neighbours, so \
                         the velocity direction of force control cannot be read"
                    ),
                )
                .at(r.line, x_field)
                .field("x"));
            }
            (None, Some(Some(p))) => {
                forced = true;
                let d = match segment {
                    ProgramSegment::Force(f) => f.direction_deg,
                    _ => 0.0,
                };
                d + wrap_deg(p - d)
            }
        };
        let (f12, f32) = ch.forces(&r, psi);
        m.strain.push(strain[i]);
        m.eta12.push(f12 * to_pa_s / setup.eta0_pa_s);
        m.eta32.push(f32 * to_pa_s / setup.eta0_pa_s);
        if let Some(c) = m.program.as_mut() {
            c.segment.push(j as u32);
            c.segment_strain.push(s);
            c.direction_deg.push(psi);
        }
        raw.push(table, &r);
    }
    let mut direction_from = match positions {
        None => "program".to_string(),
        Some(_) => "program, checked against the stage positions".to_string(),
    };
    if forced {
        direction_from.push_str("; force segments: the stage positions");
    }
    let meta = ProgramMeta {
        program: k,
        label: program.label.clone(),
        segments: program.segments.len(),
        strain: total,
        direction_from,
        direction_tolerance_deg: DIRECTION_TOLERANCE_DEG,
        max_direction_difference_deg: worst,
    };
    Ok((m, raw, meta))
}

/// The features of a converted program's points, with their errors: the noise of one
/// sample and η12_SS's error from the conversion's `meta` (`eta0_pa_s` turns the latter into
/// η0 units), η at 0⁺ read at `first_usable_strain`.
pub fn features(
    program: &Program,
    points: &[crate::series::Point],
    meta: &super::convert::AngleMeta,
    eta0_pa_s: f64,
    first_usable_strain: f64,
) -> crate::analysis::program::ProgramFeatures {
    use crate::analysis::program::{Noise, measured_features};
    let noise = Noise {
        eta12: meta.noise_eta12.unwrap_or(0.0),
        eta32: meta.noise_eta32.unwrap_or(0.0),
        eta12_ss_err: meta.eta12_ss_err_pa_s.map_or(0.0, |e| e / eta0_pa_s),
        first_usable_strain,
    };
    let plan =
        crate::job::program::ProgramPlan::resolve(program, &crate::job::OutputSpec::default());
    measured_features(&plan, points, Some(meta.eta12_ss), &noise)
}

/// The noise of one sample from second differences within each segment (η jumps where the
/// direction does), pooled: Σ (y₊ − 2y + y₋)² / (6 Σ (n_j − 2)); needs 3 differences.
pub fn pooled_noise(y: &[f64], segment: &[u32]) -> Option<f64> {
    let (mut ss, mut count) = (0.0, 0usize);
    for i in 1..y.len().saturating_sub(1) {
        if segment[i - 1] == segment[i] && segment[i + 1] == segment[i] {
            ss += (y[i + 1] - 2.0 * y[i] + y[i - 1]).powi(2);
            count += 1;
        }
    }
    (count >= 3).then(|| (ss / (6.0 * count as f64)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_the_half_open_circle() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(360.0 + 5.0), 5.0);
        assert!((wrap_deg(-355.0) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_sample_at_a_segments_end_is_the_next_segments_zero() {
        let starts = [0.0, 0.5, 1.5];
        assert_eq!(locate(&starts, 0.25, 1e-9), (0, 0.25));
        assert_eq!(locate(&starts, 0.5 - 1e-12, 1e-9), (1, 0.0));
        let (j, s) = locate(&starts, 2.0, 1e-9);
        assert_eq!(j, 2);
        assert!((s - 0.5).abs() < 1e-15);
    }

    #[test]
    fn pooled_noise_ignores_the_jumps_between_segments() {
        // Two flat segments with a jump between them: no noise.
        let y = [1.0, 1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 5.0];
        let seg = [0, 0, 0, 0, 1, 1, 1, 1];
        assert_eq!(pooled_noise(&y, &seg), Some(0.0));
        // The estimate over the whole run sees the jump as noise.
        assert!(super::super::convert::noise(&y).unwrap() > 0.9);
    }
}
