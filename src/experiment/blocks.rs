//! What each block of a file is, in a rheologist's words, and whether the conversion uses
//! it: a cross-rheometer conversion reads the blocks that have a time and a force channel
//! (F_parallel/F_perp, Fx/Fz); the others — a flow curve, an oscillatory sweep, a
//! rotational rheometer's constant-rate step, stress relaxation — are named and left out,
//! each with its reason (`block 3 'Flow sweep - 3': the shear rate varies from 0.01 to 1000
//! 1/s: a flow curve, not a transient: not used`).

use super::columns::{Channel, Mapping, key};
use super::table::Table;

/// A block judged.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockUse {
    pub used: bool,
    /// What the conversion makes of it, in words.
    pub words: String,
}

/// What a column measures, from its name (English, French and German vendor names).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    ShearRate,
    Oscillation,
    Torque,
}

fn quantity(name: &str) -> Option<Quantity> {
    let k = key(name);
    let has = |words: &[&str]| words.iter().any(|w| k.contains(w));
    if has(&[
        "shearrate",
        "gradientdecisaillement",
        "vitessedecisaillement",
        "scherrate",
        "schergeschwindigkeit",
        "γ̇",
    ]) && !has(&["oscillation", "strainrate"])
    {
        return Some(Quantity::ShearRate);
    }
    if has(&[
        "frequency",
        "fréquence",
        "frequenz",
        "storagemodulus",
        "moduledestockage",
        "speichermodul",
        "elasticcomponent",
    ]) {
        return Some(Quantity::Oscillation);
    }
    if has(&["torque", "couple", "drehmoment"]) {
        return Some(Quantity::Torque);
    }
    None
}

/// A number for a message: four significant digits, no trailing zeros.
pub(super) fn short(v: f64) -> String {
    if v == 0.0 || (1e-3..1e5).contains(&v.abs()) {
        let s = format!(
            "{:.*}",
            (3 - v.abs().log10().floor() as i32).max(0) as usize,
            v
        );
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        };
        if s == "-0" { "0".into() } else { s }
    } else {
        format!("{v:.3e}")
    }
}

/// Every block of `table`, judged for a cross-rheometer conversion through `mapping`.
pub fn judge(table: &Table, mapping: &Mapping) -> Vec<BlockUse> {
    table
        .blocks
        .iter()
        .enumerate()
        .map(|(b, block)| {
            let fields = &block.columns[usize::from(block.label)..];
            let channels: Vec<Channel> = fields
                .iter()
                .filter_map(|&c| mapping.channel_of(&table.columns[c].name))
                .collect();
            let forces = channels.iter().any(|c| {
                matches!(
                    c,
                    Channel::FParallel | Channel::FPerp | Channel::Fx | Channel::Fz
                )
            });
            let title = match &block.name {
                Some(n) => format!("block {} '{n}'", block.number),
                None => format!("block {} (line {})", block.number, block.line),
            };
            if channels.contains(&Channel::Time) && forces {
                return BlockUse {
                    used: true,
                    words: format!("{title}: time and forces: converted"),
                };
            }
            let why = what_it_is(table, b, fields);
            BlockUse {
                used: false,
                words: format!("{title}: {why}: not used"),
            }
        })
        .collect()
}

/// Why a block without the cross rheometer's channels is what it is.
pub(super) fn what_it_is(table: &Table, b: usize, fields: &[usize]) -> String {
    let block = &table.blocks[b];
    let rows = table
        .rows
        .slice(block.first_row..block.first_row + block.rows);
    // RheoCompass keeps the points it could not measure, marked `1  (invalide)`, with
    // every cell empty: such a block has columns but no values.
    if rows
        .iter()
        .all(|r| fields.iter().all(|&c| !r.values[c].is_finite()))
    {
        return format!(
            "no measured values: every one of its {} rows is empty or text (points the \
             instrument marked invalid)",
            rows.len()
        );
    }
    // A column counts if the block has numbers in it (rSpace writes every column on
    // every action's rows, empty where the action does not measure it).
    let find = |q: Quantity| {
        fields.iter().copied().find(|&c| {
            quantity(&table.columns[c].name) == Some(q)
                && rows.iter().any(|r| r.values[c].is_finite())
        })
    };
    if find(Quantity::Oscillation).is_some() {
        return "an oscillatory test (frequency, moduli), not steady shear".into();
    }
    if let Some(c) = find(Quantity::ShearRate) {
        let rates: Vec<f64> = rows
            .iter()
            .map(|r| r.values[c])
            .filter(|v| v.is_finite())
            .collect();
        let unit = &table.columns[c].unit;
        let (lo, hi) = rates
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(*v), hi.max(*v))
            });
        if let Some(median) = constant_rate(&rates) {
            return format!(
                "a constant shear rate of {} {unit} over {} rows: a rotational rheometer's \
                 step, without the cross rheometer's two forces",
                short(median),
                rates.len()
            );
        }
        let up = rates.windows(2).all(|w| w[1] >= w[0]);
        let down = rates.windows(2).all(|w| w[1] <= w[0]);
        let range = format!(
            "the shear rate varies from {} to {} {unit}",
            short(lo),
            short(hi)
        );
        return if up || down {
            format!("{range}: a flow curve, not a transient")
        } else {
            format!("{range}: not a constant-rate step, not a transient")
        };
    }
    if find(Quantity::Torque).is_some() {
        return "torque without a shear rate (stress relaxation or raw signals)".into();
    }
    "no time and force columns (F_parallel/F_perp or Fx/Fz)".into()
}

/// The rate of a constant-rate step: the median, when most rows (four in five) are within
/// 10 % of it (a start-up's first rows ramp); none for an empty or zero-rate block.
pub(super) fn constant_rate(rates: &[f64]) -> Option<f64> {
    if rates.is_empty() {
        return None;
    }
    let mut sorted = rates.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let near = rates
        .iter()
        .filter(|v| (*v - median).abs() <= 0.1 * median.abs())
        .count();
    (median != 0.0 && near * 5 >= rates.len() * 4).then_some(median)
}

/// The blocks a conversion reads: those judged used, or all when none is (its errors then
/// say what is missing) or all are.
pub fn used(judged: &[BlockUse]) -> Option<Vec<usize>> {
    let keep: Vec<usize> = (0..judged.len()).filter(|&i| judged[i].used).collect();
    (!keep.is_empty() && keep.len() < judged.len()).then_some(keep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_in_words_are_short() {
        assert_eq!(short(0.01), "0.01");
        assert_eq!(short(1000.0), "1000");
        assert_eq!(short(-0.5), "-0.5");
        assert_eq!(short(12.3456), "12.35");
        assert_eq!(short(2.5e6), "2.500e6");
    }
}
