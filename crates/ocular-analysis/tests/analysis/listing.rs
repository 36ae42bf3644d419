//! Listing's plane on synthetic orientations.

use glam::DVec3;
use ocular_analysis::{listing, listing_plane, rotation_vector_deg, Eye};

use crate::synth::{axis_angle, xyz_angles, Rng, Synth};

/// Both eyes rotating about axes in the y–z plane (Listing's law), with
/// torsion of SD `torsion_sd_deg` about the rotated line of sight added;
/// returns the trajectory builder and the torsion actually added (deg).
fn listing_trajectory(torsion_sd_deg: f64) -> (Synth, Vec<f64>) {
    let dt = 1e-3;
    let n = 4000;
    let mut s = Synth::fixation(n, dt);
    let mut rng = Rng::new(3);
    let mut torsions = Vec::new();
    for right in [true, false] {
        let phase = if right { 0.0 } else { 0.4 };
        let time = s.time.clone();
        let e = s.eye_mut(right);
        let mut angles = Vec::new();
        for (i, &t) in time.iter().enumerate() {
            // A Lissajous figure of rotation vectors up to 15° × 10°.
            let ry = 15.0 * (2.0 * std::f64::consts::PI * 0.7 * t + phase).sin();
            let rz = 10.0 * (2.0 * std::f64::consts::PI * 1.1 * t + 0.3).sin();
            let r = DVec3::new(0.0, ry, rz);
            let tau = torsion_sd_deg * rng.normal();
            torsions.push(tau);
            let m = axis_angle(r, r.length().to_radians()) * axis_angle(DVec3::X, tau.to_radians());
            angles.push(xyz_angles(m));
            e.gaze[i] = m * DVec3::X;
        }
        e.angles = Some(angles);
    }
    (s, torsions)
}

fn sd(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt()
}

#[test]
fn listing_obeying_orientations_lie_in_a_thin_plane() {
    let (s, _) = listing_trajectory(0.0);
    let traj = s.trajectory();
    for eye in Eye::BOTH {
        let p = listing_plane(&traj, eye).expect("the trajectory has angles");
        assert_eq!(p.samples, 4000);
        assert!(p.thickness_deg < 0.01, "{eye}: {p:?}");
        assert!(p.normal[0] > 0.9999, "{eye}: {p:?}");
        assert!(p.offset_deg.abs() < 0.01, "{eye}: {p:?}");
    }
}

#[test]
fn added_torsion_shows_as_thickness() {
    let sd_deg = 0.5;
    let (s, torsions) = listing_trajectory(sd_deg);
    let traj = s.trajectory();
    let per_eye = torsions.len() / 2;
    for (k, eye) in Eye::BOTH.into_iter().enumerate() {
        let p = listing_plane(&traj, eye).expect("the trajectory has angles");
        let want = sd(&torsions[k * per_eye..(k + 1) * per_eye]);
        assert!(
            (p.thickness_deg / want - 1.0).abs() < 0.03,
            "{eye}: {p:?} vs SD {want}"
        );
        assert!(p.normal[0] > 0.999, "{eye}: {p:?}");
    }
}

#[test]
fn tilted_plane_is_found() {
    // Rotation vectors in a plane tilted 10° about z: r_x = tan(10°)·r_y.
    let dt = 1e-3;
    let mut s = Synth::fixation(2000, dt);
    let k = 10f64.to_radians().tan();
    let time = s.time.clone();
    for right in [true, false] {
        let e = s.eye_mut(right);
        let angles = time
            .iter()
            .map(|&t| {
                let ry = 12.0 * (6.0 * t).sin();
                let rz = 8.0 * (9.0 * t).cos();
                let r = DVec3::new(k * ry, ry, rz);
                xyz_angles(axis_angle(r, r.length().to_radians()))
            })
            .collect();
        e.angles = Some(angles);
    }
    let traj = s.trajectory();
    let p = listing_plane(&traj, Eye::Right).expect("angles");
    let want = DVec3::new(1.0, -k, 0.0).normalize();
    assert!(DVec3::from_array(p.normal).dot(want) > 0.99999, "{p:?}");
    assert!(p.thickness_deg < 0.01, "{p:?}");
}

#[test]
fn no_angles_no_listing() {
    let s = Synth::fixation(100, 1e-3);
    let traj = s.trajectory();
    assert!(listing_plane(&traj, Eye::Right).is_none());
    assert!(listing(&traj).is_none());
}

#[test]
fn rotation_vector_matches_axis_angle() {
    let axis = DVec3::new(0.2, -0.7, 0.4).normalize();
    for deg in [1e-6, 0.3, 12.0, 40.0] {
        let a = xyz_angles(axis_angle(axis, f64::to_radians(deg)));
        let r = DVec3::from_array(rotation_vector_deg(a));
        assert!(
            (r - axis * deg).length() < 1e-9 * deg.max(1.0),
            "{deg}: {r}"
        );
    }
}
