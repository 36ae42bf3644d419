//! Smooth pursuit of a moving target.
//!
//! Per eye, the gaze direction and the target's direction from the eye
//! centre are each expressed as a horizontal angle `atan2(z, x)` and a
//! vertical angle `atan2(y, √(x² + z²))` (deg), resampled onto a uniform
//! grid at the median sample interval and differentiated (central
//! differences, deg/s). Eye samples within `saccade_margin_ms` of one of
//! the eye's saccades are excluded (desaccading). Then:
//!
//! - **Lag** (ms): the shift of the eye's smooth path (its desaccaded
//!   velocity, bridged linearly across saccades, integrated: without the
//!   saccades' displacements) against the target's path that maximises
//!   their normalised correlation (means removed, 2-D); searched over
//!   ±`max_lag_ms` and refined by a parabola; positive when the eye lags.
//!   Paths, not velocities: for a slow target the velocity
//!   cross-correlation is nearly flat and numerical differentiation's
//!   ripple moves its peak. 0 where the eye's velocity does not correlate
//!   positively with the target's at that shift (e.g. a still eye), and 0
//!   and unresolved where the correlation has no clear peak (a
//!   constant-speed ramp without a turn correlates fully at any shift).
//! - **Gain** (unitless): the least-squares slope of eye velocity on target
//!   velocity (`Σ e·t / Σ t·t`) with the eye shifted by the lag, so that
//!   for a sinusoid it is the amplitude ratio whatever the phase.
//! - **Frequency** (Hz) and **phase** (deg): when the target's velocity is
//!   sinusoidal (at least three cycles in the record, and at least
//!   `sinusoid_power_fraction` of its Hann-windowed DFT power, DC
//!   included, within ±2 bins of the peak),
//!   the frequency from the zero crossings of the velocity along its
//!   principal direction, and phase = lag × frequency × 360 (positive when
//!   the eye lags).

use serde::{Deserialize, Serialize};

use crate::saccade::Saccade;
use crate::trajectory::Trajectory;
use crate::{AnalysisError, DVec3, Eye};

/// Parameters of [`pursuit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PursuitParams {
    /// Samples this close to a saccade are excluded (ms); default 20.
    pub saccade_margin_ms: f64,
    /// The lag search range, ± (ms); default 200.
    pub max_lag_ms: f64,
    /// Fraction of the target velocity's spectral power near its peak above
    /// which the target counts as sinusoidal (unitless); default 0.8.
    pub sinusoid_power_fraction: f64,
}

impl Default for PursuitParams {
    fn default() -> Self {
        Self {
            saccade_margin_ms: 20.0,
            max_lag_ms: 200.0,
            sinusoid_power_fraction: 0.8,
        }
    }
}

impl PursuitParams {
    /// Checks that the margin and lag range are finite and ≥ 0 and the
    /// power fraction is in (0, 1].
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |name, why: &str| {
            Err(AnalysisError::InvalidParameter {
                name,
                why: why.to_owned(),
            })
        };
        if !(self.saccade_margin_ms.is_finite() && self.saccade_margin_ms >= 0.0) {
            return bad("saccade_margin_ms", "must be finite and ≥ 0");
        }
        if !(self.max_lag_ms.is_finite() && self.max_lag_ms >= 0.0) {
            return bad("max_lag_ms", "must be finite and ≥ 0");
        }
        if !(self.sinusoid_power_fraction > 0.0 && self.sinusoid_power_fraction <= 1.0) {
            return bad("sinusoid_power_fraction", "must be in (0, 1]");
        }
        Ok(())
    }
}

/// Pursuit metrics of one eye.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pursuit {
    /// Which eye.
    pub eye: Eye,
    /// Eye velocity / target velocity, lag-compensated (unitless).
    pub gain: f64,
    /// How far the eye's velocity lags the target's (ms).
    pub lag_ms: f64,
    /// Whether the lag is resolved: false where the velocity
    /// cross-correlation is flat over the search (it varies by less than
    /// 0.01, e.g. a constant-speed ramp without a turn, where any shift
    /// fits), and `lag_ms` is then 0.
    pub lag_resolved: bool,
    /// The target's dominant frequency (Hz), if it moves sinusoidally.
    pub frequency_hz: Option<f64>,
    /// The eye's phase lag at that frequency (deg), if sinusoidal.
    pub phase_deg: Option<f64>,
}

/// Horizontal and vertical angles (deg) of a direction.
pub(crate) fn angles_deg(d: DVec3) -> [f64; 2] {
    [
        d.z.atan2(d.x).to_degrees(),
        d.y.atan2((d.x * d.x + d.z * d.z).sqrt()).to_degrees(),
    ]
}

/// Horizontal and vertical angles (deg) per sample.
pub(crate) type AngleSeries = Vec<[f64; 2]>;

/// Per eye: the gaze angles and the target's angles from the eye centre
/// (deg), per sample; `None` without a target.
pub(crate) fn angle_series(traj: &Trajectory, eye: Eye) -> Option<(AngleSeries, AngleSeries)> {
    let target = traj.target_m()?;
    let gaze = traj.gaze(eye).iter().map(|&g| angles_deg(g)).collect();
    let tgt = target
        .iter()
        .zip(traj.centre_m(eye))
        .map(|(&p, &c)| angles_deg(p - c))
        .collect();
    Some((gaze, tgt))
}

/// A uniform grid over the trajectory at the median sample interval.
struct Grid {
    t0: f64,
    dt: f64,
    n: usize,
}

impl Grid {
    fn new(t: &[f64]) -> Self {
        let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        d.sort_by(f64::total_cmp);
        let dt = d[d.len() / 2];
        let span = t[t.len() - 1] - t[0];
        // The 1e-9 keeps the last sample when the span is a whole number of steps.
        let n = (span / dt + 1e-9).floor() as usize + 1;
        Self { t0: t[0], dt, n }
    }

    fn time(&self, i: usize) -> f64 {
        self.t0 + i as f64 * self.dt
    }

    /// `x` (sampled at `t`) linearly interpolated onto the grid.
    fn resample(&self, t: &[f64], x: &[[f64; 2]]) -> Vec<[f64; 2]> {
        let mut j = 1;
        (0..self.n)
            .map(|i| {
                let ti = self.time(i);
                while j + 1 < t.len() && t[j] < ti {
                    j += 1;
                }
                let f = ((ti - t[j - 1]) / (t[j] - t[j - 1])).clamp(0.0, 1.0);
                [
                    x[j - 1][0] + f * (x[j][0] - x[j - 1][0]),
                    x[j - 1][1] + f * (x[j][1] - x[j - 1][1]),
                ]
            })
            .collect()
    }
}

/// The integral (from 0) of `v` sampled every `dt`, with the samples not
/// `valid` replaced by linear interpolation between the valid ones around
/// them (the nearest valid value at the ends; zero if none is valid).
fn smooth_path(v: &[[f64; 2]], valid: &[bool], dt: f64) -> Vec<[f64; 2]> {
    let n = v.len();
    let idx: Vec<usize> = (0..n).filter(|&i| valid[i]).collect();
    let mut bridged = vec![[0.0; 2]; n];
    if !idx.is_empty() {
        let mut k = 0;
        for (i, b) in bridged.iter_mut().enumerate() {
            while k + 1 < idx.len() && idx[k + 1] <= i {
                k += 1;
            }
            let (a, c) = (idx[k], idx[(k + 1).min(idx.len() - 1)]);
            *b = if i <= a || c == a {
                v[a]
            } else {
                let f = (i - a) as f64 / (c - a) as f64;
                [
                    v[a][0] + f * (v[c][0] - v[a][0]),
                    v[a][1] + f * (v[c][1] - v[a][1]),
                ]
            };
        }
    }
    let mut x = [0.0; 2];
    bridged
        .iter()
        .map(|b| {
            x = [x[0] + b[0] * dt, x[1] + b[1] * dt];
            x
        })
        .collect()
}

/// Central-difference velocity (units/s) of a uniformly sampled series.
fn velocity(x: &[[f64; 2]], dt: f64) -> Vec<[f64; 2]> {
    let n = x.len();
    (0..n)
        .map(|i| {
            let (a, b) = crate::trajectory::neighbours(i, n);
            let h = (b - a) as f64 * dt;
            [(x[b][0] - x[a][0]) / h, (x[b][1] - x[a][1]) / h]
        })
        .collect()
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Sums `Σ e(i+k)·t(i)`, `Σ e·e`, `Σ t·t` over valid pairs.
fn sums(e: &[[f64; 2]], t: &[[f64; 2]], valid: &[bool], k: isize) -> (f64, f64, f64) {
    let n = e.len() as isize;
    let (mut et, mut ee, mut tt) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let j = i + k;
        if j < 0 || j >= n || !valid[j as usize] {
            continue;
        }
        let (ev, tv) = (e[j as usize], t[i as usize]);
        et += dot(ev, tv);
        ee += dot(ev, ev);
        tt += dot(tv, tv);
    }
    (et, ee, tt)
}

/// The pursuit metrics of both eyes, or none without a target, or with a
/// target that stands still on most samples (a target that jumps, as in a
/// saccade task, is not pursued). An eye is left out where its desaccaded
/// target velocity is zero throughout.
pub fn pursuit(traj: &Trajectory, saccades: &[Saccade], params: &PursuitParams) -> Vec<Pursuit> {
    Eye::BOTH
        .into_iter()
        .filter_map(|eye| eye_pursuit(traj, eye, saccades, params))
        .collect()
}

fn eye_pursuit(
    traj: &Trajectory,
    eye: Eye,
    saccades: &[Saccade],
    p: &PursuitParams,
) -> Option<Pursuit> {
    let (gaze, tgt) = angle_series(traj, eye)?;
    let t = traj.time_s();
    let grid = Grid::new(t);
    let e = velocity(&grid.resample(t, &gaze), grid.dt);
    let tv = velocity(&grid.resample(t, &tgt), grid.dt);
    let margin = p.saccade_margin_ms * 1e-3;
    let valid: Vec<bool> = (0..grid.n)
        .map(|i| {
            let ti = grid.time(i);
            !saccades
                .iter()
                .filter(|s| s.eye == eye)
                .any(|s| ti >= s.onset_s - margin && ti <= s.offset_s() + margin)
        })
        .collect();

    // A target that stands still on most samples (one that jumps) is not
    // pursued.
    let still = tv.iter().filter(|v| dot(**v, **v) < 1e-18).count();
    if 2 * still > tv.len() {
        return None;
    }
    let kmax = ((p.max_lag_ms * 1e-3 / grid.dt).round() as isize).min(grid.n as isize - 1);
    let corr = |k: isize| {
        let (et, ee, tt) = sums(&e, &tv, &valid, k);
        if tt <= 0.0 {
            f64::NEG_INFINITY
        } else if ee > 0.0 {
            et / (ee * tt).sqrt()
        } else {
            // A still eye: no correlation at any lag.
            0.0
        }
    };
    // The eye's smooth path: its desaccaded velocity (bridged linearly
    // across the saccades) integrated, so a saccade's displacement is not
    // in it. Its shift against the target's path, with a constant offset
    // allowed, is the lag.
    let smooth = smooth_path(&e, &valid, grid.dt);
    let gt = grid.resample(t, &tgt);
    // Normalised correlation of the two paths (their means removed) with
    // the eye's shifted by k samples.
    let path_corr = |k: isize| {
        let n = gt.len() as isize;
        let idx: Vec<isize> = (0..n).filter(|&i| (0..n).contains(&(i + k))).collect();
        if idx.len() < 2 {
            return f64::NEG_INFINITY;
        }
        let m = idx.len() as f64;
        let (mut ma, mut mb) = ([0.0; 2], [0.0; 2]);
        for &i in &idx {
            let (a, b) = (smooth[(i + k) as usize], gt[i as usize]);
            ma = [ma[0] + a[0] / m, ma[1] + a[1] / m];
            mb = [mb[0] + b[0] / m, mb[1] + b[1] / m];
        }
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        for &i in &idx {
            let (a, b) = (smooth[(i + k) as usize], gt[i as usize]);
            let (da, db) = ([a[0] - ma[0], a[1] - ma[1]], [b[0] - mb[0], b[1] - mb[1]]);
            ab += dot(da, db);
            aa += dot(da, da);
            bb += dot(db, db);
        }
        if aa > 0.0 && bb > 0.0 {
            ab / (aa * bb).sqrt()
        } else {
            f64::NEG_INFINITY
        }
    };
    let ms: Vec<f64> = (-kmax..=kmax).map(path_corr).collect();
    let mut best = 0;
    for (i, &m) in ms.iter().enumerate() {
        if m > ms[best] {
            best = i;
        }
    }
    let c = corr(best as isize - kmax);
    if !c.is_finite() {
        return None;
    }
    // Resolved: a clear peak, the correlation at the search's ends below
    // the best by 10⁻⁴. Two straight paths (a constant-speed ramp without a
    // turn) correlate fully at every shift.
    let ends = ms[0].max(ms[ms.len() - 1]);
    let lag_resolved = c > 0.0 && ms[best].is_finite() && ms[best] - ends > 1e-4;
    if !lag_resolved {
        // No lag makes the eye follow the target, or every lag does:
        // report it unshifted.
        best = kmax as usize;
    }
    let mut shift = best as f64;
    if lag_resolved && best > 0 && best + 1 < ms.len() {
        let (l, m, r) = (ms[best - 1], ms[best], ms[best + 1]);
        let curv = l - 2.0 * m + r;
        if curv < 0.0 && l.is_finite() && r.is_finite() {
            shift += 0.5 * (l - r) / curv;
        }
    }
    let k = best as isize - kmax;
    let lag_ms = (shift - kmax as f64) * grid.dt * 1e3;
    let (et, _, tt) = sums(&e, &tv, &valid, k);
    let gain = et / tt;
    let frequency_hz = dominant_frequency(&tv, grid.dt, p.sinusoid_power_fraction);
    Some(Pursuit {
        eye,
        gain,
        lag_ms,
        lag_resolved,
        frequency_hz,
        phase_deg: frequency_hz.map(|f| lag_ms * 1e-3 * f * 360.0),
    })
}

/// The dominant frequency (Hz) of a 2-D velocity series sampled every `dt`
/// (s), or `None` if it is not sinusoidal.
fn dominant_frequency(v: &[[f64; 2]], dt: f64, fraction: f64) -> Option<f64> {
    // Block averages keep the DFT to at most 4096 points.
    let r = v.len().div_ceil(4096).max(1);
    let x: Vec<[f64; 2]> = v
        .chunks(r)
        .filter(|c| c.len() == r)
        .map(|c| {
            let s = c.iter().fold([0.0, 0.0], |s, a| [s[0] + a[0], s[1] + a[1]]);
            [s[0] / r as f64, s[1] / r as f64]
        })
        .collect();
    let n = x.len();
    if n < 8 {
        return None;
    }
    // No mean removal: a drifting (e.g. constant-velocity) target keeps its
    // power at DC and so does not count as sinusoidal.
    let w: Vec<[f64; 2]> = x
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let h = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos();
            [a[0] * h, a[1] * h]
        })
        .collect();
    let power: Vec<f64> = (0..=n / 2)
        .map(|m| {
            let (mut re, mut im) = ([0.0; 2], [0.0; 2]);
            for (i, a) in w.iter().enumerate() {
                let ph = -2.0 * std::f64::consts::PI * (m * i % n) as f64 / n as f64;
                let (s, c) = ph.sin_cos();
                for d in 0..2 {
                    re[d] += a[d] * c;
                    im[d] += a[d] * s;
                }
            }
            re[0] * re[0] + im[0] * im[0] + re[1] * re[1] + im[1] * im[1]
        })
        .collect();
    let total: f64 = power.iter().sum();
    // At least three cycles, so the peak's Hann main lobe (±2 bins) misses DC.
    if total <= 0.0 || power.len() < 6 {
        return None;
    }
    let mut peak = 3;
    for m in 3..power.len() {
        if power[m] > power[peak] {
            peak = m;
        }
    }
    let near: f64 = power[peak - 2..(peak + 3).min(power.len())].iter().sum();
    if near / total < fraction {
        return None;
    }
    zero_crossing_frequency(v, dt)
}

/// Frequency (Hz) from the zero crossings of `v` (sampled every `dt` s)
/// along its principal direction; `None` below one full cycle.
fn zero_crossing_frequency(v: &[[f64; 2]], dt: f64) -> Option<f64> {
    let n = v.len() as f64;
    let mean = v
        .iter()
        .fold([0.0, 0.0], |s, a| [s[0] + a[0] / n, s[1] + a[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for a in v {
        let (x, y) = (a[0] - mean[0], a[1] - mean[1]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    // The principal axis of the 2×2 covariance.
    let phi = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [phi.cos(), phi.sin()];
    let s: Vec<f64> = v
        .iter()
        .map(|a| (a[0] - mean[0]) * axis[0] + (a[1] - mean[1]) * axis[1])
        .collect();
    let mut crossings = Vec::new();
    for i in 1..s.len() {
        let (a, b) = (s[i - 1], s[i]);
        if (a < 0.0 && b >= 0.0) || (a >= 0.0 && b < 0.0) {
            crossings.push((i as f64 - 1.0 + a / (a - b)) * dt);
        }
    }
    if crossings.len() < 3 {
        return None;
    }
    let span = crossings[crossings.len() - 1] - crossings[0];
    (span > 0.0).then(|| (crossings.len() - 1) as f64 / (2.0 * span))
}
