//! Conventional rotational rheometers' reversals as experiments
//! (`docs/experiments-files.md`, "Conventional rotational rheometers"): a constant-rate step,
//! then the same rate reversed (θ = 180°) or continued (θ = 0°). Their files hold stress,
//! rate, viscosity, torque and strain, not the cross rheometer's two forces; η32 is not
//! measured.
//!
//! This module knows the geometry (torque to stress), what each block's shear is (a constant
//! rate, signed, or why not), and which blocks are the preshear and the rotation: the
//! preshear is the constant-rate block just before the first block whose rate has the
//! opposite sign (θ = 180) or the same rate (θ = 0), unless the upload names them
//! (`preshear_block=`, `rotation_block=`). The conversion itself is the cross rheometer's
//! ([`convert`](super::convert)) with η12 from the viscosity, stress / rate or torque.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::blocks::{self, BlockUse};
use super::columns::{Channel, Mapping};
use super::convert::{Options, Setup};
use super::table::Table;
use super::{DataError, DataErrorKind, Problems, Rejected};

/// The measuring geometry of a rotational rheometer: how a torque becomes a stress.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Geometry {
    /// Parallel plates: the stress at the rim, τ_R = 2M / (π R³) (Newtonian).
    ParallelPlate {
        /// Plate radius R, m.
        radius_m: f64,
        /// Gap h, m.
        gap_m: f64,
    },
    /// Cone and plate: a uniform stress, τ = 3M / (2π R³).
    ConePlate {
        /// Cone radius R, m.
        radius_m: f64,
        /// Cone angle α, degrees.
        angle_deg: f64,
    },
}

impl Geometry {
    /// Stress per torque, Pa per N·m.
    pub fn stress_per_torque(&self) -> f64 {
        use std::f64::consts::PI;
        match *self {
            Geometry::ParallelPlate { radius_m, .. } => 2.0 / (PI * radius_m.powi(3)),
            Geometry::ConePlate { radius_m, .. } => 3.0 / (2.0 * PI * radius_m.powi(3)),
        }
    }

    pub fn formula(&self) -> &'static str {
        match self {
            Geometry::ParallelPlate { .. } => "shear_stress = 2 torque / (pi radius_m^3)",
            Geometry::ConePlate { .. } => "shear_stress = 3 torque / (2 pi radius_m^3)",
        }
    }

    /// Problems of the geometry, as (field path, message).
    pub fn problems(&self, path: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut check = |field: &str, v: f64, hi: f64| {
            if !(v.is_finite() && v > 0.0 && v <= hi) {
                out.push((
                    format!("{path}.{field}"),
                    format!("{v} is outside (0, {hi}]"),
                ));
            }
        };
        match *self {
            Geometry::ParallelPlate { radius_m, gap_m } => {
                check("radius_m", radius_m, 0.1);
                check("gap_m", gap_m, 0.01);
            }
            Geometry::ConePlate {
                radius_m,
                angle_deg,
            } => {
                check("radius_m", radius_m, 0.1);
                check("angle_deg", angle_deg, 10.0);
            }
        }
        out
    }
}

/// Which instrument measured the file.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Rheometer {
    /// The cross rheometer: two forces on a biaxial sensor.
    #[default]
    Cross,
    /// A conventional rotational rheometer; the geometry converts a torque.
    Rotational { geometry: Option<Geometry> },
}

impl Rheometer {
    pub fn is_rotational(self) -> bool {
        matches!(self, Rheometer::Rotational { .. })
    }

    /// Whether a channel found by its name is one this instrument's files have (a cross
    /// file's `Torque` column is raw, a rotational file's `Fx` too).
    pub fn reads(self, ch: Channel) -> bool {
        match ch {
            Channel::Time | Channel::Index => true,
            _ => ch.is_rotational() == self.is_rotational(),
        }
    }
}

/// A block's shear: a constant rate (1/s, signed), or why not (in words).
#[derive(Debug, Clone, PartialEq)]
pub enum Shear {
    Constant { rate: f64, rows: usize },
    Not(String),
}

/// The rate column of block `b` (a column of the table) and its unit's factor.
fn rate_column(table: &Table, b: usize, mapping: &Mapping) -> Option<(usize, f64)> {
    let block = &table.blocks[b];
    block.columns[usize::from(block.label)..]
        .iter()
        .copied()
        .find(|&c| mapping.channel_of(&table.columns[c].name) == Some(Channel::ShearRate))
        .map(|c| {
            let f = Channel::ShearRate
                .factor(&table.columns[c].unit)
                .unwrap_or(1.0);
            (c, f)
        })
}

/// The shear of block `b`.
pub fn shear(table: &Table, b: usize, mapping: &Mapping) -> Shear {
    let block = &table.blocks[b];
    let fields = &block.columns[usize::from(block.label)..];
    let Some((c, f)) = rate_column(table, b, mapping) else {
        return Shear::Not(blocks::what_it_is(table, b, fields));
    };
    let rows = table
        .rows
        .slice(block.first_row..block.first_row + block.rows);
    let rates: Vec<f64> = rows
        .iter()
        .map(|r| r.values[c] * f)
        .filter(|v| v.is_finite())
        .collect();
    match blocks::constant_rate(&rates) {
        Some(rate) => Shear::Constant {
            rate,
            rows: rates.len(),
        },
        None => Shear::Not(blocks::what_it_is(table, b, fields)),
    }
}

/// The preshear and rotation blocks of one angle (indices into the table's blocks).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pick {
    pub theta: f64,
    pub preshear: usize,
    pub rotation: usize,
}

fn title(table: &Table, b: usize) -> String {
    let block = &table.blocks[b];
    match &block.name {
        Some(n) => format!("block {} '{n}'", block.number),
        None => format!("block {} (line {})", block.number, block.line),
    }
}

/// The angle a pair of constant rates makes: 180 (reversed), 0 (continued), else none.
fn angle_of(pre: f64, rot: f64) -> Option<f64> {
    if pre * rot < 0.0 && ((rot.abs() / pre.abs()) - 1.0).abs() <= 0.1 {
        Some(180.0)
    } else if pre * rot > 0.0 && ((rot / pre) - 1.0).abs() <= 0.1 {
        Some(0.0)
    } else {
        None
    }
}

/// A block number of a parameter (the file's, 1-based) as an index.
fn block_param(table: &Table, n: usize, field: &'static str) -> Result<usize, DataError> {
    table
        .blocks
        .iter()
        .position(|b| b.number == n)
        .ok_or_else(|| {
            DataError::new(
                DataErrorKind::Protocol,
                format!(
                    "{field}={n}: the file has blocks 1 to {}",
                    table.blocks.len()
                ),
            )
            .field(field)
        })
}

/// Which blocks are each angle's preshear and rotation; every choice in words.
pub fn pick(
    table: &Table,
    mapping: &Mapping,
    setup: &Setup,
    opts: &Options,
    choices: &mut Vec<String>,
) -> Result<Vec<Pick>, Rejected> {
    let mut problems = Problems::default();
    let shears: Vec<Shear> = (0..table.blocks.len())
        .map(|b| shear(table, b, mapping))
        .collect();
    let rate_of = |b: usize| match shears[b] {
        Shear::Constant { rate, .. } => Some(rate),
        Shear::Not(_) => None,
    };
    let wanted: Vec<f64> = if opts.theta_deg.is_empty() {
        setup.thetas.clone()
    } else {
        opts.theta_deg.clone()
    };
    for t in &wanted {
        if !setup.thetas.contains(t) {
            problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "theta_deg = {t} is not an angle of the job's protocol ({:?})",
                        setup.thetas
                    ),
                )
                .field("theta_deg"),
            );
        }
    }
    if let Some(r) = problems.rejected() {
        return Err(r);
    }
    let mut picks: Vec<Pick> = Vec::new();
    if opts.preshear_block.is_some() || opts.rotation_block.is_some() {
        let (pre, rot) = match (opts.preshear_block, opts.rotation_block) {
            (Some(p), Some(r)) => (
                block_param(table, p, "preshear_block"),
                block_param(table, r, "rotation_block"),
            ),
            (Some(p), None) => {
                let p = block_param(table, p, "preshear_block");
                let r = p.clone().and_then(|p| {
                    (p + 1 < table.blocks.len())
                        .then_some(p + 1)
                        .ok_or_else(|| {
                            DataError::new(
                                DataErrorKind::Protocol,
                                "the preshear block is the file's last: give rotation_block",
                            )
                            .field("rotation_block")
                        })
                });
                (p, r)
            }
            (None, Some(r)) => {
                let r = block_param(table, r, "rotation_block");
                let p = r.clone().and_then(|r| {
                    r.checked_sub(1).ok_or_else(|| {
                        DataError::new(
                            DataErrorKind::Protocol,
                            "the rotation block is the file's first: give preshear_block",
                        )
                        .field("preshear_block")
                    })
                });
                (p, r)
            }
            (None, None) => unreachable!("one of them is given"),
        };
        let (pre, rot) = match (pre, rot) {
            (Ok(p), Ok(r)) => (p, r),
            (p, r) => {
                p.err()
                    .into_iter()
                    .chain(r.err())
                    .for_each(|e| problems.push(e));
                return Err(problems.rejected().unwrap_or_else(none_recorded));
            }
        };
        if pre >= rot {
            problems.push(
                DataError::new(
                    DataErrorKind::Protocol,
                    format!(
                        "the preshear ({}) must come before the rotation ({})",
                        title(table, pre),
                        title(table, rot)
                    ),
                )
                .field("rotation_block"),
            );
        }
        for (b, field) in [(pre, "preshear_block"), (rot, "rotation_block")] {
            if let Shear::Not(why) = &shears[b] {
                problems.push(
                    DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "{}: {why}: not a constant-rate step, so neither a preshear nor a \
                             rotation",
                            title(table, b)
                        ),
                    )
                    .at(table.blocks[b].line, None)
                    .field(field),
                );
            }
        }
        if let Some(r) = problems.rejected() {
            return Err(r);
        }
        let (rp, rr) = (rate_of(pre).unwrap_or(0.0), rate_of(rot).unwrap_or(0.0));
        let theta = match (angle_of(rp, rr), &wanted[..]) {
            (Some(t), _) if wanted.contains(&t) => t,
            (t, _) => {
                problems.push(
                    DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "{} shears at {} 1/s and {} at {} 1/s: {}, and the job asks for \
                             θ = {:?}",
                            title(table, pre),
                            rp,
                            title(table, rot),
                            rr,
                            match t {
                                Some(t) => format!("θ = {t}"),
                                None => "neither a reversal nor a continuation of one rate".into(),
                            },
                            wanted
                        ),
                    )
                    .at(table.blocks[rot].line, None)
                    .field("rotation_block"),
                );
                return Err(problems.rejected().unwrap_or_else(none_recorded));
            }
        };
        choices.push(format!(
            "theta_deg = {theta}: {} is the preshear and {} the rotation (preshear_block, \
             rotation_block)",
            title(table, pre),
            title(table, rot)
        ));
        picks.push(Pick {
            theta,
            preshear: pre,
            rotation: rot,
        });
    } else {
        for &theta in &wanted {
            let found = (1..table.blocks.len()).find(|&k| {
                let taken = picks
                    .iter()
                    .any(|p| [p.preshear, p.rotation].contains(&k) || p.rotation == k - 1);
                !taken
                    && rate_of(k - 1)
                        .zip(rate_of(k))
                        .and_then(|(a, b)| angle_of(a, b))
                        == Some(theta)
            });
            match found {
                Some(k) => {
                    choices.push(format!(
                        "theta_deg = {theta}: {} is the preshear and {} the rotation: the first \
                         constant-rate block {} the rate of the block before it",
                        title(table, k - 1),
                        title(table, k),
                        if theta == 180.0 {
                            "that reverses"
                        } else {
                            "that continues"
                        }
                    ));
                    picks.push(Pick {
                        theta,
                        preshear: k - 1,
                        rotation: k,
                    });
                }
                None if opts.theta_deg.is_empty() && wanted.len() > 1 => choices.push(format!(
                    "theta_deg = {theta}: no pair of constant-rate blocks for it in this file"
                )),
                None => {
                    let words: Vec<String> = (0..table.blocks.len())
                        .map(|b| match &shears[b] {
                            Shear::Constant { rate, rows } => format!(
                                "{}: a constant shear rate of {} 1/s over {rows} rows",
                                title(table, b),
                                blocks::short(*rate)
                            ),
                            Shear::Not(why) => format!("{}: {why}", title(table, b)),
                        })
                        .collect();
                    problems.push(
                        DataError::new(
                            DataErrorKind::Protocol,
                            format!(
                                "theta_deg = {theta}: no constant-rate block followed by one \
                                 {} (the preshear, then the rotation); name them with \
                                 preshear_block= and rotation_block=. The blocks: {}",
                                if theta == 180.0 {
                                    "of the opposite rate"
                                } else {
                                    "of the same rate"
                                },
                                words.join("; ")
                            ),
                        )
                        .at(table.header_line(), None)
                        .field("rotation_block"),
                    );
                }
            }
        }
    }
    // The rate the job states is the rate of the file.
    for p in &picks {
        for b in [p.preshear, p.rotation] {
            let r = rate_of(b).unwrap_or(f64::NAN);
            let off = (r.abs() / setup.rate - 1.0).abs();
            if off.is_nan() || off > 0.1 {
                problems.push(
                    DataError::new(
                        DataErrorKind::Protocol,
                        format!(
                            "{} shears at {} 1/s, the job's protocol.rate is {} 1/s",
                            title(table, b),
                            blocks::short(r),
                            setup.rate
                        ),
                    )
                    .at(table.blocks[b].line, None)
                    .field("shear_rate"),
                );
            }
        }
    }
    if picks.is_empty() && problems.is_empty() {
        problems.push(
            DataError::new(
                DataErrorKind::Protocol,
                "no angle of the job's protocol found in this file",
            )
            .field("theta_deg"),
        );
    }
    problems.result(picks)
}

fn none_recorded() -> Rejected {
    DataError::new(DataErrorKind::Syntax, "no problem recorded").into()
}

/// Every block in words, for a rotational conversion: the picked blocks used, the others
/// with what they are.
pub fn judge(table: &Table, mapping: &Mapping, picks: &[Pick]) -> Vec<BlockUse> {
    (0..table.blocks.len())
        .map(|b| {
            let role = picks.iter().find_map(|p| {
                if p.preshear == b {
                    Some(format!("the preshear of θ = {}", p.theta))
                } else if p.rotation == b {
                    Some(format!("the rotation to θ = {}", p.theta))
                } else {
                    None
                }
            });
            let what = match shear(table, b, mapping) {
                Shear::Constant { rate, rows } => format!(
                    "a constant shear rate of {} 1/s over {rows} rows",
                    blocks::short(rate)
                ),
                Shear::Not(why) => why,
            };
            match role {
                Some(r) => BlockUse {
                    used: true,
                    words: format!("{}: {what}: {r}: converted", title(table, b)),
                },
                None => BlockUse {
                    used: false,
                    words: format!("{}: {what}: not used", title(table, b)),
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_torque_becomes_the_stress_of_its_geometry() {
        // R = 25 mm: 2/(π R³) = 40 743.7 Pa per N·m for plates, 3/4 of it for a cone.
        let plate = Geometry::ParallelPlate {
            radius_m: 0.025,
            gap_m: 1e-3,
        };
        let cone = Geometry::ConePlate {
            radius_m: 0.025,
            angle_deg: 1.0,
        };
        assert!((plate.stress_per_torque() - 40_743.665_431).abs() < 1e-3);
        assert!((cone.stress_per_torque() / plate.stress_per_torque() - 0.75).abs() < 1e-15);
        assert!(cone.problems("instrument.geometry").is_empty());
        let bad = Geometry::ConePlate {
            radius_m: 0.0,
            angle_deg: 1.0,
        };
        assert_eq!(bad.problems("g")[0].0, "g.radius_m");
    }

    #[test]
    fn opposite_rates_are_a_reversal_and_equal_ones_a_continuation() {
        assert_eq!(angle_of(0.5, -0.5), Some(180.0));
        assert_eq!(angle_of(-0.5, 0.52), Some(180.0));
        assert_eq!(angle_of(0.5, 0.5), Some(0.0));
        assert_eq!(angle_of(0.5, -5.0), None);
        assert_eq!(angle_of(0.5, 0.1), None);
    }
}
