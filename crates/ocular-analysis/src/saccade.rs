//! Saccade detection by a velocity threshold.
//!
//! Per eye, on the gaze speed `v` of
//! [`Trajectory::angular_speed_deg_s`] (central differences of the gaze
//! direction, deg/s):
//!
//! 0. **Smooth component.** The gaze's angular velocity (a vector, by
//!    central differences) minus its running median, component by
//!    component, over `smooth_window_ms` (default 200 ms; 0: none): the
//!    speed left, `v`, is the fast component. A saccade shorter than half
//!    the window leaves the median at the velocity around it, so on a
//!    still eye `v` is its speed unchanged, while under smooth pursuit or
//!    drift the eye's slow velocity does not count as a saccade (pursuit of
//!    a 15°, 1 Hz sinusoid peaks at 94 °/s).
//! 1. **Detection.** Every run of consecutive samples with
//!    `v ≥ detection_deg_s` (default 30 °/s) seeds an event.
//! 2. **Extension.** From the run's first sample the onset moves back one
//!    sample at a time while the speed keeps falling, at least at
//!    `min_slope_deg_s2` (default 1000 °/s²), and stays above `floor_deg_s`
//!    (default 0.5 °/s); the offset moves forward from the run's last
//!    sample likewise. So onset and offset sit where the movement starts
//!    and stops (at the floor, at a local speed minimum such as noise or a
//!    dip between two movements, or where the speed levels off onto a
//!    smooth pursuit or drift underneath the saccade), not where the speed
//!    crosses the detection threshold.
//! 3. **Sub-sample boundaries.** Where the extension stopped at the floor,
//!    the boundary is the time at which the linearly interpolated speed
//!    crosses the floor; elsewhere it is the boundary sample's time.
//! 4. **Merging.** Events whose extended sample ranges overlap or touch
//!    are merged into one (a movement that never came to rest).
//! 5. **Short events.** Events shorter than `min_duration_ms` (default
//!    5 ms) are dropped (spikes).
//!
//! Reported per event: `onset_s`; `duration_ms` = offset − onset;
//! `amplitude_deg` = the angle between the gaze directions (interpolated)
//! at onset and offset; `peak_velocity_deg_s` = the largest gaze speed
//! inside (the whole speed, smooth component included, as eye trackers
//! report it), refined by a parabola through the largest sample and its
//! neighbours.
//!
//! On minimum-jerk saccades sampled at 1 kHz (2–30°, main-sequence
//! durations) this recovers amplitude within 1 %, peak velocity within 2 %
//! and onset and duration within 1 ms (see the crate's tests); neither
//! the floor nor the slope criterion cuts into those profiles (a minimum-
//! jerk saccade's acceleration passes 1000 °/s² within 0.4 ms of its start
//! for amplitudes up to 30°). Boundaries are only as fine as the sampling:
//! the central differences spread a movement by one sample each way, so
//! at 10 ms sampling onsets come out about a sample early and durations
//! two to three samples long; sample at 1 ms for main-sequence work.

use serde::{Deserialize, Serialize};

use crate::trajectory::{angle_between, Trajectory};
use crate::{AnalysisError, Eye};

/// Parameters of [`saccades`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SaccadeParams {
    /// Speed above which a saccade is detected (deg/s); default 30.
    pub detection_deg_s: f64,
    /// Speed down to which onset and offset are extended (deg/s); default 0.5.
    pub floor_deg_s: f64,
    /// The extension stops where the speed falls more slowly than this
    /// (deg/s²); default 1000.
    pub min_slope_deg_s2: f64,
    /// Events shorter than this are dropped (ms); default 5.
    pub min_duration_ms: f64,
    /// Window of the running median taken as the smooth component (ms);
    /// default 200; 0 leaves the speed whole.
    pub smooth_window_ms: f64,
}

impl Default for SaccadeParams {
    fn default() -> Self {
        Self {
            detection_deg_s: 30.0,
            floor_deg_s: 0.5,
            min_slope_deg_s2: 1000.0,
            min_duration_ms: 5.0,
            smooth_window_ms: 200.0,
        }
    }
}

impl SaccadeParams {
    /// Checks that `0 ≤ floor < detection`, `min_slope ≥ 0` and
    /// `min_duration ≥ 0`, all finite.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |name, why: &str| {
            Err(AnalysisError::InvalidParameter {
                name,
                why: why.to_owned(),
            })
        };
        if !(self.detection_deg_s.is_finite() && self.detection_deg_s > 0.0) {
            return bad("detection_deg_s", "must be finite and positive");
        }
        if !(self.floor_deg_s.is_finite()
            && self.floor_deg_s >= 0.0
            && self.floor_deg_s < self.detection_deg_s)
        {
            return bad(
                "floor_deg_s",
                "must be finite, ≥ 0 and below detection_deg_s",
            );
        }
        if !(self.min_slope_deg_s2.is_finite() && self.min_slope_deg_s2 >= 0.0) {
            return bad("min_slope_deg_s2", "must be finite and ≥ 0");
        }
        if !(self.min_duration_ms.is_finite() && self.min_duration_ms >= 0.0) {
            return bad("min_duration_ms", "must be finite and ≥ 0");
        }
        if !(self.smooth_window_ms.is_finite() && self.smooth_window_ms >= 0.0) {
            return bad("smooth_window_ms", "must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// One detected saccade.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Saccade {
    /// Which eye moved.
    pub eye: Eye,
    /// Onset time (s).
    pub onset_s: f64,
    /// Offset − onset (ms).
    pub duration_ms: f64,
    /// Angle between the gaze directions at onset and offset (deg).
    pub amplitude_deg: f64,
    /// Largest gaze speed during the saccade (deg/s).
    pub peak_velocity_deg_s: f64,
}

impl Saccade {
    /// Offset time (s).
    pub fn offset_s(&self) -> f64 {
        self.onset_s + self.duration_ms * 1e-3
    }
}

/// The saccades of both eyes, sorted by onset (right before left at equal
/// onsets). See the [module docs](self) for the method.
pub fn saccades(traj: &Trajectory, params: &SaccadeParams) -> Vec<Saccade> {
    let mut all: Vec<Saccade> = Eye::BOTH
        .into_iter()
        .flat_map(|eye| eye_saccades(traj, eye, params))
        .collect();
    all.sort_by(|a, b| a.onset_s.total_cmp(&b.onset_s));
    all
}

/// Sample ranges `[first, last]` of the events in `v`, extended and merged.
fn events(t: &[f64], v: &[f64], p: &SaccadeParams) -> Vec<(usize, usize)> {
    // Whether the speed keeps falling from sample `i` to its neighbour `o`.
    let falls = |i: usize, o: usize| {
        v[o] < v[i] - p.min_slope_deg_s2 * (t[i] - t[o]).abs() && v[o] > p.floor_deg_s
    };
    let n = v.len();
    let mut out: Vec<(usize, usize)> = Vec::new();
    let mut i = 0;
    while i < n {
        if v[i] < p.detection_deg_s {
            i += 1;
            continue;
        }
        let mut j = i;
        while j + 1 < n && v[j + 1] >= p.detection_deg_s {
            j += 1;
        }
        let mut a = i;
        while a > 0 && falls(a, a - 1) {
            a -= 1;
        }
        let mut b = j;
        while b + 1 < n && falls(b, b + 1) {
            b += 1;
        }
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
        i = j + 1;
    }
    out
}

/// The time at which the speed, linearly interpolated between samples `i`
/// (inside) and `o` (outside), crosses the floor; `t[i]` if it does not.
fn boundary(t: &[f64], v: &[f64], i: usize, o: Option<usize>, floor: f64) -> f64 {
    match o {
        Some(o) if v[o] <= floor && v[i] > v[o] => {
            t[o] + (t[i] - t[o]) * (floor - v[o]) / (v[i] - v[o])
        }
        _ => t[i],
    }
}

/// The largest speed in `v[a..=b]`, refined by a parabola through the
/// largest sample and its neighbours.
fn peak(v: &[f64], a: usize, b: usize) -> f64 {
    let mut m = a;
    for k in a..=b {
        if v[k] > v[m] {
            m = k;
        }
    }
    if m == 0 || m + 1 >= v.len() {
        return v[m];
    }
    let (l, c, r) = (v[m - 1], v[m], v[m + 1]);
    let curv = l - 2.0 * c + r;
    if curv < 0.0 {
        c - (r - l) * (r - l) / (8.0 * curv)
    } else {
        c
    }
}

/// The gaze speed less its smooth component (module docs, step 0), deg/s.
fn fast_speed(traj: &Trajectory, eye: Eye, window_ms: f64) -> Vec<f64> {
    let (t, g) = (traj.time_s(), traj.gaze(eye));
    let n = t.len();
    let mut dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    dt.sort_by(f64::total_cmp);
    let half = (0.5 * window_ms * 1e-3 / dt[dt.len() / 2]).round() as usize;
    if half == 0 {
        return traj.angular_speed_deg_s(eye).to_vec();
    }
    // Angular velocity (deg/s): the neighbours' rotation axis × angle / Δt.
    let w: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let (a, b) = crate::trajectory::neighbours(i, n);
            let axis = g[a].cross(g[b]).normalize_or_zero();
            (axis * angle_between(g[a], g[b]).to_degrees() / (t[b] - t[a])).to_array()
        })
        .collect();
    let mut buf = Vec::with_capacity(2 * half + 1);
    (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(half), (i + half).min(n - 1));
            let mut d2 = 0.0;
            for k in 0..3 {
                buf.clear();
                buf.extend(w[lo..=hi].iter().map(|x| x[k]));
                let mid = buf.len() / 2;
                let (_, m, _) = buf.select_nth_unstable_by(mid, f64::total_cmp);
                d2 += (w[i][k] - *m).powi(2);
            }
            d2.sqrt()
        })
        .collect()
}

fn eye_saccades(traj: &Trajectory, eye: Eye, p: &SaccadeParams) -> Vec<Saccade> {
    let whole = traj.angular_speed_deg_s(eye);
    let v = &fast_speed(traj, eye, p.smooth_window_ms)[..];
    let t = traj.time_s();
    let n = v.len();
    events(t, v, p)
        .into_iter()
        .filter_map(|(a, b)| {
            let on = boundary(t, v, a, a.checked_sub(1), p.floor_deg_s);
            let off = boundary(t, v, b, (b + 1 < n).then_some(b + 1), p.floor_deg_s);
            let duration_ms = (off - on) * 1e3;
            (duration_ms >= p.min_duration_ms).then(|| Saccade {
                eye,
                onset_s: on,
                duration_ms,
                amplitude_deg: angle_between(traj.gaze_at(eye, on), traj.gaze_at(eye, off))
                    .to_degrees(),
                peak_velocity_deg_s: peak(whole, a, b),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_extend_to_floor_and_merge() {
        let p = SaccadeParams::default();
        let t: Vec<f64> = (0..10).map(|i| i as f64 * 1e-3).collect();
        // Two bumps joined by a dip above the floor: one event.
        let v = [0.0, 0.2, 5.0, 40.0, 10.0, 3.0, 50.0, 4.0, 0.1, 0.0];
        assert_eq!(events(&t, &v, &p), vec![(2, 7)]);
        // The dip reaches the floor: two events.
        let v = [0.0, 5.0, 40.0, 6.0, 0.2, 6.0, 50.0, 4.0, 0.0];
        assert_eq!(events(&t, &v, &p), vec![(1, 3), (5, 7)]);
        // Levelling off at 20 °/s (a drop of 0.5 °/s per ms) ends the event.
        let v = [20.0, 20.5, 21.0, 40.0, 80.0, 40.0, 21.0, 20.5, 20.0];
        assert_eq!(events(&t, &v, &p), vec![(2, 6)]);
    }

    #[test]
    fn peak_refines_between_samples() {
        // Samples of 100 − (x − 0.3)² at x = −1, 0, 1: the vertex is 100.
        let f = |x: f64| 100.0 - (x - 0.3) * (x - 0.3);
        let v = [f(-1.0), f(0.0), f(1.0)];
        assert!((peak(&v, 0, 2) - 100.0).abs() < 1e-12);
    }
}
