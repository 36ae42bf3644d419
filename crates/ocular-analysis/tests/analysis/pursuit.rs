//! Pursuit gain, lag and phase, and vergence, on synthetic targets.

use glam::DVec3;
use ocular_analysis::{pursuit, saccades, vergence, Eye, PursuitParams, SaccadeParams};

use crate::synth::{direction, min_jerk, Synth, LEFT_CENTRE, RIGHT_CENTRE};

/// A target moving sinusoidally at `f_hz` on a sphere 0.6 m ahead; each
/// eye's horizontal/vertical angles are the target's (seen from that eye)
/// `delay_s` earlier, scaled by `gain` about the starting direction.
fn pursuit_trajectory(f_hz: f64, delay_s: f64, gain: f64, duration_s: f64) -> Synth {
    let dt = 1e-3;
    let n = (duration_s / dt) as usize;
    let mut s = Synth::fixation(n, dt);
    let w = 2.0 * std::f64::consts::PI * f_hz;
    let head = DVec3::new(0.08, 0.05, 0.0);
    let target_at = |t: f64| {
        let h = 8.0 * (w * t).sin();
        let v = 4.0 * (w * t + 0.7).sin();
        head + direction(h, v) * 0.6
    };
    s.target = Some(s.time.iter().map(|&t| target_at(t).to_array()).collect());
    let time = s.time.clone();
    for (right, c) in [(true, RIGHT_CENTRE), (false, LEFT_CENTRE)] {
        let c = DVec3::from_array(c);
        let ang = |t: f64| {
            let d = (target_at(t) - c).normalize();
            [
                d.z.atan2(d.x).to_degrees(),
                d.y.atan2(d.x.hypot(d.z)).to_degrees(),
            ]
        };
        let a0 = ang(-delay_s);
        let e = s.eye_mut(right);
        for (g, &t) in e.gaze.iter_mut().zip(&time) {
            let a = ang(t - delay_s);
            *g = direction(a0[0] + gain * (a[0] - a0[0]), a0[1] + gain * (a[1] - a0[1]));
        }
    }
    s
}

#[test]
fn gain_lag_and_phase_of_a_delayed_scaled_eye() {
    let s = pursuit_trajectory(0.5, 0.05, 0.9, 8.0);
    let traj = s.trajectory();
    let sacc = saccades(&traj, &SaccadeParams::default());
    assert!(sacc.is_empty(), "{sacc:?}");
    let p = pursuit(&traj, &sacc, &PursuitParams::default());
    assert_eq!(p.len(), 2);
    for x in &p {
        assert!((x.gain - 0.9).abs() < 0.02, "{x:?}");
        assert!((x.lag_ms - 50.0).abs() < 1.0 && x.lag_resolved, "{x:?}");
        let f = x.frequency_hz.expect("a sinusoidal target");
        assert!((f - 0.5).abs() < 0.01, "{x:?}");
        let ph = x.phase_deg.expect("a sinusoidal target");
        assert!((ph - 9.0).abs() < 0.5, "{x:?}");
    }
}

#[test]
fn catch_up_saccades_are_removed_before_the_gain() {
    let mut s = pursuit_trajectory(0.4, 0.08, 0.7, 8.0);
    // A 4° catch-up saccade of the right eye at 2.5 s, where the target is
    // fastest; its offset stays.
    let time = s.time.clone();
    let d = 0.03;
    for (g, &t) in s.right.gaze.iter_mut().zip(&time) {
        let k = 4.0 * min_jerk((t - 2.5) / d);
        let a = [
            g.z.atan2(g.x).to_degrees(),
            g.y.atan2(g.x.hypot(g.z)).to_degrees(),
        ];
        *g = direction(a[0] + k, a[1]);
    }
    let traj = s.trajectory();
    let sacc = saccades(&traj, &SaccadeParams::default());
    assert_eq!(sacc.len(), 1, "{sacc:?}");
    assert_eq!(sacc[0].eye, Eye::Right);
    let p = pursuit(&traj, &sacc, &PursuitParams::default());
    let right = p.iter().find(|x| x.eye == Eye::Right).expect("right eye");
    assert!((right.gain - 0.7).abs() < 0.02, "{right:?}");
    assert!((right.lag_ms - 80.0).abs() < 1.0, "{right:?}");
    // Without desaccading the saccade's velocity spoils the regression.
    let raw = pursuit(&traj, &[], &PursuitParams::default());
    let raw = raw.iter().find(|x| x.eye == Eye::Right).expect("right eye");
    assert!((raw.gain - 0.7).abs() > 0.02, "{raw:?}");
}

#[test]
fn non_sinusoidal_target_has_no_phase() {
    // A constant-velocity ramp: gain and lag but no frequency.
    let dt = 1e-3;
    let mut s = Synth::fixation(2000, dt);
    let head = DVec3::new(0.08, 0.05, 0.0);
    let at = |t: f64| head + direction(-10.0 + 10.0 * t, 0.0) * 0.6;
    s.target = Some(s.time.iter().map(|&t| at(t).to_array()).collect());
    let time = s.time.clone();
    for (right, c) in [(true, RIGHT_CENTRE), (false, LEFT_CENTRE)] {
        let c = DVec3::from_array(c);
        let e = s.eye_mut(right);
        for (g, &t) in e.gaze.iter_mut().zip(&time) {
            *g = (at(t) - c).normalize();
        }
    }
    let p = pursuit(&s.trajectory(), &[], &PursuitParams::default());
    assert_eq!(p.len(), 2);
    for x in &p {
        assert!((x.gain - 1.0).abs() < 0.02, "{x:?}");
        assert!(x.frequency_hz.is_none() && x.phase_deg.is_none(), "{x:?}");
        // A constant velocity fits every shift: no lag to report.
        assert!(!x.lag_resolved && x.lag_ms == 0.0, "{x:?}");
    }
}

#[test]
fn still_eyes_have_zero_gain() {
    let mut s = pursuit_trajectory(0.5, 0.0, 1.0, 8.0);
    for e in [&mut s.right, &mut s.left] {
        let g0 = e.gaze[0];
        e.gaze.iter_mut().for_each(|g| *g = g0);
    }
    let p = pursuit(&s.trajectory(), &[], &PursuitParams::default());
    assert_eq!(p.len(), 2);
    for x in &p {
        assert!(x.gain.abs() < 1e-12 && x.lag_ms == 0.0, "{x:?}");
        assert!((x.frequency_hz.expect("sinusoidal target") - 0.5).abs() < 0.01);
    }
}

#[test]
fn no_target_no_pursuit() {
    let s = Synth::fixation(100, 1e-3);
    assert!(pursuit(&s.trajectory(), &[], &PursuitParams::default()).is_empty());
}

#[test]
fn vergence_is_positive_converging() {
    let dt = 1e-3;
    let mut s = Synth::fixation(500, dt);
    // A near target straight ahead, 0.3 m in front of the eyes.
    let target = DVec3::new(0.38, 0.05, 0.0);
    s.target = Some(vec![target.to_array(); 500]);
    let time = s.time.clone();
    for (right, c) in [(true, RIGHT_CENTRE), (false, LEFT_CENTRE)] {
        let c = DVec3::from_array(c);
        let e = s.eye_mut(right);
        for (g, &t) in e.gaze.iter_mut().zip(&time) {
            // Converging from parallel over the first 0.2 s.
            let k = min_jerk(t / 0.2);
            *g = DVec3::X.lerp((target - c).normalize(), k).normalize();
        }
    }
    let want = 2.0 * (0.03f64 / 0.3).atan().to_degrees();
    let v = vergence(&s.trajectory(), 0.25);
    assert!((v.final_deg - want).abs() < 1e-9, "{v:?} vs {want}");
    assert!((v.target_final_deg.expect("target") - want).abs() < 1e-9);
    assert!(v.mean_abs_error_deg.expect("target") < 1e-9, "{v:?}");
    assert!(v.final_error_deg.expect("target").abs() < 1e-9);
    assert!(v.samples == 250, "{v:?}");
    // From the start, the convergence phase counts as error.
    let v0 = vergence(&s.trajectory(), 0.0);
    assert!(v0.mean_abs_error_deg.expect("target") > 1.0 && v0.min_deg.abs() < 1e-9);

    // Mirrored eyes (right at −z) still give positive convergence.
    let mut m = s.clone();
    for e in [&mut m.right, &mut m.left] {
        for c in &mut e.centre {
            c[2] = -c[2];
        }
        for g in &mut e.gaze {
            g.z = -g.z;
        }
    }
    m.target = None;
    let v = vergence(&m.trajectory(), 0.25);
    assert!((v.final_deg - want).abs() < 1e-9, "{v:?}");
    assert!(v.mean_abs_error_deg.is_none());
}

/// A target that jumps (a saccade task's) is not pursued: no entries.
#[test]
fn a_jumping_target_has_no_pursuit() {
    let dt = 1e-3;
    let mut s = Synth::fixation(1000, dt);
    let head = DVec3::new(0.08, 0.05, 0.0);
    s.target = Some(
        s.time
            .iter()
            .map(|&t| {
                let h = if t < 0.5 { 0.0 } else { 10.0 };
                (head + direction(h, 0.0) * 0.6).to_array()
            })
            .collect(),
    );
    let traj = s.trajectory();
    assert!(pursuit(&traj, &[], &PursuitParams::default()).is_empty());
}
