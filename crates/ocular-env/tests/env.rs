//! Contract tests of the fixation environment and the vector environment.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::path::PathBuf;
use std::sync::Arc;

use ocular_env::{
    AutoReset, Env, EnvError, EyeEnv, FixationConfig, ObsLayout, ObservationKind, PlantFailure,
    PrecisionReward, ResetOptions, RewardKind, VecEnv,
};
use ocular_model::default_model;
use ocular_sim::{Integrator, SimError};

fn env(config: FixationConfig) -> EyeEnv {
    EyeEnv::new(Arc::new(default_model().unwrap()), config).unwrap()
}

fn close(a: f32, b: f64, tol: f64) -> bool {
    (a as f64 - b).abs() <= tol
}

#[test]
fn reset_observation_and_reward_equal_hand_computed_values() {
    let mut e = env(FixationConfig::default());
    let (obs, info) = e
        .reset(
            Some(1),
            Some(&ResetOptions {
                offset: Some([0.1, -0.2]),
                ..Default::default()
            }),
        )
        .unwrap();
    let expect = [
        1.08, 1.15, -0.2, // target = ball origin (0.08, 1.05, 0) + (1, 0.1, −0.2)
        1.08, 1.05, 0.03, // RPOG: right eye centre + 1 m forward
        1.08, 1.05, -0.03, // LPOG
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, // coordinates at rest
    ];
    for (i, v) in expect.iter().enumerate() {
        assert!(
            close(obs[i], *v, 1e-6),
            "{}: {} vs {v}",
            e.observation_space().names[i],
            obs[i]
        );
    }
    assert!(
        obs[15..].iter().all(|&a| (a - 0.05).abs() < 1e-7),
        "default activations"
    );
    assert_eq!(obs.len(), 27);
    assert!((info.distance_m[0] - (0.01f64 + 0.23 * 0.23).sqrt()).abs() < 1e-9);
    let t = e.reward_terms();
    assert!((t.right_target - 0.0629).abs() < 1e-12);
    assert!((t.left_target - 0.0389).abs() < 1e-12);
    assert!((t.pog_pog - 0.06).abs() < 1e-12);
    assert!(t.vertical.abs() < 1e-24 && t.crossed == 0.0);
    assert!((t.total + (16.0 * 0.0629 + 16.0 * 0.0389 + 32.0 * 0.06)).abs() < 1e-10);

    let mut j = env(FixationConfig {
        reward: RewardKind::JEyeRL,
        ..Default::default()
    });
    j.reset(
        Some(1),
        Some(&ResetOptions {
            offset: Some([0.1, -0.2]),
            ..Default::default()
        }),
    )
    .unwrap();
    let t = j.reward_terms();
    // Squared PoG–PoG distance, and the jEyeRL "crossing" test fires for uncrossed eyes.
    assert!((t.pog_pog - 0.0036).abs() < 1e-12 && t.crossed == 1.0);
    assert!((t.total + (16.0 * 0.0629 + 16.0 * 0.0389 + 32.0 * 0.0036 + 64.0)).abs() < 1e-10);
}

/// The target at offset (0.1, −0.2) from each eye's centre at rest
/// (right, left), m, as in the test above.
const TO_TARGET: [[f64; 3]; 2] = [[1.0, 0.1, -0.23], [1.0, 0.1, -0.17]];

#[test]
fn precision_reward_equals_hand_computed_values() {
    let precision = PrecisionReward {
        effort: 2.0,
        ..PrecisionReward::default()
    };
    let mut e = env(FixationConfig {
        reward: RewardKind::Precision,
        precision,
        ..Default::default()
    });
    e.reset(
        Some(1),
        Some(&ResetOptions {
            offset: Some([0.1, -0.2]),
            ..Default::default()
        }),
    )
    .unwrap();
    let t = e.reward_terms();
    // Eyes at rest look straight ahead (+x): δ = acos(x/‖t‖).
    let dev = TO_TARGET.map(|[x, y, z]| (x / (x * x + y * y + z * z).sqrt()).acos().to_degrees());
    for (got, want) in t.deviation_deg.iter().zip(dev) {
        assert!((got - want).abs() < 1e-9, "{t:?}");
    }
    // Parallel lines of sight; the target's vergence is the difference of
    // its azimuths from the two centres.
    let target_vergence = ((-0.17f64).atan2(1.0) - (-0.23f64).atan2(1.0)).to_degrees();
    assert!((t.vergence_error_deg + target_vergence).abs() < 1e-9);
    // Every excitation at the default activation 0.05.
    assert!((t.effort - 0.0025).abs() < 1e-12);
    let eye = |d: f64| (1.0 + d / 0.1).ln() + 0.1 * d;
    let expect =
        -(0.5 * (eye(dev[0]) + eye(dev[1])) + 0.1 * (target_vergence - 1.0) + 2.0 * 0.0025);
    assert!((t.total - expect).abs() < 1e-9, "{} vs {expect}", t.total);
    // On target: the log term is zero and its slope 1/s per degree.
    let at = |d: f64| -(eye(d));
    assert!(at(0.0) == 0.0 && ((at(0.0) - at(1e-6)) / 1e-6 - 10.1).abs() < 1e-3);

    let bad = FixationConfig {
        reward: RewardKind::Precision,
        precision: PrecisionReward {
            scale_deg: 0.0,
            ..PrecisionReward::default()
        },
        ..Default::default()
    };
    let err = EyeEnv::new(Arc::new(default_model().unwrap()), bad).unwrap_err();
    assert!(err.to_string().contains("precision.scale_deg"), "{err}");
}

#[test]
fn egocentric_observation_equals_hand_computed_values() {
    let mut e = env(FixationConfig {
        observation: ObservationKind::Egocentric,
        ..Default::default()
    });
    let (obs, _) = e
        .reset(
            Some(1),
            Some(&ResetOptions {
                offset: Some([0.1, -0.2]),
                ..Default::default()
            }),
        )
        .unwrap();
    let names = &e.observation_space().names;
    assert_eq!(obs.len(), 32);
    assert_eq!(names.len(), 32);
    assert_eq!(names[0], "r.gaze_error.horizontal");
    assert_eq!(names[3], "r.gaze_error_log.vertical");
    assert_eq!(names[4], "rin_ex_cyclotorsion");
    assert_eq!(names[7], "rin_ex_cyclotorsion.speed");
    assert_eq!(names[10], "rLR.activation");
    assert_eq!(names[16], "l.gaze_error.horizontal");
    let s = 0.1f64.to_radians();
    let log = |x: f64| x.signum() * (1.0 + x.abs() / s).ln();
    for (eye, [x, y, z]) in TO_TARGET.iter().enumerate() {
        let o = &obs[16 * eye..16 * (eye + 1)];
        // At rest the eye frame is ground's: forward x, up y, right z.
        let h = z.atan2(*x);
        let v = y.atan2(x.hypot(*z));
        assert!(close(o[0], h, 1e-6) && close(o[1], v, 1e-6), "{eye}: {o:?}");
        assert!(close(o[2], log(h), 1e-5) && close(o[3], log(v), 1e-5));
        assert!(o[4..10].iter().all(|&q| q == 0.0), "at rest, still");
        assert!(o[10..].iter().all(|&a| (a - 0.05).abs() < 1e-7));
    }
    let space = e.observation_space().clone();
    // Moving: the speeds are the plant's, the errors follow the eye.
    let step = e.step(&[0.3; 12]).unwrap();
    for (i, v) in step.obs.iter().enumerate() {
        assert!(v.is_finite() && *v >= space.low[i] && *v <= space.high[i]);
    }
    let ci = e.model().coordinate_index("rab_ad_duction").unwrap();
    let u = e.data().coordinate_speed(e.model(), ci) as f32;
    assert!(u != 0.0 && step.obs[8] == u, "{} vs {u}", step.obs[8]);
}

#[test]
fn observation_names_follow_the_layouts() {
    let p = env(FixationConfig::default());
    let j = env(FixationConfig {
        layout: ObsLayout::JEyeRL,
        ..Default::default()
    });
    let (pn, jn) = (&p.observation_space().names, &j.observation_space().names);
    assert_eq!(pn[0], "target.x");
    assert_eq!(pn[3], "RPOG.x");
    assert_eq!(pn[6], "LPOG.x");
    assert_eq!(pn[9], "rin_ex_cyclotorsion");
    assert_eq!(pn[12], "lin_ex_cyclotorsion");
    assert_eq!(pn[15], "rLR.activation");
    assert_eq!(pn[21], "lLR.activation");
    assert_eq!(jn[15], "lLR.activation");
    assert_eq!(jn[21], "rLR.activation");
    assert_eq!(p.action_space().names[6], "lLR.excitation");
    assert_eq!(p.observation_space().index("RPOG.z"), Some(5));
}

fn golden(name: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../ocular-sim/tests/golden/{name}"));
    let mut rd = csv::Reader::from_path(p).unwrap();
    let h = rd.headers().unwrap().iter().map(str::to_owned).collect();
    let rows = rd
        .records()
        .map(|r| r.unwrap().iter().map(|v| v.parse().unwrap()).collect())
        .collect();
    (h, rows)
}

#[test]
fn jeyerl_observation_equals_opensims_for_the_same_excitations() {
    let (eh, exc) = golden("pulse_step.excitations.csv");
    let (h, reference) = golden("pulse_step.opensim.csv");
    // The layout against OpenSim's columns, at a tolerance where integration
    // error is far below the limits used here; the default integrator's
    // agreement is checked in ocular-cli's golden tests.
    let mut e = env(FixationConfig {
        layout: ObsLayout::JEyeRL,
        integrator: Integrator::Dp5 { tolerance: 1e-5 },
        ..Default::default()
    });
    let (mut obs, _) = e
        .reset(
            Some(0),
            Some(&ResetOptions {
                target: Some([1.0, 0.0, 0.0]),
                ..Default::default()
            }),
        )
        .unwrap();
    let names = e.observation_space().names.clone();
    assert_eq!(eh.len(), 12);
    for (k, row) in reference.iter().enumerate() {
        for (i, n) in names.iter().enumerate().skip(3) {
            let col = if let Some(c) = n.strip_suffix(".activation") {
                format!("{c}.activation")
            } else {
                n.clone()
            };
            let c = h
                .iter()
                .position(|x| *x == col)
                .unwrap_or_else(|| panic!("no column {col}"));
            let tol = if n.contains("POG") {
                3e-4
            } else if n.ends_with("activation") {
                2e-4
            } else {
                3e-4
            };
            assert!(
                close(obs[i], row[c], tol),
                "row {k} {n}: ocular {} OpenSim {}",
                obs[i],
                row[c]
            );
        }
        if k < exc.len() {
            let a: Vec<f32> = exc[k].iter().map(|&v| v as f32).collect();
            obs = e.step(&a).unwrap().obs;
        }
    }
}

#[test]
fn episodes_truncate_at_the_time_limit_and_never_terminate() {
    let mut e = env(FixationConfig::default());
    e.reset(Some(3), None).unwrap();
    let a = vec![0.1f32; 12];
    for k in 1..=100 {
        let s = e.step(&a).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, k == 100, "step {k}");
        assert_eq!(s.info.step, k);
    }
    assert_eq!(e.step(&a), Err(EnvError::NeedsReset));
    let mut fresh = env(FixationConfig::default());
    assert_eq!(fresh.step(&a), Err(EnvError::NeedsReset));
}

#[test]
fn bad_actions_are_typed_errors_and_leave_the_state_untouched() {
    let mut e = env(FixationConfig::default());
    e.reset(Some(4), None).unwrap();
    e.step(&[0.3; 12]).unwrap();
    let before = e.data().state().to_vec();
    let mut a = [0.3f32; 12];
    a[5] = f32::NAN;
    assert!(matches!(
        e.step(&a),
        Err(EnvError::NonFiniteAction { index: 5, .. })
    ));
    a[5] = f32::NEG_INFINITY;
    assert!(matches!(e.step(&a), Err(EnvError::NonFiniteAction { .. })));
    assert!(matches!(
        e.step(&[0.3; 11]),
        Err(EnvError::ActionLength {
            expected: 12,
            got: 11
        })
    ));
    assert_eq!(e.data().state(), &before[..]);
    a[5] = 1.7;
    a[0] = -0.2;
    let s = e.step(&a).unwrap();
    assert_eq!(s.info.clipped, 2);
    assert_eq!(s.info.clipped_total, 2);
}

#[test]
fn normalized_actions_map_minus_one_to_zero_excitation() {
    let mut a = env(FixationConfig {
        normalized_actions: true,
        ..Default::default()
    });
    let mut b = env(FixationConfig::default());
    a.reset(Some(5), None).unwrap();
    b.reset(Some(5), None).unwrap();
    let sa = a.step(&[-1.0; 12]).unwrap();
    let sb = b.step(&[0.0; 12]).unwrap();
    assert_eq!(sa.obs, sb.obs);
    assert_eq!(a.action_space().low[0], -1.0);
}

#[test]
fn same_seed_gives_the_same_episode_and_other_seeds_other_targets() {
    let run = |seed| {
        let mut e = env(FixationConfig::default());
        let (o, _) = e.reset(Some(seed), None).unwrap();
        let mut out = vec![o];
        for k in 0..20 {
            let a: Vec<f32> = (0..12)
                .map(|i| ((k * 5 + i * 3) % 10) as f32 / 10.0)
                .collect();
            let s = e.step(&a).unwrap();
            out.push(s.obs);
        }
        out
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11)[0][..3], run(12)[0][..3]);
}

#[test]
fn targets_stay_in_the_configured_ranges_and_observations_in_the_space() {
    let mut e = env(FixationConfig::default());
    let space = e.observation_space().clone();
    for seed in 0..40 {
        let (o, info) = e.reset(Some(seed), None).unwrap();
        assert!(space.contains(&o));
        let dy = info.target[1] - 1.05;
        let dz = info.target[2];
        assert!(dy.abs() <= 0.16 + 1e-12 && dz.abs() <= 0.32 + 1e-12);
        for k in 0..10 {
            let a: Vec<f32> = (0..12)
                .map(|i| {
                    if (i + k + seed as usize).is_multiple_of(3) {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect();
            let s = e.step(&a).unwrap();
            assert!(space.contains(&s.obs), "seed {seed} step {k}");
        }
    }
}

#[test]
fn snapshot_restore_then_continue_equals_an_uninterrupted_run() {
    let mut e = env(FixationConfig::default());
    e.reset(Some(9), None).unwrap();
    let act = |k: usize| -> Vec<f32> { (0..12).map(|i| ((k + i) % 7) as f32 / 7.0).collect() };
    for k in 0..30 {
        e.step(&act(k)).unwrap();
    }
    let snap = e.snapshot();
    let first: Vec<_> = (30..60).map(|k| e.step(&act(k)).unwrap()).collect();
    e.restore(&snap);
    let second: Vec<_> = (30..60).map(|k| e.step(&act(k)).unwrap()).collect();
    assert_eq!(first, second);
    // The random stream is part of the snapshot too.
    let mut a = e.clone();
    a.restore(&snap);
    let mut b = e.clone();
    b.restore(&snap);
    assert_eq!(a.reset(None, None).unwrap(), b.reset(None, None).unwrap());
}

#[test]
fn vector_env_results_do_not_depend_on_the_thread_count() {
    let model = Arc::new(default_model().unwrap());
    let cfg = FixationConfig {
        max_steps: 7,
        ..Default::default()
    };
    let run = |threads| {
        let mut v = VecEnv::new(model.clone(), cfg.clone(), 3, threads).unwrap();
        let (o, _) = v.reset(Some(100)).unwrap();
        let mut out = vec![o];
        let mut finals = 0;
        for k in 0..16 {
            let a: Vec<f32> = (0..36).map(|i| ((k * 7 + i) % 11) as f32 / 10.0).collect();
            let s = v.step(&a).unwrap();
            finals += s.final_obs.iter().filter(|f| f.is_some()).count();
            out.push(s.obs);
            out.push(s.rewards.iter().map(|&r| r as f32).collect());
        }
        (out, finals)
    };
    let (a, fa) = run(1);
    let (b, fb) = run(2);
    assert_eq!(a, b);
    assert_eq!(
        fa, 6,
        "two autoresets per env in 16 steps of 7-step episodes"
    );
    assert_eq!(fb, 6);
}

#[test]
fn vector_env_next_step_autoreset_gives_the_same_episodes() {
    let model = Arc::new(default_model().unwrap());
    let cfg = FixationConfig {
        max_steps: 3,
        ..Default::default()
    };
    let act = |k: usize| -> Vec<f32> { (0..24).map(|i| ((k * 5 + i) % 9) as f32 / 8.0).collect() };
    // Same-step: 7 steps are two 3-step episodes and one step of a third.
    let mut same = VecEnv::new(model.clone(), cfg.clone(), 2, 1).unwrap();
    let mut next = VecEnv::new(model, cfg, 2, 1)
        .unwrap()
        .with_autoreset(AutoReset::NextStep);
    assert_eq!(next.autoreset(), AutoReset::NextStep);
    let (o_same, _) = same.reset(Some(5)).unwrap();
    let (o_next, _) = next.reset(Some(5)).unwrap();
    assert_eq!(o_same, o_next);
    let mut k_next = 0;
    for k in 0..7 {
        let s = same.step(&act(k)).unwrap();
        let n = next.step(&act(k)).unwrap();
        k_next += 1;
        assert!(n.final_obs.iter().all(Option::is_none));
        assert_eq!(n.rewards, s.rewards);
        if s.truncated[0] {
            // Next-step returns the last observation now, the first of the
            // next episode on the following step, whatever its action.
            assert!(n.truncated.iter().all(|&t| t));
            assert_eq!(Some(&n.obs[..27]), s.final_obs[0].as_deref());
            let r = next.step(&[1.0; 24]).unwrap();
            k_next += 1;
            assert_eq!(r.reset, vec![true, true]);
            assert_eq!(r.rewards, vec![0.0, 0.0]);
            assert!(r.terminated.iter().chain(&r.truncated).all(|&d| !d));
            assert_eq!(r.obs, s.obs);
            assert_eq!(r.infos[0].step, 0);
        } else {
            assert_eq!(n.reset, vec![false, false]);
            assert_eq!(n.obs, s.obs);
        }
    }
    assert_eq!(k_next, 9);
    // reset() clears a pending reset: the next step steps.
    let n = next.step(&act(0)).unwrap();
    assert!(n.reset.iter().all(|&r| !r));
    let n = next.step(&act(1)).unwrap();
    assert!(n.truncated[0]);
    next.reset(Some(5)).unwrap();
    assert!(next.step(&act(0)).unwrap().reset.iter().all(|&r| !r));
}

#[test]
fn vector_env_autoresets_in_the_same_step() {
    let model = Arc::new(default_model().unwrap());
    let cfg = FixationConfig {
        max_steps: 2,
        ..Default::default()
    };
    let mut v = VecEnv::new(model, cfg, 2, 1).unwrap();
    v.reset(Some(1)).unwrap();
    let a = vec![0.2f32; 24];
    let s1 = v.step(&a).unwrap();
    assert!(s1.final_obs.iter().all(Option::is_none));
    let s2 = v.step(&a).unwrap();
    assert!(s2.truncated.iter().all(|&t| t));
    let fin = s2.final_obs[0].as_ref().unwrap();
    // The returned observation is the new episode's first one: eyes at rest.
    assert!(s2.obs[9..15].iter().all(|&q| q == 0.0));
    assert!(fin[9..15].iter().any(|&q| q != 0.0));
    assert_eq!(s2.infos[0].step, 0);
    assert_eq!(s2.final_info[0].as_ref().unwrap().step, 2);
    assert!(v.step(&a[..10]).is_err());
}

#[test]
fn a_model_without_a_ball_gets_the_target_in_the_head_frame() {
    let xml = ocular_model::DEFAULT_MODEL_XML;
    let start = xml.find("<Body name=\"ball\">").unwrap();
    let end = start + xml[start..].find("</Body>").unwrap() + "</Body>".len();
    let text = format!("{}{}", &xml[..start], &xml[end..]);
    let model = ocular_model::parse_osim(&text).unwrap();
    assert!(model.body_index("ball").is_none());
    let mut e = EyeEnv::new(Arc::new(model), FixationConfig::default()).unwrap();
    let (obs, _) = e
        .reset(
            Some(0),
            Some(&ResetOptions {
                offset: Some([0.05, 0.1]),
                ..Default::default()
            }),
        )
        .unwrap();
    // Midway between the eye centres (0.08, 1.05, 0), then 1 m ahead plus the offset.
    assert!(close(obs[0], 1.08, 1e-6) && close(obs[1], 1.10, 1e-6) && close(obs[2], 0.1, 1e-6));
    assert!(e.step(&[0.2; 12]).is_ok());
}

#[test]
fn invalid_configurations_and_targets_are_rejected() {
    let model = Arc::new(default_model().unwrap());
    let bad = FixationConfig {
        max_steps: 0,
        ..Default::default()
    };
    assert!(matches!(
        EyeEnv::new(model.clone(), bad),
        Err(EnvError::InvalidConfig { .. })
    ));
    let bad = FixationConfig {
        control_step: f64::NAN,
        ..Default::default()
    };
    assert!(matches!(
        EyeEnv::new(model.clone(), bad),
        Err(EnvError::InvalidConfig { .. })
    ));
    let mut e = EyeEnv::new(model, FixationConfig::default()).unwrap();
    let far = ResetOptions {
        target: Some([1.0, 5.0, 0.0]),
        ..Default::default()
    };
    assert!(matches!(
        e.reset(Some(0), Some(&far)),
        Err(EnvError::InvalidConfig { .. })
    ));
}

#[test]
fn exported_state_continues_exactly_in_a_new_environment() {
    let mut e = env(FixationConfig::default());
    e.reset(Some(21), None).unwrap();
    let act = |k: usize| -> Vec<f32> { (0..12).map(|i| ((k * 3 + i) % 9) as f32 / 9.0).collect() };
    for k in 0..25 {
        e.step(&act(k)).unwrap();
    }
    let state = e.export_state();
    let mut f = env(FixationConfig::default());
    f.import_state(&state).unwrap();
    for k in 25..60 {
        let (a, b) = (e.step(&act(k)).unwrap(), f.step(&act(k)).unwrap());
        assert_eq!(a, b);
        if a.truncated {
            assert_eq!(e.reset(None, None).unwrap(), f.reset(None, None).unwrap());
        }
    }
}

#[test]
fn render_returns_an_rgb_frame_of_the_current_state() {
    let mut e = env(FixationConfig::default());
    e.reset(Some(0), None).unwrap();
    let a = e.render();
    assert_eq!(
        (a.width, a.height),
        (ocular_render::WIDTH, ocular_render::HEIGHT)
    );
    let mut act = [0.05f32; 12];
    act[0] = 1.0; // rLR: the right eye abducts.
    for _ in 0..20 {
        e.step(&act).unwrap();
    }
    let s = e.frame_state();
    assert!(ocular_render::pupil_position(&s, 0).x > ocular_render::front_centres()[0].x + 10);
    assert_ne!(e.render(), a);
}

#[test]
fn reset_equilibrates_elastic_tendons_as_osim_rl_does() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../ocular-sim/tests/golden/compliant/undamped/model.osim");
    let model = Arc::new(ocular_model::load_osim(&path).unwrap());
    // OpenSim's equilibrium is on the exact geometry (the table's lengths
    // move it by 2e-8 m).
    let cfg = FixationConfig {
        paths: ocular_env::Paths::Exact,
        ..FixationConfig::default()
    };
    let mut e = EyeEnv::new(model.clone(), cfg).unwrap();
    e.reset(Some(3), None).unwrap();
    // OpenSim's equilibrateMuscles at the default state (equilibrium.csv).
    let lf = e.data().fiber_length_state(0).unwrap();
    assert!((lf - 0.04287816028039443).abs() < 1e-9, "{lf}");
    let s = e.step(&[0.2; 12]).unwrap();
    assert!(s.obs.iter().all(|v| v.is_finite()));
}

#[test]
fn a_plant_failure_truncates_the_episode_or_is_an_error_as_configured() {
    // A tolerance no step can meet makes the integrator give up at once, as
    // it does when the model's dynamics run away in a tumbling globe.
    let failing = FixationConfig {
        integrator: Integrator::adaptive(1e-300),
        ..FixationConfig::default()
    };
    let mut e = env(failing.clone());
    let (obs0, _) = e.reset(Some(3), None).unwrap();
    let s = e.step(&[0.5; 12]).unwrap();
    assert!(s.truncated && !s.terminated);
    let why = s.info.plant_error.as_deref().unwrap();
    assert!(why.contains("step size fell below"), "{why}");
    // The state is the one before the failed step, so is the observation.
    assert_eq!(s.obs, obs0);
    assert!(s.reward.is_finite());
    assert!(matches!(e.step(&[0.5; 12]), Err(EnvError::NeedsReset)));
    // A vector environment resets it and goes on.
    let mut v = VecEnv::new(Arc::new(default_model().unwrap()), failing.clone(), 2, 1).unwrap();
    v.reset(Some(0)).unwrap();
    for _ in 0..3 {
        let r = v.step(&[0.5; 24]).unwrap();
        assert!(r.truncated.iter().all(|&t| t));
        assert!(r
            .final_info
            .iter()
            .all(|i| i.as_ref().unwrap().plant_error.is_some()));
    }

    let mut fine = env(FixationConfig::default());
    fine.reset(Some(3), None).unwrap();
    assert!(fine.step(&[0.5; 12]).unwrap().info.plant_error.is_none());

    let mut strict = env(FixationConfig {
        plant_failure: PlantFailure::Error,
        ..failing
    });
    strict.reset(Some(3), None).unwrap();
    let (rejected, reward) = (strict.data().steps_rejected, strict.reward_terms());
    assert!(matches!(
        strict.step(&[0.5; 12]),
        Err(EnvError::Sim(SimError::StepTooSmall { .. }))
    ));
    // Unchanged, the plant's caches and counters included.
    assert_eq!(strict.data().steps_rejected, rejected);
    assert_eq!(strict.reward_terms(), reward);
}

#[test]
fn setting_names_read_back_and_bad_ones_are_config_errors() {
    for l in [ObsLayout::Paper, ObsLayout::JEyeRL] {
        assert_eq!(l.to_string().parse::<ObsLayout>().unwrap(), l);
    }
    for r in [RewardKind::Paper, RewardKind::JEyeRL] {
        assert_eq!(r.to_string().parse::<RewardKind>().unwrap(), r);
    }
    for p in [PlantFailure::Truncate, PlantFailure::Error] {
        assert_eq!(p.to_string().parse::<PlantFailure>().unwrap(), p);
    }
    assert_eq!(ObsLayout::JEyeRL.to_string(), "jeyerl");
    assert_eq!(PlantFailure::Truncate.to_string(), "truncate");
    match "sideways".parse::<ObsLayout>() {
        Err(EnvError::InvalidConfig { field, why }) => {
            assert_eq!(field, "layout");
            assert!(why.contains("'paper' or 'jeyerl'"), "{why}");
        }
        other => panic!("{other:?}"),
    }
}

/// Every vergence reset draws targets inside the model's range: an
/// off-midline target at the nearest depths used to fall short of its
/// `ball_tx` minimum (seed 8034429048544257871 among them).
#[test]
fn vergence_resets_stay_in_the_models_target_range() {
    use ocular_env::Motion;
    let mut e = env(FixationConfig::moving(Motion::Vergence));
    for seed in (0..3000).chain([8_034_429_048_544_257_871]) {
        if let Err(err) = e.reset(Some(seed), None) {
            panic!("seed {seed}: {err}");
        }
    }
}

/// The moving targets through the environment: the saccade target jumps
/// on step boundaries and stays put between, a pursuit target moves every
/// step, a vergence target changes depth; the task state carries the
/// schedule, so an exported episode continues exactly elsewhere.
#[test]
fn moving_targets_follow_their_schedules_and_continue_after_export() {
    use ocular_env::Motion;
    for motion in [Motion::Saccade, Motion::Pursuit, Motion::Vergence] {
        let config = FixationConfig::moving(motion);
        let mut e = env(config.clone());
        let (_, first) = e.reset(Some(3), None).unwrap();
        let action = vec![0.2f32; 12];
        let mut targets = vec![first.target];
        let mut state = None;
        let mut rest = Vec::new();
        for k in 0..config.max_steps {
            let s = e.step(&action).unwrap();
            targets.push(s.info.target);
            if k == 57 {
                state = Some(e.export_state());
            }
            if k > 57 {
                rest.push(s.obs);
            }
        }
        let changes = targets.windows(2).filter(|w| w[0] != w[1]).count();
        match motion {
            Motion::Saccade | Motion::Vergence => assert!(
                (2..=8).contains(&changes),
                "{motion}: {changes} target changes in {} steps",
                config.max_steps
            ),
            _ => assert_eq!(changes, config.max_steps, "{motion}"),
        }
        if motion == Motion::Vergence {
            let depth = |t: &[f64; 3]| t[0] - 0.08;
            assert!(targets
                .iter()
                .all(|t| (0.25 - 1e-9..=2.0 + 1e-9).contains(&depth(t))));
        }
        let mut other = env(config.clone());
        other.import_state(&state.unwrap()).unwrap();
        for want in rest {
            assert_eq!(other.step(&action).unwrap().obs, want, "{motion}");
        }
    }
    // The fixed target is the paper's task, unchanged.
    assert_eq!(
        FixationConfig::moving(Motion::Fixed),
        FixationConfig::default()
    );
}

/// Recording every millisecond: a row at reset and ten per step, at the
/// sample times, with the target's columns; the rows at the control steps
/// stay within the integrator's accuracy of an unrecorded run; a sample
/// that does not divide the control step is refused.
#[test]
fn the_environment_records_sub_step_trajectories() {
    let mut e = env(FixationConfig::default());
    let mut plain = env(FixationConfig::default());
    assert!(e.record(Some(3)).is_err());
    e.record(Some(1)).unwrap();
    let opts = ResetOptions {
        offset: Some([0.1, 0.2]),
        ..Default::default()
    };
    e.reset(Some(0), Some(&opts)).unwrap();
    plain.reset(Some(0), Some(&opts)).unwrap();
    let cols = e.trajectory_columns();
    let (mut a, mut b) = (None, None);
    for k in 0..20 {
        let u: Vec<f32> = (0..12).map(|i| ((i * 7 + k) % 10) as f32 / 10.0).collect();
        a = Some(e.step(&u).unwrap());
        b = Some(plain.step(&u).unwrap());
    }
    let rows = e.trajectory();
    assert_eq!(rows.len(), 1 + 20 * 10);
    assert!(rows.iter().all(|r| r.len() == cols.len()));
    for (i, r) in rows.iter().enumerate() {
        assert!(
            (r[0] - i as f64 * 1e-3).abs() < 1e-12,
            "row {i}: t = {}",
            r[0]
        );
    }
    let tx = cols.iter().position(|c| c == "target.x").unwrap();
    assert_eq!(&rows[200][tx..tx + 3], &a.as_ref().unwrap().info.target);
    let (a, b) = (a.unwrap(), b.unwrap());
    for e in 0..2 {
        let d = (a.info.deviation_deg[e] - b.info.deviation_deg[e]).abs();
        assert!(d < 0.01, "eye {e}: recorded and plain differ by {d}°");
    }
    e.reset(Some(0), None).unwrap();
    assert_eq!(e.trajectory().len(), 1);
}

#[test]
fn motor_noise_scales_with_the_excitation_and_is_seeded() {
    let noisy = FixationConfig {
        motor_noise: 0.3,
        ..FixationConfig::default()
    };
    let act = |k: usize| -> Vec<f32> { (0..12).map(|i| ((k + i) % 4) as f32 / 4.0).collect() };
    // The applied excitations' relative spread is k, and a zero command
    // stays zero; clipping at 1 is avoided by commands ≤ 0.75.
    let mut e = env(noisy.clone());
    e.reset(Some(3), None).unwrap();
    let mut rel = Vec::new();
    for k in 0..100 {
        let a = act(k);
        e.step(&a).unwrap();
        for (&u, &x) in a.iter().zip(e.data().excitations()) {
            if u == 0.0 {
                assert_eq!(x, 0.0);
            } else {
                rel.push(x / u as f64 - 1.0);
            }
        }
    }
    let n = rel.len() as f64;
    let mean = rel.iter().sum::<f64>() / n;
    let sd = (rel.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 0.03, "mean relative noise {mean}");
    assert!((sd - 0.3).abs() < 0.03, "relative SD {sd}");

    // Seeded: the same seed, the same episode; another noise level, another one.
    let run = |config: FixationConfig, seed: u64| {
        let mut e = env(config);
        e.reset(Some(seed), None).unwrap();
        (0..30)
            .map(|k| e.step(&act(k)).unwrap().obs)
            .collect::<Vec<_>>()
    };
    assert_eq!(run(noisy.clone(), 5), run(noisy.clone(), 5));
    assert_ne!(run(noisy.clone(), 5), run(FixationConfig::default(), 5));

    // The noise stream is part of the exported state.
    let mut e = env(noisy.clone());
    e.reset(Some(8), None).unwrap();
    for k in 0..10 {
        e.step(&act(k)).unwrap();
    }
    let mut f = env(noisy.clone());
    f.import_state(&e.export_state()).unwrap();
    for k in 10..40 {
        assert_eq!(e.step(&act(k)).unwrap(), f.step(&act(k)).unwrap());
    }

    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        let config = FixationConfig {
            motor_noise: bad,
            ..FixationConfig::default()
        };
        let err = EyeEnv::new(Arc::new(default_model().unwrap()), config).unwrap_err();
        assert!(
            matches!(
                err,
                EnvError::InvalidConfig {
                    field: "motor_noise",
                    ..
                }
            ),
            "{err}"
        );
    }
}

fn upat_model() -> Arc<ocular_model::Model> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/upat/UPAT_Eye_Model_Passive_Pulleys_v4.osim");
    Arc::new(ocular_model::load_osim(&p).unwrap())
}

#[test]
fn the_upat_model_gives_spaces_that_follow_it() {
    // Six muscles on the right eye; the left eye follows by constraint.
    let model = upat_model();
    let mut e = EyeEnv::new(model.clone(), FixationConfig::default()).unwrap();
    assert_eq!(e.action_space().low.len(), 6);
    let names = e.observation_space().names.clone();
    // target 3, two lines of sight 6, two eyes' coordinates 6, six activations.
    assert_eq!(names.len(), 21);
    assert_eq!(names[3], "r_eye_marker.x");
    assert_eq!(names[6], "l_eye_marker.x");
    assert_eq!(names[9], "r_eye_add_abd");
    assert_eq!(names[12], "l_eye_add_abd");
    assert_eq!(names[15], "r_Lateral_Rectus.activation");
    let (obs, info) = e
        .reset(
            Some(3),
            Some(&ResetOptions {
                offset: Some([0.1, -0.2]),
                ..Default::default()
            }),
        )
        .unwrap();
    // Target 1 m ahead of the point between the eyes (z = 0 and −0.062), offset.
    let expect = [1.0, 0.1, -0.031 - 0.2, 0.3, 0.0, 0.0, 0.3, 0.0, -0.062];
    for (i, v) in expect.iter().enumerate() {
        assert!(close(obs[i], *v, 1e-6), "{}: {} vs {v}", names[i], obs[i]);
    }
    let to = |c: f64| glam::DVec3::new(1.0, 0.1, -0.031 - 0.2 - c);
    let dev = to(0.0).angle_between(glam::DVec3::X).to_degrees();
    assert!(
        (info.deviation_deg[0] - dev).abs() < 1e-6,
        "{:?}",
        info.deviation_deg
    );
    let dev_l = to(-0.062).angle_between(glam::DVec3::X).to_degrees();
    assert!((info.deviation_deg[1] - dev_l).abs() < 1e-6);
    // Moving: the left eye turns with the right, observations in the space.
    let space = e.observation_space().clone();
    let mut u = [0.05; 6];
    u[0] = 0.6; // lateral rectus: abduction
    let mut last = Vec::new();
    for _ in 0..20 {
        last = e.step(&u).unwrap().obs;
        for (i, v) in last.iter().enumerate() {
            assert!(
                v.is_finite() && *v >= space.low[i] && *v <= space.high[i],
                "{}",
                names[i]
            );
        }
    }
    assert!(last[9].abs() > 1e-3, "the right eye turned: {}", last[9]);
    assert_eq!(last[9], last[12], "the left eye follows");
    let mut ego = EyeEnv::new(
        model,
        FixationConfig {
            observation: ObservationKind::Egocentric,
            ..Default::default()
        },
    )
    .unwrap();
    let names = &ego.observation_space().names;
    // Per eye 4 errors, 3 coordinates, 3 speeds; the right eye's 6 activations.
    assert_eq!(names.len(), 16 + 10);
    assert_eq!(names[16], "l.gaze_error.horizontal");
    ego.reset(Some(1), None).unwrap();
    assert!(ego.step(&u).unwrap().obs.iter().all(|v| v.is_finite()));
}
