//! Hering's law of equal innervation: the two eyes' saccades should match.
//!
//! Each right-eye saccade is paired with the left-eye saccade that overlaps
//! it most in time, if they overlap for at least half of the shorter one's
//! duration (so a small corrective movement of one eye is not taken for
//! the other eye's saccade; unmatched saccades stay unpaired); the pair
//! reports left/right ratios, 1 for perfectly yoked eyes.

use serde::{Deserialize, Serialize};

use crate::saccade::Saccade;
use crate::Eye;

/// A right-eye saccade and the left-eye saccade overlapping it most.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeringPair {
    /// The right-eye saccade's onset (s).
    pub onset_s: f64,
    /// Left amplitude / right amplitude (unitless).
    pub amplitude_ratio: f64,
    /// Left peak velocity / right peak velocity (unitless).
    pub peak_velocity_ratio: f64,
    /// The right-eye saccade's amplitude (deg).
    pub right_amplitude_deg: f64,
    /// The left-eye saccade's amplitude (deg).
    pub left_amplitude_deg: f64,
}

fn overlap_s(a: &Saccade, b: &Saccade) -> f64 {
    a.offset_s().min(b.offset_s()) - a.onset_s.max(b.onset_s)
}

/// Pairs each right-eye saccade in `saccades` with the left-eye saccade
/// overlapping it most in time; ordered by the right-eye onsets.
pub fn hering(saccades: &[Saccade]) -> Vec<HeringPair> {
    let mut right: Vec<&Saccade> = saccades.iter().filter(|s| s.eye == Eye::Right).collect();
    right.sort_by(|a, b| a.onset_s.total_cmp(&b.onset_s));
    right
        .into_iter()
        .filter_map(|r| {
            let l = saccades
                .iter()
                .filter(|s| {
                    s.eye == Eye::Left
                        && overlap_s(r, s) >= 0.5 * r.duration_ms.min(s.duration_ms) * 1e-3
                        && overlap_s(r, s) > 0.0
                })
                .max_by(|a, b| overlap_s(r, a).total_cmp(&overlap_s(r, b)))?;
            Some(HeringPair {
                onset_s: r.onset_s,
                amplitude_ratio: l.amplitude_deg / r.amplitude_deg,
                peak_velocity_ratio: l.peak_velocity_deg_s / r.peak_velocity_deg_s,
                right_amplitude_deg: r.amplitude_deg,
                left_amplitude_deg: l.amplitude_deg,
            })
        })
        // A zero right-eye amplitude has no ratio.
        .filter(|p| p.amplitude_ratio.is_finite())
        .collect()
}
