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
use super::table::{Block, Table};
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

    /// Strain per radian of the measuring system's deflection: R/h at the rim of parallel
    /// plates (where the stress is taken), 1/α for a cone (a uniform strain).
    pub fn strain_per_radian(&self) -> f64 {
        match *self {
            Geometry::ParallelPlate { radius_m, gap_m } => radius_m / gap_m,
            Geometry::ConePlate { angle_deg, .. } => 1.0 / angle_deg.to_radians(),
        }
    }

    /// The strain formula of [`strain_per_radian`](Self::strain_per_radian), for the
    /// provenance.
    pub fn strain_formula(&self) -> &'static str {
        match self {
            Geometry::ParallelPlate { .. } => "strain = deflection_angle radius_m / gap_m",
            Geometry::ConePlate { .. } => "strain = deflection_angle / angle_rad",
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

/// A block's shear: a constant rate (1/s, signed), a rest, or why neither (in words).
#[derive(Debug, Clone, PartialEq)]
pub enum Shear {
    Constant {
        rate: f64,
        rows: usize,
    },
    /// At rest: four rows in five at most [`REST_FRACTION`] of the job's rate.
    Rest {
        rows: usize,
    },
    Not(String),
}

/// Rows whose |rate| is at most this fraction of the job's `protocol.rate` are at rest (an
/// instrument at rest reads a rate of noise, not zero).
pub const REST_FRACTION: f64 = 0.01;

/// Fewer rows than this in one sign of the rate, between two steps of a block, are the
/// passage from one rate to the next (the motor's deceleration): they go with the step
/// that follows, whose start-up they are.
pub const PASSAGE_ROWS: usize = 3;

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

/// The rates of rows `range` of the table (1/s), the empty cells left out.
fn rates(table: &Table, range: std::ops::Range<usize>, (c, f): (usize, f64)) -> Vec<f64> {
    table
        .rows
        .slice(range)
        .iter()
        .map(|r| r.values[c] * f)
        .filter(|v| v.is_finite())
        .collect()
}

/// The shear of rates: a rest, a constant rate, or neither.
fn shear_of(rates: &[f64], job_rate: f64) -> Option<Shear> {
    let still = rates
        .iter()
        .filter(|v| v.abs() <= REST_FRACTION * job_rate)
        .count();
    if !rates.is_empty() && still * 5 >= rates.len() * 4 {
        return Some(Shear::Rest { rows: rates.len() });
    }
    blocks::constant_rate(rates).map(|rate| Shear::Constant {
        rate,
        rows: rates.len(),
    })
}

/// The shear of block `b`, a rest judged against the job's rate.
pub fn shear(table: &Table, b: usize, mapping: &Mapping, job_rate: f64) -> Shear {
    let block = &table.blocks[b];
    let fields = &block.columns[usize::from(block.label)..];
    let Some(col) = rate_column(table, b, mapping) else {
        return Shear::Not(blocks::what_it_is(table, b, fields));
    };
    let rates = rates(table, block.first_row..block.first_row + block.rows, col);
    shear_of(&rates, job_rate).unwrap_or_else(|| Shear::Not(blocks::what_it_is(table, b, fields)))
}

/// Steps inside one block: a block whose rate changes sign (a reversal inside one step) or
/// stops (a rest), in runs each of which is a constant rate or a rest, is read as one block
/// per run, named by its lines, so that the preshear, a rest and the rotation are picked
/// from them as from separate steps. A block of any other shear (a flow curve, an
/// oscillation) stays whole. The table of the split blocks (none when no block splits) and
/// the choices in words.
pub fn split_steps(
    table: &Table,
    mapping: &Mapping,
    job_rate: f64,
) -> (Option<Table>, Vec<String>) {
    let mut out: Vec<Block> = Vec::with_capacity(table.blocks.len());
    let mut words = Vec::new();
    for (b, block) in table.blocks.iter().enumerate() {
        let parts = rate_column(table, b, mapping)
            .map(|col| steps_of(table, block, col, job_rate))
            .unwrap_or_default();
        if parts.len() < 2 {
            out.push(block.clone());
            continue;
        }
        let base = block.name.clone();
        let mut said = Vec::new();
        for (k, (range, shear)) in parts.iter().enumerate() {
            let rows = table.rows.slice(range.clone());
            let (a, z) = (rows.get(0).line, rows.get(rows.len() - 1).line);
            let lines = format!("lines {a}–{z}");
            said.push(format!(
                "{lines} ({})",
                match shear {
                    Shear::Constant { rate, .. } =>
                        format!("a constant shear rate of {} 1/s", blocks::short(*rate)),
                    Shear::Rest { .. } => "at rest".into(),
                    Shear::Not(w) => w.clone(),
                }
            ));
            out.push(Block {
                name: Some(match &base {
                    Some(n) => format!("{n} ({lines})"),
                    None => lines,
                }),
                line: if k == 0 { block.line } else { a },
                first_row: range.start,
                rows: range.len(),
                ..block.clone()
            });
        }
        words.push(format!(
            "{}: its shear rate changes within the block: read as {} steps, {}",
            title(table, b),
            parts.len(),
            said.join(", ")
        ));
    }
    // The blocks must hold every row, in order, for their rows to be regrouped.
    let whole = table
        .blocks
        .iter()
        .try_fold(0, |at, b| (b.first_row == at).then_some(at + b.rows))
        == Some(table.rows.len());
    if words.is_empty() || !whole {
        return (None, Vec::new());
    }
    (Some(table.regrouped(out)), words)
}

/// The runs of one sign of the rate (+, −, at rest) of a block's rows, as row ranges of the
/// table, when every run is a constant rate or a rest; else none.
fn steps_of(
    table: &Table,
    block: &Block,
    col: (usize, f64),
    job_rate: f64,
) -> Vec<(std::ops::Range<usize>, Shear)> {
    let (c, f) = col;
    let sign = |i: usize| {
        let v = table.rows.get(i).values[c] * f;
        if !v.is_finite() {
            None
        } else if v.abs() <= REST_FRACTION * job_rate {
            Some(0)
        } else {
            Some(if v > 0.0 { 1 } else { -1 })
        }
    };
    let end = block.first_row + block.rows;
    // (sign, first row, end row); an empty cell goes with the run it is in.
    let mut runs: Vec<(i8, usize, usize)> = Vec::new();
    for i in block.first_row..end {
        // 2: no rate yet (empty cells at the block's start).
        match (sign(i), runs.last_mut()) {
            (Some(s), Some(run)) if run.0 == s || run.0 == 2 => {
                run.0 = s;
                run.2 = i + 1;
            }
            (None, Some(run)) => run.2 = i + 1,
            (s, _) => runs.push((s.unwrap_or(2), i, i + 1)),
        }
    }
    // A short run is the passage into the next (or, last, the end of the one before).
    let mut merged: Vec<(i8, usize, usize)> = Vec::new();
    let mut carry: Option<usize> = None;
    for (k, &(s, a, z)) in runs.iter().enumerate() {
        let start = carry.take().unwrap_or(a);
        if z - a < PASSAGE_ROWS && k + 1 < runs.len() {
            carry = Some(start);
            continue;
        }
        match merged.last_mut() {
            Some(last) if last.0 == s || z - a < PASSAGE_ROWS => last.2 = z,
            _ => merged.push((s, start, z)),
        }
    }
    if merged.len() < 2 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(merged.len());
    for (_, a, z) in merged {
        match shear_of(&rates(table, a..z, col), job_rate) {
            Some(sh) => out.push((a..z, sh)),
            None => return Vec::new(),
        }
    }
    out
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

/// A block number of a parameter (the file's, 1-based) as an index: of a block read as
/// several steps ([`split_steps`]), its first step for the preshear, its last for the
/// rotation.
fn block_param(table: &Table, n: usize, field: &'static str) -> Result<usize, DataError> {
    let is = |b: &Block| b.number == n;
    let found = if field == "rotation_block" {
        table.blocks.iter().rposition(is)
    } else {
        table.blocks.iter().position(is)
    };
    let last = table.blocks.last().map_or(0, |b| b.number);
    found.ok_or_else(|| {
        DataError::new(
            DataErrorKind::Protocol,
            format!("{field}={n}: the file has blocks 1 to {last}"),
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
        .map(|b| shear(table, b, mapping, setup.rate))
        .collect();
    let rate_of = |b: usize| match shears[b] {
        Shear::Constant { rate, .. } => Some(rate),
        Shear::Rest { .. } | Shear::Not(_) => None,
    };
    let resting = |b: usize| matches!(shears[b], Shear::Rest { .. });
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
            let why = match &shears[b] {
                Shear::Not(why) => Some(why.clone()),
                Shear::Rest { .. } => Some("at rest".to_string()),
                Shear::Constant { .. } => None,
            };
            if let Some(why) = why {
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
            // The preshear is the block before the rotation, or the one before a rest.
            let before = |k: usize| {
                if k >= 2 && resting(k - 1) {
                    k - 2
                } else {
                    k - 1
                }
            };
            let found = (1..table.blocks.len()).find(|&k| {
                let pre = before(k);
                let taken = picks.iter().any(|p| {
                    [p.preshear, p.rotation].contains(&k) || [p.preshear, p.rotation].contains(&pre)
                });
                !taken
                    && rate_of(pre)
                        .zip(rate_of(k))
                        .and_then(|(a, b)| angle_of(a, b))
                        == Some(theta)
            });
            match found {
                Some(k) => {
                    let pre = before(k);
                    choices.push(format!(
                        "theta_deg = {theta}: {} is the preshear and {} the rotation: the first \
                         constant-rate block {} the rate of the block before it{}",
                        title(table, pre),
                        title(table, k),
                        if theta == 180.0 {
                            "that reverses"
                        } else {
                            "that continues"
                        },
                        if pre + 1 < k {
                            format!(" ({} between them is at rest)", title(table, pre + 1))
                        } else {
                            String::new()
                        }
                    ));
                    picks.push(Pick {
                        theta,
                        preshear: pre,
                        rotation: k,
                    });
                }
                None if opts.theta_deg.is_empty() && wanted.len() > 1 => choices.push(format!(
                    "theta_deg = {theta}: no pair of constant-rate blocks for it in this file"
                )),
                None => {
                    let words: Vec<String> = (0..table.blocks.len())
                        .map(|b| match &shears[b] {
                            Shear::Rest { rows } => {
                                format!("{}: at rest over {rows} rows", title(table, b))
                            }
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
/// with what they are (a rest between a preshear and its rotation said so).
pub fn judge(table: &Table, mapping: &Mapping, picks: &[Pick], job_rate: f64) -> Vec<BlockUse> {
    (0..table.blocks.len())
        .map(|b| {
            let shear = shear(table, b, mapping, job_rate);
            let role = picks.iter().find_map(|p| {
                if p.preshear == b {
                    Some(format!("the preshear of θ = {}", p.theta))
                } else if p.rotation == b {
                    Some(format!("the rotation to θ = {}", p.theta))
                } else {
                    None
                }
            });
            let rest = picks
                .iter()
                .find(|p| p.preshear < b && b < p.rotation)
                .filter(|_| matches!(shear, Shear::Rest { .. }));
            let what = match shear {
                Shear::Constant { rate, rows } => format!(
                    "a constant shear rate of {} 1/s over {rows} rows",
                    blocks::short(rate)
                ),
                Shear::Rest { rows } => format!("at rest over {rows} rows"),
                Shear::Not(why) => why,
            };
            if let Some(p) = rest {
                return BlockUse {
                    used: false,
                    words: format!(
                        "{}: {what}: the rest between the preshear and the rotation to θ = {}: \
                         not converted (the strain after the rotation counts from the rotation \
                         block)",
                        title(table, b),
                        p.theta
                    ),
                };
            }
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

/// The file's blocks judged for the preview: its steps read as a conversion reads them
/// ([`split_steps`], [`pick`], [`judge`]), the words of a block read as several steps
/// joined.
pub fn judge_file(
    table: &Table,
    mapping: &Mapping,
    setup: &Setup,
    opts: &Options,
) -> Vec<BlockUse> {
    let (split, _) = split_steps(table, mapping, setup.rate);
    let steps = split.as_ref().unwrap_or(table);
    // The blocks a conversion would pick (none when it cannot: its problems say why).
    let picks = pick(steps, mapping, setup, opts, &mut Vec::new()).unwrap_or_default();
    let judged = judge(steps, mapping, &picks, setup.rate);
    table
        .blocks
        .iter()
        .map(|block| {
            let parts: Vec<&BlockUse> = steps
                .blocks
                .iter()
                .zip(&judged)
                .filter(|(s, _)| s.number == block.number)
                .map(|(_, j)| j)
                .collect();
            BlockUse {
                used: parts.iter().any(|j| j.used),
                words: parts
                    .iter()
                    .map(|j| j.words.as_str())
                    .collect::<Vec<_>>()
                    .join("; "),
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
