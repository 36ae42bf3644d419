//! Horizontal vergence.
//!
//! Each line of sight's azimuth in the horizontal x–z plane is
//! `atan2(z, x)`; the vergence angle is the difference of the two eyes'
//! azimuths, signed so that lines of sight crossing in front of the eyes
//! (converging) give a positive angle whichever side of the head each eye
//! sits on: `(az_left − az_right)·sign(z_right − z_left)`, from the eye
//! centres. The target's vergence is the same with the directions from the
//! eye centres to the target.

use serde::{Deserialize, Serialize};

use crate::trajectory::Trajectory;
use crate::{DVec3, Eye};

/// Vergence statistics over the samples after a settling time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vergence {
    /// Samples before `time[0] + settle_s` are left out of the statistics (s).
    pub settle_s: f64,
    /// Number of samples in the statistics.
    pub samples: usize,
    /// Mean vergence angle (deg), positive converging.
    pub mean_deg: f64,
    /// Smallest vergence angle (deg).
    pub min_deg: f64,
    /// Largest vergence angle (deg).
    pub max_deg: f64,
    /// The last sample's vergence angle (deg).
    pub final_deg: f64,
    /// The last sample's target vergence (deg), with a target.
    pub target_final_deg: Option<f64>,
    /// Mean |vergence − target vergence| (deg), with a target.
    pub mean_abs_error_deg: Option<f64>,
    /// The last sample's vergence − target vergence (deg), with a target.
    pub final_error_deg: Option<f64>,
}

fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

fn vergence_of(right: DVec3, left: DVec3, zr: f64, zl: f64) -> f64 {
    let az = |d: DVec3| d.z.atan2(d.x).to_degrees();
    let sign = if zr >= zl { 1.0 } else { -1.0 };
    wrap_deg(az(left) - az(right)) * sign
}

/// The vergence angle per sample (deg), positive converging.
pub fn vergence_deg(traj: &Trajectory) -> Vec<f64> {
    let (cr, cl) = (traj.centre_m(Eye::Right), traj.centre_m(Eye::Left));
    traj.gaze(Eye::Right)
        .iter()
        .zip(traj.gaze(Eye::Left))
        .enumerate()
        .map(|(i, (&r, &l))| vergence_of(r, l, cr[i].z, cl[i].z))
        .collect()
}

/// The target's vergence per sample (deg): the vergence the eyes would have
/// looking at it; `None` without a target.
pub fn target_vergence_deg(traj: &Trajectory) -> Option<Vec<f64>> {
    let (cr, cl) = (traj.centre_m(Eye::Right), traj.centre_m(Eye::Left));
    Some(
        traj.target_m()?
            .iter()
            .enumerate()
            .map(|(i, &p)| vergence_of(p - cr[i], p - cl[i], cr[i].z, cl[i].z))
            .collect(),
    )
}

/// Vergence statistics over the samples at or after `time[0] + settle_s`
/// (`settle_s` in s); only the last sample if none is that late.
pub fn vergence(traj: &Trajectory, settle_s: f64) -> Vergence {
    let v = vergence_deg(traj);
    let t = traj.time_s();
    let n = v.len();
    let start = t
        .iter()
        .position(|&x| x >= t[0] + settle_s)
        .unwrap_or(n - 1);
    let tail = &v[start..];
    let m = tail.len() as f64;
    let target = target_vergence_deg(traj);
    let errors: Option<Vec<f64>> = target
        .as_ref()
        .map(|tv| tail.iter().zip(&tv[start..]).map(|(a, b)| a - b).collect());
    Vergence {
        settle_s,
        samples: tail.len(),
        mean_deg: tail.iter().sum::<f64>() / m,
        min_deg: tail.iter().copied().fold(f64::INFINITY, f64::min),
        max_deg: tail.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        final_deg: v[n - 1],
        target_final_deg: target.as_ref().map(|tv| tv[n - 1]),
        mean_abs_error_deg: errors
            .as_ref()
            .map(|e| e.iter().map(|x| x.abs()).sum::<f64>() / m),
        final_error_deg: errors.as_ref().and_then(|e| e.last().copied()),
    }
}
