//! `kn`/`kt` = "auto": LF_DEM's stiffness tuning (dem-method.md §3). Overlaps scale like
//! stress / kn, so near jamming a fixed kn lets overlaps grow; the tuning follows the
//! exponentially averaged maximum overlap and tangential stretch and moves each stiffness
//! towards the value that would put them at their target (5 % of the mean radius).

use serde::{Deserialize, Serialize};

/// Target of the averaged maximum overlap |ξ| and tangential stretch |d|/ā.
pub const TARGET: f64 = 0.05;
/// Memory strain of the exponential averages.
pub const MEMORY: f64 = 0.01;
/// Strain over which a stiffness relaxes to its target value.
pub const RELAXATION: f64 = 0.02;
/// The tuning starts after this much strain (the start-up transient is left alone).
pub const START_STRAIN: f64 = 0.2;
/// Stiffnesses stay within this range (units F0/a).
pub const RANGE: (f64, f64) = (1e3, 1e6);

/// The tuning's running averages: part of a simulation's state (and of its checkpoints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StiffnessTuning {
    pub tune_kn: bool,
    pub tune_kt: bool,
    /// Averaged maximum overlap, maximum stretch, kn and kt; `None` before the first output.
    averages: Option<[f64; 4]>,
}

impl StiffnessTuning {
    pub fn new(tune_kn: bool, tune_kt: bool) -> StiffnessTuning {
        StiffnessTuning {
            tune_kn,
            tune_kt,
            averages: None,
        }
    }

    /// At an output after `dgamma` of strain at total strain `strain`, with the largest
    /// overlap and stretch seen there: the new (kn, kt).
    pub fn update(
        &mut self,
        strain: f64,
        dgamma: f64,
        max_overlap: f64,
        max_stretch: f64,
        (kn, kt): (f64, f64),
    ) -> (f64, f64) {
        let now = [max_overlap.max(0.0), max_stretch.max(0.0), kn, kt];
        let avg = match &mut self.averages {
            None => self.averages.insert(now),
            Some(avg) => {
                let w = 1.0 - (-dgamma / MEMORY).exp();
                for (a, x) in avg.iter_mut().zip(now) {
                    *a += w * (x - *a);
                }
                avg
            }
        };
        if strain < START_STRAIN {
            return (kn, kt);
        }
        let relax = (dgamma / RELAXATION).min(1.0);
        let toward = |k: f64, k_avg: f64, measure: f64| {
            let target = k_avg * measure / TARGET;
            (k + (target - k) * relax).clamp(RANGE.0, RANGE.1)
        };
        let kn_new = if self.tune_kn {
            toward(kn, avg[2], avg[0])
        } else {
            kn
        };
        let kt_new = if self.tune_kt {
            toward(kt, avg[3], avg[1])
        } else {
            kt
        };
        (kn_new, kt_new)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_overlap_above_target_raises_kn_until_it_would_sit_at_the_target() {
        // Overlap ∝ 1/kn at fixed stress: o = c / kn. The fixed point is kn = c / TARGET.
        let c = 800.0;
        let mut t = StiffnessTuning::new(true, false);
        let (mut kn, kt) = (1e4, 5e3);
        let mut strain = 0.0;
        for _ in 0..2000 {
            strain += 0.01;
            (kn, _) = t.update(strain, 0.01, c / kn, 0.0, (kn, kt));
        }
        assert!((kn - c / TARGET).abs() < 1e-6 * kn, "kn = {kn}");
    }

    #[test]
    fn nothing_moves_before_the_start_strain_or_when_not_asked() {
        let mut t = StiffnessTuning::new(false, true);
        assert_eq!(t.update(0.1, 0.01, 0.5, 0.5, (1e4, 5e3)), (1e4, 5e3));
        let (kn, kt) = t.update(0.3, 0.01, 0.5, 0.5, (1e4, 5e3));
        assert_eq!(kn, 1e4);
        assert!(kt > 5e3);
    }

    #[test]
    fn the_range_clamps() {
        let mut t = StiffnessTuning::new(true, true);
        let (kn, kt) = t.update(1.0, 1.0, 1e-9, 1e-9, (2e3, 2e3));
        assert_eq!((kn, kt), (RANGE.0, RANGE.0));
    }
}
