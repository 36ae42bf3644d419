//! Gaze poses, static optimisation and the fixation controller on the UPAT
//! model: a CustomJoint right eye with six muscles, the left eye coupled to it.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::sync::Arc;

use glam::DVec3;
use ocular_control::{gaze_pose, FixationController, StaticOptimizer};
use ocular_model::Model;
use ocular_sim::{step, Data};

fn model() -> Model {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/upat/UPAT_Eye_Model_Passive_Pulleys_v4.osim");
    ocular_model::load_osim(&p).unwrap()
}

fn target(m: &Model, dy: f64, dz: f64) -> DVec3 {
    ocular_env::Fixation::new(m, &ocular_env::FixationConfig::default())
        .unwrap()
        .target_at_offset([dy, dz])
}

/// The right eye's line of sight (pivot → marker) at the data's state.
fn right_gaze(m: &Model, d: &Data) -> DVec3 {
    let los = m.lines_of_sight().unwrap()[0];
    d.marker_position(m, los.pog) - m.joints[los.joint].center()
}

#[test]
fn gaze_poses_aim_the_right_eye_and_the_left_follows() {
    let m = model();
    for (dy, dz) in [(0.0, 0.0), (0.1, -0.2), (-0.15, 0.3)] {
        let t = target(&m, dy, dz);
        let p = gaze_pose(&m, t).unwrap();
        assert!(
            p.gaze_error_rad[0] < 1e-9,
            "{dy},{dz}: {:?}",
            p.gaze_error_rad
        );
        // The coupling copies the angles; the left eye misses by the vergence.
        assert_eq!(p.q[..3], p.q[3..6]);
        assert!(p.gaze_error_rad[1] > 1e-3);
        let mut d = Data::new(&m);
        let mut s = d.state().to_vec();
        s[..6].copy_from_slice(&p.q);
        d.set_state(&s).unwrap();
        d.refresh(&m);
        let aim = right_gaze(&m, &d).angle_between(t - m.joints[0].center());
        assert!(aim < 1e-9, "{aim}");
        // Listing: no rotation about the primary line of sight (x).
        assert!(
            p.rotation_vector[0].x.abs() < 1e-12,
            "{}",
            p.rotation_vector[0]
        );
    }
}

#[test]
fn the_statics_hold_the_right_eye_for_a_second() {
    let m = model();
    let opt = StaticOptimizer::new(&m);
    for (dy, dz) in [(0.0, 0.0), (0.1, 0.1), (-0.1, -0.25)] {
        let p = gaze_pose(&m, target(&m, dy, dz)).unwrap();
        let s = opt.solve(&p.q).unwrap();
        assert!(
            s.residual_nm.iter().all(|r| r.abs() < 1e-12),
            "{:?}",
            s.residual_nm
        );
        let mut d = Data::new(&m);
        let nd = m.dof_count();
        let mut st = d.state().to_vec();
        st[..nd].copy_from_slice(&p.q);
        st[2 * nd..2 * nd + 6].copy_from_slice(&s.activations);
        d.set_state(&st).unwrap();
        d.set_excitations(&m, &s.activations).unwrap();
        d.refresh(&m);
        let start = right_gaze(&m, &d);
        let mut worst = 0.0f64;
        for _ in 0..100 {
            step(&m, &mut d).unwrap();
            d.refresh(&m);
            worst = worst.max(right_gaze(&m, &d).angle_between(start).to_degrees());
        }
        assert!(worst <= 0.05, "{dy},{dz}: the gaze drifts {worst}° in 1 s");
    }
}

#[test]
fn the_statics_moments_are_the_moment_arms_times_tendon_forces() {
    // Probing the plant muscle by muscle and the moment arms agree on the
    // CustomJoint's coordinates.
    let m = model();
    let p = gaze_pose(&m, target(&m, 0.1, -0.2)).unwrap();
    let a = vec![0.2; 6];
    let by_arms = StaticOptimizer::new(&m)
        .with_moment_arms(true)
        .solve(&p.q)
        .unwrap();
    let by_probe = StaticOptimizer::new(&m).solve(&p.q).unwrap();
    for (x, y) in by_arms.activations.iter().zip(&by_probe.activations) {
        assert!((x - y).abs() < 1e-9, "{x} vs {y}");
    }
    let net = StaticOptimizer::new(&m).net_moments(&p.q, &a).unwrap();
    assert!(
        net[3..].iter().all(|&v| v == 0.0),
        "a follower's entries are 0"
    );
}

#[test]
fn the_fixation_controller_fixates_with_the_right_eye() {
    use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};
    let m = Arc::new(model());
    let mut env = EyeEnv::new(m.clone(), FixationConfig::default()).unwrap();
    let controller = FixationController::new(&m);
    for (dy, dz) in [(0.0, 0.0), (0.1, -0.1), (-0.1, 0.1)] {
        let reset = ResetOptions {
            offset: Some([dy, dz]),
            ..Default::default()
        };
        env.reset(Some(0), Some(&reset)).unwrap();
        let t = env.task().target_at(env.data().time);
        let mut devs = Vec::new();
        for k in 0..100 {
            let u = controller.excitations(env.data(), t).unwrap();
            let a: Vec<f32> = u.iter().map(|&v| v as f32).collect();
            let s = env.step(&a).unwrap();
            if k >= 20 {
                devs.push(s.info.deviation_deg[0]);
            }
        }
        let mean = devs.iter().sum::<f64>() / devs.len() as f64;
        assert!(mean <= 0.2, "{dy},{dz}: right eye {mean}° off the target");
    }
}
