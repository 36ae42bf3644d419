//! Saccade detection against synthetic minimum-jerk saccades.

use glam::DVec3;
use ocular_analysis::{hering, saccades, Eye, SaccadeParams};

use crate::synth::{axis_angle, main_sequence_duration_s, Rng, Synth};

/// A random start direction within ~20° of primary and a random axis ⊥ it.
fn random_geometry(rng: &mut Rng) -> (DVec3, DVec3) {
    let tilt = DVec3::new(0.0, rng.uniform() - 0.5, rng.uniform() - 0.5);
    let start = axis_angle(
        DVec3::new(0.0, tilt.z, -tilt.y).normalize_or(DVec3::Y),
        tilt.length() * 0.7,
    ) * DVec3::X;
    let any = DVec3::new(
        rng.uniform() - 0.5,
        rng.uniform() - 0.5,
        rng.uniform() - 0.5,
    );
    let axis = start.cross(any).normalize();
    (start, axis)
}

#[test]
fn min_jerk_saccades_are_measured_accurately() {
    let dt = 1e-3;
    let mut rng = Rng::new(7);
    let mut worst = [0.0f64; 4];
    let mut cases = 0;
    for &a in &[
        2.0, 2.7, 3.5, 5.0, 6.3, 8.0, 10.0, 12.5, 15.0, 18.0, 21.7, 25.0, 30.0,
    ] {
        for _ in 0..6 {
            let d = main_sequence_duration_s(a);
            // Onsets anywhere between samples, different for the two eyes.
            let t0 = [0.2 + rng.uniform() * dt, 0.23 + rng.uniform() * dt];
            let n = ((0.5 + d) / dt) as usize;
            let mut s = Synth::fixation(n, dt);
            for (k, right) in [true, false].into_iter().enumerate() {
                let (start, axis) = random_geometry(&mut rng);
                s.saccade(right, start, axis, a, t0[k], d);
            }
            let found = saccades(&s.trajectory(), &SaccadeParams::default());
            for (k, eye) in Eye::BOTH.into_iter().enumerate() {
                let mine: Vec<_> = found.iter().filter(|x| x.eye == eye).collect();
                assert_eq!(mine.len(), 1, "{a}°, {eye}: {found:?}");
                let x = mine[0];
                let peak = 1.875 * a / d;
                let err = [
                    (x.amplitude_deg / a - 1.0).abs(),
                    (x.peak_velocity_deg_s / peak - 1.0).abs(),
                    (x.duration_ms - d * 1e3).abs(),
                    (x.onset_s - t0[k]).abs() * 1e3,
                ];
                assert!(err[0] < 0.01, "{a}° {eye}: amplitude {x:?}");
                assert!(err[1] < 0.02, "{a}° {eye}: peak {x:?} vs {peak}");
                assert!(
                    err[2] <= 1.0,
                    "{a}° {eye}: duration {x:?} vs {} ms",
                    d * 1e3
                );
                assert!(err[3] <= 1.0, "{a}° {eye}: onset {x:?} vs {}", t0[k]);
                for i in 0..4 {
                    worst[i] = worst[i].max(err[i]);
                }
                cases += 1;
            }
        }
    }
    eprintln!(
        "{cases} saccades; worst: amplitude {:.3} %, peak {:.3} %, duration {:.3} ms, onset {:.3} ms",
        worst[0] * 100.0,
        worst[1] * 100.0,
        worst[2],
        worst[3]
    );
}

#[test]
fn fixation_with_noise_and_drift_has_no_saccades() {
    let dt = 1e-3;
    let n = 3000;
    let mut s = Synth::fixation(n, dt);
    let mut rng = Rng::new(11);
    for right in [true, false] {
        let time = s.time.clone();
        for (g, t) in s.eye_mut(right).gaze.iter_mut().zip(time) {
            // 0.8 °/s drift about y plus 0.002° (SD) tremor-like noise.
            let drift = axis_angle(DVec3::Y, (0.8 * t).to_radians());
            let noise = DVec3::new(0.0, rng.normal(), rng.normal()) * 0.002f64.to_radians();
            *g = (drift * DVec3::X + noise).normalize();
        }
    }
    let traj = s.trajectory();
    let v = traj.angular_speed_deg_s(Eye::Right);
    let max = v.iter().copied().fold(0.0, f64::max);
    // The noise is not negligible against the floor, only against detection.
    assert!(max > 1.0 && max < 30.0, "max speed {max}");
    assert!(saccades(&traj, &SaccadeParams::default()).is_empty());
}

#[test]
fn a_glitch_shorter_than_min_duration_is_dropped() {
    let dt = 1e-3;
    let mut s = Synth::fixation(400, dt);
    // One sample displaced by 0.2°: two speed samples of 100 °/s.
    s.right.gaze[200] = axis_angle(DVec3::Y, 0.2f64.to_radians()) * DVec3::X;
    let traj = s.trajectory();
    assert!(saccades(&traj, &SaccadeParams::default()).is_empty());
    let keep_all = SaccadeParams {
        min_duration_ms: 0.0,
        ..SaccadeParams::default()
    };
    // Central differences see the out-and-back as two short movements.
    assert_eq!(saccades(&traj, &keep_all).len(), 2);
}

#[test]
fn saccades_at_100_hz_are_still_found() {
    // The simulator's control rate: 10 ms per sample. Amplitudes stay
    // exact; boundaries are only good to a sample or two.
    let dt = 0.01;
    let a = 10.0;
    let d = main_sequence_duration_s(a);
    let mut s = Synth::fixation(60, dt);
    s.saccade(true, DVec3::X, DVec3::Y, a, 0.203, d);
    s.saccade(false, DVec3::X, DVec3::Y, a, 0.203, d);
    let found = saccades(&s.trajectory(), &SaccadeParams::default());
    assert_eq!(found.len(), 2, "{found:?}");
    for x in &found {
        assert!((x.amplitude_deg / a - 1.0).abs() < 0.01, "{x:?}");
        assert!((x.onset_s - 0.203).abs() < 2.0 * dt, "{x:?}");
    }
}

#[test]
fn hering_pairs_overlapping_saccades() {
    let dt = 1e-3;
    let mut s = Synth::fixation(600, dt);
    let d = main_sequence_duration_s(10.0);
    s.saccade(true, DVec3::X, DVec3::Y, 10.0, 0.2, d);
    // The left eye: 5 % smaller and a little later, same duration.
    s.saccade(false, DVec3::X, DVec3::Y, 9.5, 0.205, d);
    let found = saccades(&s.trajectory(), &SaccadeParams::default());
    let pairs = hering(&found);
    assert_eq!(pairs.len(), 1, "{pairs:?}");
    let p = pairs[0];
    assert!((p.amplitude_ratio - 0.95).abs() < 0.005, "{p:?}");
    assert!((p.peak_velocity_ratio - 0.95).abs() < 0.01, "{p:?}");
    assert!((p.right_amplitude_deg - 10.0).abs() < 0.1 && (p.left_amplitude_deg - 9.5).abs() < 0.1);
    assert!((p.onset_s - 0.2).abs() <= 1e-3);

    // A right-eye saccade with no left-eye one overlapping is not paired.
    let mut s = Synth::fixation(600, dt);
    s.saccade(true, DVec3::X, DVec3::Y, 10.0, 0.1, d);
    s.saccade(false, DVec3::X, DVec3::Y, 10.0, 0.4, d);
    assert!(hering(&saccades(&s.trajectory(), &SaccadeParams::default())).is_empty());
}

/// Smooth pursuit of a 15°, 1 Hz sinusoid (peak 94 °/s, above the
/// detection threshold) is not a saccade; a 10° catch-up saccade on top of
/// it is found once per eye, its peak the whole gaze speed. Without the
/// smooth component taken out, the pursuit itself is "detected".
#[test]
fn pursuit_underneath_is_not_a_saccade() {
    use crate::synth::{direction, min_jerk};
    let (n, dt) = (3000, 1e-3);
    let pursuit = |t: f64| 15.0 * (std::f64::consts::TAU * t).sin();
    let d = main_sequence_duration_s(10.0);
    for with_saccade in [false, true] {
        let mut s = Synth::fixation(n, dt);
        for right in [true, false] {
            let e = s.eye_mut(right);
            for i in 0..n {
                let t = i as f64 * dt;
                let jump = if with_saccade {
                    10.0 * min_jerk((t - 1.3) / d)
                } else {
                    0.0
                };
                e.gaze[i] = direction(pursuit(t), jump);
            }
        }
        let found = saccades(&s.trajectory(), &SaccadeParams::default());
        let plain = saccades(
            &s.trajectory(),
            &SaccadeParams {
                smooth_window_ms: 0.0,
                ..SaccadeParams::default()
            },
        );
        assert!(
            plain.len() > found.len(),
            "{} vs {}",
            plain.len(),
            found.len()
        );
        if !with_saccade {
            assert!(found.is_empty(), "{found:?}");
            continue;
        }
        assert_eq!(found.len(), 2, "{found:?}");
        for sac in &found {
            assert!((sac.onset_s - 1.3).abs() < 3e-3, "{sac:?}");
            assert!((sac.duration_ms - d * 1e3).abs() < 3.0, "{sac:?}");
            // 1.875·A/D of the saccade, beside the pursuit's ~85 °/s there.
            assert!(sac.peak_velocity_deg_s > 1.875 * 10.0 / d, "{sac:?}");
        }
    }
}

/// A pair must overlap for half of the shorter saccade: a brief corrective
/// movement of the left eye at the end of a right-eye saccade is no pair.
#[test]
fn hering_pairs_need_half_an_overlap() {
    use ocular_analysis::Saccade;
    let s = |eye, onset_s, duration_ms, amplitude_deg| Saccade {
        eye,
        onset_s,
        duration_ms,
        amplitude_deg,
        peak_velocity_deg_s: 30.0 * amplitude_deg,
    };
    let right = s(Eye::Right, 1.0, 50.0, 10.0);
    let corrective = s(Eye::Left, 1.045, 20.0, 0.5);
    assert!(hering(&[right, corrective]).is_empty());
    let yoked = s(Eye::Left, 1.001, 50.0, 9.5);
    let pairs = hering(&[right, corrective, yoked]);
    assert_eq!(pairs.len(), 1);
    assert!((pairs[0].amplitude_ratio - 0.95).abs() < 1e-12);
}
