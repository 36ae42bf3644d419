//! Physics and contract tests of the plant on the paper's model.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use glam::{DMat3, DVec3};
use ocular_model::func::{CubicSpline, Func1};
use ocular_model::{default_model, Model, PointLocation};
use ocular_sim::actions::{is_right, single_muscle_action};
use ocular_sim::{step, Data, Integrator, PathTable, Paths, SimError};
use proptest::prelude::*;

fn run(model: &Model, rows: &[Vec<f64>]) -> Data {
    let mut d = Data::new(model);
    for r in rows {
        d.set_excitations(model, r).unwrap();
        step(model, &mut d).unwrap();
    }
    d
}

fn pattern(n: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|k| {
            (0..12)
                .map(|i| 0.5 + 0.45 * ((k * 7 + i * 13) as f64 * 0.37).sin())
                .collect()
        })
        .collect()
}

#[test]
fn each_muscle_moves_its_eye_in_its_primary_direction() {
    let model = default_model().unwrap();
    for (i, m) in model.muscles.iter().enumerate() {
        let (r, l) = single_muscle_action(&model, i, 1.0, 30).unwrap().unwrap();
        let a = if is_right(&m.name) { r } else { l };
        let primary = match &m.name[1..] {
            "LR" => a.abduction_deg,
            "MR" => -a.abduction_deg,
            "SR" => a.elevation_deg,
            "IR" => -a.elevation_deg,
            "SO" => a.intorsion_deg,
            "IO" => -a.intorsion_deg,
            other => panic!("unexpected muscle {other}"),
        };
        assert!(
            primary > 5.0,
            "{}: primary action only {primary:.2}° ({a:?})",
            m.name
        );
        // The other eye is not driven.
        let other = if is_right(&m.name) { l } else { r };
        assert!(other.abduction_deg.abs() < 1e-9 && other.elevation_deg.abs() < 1e-9);
    }
}

fn mirror_func(f: &Func1, flip_value: bool, flip_arg: bool) -> Func1 {
    let sv = if flip_value { -1.0 } else { 1.0 };
    match f {
        Func1::Constant(c) => Func1::Constant(sv * c),
        Func1::Linear { slope, intercept } => Func1::Linear {
            slope: sv * slope * if flip_arg { -1.0 } else { 1.0 },
            intercept: sv * intercept,
        },
        Func1::Spline(s) => {
            let n = s.knots().len();
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for i in 0..n {
                let j = if flip_arg { n - 1 - i } else { i };
                let xj = s.knots()[j];
                x.push(if flip_arg { -xj } else { xj });
                y.push(sv * s.value(xj));
            }
            Func1::Spline(CubicSpline::new("mirror", x, y).unwrap())
        }
    }
}

/// The paper's model with the left eye rebuilt as the exact mirror (z → −z)
/// of the right: the paper's own left pulleys differ from the mirror by up to 0.4 mm.
fn mirrored_model() -> Model {
    let mut model = default_model().unwrap();
    for k in 0..6 {
        let right = model.muscles[k].clone();
        let left = &mut model.muscles[k + 6];
        for (lp, rp) in left.path.points.iter_mut().zip(&right.path.points) {
            lp.location = match &rp.location {
                PointLocation::Fixed(p) => PointLocation::Fixed(DVec3::new(p.x, p.y, -p.z)),
                PointLocation::Moving {
                    functions,
                    coordinate,
                    ..
                } => {
                    let cname = &model.coordinates[coordinate.unwrap()].name;
                    let lname = format!("l{}", &cname[1..]);
                    let lc = model
                        .coordinates
                        .iter()
                        .position(|c| c.name == lname)
                        .unwrap();
                    // Rotations about x and y change sign under the mirror; about z they do not.
                    let flip_arg = !cname.ends_with("infra_supra_duction");
                    let functions = [
                        mirror_func(&functions[0], false, flip_arg),
                        mirror_func(&functions[1], false, flip_arg),
                        mirror_func(&functions[2], true, flip_arg),
                    ];
                    PointLocation::Moving {
                        packed: ocular_model::func::Spline3::pack(&functions),
                        functions,
                        coordinate: Some(lc),
                    }
                }
            };
        }
    }
    model
}

#[test]
fn left_eye_mirrors_the_right_in_a_mirrored_model() {
    let model = mirrored_model();
    let rows = pattern(40);
    let mirrored: Vec<Vec<f64>> = rows.iter().map(|r| [&r[6..], &r[..6]].concat()).collect();
    let a = run(&model, &rows);
    let b = run(&model, &mirrored);
    let (ra, la) = ocular_sim::actions::eye_angles(&model, &a).unwrap();
    let (rb, lb) = ocular_sim::actions::eye_angles(&model, &b).unwrap();
    for (x, y) in [(ra, lb), (la, rb)] {
        assert!(
            (x.abduction_deg - y.abduction_deg).abs() < 1e-7,
            "{x:?} vs {y:?}"
        );
        assert!(
            (x.elevation_deg - y.elevation_deg).abs() < 1e-7,
            "{x:?} vs {y:?}"
        );
        assert!(
            (x.intorsion_deg - y.intorsion_deg).abs() < 1e-7,
            "{x:?} vs {y:?}"
        );
    }
}

/// Path length of muscle `m` with joint `j` turned by `phi` about axis `k` of its
/// parent frame, pulleys held where they are.
fn rotated_length(model: &Model, d: &Data, m: usize, j: usize, k: usize, phi: f64) -> f64 {
    let mut s = d.state().to_vec();
    let q = DVec3::new(s[3 * j], s[3 * j + 1], s[3 * j + 2]);
    let axis = [DVec3::X, DVec3::Y, DVec3::Z][k];
    let r = DMat3::from_axis_angle(axis, phi) * ocular_model::rotation_xyz_body_fixed(q);
    // Body-fixed X-Y-Z angles of r.
    // glam is column-major: r.z_axis.x is R[0][2].
    let qy = r.z_axis.x.clamp(-1.0, 1.0).asin();
    let qx = (-r.z_axis.y).atan2(r.z_axis.z);
    let qz = (-r.y_axis.x).atan2(r.x_axis.x);
    s[3 * j] = qx;
    s[3 * j + 1] = qy;
    s[3 * j + 2] = qz;
    let mut e = d.clone();
    e.set_state(&s).unwrap();
    e.refresh(model);
    e.path(m).length
}

#[test]
fn moment_arms_equal_minus_length_derivative_for_fixed_point_paths() {
    let model = default_model().unwrap();
    let mut d = run(&model, &pattern(15));
    for (m, mu) in model.muscles.iter().enumerate() {
        let fixed = mu
            .path
            .points
            .iter()
            .all(|p| matches!(p.location, PointLocation::Fixed(_)));
        if !fixed {
            continue;
        }
        let arms = d.moment_arms(&model, m);
        for j in 0..model.joints.len() {
            for k in 0..3 {
                let h = 1e-6;
                let fd = -(rotated_length(&model, &d, m, j, k, h)
                    - rotated_length(&model, &d, m, j, k, -h))
                    / (2.0 * h);
                let a = arms[3 * j + k];
                assert!(
                    (a - fd).abs() < 1e-8,
                    "{} joint {j} axis {k}: {a} vs {fd}",
                    mu.name
                );
            }
        }
    }
}

#[test]
fn lengthening_speed_equals_the_time_derivative_of_length() {
    // OpenSim moves a moving path point with dP/dq times the coordinate's
    // *speed* u (an angular-velocity component), not q̇. With no torsion and no
    // horizontal rotation u = q̇ for both pulley coordinates, so there the path
    // speed must be the exact time derivative of the length.
    let model = default_model().unwrap();
    let mut d = run(&model, &pattern(12));
    let nd = model.dof_count();
    let mut s0 = d.state().to_vec();
    for j in 0..nd / 3 {
        s0[3 * j] = 0.0;
        s0[3 * j + 1] = 0.0;
        s0[3 * j + 2] = 0.15 - 0.3 * j as f64;
        s0[nd + 3 * j] = 0.7;
        s0[nd + 3 * j + 1] = -1.3 + 2.0 * j as f64;
        s0[nd + 3 * j + 2] = 0.9;
    }
    d.set_state(&s0).unwrap();
    d.refresh(&model);
    let speeds: Vec<f64> = (0..12).map(|m| d.path(m).speed).collect();
    // Move the state along q̇ = N(q)u for ±h.
    let s = d.state().to_vec();
    let qdot = |s: &[f64]| -> Vec<f64> {
        let mut out = vec![0.0; nd];
        for j in 0..nd / 3 {
            let (q1, q2) = (s[3 * j], s[3 * j + 1]);
            let w = [s[nd + 3 * j], s[nd + 3 * j + 1], s[nd + 3 * j + 2]];
            let q3d = (-q1.sin() * w[1] + q1.cos() * w[2]) / q2.cos();
            out[3 * j] = w[0] - q2.sin() * q3d;
            out[3 * j + 1] = q1.cos() * w[1] + q1.sin() * w[2];
            out[3 * j + 2] = q3d;
        }
        out
    };
    let v = qdot(&s);
    let h = 1e-7;
    let len_at = |sign: f64| -> Vec<f64> {
        let mut t = s.clone();
        for i in 0..nd {
            t[i] += sign * h * v[i];
        }
        let mut e = d.clone();
        e.set_state(&t).unwrap();
        e.refresh(&model);
        (0..12).map(|m| e.path(m).length).collect()
    };
    let (p, n) = (len_at(1.0), len_at(-1.0));
    for m in 0..12 {
        let fd = (p[m] - n[m]) / (2.0 * h);
        assert!(
            (speeds[m] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
            "{}: speed {} vs d/dt {}",
            model.muscles[m].name,
            speeds[m],
            fd
        );
    }
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let model = default_model().unwrap();
    let rows = pattern(50);
    let a = run(&model, &rows);
    let b = run(&model, &rows);
    assert_eq!(a.state(), b.state());
    assert_eq!(a.time, b.time);
}

#[test]
fn reusing_the_last_stage_across_control_steps_is_bit_identical() {
    // The adaptive integrator starts each control step from the previous
    // step's last stage (only the activation derivatives see the new
    // excitations); set_state forces a fresh evaluation instead.
    let model = default_model().unwrap();
    let rows = pattern(40);
    let (mut reused, mut fresh) = (Data::new(&model), Data::new(&model));
    for r in &rows {
        reused.set_excitations(&model, r).unwrap();
        step(&model, &mut reused).unwrap();
        let s = fresh.state().to_vec();
        fresh.set_state(&s).unwrap();
        fresh.set_excitations(&model, r).unwrap();
        step(&model, &mut fresh).unwrap();
        assert_eq!(reused.state(), fresh.state());
    }
    assert_eq!(
        reused.evaluations + rows.len() as f64 - 1.0,
        fresh.evaluations
    );
}

#[test]
fn bad_excitations_are_typed_errors_and_leave_the_state_untouched() {
    let model = default_model().unwrap();
    let mut d = run(&model, &pattern(5));
    let before = d.state().to_vec();
    let exc_before = d.excitations().to_vec();
    let mut bad = vec![0.5; 12];
    bad[3] = f64::NAN;
    assert!(matches!(
        d.set_excitations(&model, &bad),
        Err(SimError::NonFiniteExcitation { .. })
    ));
    bad[3] = f64::INFINITY;
    assert!(matches!(
        d.set_excitations(&model, &bad),
        Err(SimError::NonFiniteExcitation { .. })
    ));
    bad[3] = 1.5;
    assert!(matches!(
        d.set_excitations(&model, &bad),
        Err(SimError::ExcitationOutOfRange { .. })
    ));
    bad[3] = -0.1;
    assert!(matches!(
        d.set_excitations(&model, &bad),
        Err(SimError::ExcitationOutOfRange { .. })
    ));
    assert!(matches!(
        d.set_excitations(&model, &[0.5; 11]),
        Err(SimError::ExcitationCount { .. })
    ));
    assert_eq!(d.state(), &before[..]);
    assert_eq!(d.excitations(), &exc_before[..]);
    assert!(matches!(
        ocular_sim::step_for(&model, &mut d, f64::NAN),
        Err(SimError::InvalidStep(_))
    ));
    assert_eq!(d.state(), &before[..]);
}

#[test]
fn default_state_is_opensims_initial_state() {
    let model = default_model().unwrap();
    let mut d = Data::new(&model);
    assert!(d.q().iter().all(|&q| q == 0.0));
    assert!(d.u().iter().all(|&u| u == 0.0));
    assert!(d.activation_state().iter().all(|&a| a == 0.05));
    d.refresh(&model);
    let pog = d.marker_position(&model, model.marker_index("RPOG").unwrap());
    assert!((pog - DVec3::new(1.08, 1.05, 0.03)).length() < 1e-12);
}

/// The paper's model with elastic tendons (tests/golden/compliant).
fn elastic_model(kind: &str) -> Model {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden/compliant")
        .join(kind)
        .join("model.osim");
    ocular_model::load_osim(&p).unwrap()
}

#[test]
fn elastic_tendons_add_a_fibre_length_state_whose_derivative_is_the_fibre_velocity() {
    for kind in ["damped", "undamped"] {
        let model = elastic_model(kind);
        let rigid = Data::new(&default_model().unwrap());
        let mut d = Data::new(&model);
        assert_eq!(d.state().len(), rigid.state().len() + 12);
        assert_eq!(d.activation_state().len(), 12);
        for i in 0..12 {
            // OpenSim's initializeState(): default_fiber_length, clamped.
            assert_eq!(d.fiber_length_state(i), Some(0.1));
        }
        assert_eq!(rigid.fiber_length_state(0), None);
        d.set_excitations(&model, &[0.3; 12]).unwrap();
        for _ in 0..5 {
            step(&model, &mut d).unwrap();
        }
        let f = d.state_derivative(&model);
        let n = rigid.state().len();
        for i in 0..12 {
            let ms = d.muscle(i);
            assert_eq!(f[n + i], ms.fiber_velocity, "{kind} muscle {i}");
            assert_eq!(Some(ms.fiber_length), d.fiber_length_state(i));
            assert!(ms.tendon_force > 0.0, "{kind}: tendon taut after 50 ms");
        }
    }
}

#[test]
fn elastic_tendon_equilibrium_holds_along_a_run() {
    // Fibre force along the tendon equals tendon force at every evaluation
    // (the fibre velocity is chosen to make it so), unless the fibre is clamped.
    let model = elastic_model("damped");
    let mut d = Data::new(&model);
    for k in 0..10 {
        let u: Vec<f64> = (0..12)
            .map(|i| 0.1 + 0.08 * ((i + k) % 10) as f64)
            .collect();
        d.set_excitations(&model, &u).unwrap();
        step(&model, &mut d).unwrap();
        d.refresh(&model);
        for i in 0..12 {
            let ms = d.muscle(i);
            if ms.fiber_force > 0.0 {
                let along = ms.fiber_force * ms.cos_pennation;
                assert!(
                    (along - ms.tendon_force).abs() < 1e-9 * model.muscles[i].max_isometric_force,
                    "step {k}, muscle {i}: {along} vs {}",
                    ms.tendon_force
                );
            }
        }
    }
}

#[test]
fn equilibrated_fibre_lengths_equal_opensims() {
    // equilibrium.csv: Model.equilibrateMuscles in OpenSim 4.6 at the default
    // state and at a posed, activated one (tools/opensim_golden.py).
    let poses: [(&str, &[(&str, f64)]); 2] = [
        ("default", &[]),
        (
            "posed",
            &[
                ("rab_ad_duction", 0.3),
                ("rinfra_supra_duction", -0.2),
                ("lab_ad_duction", -0.25),
                ("lin_ex_cyclotorsion", 0.1),
            ],
        ),
    ];
    for kind in ["damped", "undamped"] {
        let model = elastic_model(kind);
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden/compliant")
            .join(kind)
            .join("equilibrium.csv");
        let mut rd = csv::Reader::from_path(path).unwrap();
        let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
        assert_eq!(rows.len(), 24);
        for (case, coords) in poses {
            let mut d = Data::new(&model);
            let mut s = d.state().to_vec();
            let nd = d.q().len();
            for (name, v) in coords {
                let c = model.coordinates.iter().find(|c| c.name == *name).unwrap();
                s[c.dof.unwrap()] = *v;
            }
            if case == "posed" {
                for i in 0..12 {
                    s[2 * nd + i] = 0.3 + 0.05 * i as f64;
                }
            }
            d.set_state(&s).unwrap();
            d.equilibrate_muscles(&model).unwrap();
            d.refresh(&model);
            for r in rows.iter().filter(|r| &r[0] == case) {
                let i = model.muscles.iter().position(|m| m.name == r[1]).unwrap();
                let v = |k: usize| r[k].parse::<f64>().unwrap();
                let fmax = model.muscles[i].max_isometric_force;
                assert!((d.muscle(i).activation - v(2)).abs() < 1e-12);
                assert!(
                    (d.path(i).length - v(3)).abs() < 1e-12,
                    "{kind}/{case} {}",
                    &r[1]
                );
                let lf = d.fiber_length_state(i).unwrap();
                assert!(
                    (lf - v(4)).abs() < 1e-9,
                    "{kind}/{case} {}: fibre {lf} vs OpenSim {}",
                    &r[1],
                    v(4)
                );
                assert!((d.muscle(i).tendon_force - v(5)).abs() < 1e-6 * fmax);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]
    #[test]
    fn any_excitations_in_range_keep_the_state_finite(
        rows in prop::collection::vec(prop::collection::vec(0.0f64..=1.0, 12), 1..40),
        extremes in prop::collection::vec(prop::bool::ANY, 12),
    ) {
        let model = default_model().unwrap();
        let mut d = Data::new(&model);
        for (k, r) in rows.iter().enumerate() {
            // Mix in exact 0/1 rails on some muscles.
            let u: Vec<f64> = r.iter().zip(&extremes).map(|(&x, &e)| if e && k % 2 == 0 { x.round() } else { x }).collect();
            d.set_excitations(&model, &u).unwrap();
            step(&model, &mut d).unwrap();
            prop_assert!(d.state().iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn any_excitations_in_range_keep_an_elastic_tendon_state_finite(
        rows in prop::collection::vec(prop::collection::vec(0.0f64..=1.0, 12), 1..8),
    ) {
        let model = elastic_model("undamped");
        let mut d = Data::new(&model);
        for r in &rows {
            d.set_excitations(&model, r).unwrap();
            step(&model, &mut d).unwrap();
            prop_assert!(d.state().iter().all(|v| v.is_finite()));
        }
    }
}

/// Gaze direction of both eyes (PoG marker − centre), from the refreshed data.
fn gazes(model: &Model, d: &mut Data) -> Vec<DVec3> {
    d.refresh(model);
    let pos = |name: &str| {
        let i = model.markers.iter().position(|m| m.name == name).unwrap();
        d.marker_position(model, i)
    };
    ["R", "L"]
        .iter()
        .map(|e| (pos(&format!("{e}POG")) - pos(&format!("{e}Eye"))).normalize())
        .collect()
}

#[test]
fn tabulated_paths_follow_the_exact_plant() {
    // Random excitations held for 5 steps, 100 steps from rest, integrated
    // tightly so that the difference is the table's, not the integrator's:
    // it must be far inside the OpenSim limits (0.05°, 1 % F_max).
    let model = default_model().unwrap();
    let mut exact = Data::new(&model);
    let mut table = Data::new(&model);
    table.set_paths(&model, Paths::TABLE).unwrap();
    for d in [&mut exact, &mut table] {
        d.integrator = ocular_sim::Integrator::Dp5 { tolerance: 1e-8 };
    }
    let mut rng = ocular_sim::load::XorShift64::new(0x2545_f491_4f6c_dd1d);
    let mut u = vec![0.0; 12];
    let (mut worst_gaze, mut worst_force) = (0.0f64, 0.0f64);
    for k in 0..100 {
        if k % 5 == 0 {
            for v in u.iter_mut() {
                *v = rng.unit();
            }
        }
        for d in [&mut exact, &mut table] {
            d.set_excitations(&model, &u).unwrap();
            step(&model, d).unwrap();
        }
        for (a, b) in gazes(&model, &mut exact)
            .iter()
            .zip(gazes(&model, &mut table))
        {
            worst_gaze = worst_gaze.max(a.dot(b).clamp(-1.0, 1.0).acos().to_degrees());
        }
        for (i, m) in model.muscles.iter().enumerate() {
            let df = exact.muscle(i).tendon_force - table.muscle(i).tendon_force;
            worst_force = worst_force.max(df.abs() / m.max_isometric_force);
        }
    }
    assert!(worst_gaze < 0.01, "gaze differs by {worst_gaze}°");
    assert!(
        worst_force < 1e-3,
        "tendon force differs by {worst_force} F_max"
    );
    let share = table.tabulated_paths as f64 / (table.evaluations * 12.0);
    assert!(share > 0.5, "only {share} of paths from the table");
    assert_eq!(exact.tabulated_paths, 0);
}

#[test]
fn tabulated_paths_give_bit_identical_runs() {
    let model = default_model().unwrap();
    let rows = pattern(50);
    let run_table = || {
        let mut d = Data::new(&model);
        d.set_paths(&model, Paths::TABLE).unwrap();
        for r in &rows {
            d.set_excitations(&model, r).unwrap();
            step(&model, &mut d).unwrap();
        }
        d
    };
    let (a, b) = (run_table(), run_table());
    assert_eq!(a.state(), b.state());
    assert!(a.tabulated_paths > 0);
}

#[test]
fn a_path_table_of_another_model_is_refused() {
    let model = default_model().unwrap();
    let table = std::sync::Arc::new(PathTable::build(&model, 9).unwrap());
    let mut other = model.clone();
    other.muscles[0].max_isometric_force *= 2.0;
    let mut d = Data::new(&other);
    let err = d.set_path_table(&other, Some(table)).unwrap_err();
    assert!(matches!(err, SimError::InvalidPathTable(_)), "{err}");
    assert!(d.path_table().is_none());
}

#[test]
fn moment_arms_come_from_the_exact_geometry_with_a_path_table_too() {
    let model = default_model().unwrap();
    let rows = pattern(10);
    let mut exact = run(&model, &rows);
    let mut table = Data::new(&model);
    table.set_paths(&model, Paths::TABLE).unwrap();
    table.set_state(exact.state()).unwrap();
    for i in 0..model.muscles.len() {
        assert_eq!(exact.moment_arms(&model, i), table.moment_arms(&model, i));
    }
}

/// The plant's moment on each globe per unit activation of one muscle,
/// I·Δu̇ at rest, against that muscle's applied moment arms times its
/// change of tendon force: with a path table the arms are the table's and
/// the balance is exact; the table's arms stay within its tolerance of the
/// exact geometry's, and with exact paths they are the exact ones.
#[test]
fn applied_moment_arms_are_those_the_plant_applies() {
    let model = default_model().unwrap();
    let nd = model.dof_count();
    let mut s = run(&model, &pattern(10)).state().to_vec();
    s[nd..2 * nd].iter_mut().for_each(|v| *v = 0.0);
    let mut exact = Data::new(&model);
    exact.set_state(&s).unwrap();
    let mut table = Data::new(&model);
    table.set_paths(&model, Paths::TABLE).unwrap();
    table.set_state(&s).unwrap();
    let exact_arms = exact.applied_moment_arms(&model);
    for (i, arms) in exact_arms.iter().enumerate() {
        assert_eq!(*arms, exact.moment_arms(&model, i));
    }
    let arms = table.applied_moment_arms(&model);
    assert_ne!(arms, exact_arms, "the table gives no path here");
    let moment = |d: &mut Data, i: usize, a: f64| -> (Vec<f64>, f64) {
        let mut st = s.clone();
        st[2 * nd + i] = a;
        d.set_state(&st).unwrap();
        let acc = d.state_derivative(&model);
        let mut tau = vec![0.0; nd];
        for joint in &model.joints {
            let b = joint.first_dof;
            let r_fb = joint.ground_to_f.rotation.transpose() * d.body_pose(joint.body).0;
            let inertia = r_fb * joint.pivot_inertia * r_fb.transpose();
            let t = inertia * DVec3::new(acc[nd + b], acc[nd + b + 1], acc[nd + b + 2]);
            tau[b..b + 3].copy_from_slice(&t.to_array());
        }
        (tau, d.muscle(i).tendon_force)
    };
    for i in 0..model.muscles.len() {
        for k in 0..nd {
            assert!(
                (arms[i][k] - exact_arms[i][k]).abs() < 2e-5,
                "muscle {i}, DoF {k}: table {} vs exact {}",
                arms[i][k],
                exact_arms[i][k]
            );
        }
        let (t0, f0) = moment(&mut table, i, 0.05);
        let (t1, f1) = moment(&mut table, i, 0.95);
        for k in 0..nd {
            let want = arms[i][k] * (f1 - f0);
            let got = t1[k] - t0[k];
            assert!(
                (got - want).abs() <= 1e-10 * want.abs().max(1e-6),
                "muscle {i}, DoF {k}: {got:e} vs {want:e}"
            );
        }
    }
}

#[test]
fn fixed_steps_hand_a_tumbling_eye_over_instead_of_spinning_it_up() {
    // The bench's stream (episodes of 100 steps from rest, uniform random
    // excitations held 5 steps): its right eye tumbles through the
    // singularity at thousands of °/s, where fixed steps that hand over only
    // near the singularity fed energy into it until it spun at 2·10⁸ °/s
    // (rk4:4 here; rk4:6 until DP5 gave up with StepTooSmall in the bench).
    // The speed-paced RK4 allows twice the turn per substep at its most.
    let model = default_model().unwrap();
    for integrator in [
        Integrator::Rk4 { substeps: 4 },
        Integrator::Rk4Paced { fewest: 2, most: 3 },
    ] {
        let mut rng = ocular_sim::load::XorShift64::new(0x9E37_79B9_7F4A_7C15);
        let mut u = vec![0.05; 12];
        let mut d = Data::new(&model);
        let mut fastest: f64 = 0.0;
        for k in 0..8000 {
            if k % 100 == 0 {
                d = Data::new(&model);
                d.integrator = integrator;
            }
            if k % 5 == 0 {
                for v in u.iter_mut() {
                    *v = f64::from(rng.unit() as f32);
                }
            }
            d.set_excitations(&model, &u).unwrap();
            step(&model, &mut d).unwrap_or_else(|e| panic!("{integrator:?} step {k}: {e}"));
            fastest = fastest.max(d.u().iter().fold(0.0, |m, w| m.max(w.abs())));
        }
        // Tumbles stay tumbles (OpenSim's reference sequence reaches 10 000°/s).
        assert!(
            fastest.to_degrees() < 50_000.0,
            "{integrator:?}: {}°/s",
            fastest.to_degrees()
        );
    }
}

#[test]
fn each_globe_takes_fixed_steps_at_its_own_pace() {
    // The globes share no force, so fixed steps take each at its own pace:
    // the right eye's trajectory is the same to the bit whether the left eye
    // rests or makes fast saccades (which need more substeps, or error
    // control), and the resting eye costs fewer evaluations.
    let model = default_model().unwrap();
    let nd = model.dof_count();
    let right = model
        .joints
        .iter()
        .position(|j| model.bodies[j.body].name == "reye")
        .unwrap();
    let mut own: Vec<usize> = (3 * right..3 * right + 3)
        .chain(nd + 3 * right..nd + 3 * right + 3)
        .collect();
    own.extend(
        (0..model.muscles.len())
            .filter(|&i| is_right(&model.muscles[i].name))
            .map(|i| 2 * nd + i),
    );
    let rows = |left_moves: bool| -> Vec<Vec<f64>> {
        (0..60)
            .map(|k| {
                model
                    .muscles
                    .iter()
                    .enumerate()
                    .map(|(i, m)| {
                        if is_right(&m.name) {
                            0.3 + 0.2 * ((k * 5 + i * 11) as f64 * 0.21).sin()
                        } else if left_moves {
                            // Bang-bang: all on, then all off, every 4 steps.
                            if (k / 4 + i) % 2 == 0 {
                                1.0
                            } else {
                                0.0
                            }
                        } else {
                            0.05
                        }
                    })
                    .collect()
            })
            .collect()
    };
    for integrator in [
        Integrator::Rk4Paced { fewest: 2, most: 3 },
        Integrator::Rk4 { substeps: 3 },
    ] {
        let mut moving = Data::new(&model);
        let mut resting = Data::new(&model);
        moving.integrator = integrator;
        resting.integrator = integrator;
        let mut fastest: f64 = 0.0;
        for (a, b) in rows(true).iter().zip(&rows(false)) {
            moving.set_excitations(&model, a).unwrap();
            resting.set_excitations(&model, b).unwrap();
            step(&model, &mut moving).unwrap();
            step(&model, &mut resting).unwrap();
            for &i in &own {
                assert_eq!(
                    moving.state()[i].to_bits(),
                    resting.state()[i].to_bits(),
                    "{integrator:?}, state entry {i} at t = {}",
                    moving.time
                );
            }
            fastest = fastest.max(moving.u().iter().fold(0.0, |m, w| m.max(w.abs())));
        }
        // The moving eye went beyond two substeps' pace (0.1 rad per 5 ms)...
        assert!(fastest > 20.0, "{integrator:?}: {fastest} rad/s at most");
        // ... which cost the resting plant nothing.
        assert!(
            resting.evaluations < moving.evaluations,
            "{integrator:?}: {} ≥ {}",
            resting.evaluations,
            moving.evaluations
        );
    }
}

/// One control interval from `state` at excitations `u` under `integrator`.
fn one_interval(model: &Model, state: &[f64], u: &[f64], integrator: Integrator) -> Data {
    let mut d = Data::new(model);
    d.integrator = integrator;
    d.set_state(state).unwrap();
    d.set_excitations(model, u).unwrap();
    step(model, &mut d).unwrap();
    d
}

#[test]
fn fixed_steps_take_activations_from_the_closed_form() {
    // Rising, falling and below the minimum activation: RK4's own stages
    // left activation errors of 1e-4 after an excitation switch.
    let model = default_model().unwrap();
    let mut state = Data::new(&model).state().to_vec();
    // Antagonists alike, so that the eyes stay slow and no interval hands over.
    let u: Vec<f64> = (0..12).map(|i| if i < 2 { 0.0 } else { 0.3 }).collect();
    let starts = [
        0.0005, 0.05, 0.0005, 0.9, 0.5, 0.5, 0.05, 0.05, 0.9, 0.9, 0.3, 0.3,
    ];
    state[12..24].copy_from_slice(&starts);
    let reference = one_interval(&model, &state, &u, Integrator::Tsit5 { tolerance: 1e-10 });
    for integrator in [
        Integrator::Rk4 { substeps: 3 },
        Integrator::Rk3 { substeps: 4 },
        Integrator::Rk4Paced { fewest: 2, most: 3 },
    ] {
        let d = one_interval(&model, &state, &u, integrator);
        assert!(d.steps_accepted == 0, "{integrator:?} handed over");
        for (i, (a, b)) in d
            .activation_state()
            .iter()
            .zip(reference.activation_state())
            .enumerate()
        {
            assert!(
                (a - b).abs() < 1e-9,
                "{integrator:?} muscle {i}: {a} against {b}"
            );
        }
    }
}

#[test]
fn fixed_steps_step_over_a_tissue_ramp_they_cannot_resolve() {
    // The left eye starts inside the 0.01° ramp of its abduction tissue
    // (limits 0°, no damping inside) at 10 rad/s: RK4's first stage sampled
    // the ramp for a sixth of the substep and missed the damping there.
    let model = default_model().unwrap();
    let mut state = Data::new(&model).state().to_vec();
    let k = model
        .coordinates
        .iter()
        .position(|c| c.name == "lab_ad_duction")
        .and_then(|c| model.coordinates[c].dof)
        .unwrap();
    state[k] = 0.005f64.to_radians();
    state[6 + k] = -10.0;
    let u = vec![0.05; 12];
    let reference = one_interval(&model, &state, &u, Integrator::Tsit5 { tolerance: 1e-10 });
    let d = one_interval(&model, &state, &u, Integrator::Rk4 { substeps: 3 });
    let err = (d.u()[k] - reference.u()[k]).abs().to_degrees();
    // 1.0°/s when the first stage sampled the ramp; 0.09°/s stepping over it.
    assert!(err < 0.3, "speed error {err}°/s");
}

#[test]
fn integrator_specs_parse_print_back_and_bad_ones_are_typed_errors() {
    let ok = |s: &str| {
        s.parse::<Integrator>()
            .unwrap_or_else(|e| panic!("{s}: {e}"))
    };
    assert_eq!(ok("rk4:3"), Integrator::Rk4 { substeps: 3 });
    assert_eq!(ok("rk4"), Integrator::Rk4 { substeps: 4 });
    assert_eq!(ok("rk3:2"), Integrator::Rk3 { substeps: 2 });
    assert_eq!(ok("rk4:2-3"), Integrator::Rk4Paced { fewest: 2, most: 3 });
    assert_eq!(ok("tsit5:1e-4"), Integrator::Tsit5 { tolerance: 1e-4 });
    assert_eq!(ok("dp5:0.001"), Integrator::Dp5 { tolerance: 1e-3 });
    assert_eq!(ok("default"), Integrator::default());
    assert_eq!(ok("rk4:1000"), Integrator::Rk4 { substeps: 1000 });
    for i in [
        Integrator::Rk4 { substeps: 3 },
        Integrator::Rk4Paced { fewest: 2, most: 3 },
        Integrator::Rk3 { substeps: 5 },
        Integrator::Tsit5 { tolerance: 1.25e-3 },
        Integrator::Dp5 { tolerance: 1e-8 },
    ] {
        assert_eq!(ok(&i.to_string()), i, "{i}");
    }
    for bad in [
        "rk4:3-2",
        "rk4:0-2",
        "rk4:a-3",
        "rk4:2-",
        "rk4:-3",
        "rk4:0",
        "rk5:3",
        "dp5:2",
        "tsit5:x",
        "",
        "rk4:1001",
        "rk3:1000000",
        "rk4:2-1001",
    ] {
        assert!(
            matches!(
                bad.parse::<Integrator>(),
                Err(SimError::InvalidIntegrator(_))
            ),
            "{bad}"
        );
    }
}

#[test]
fn the_state_derivative_has_activation_rates_after_fixed_steps_too() {
    // Fixed steps skip the activation rates (they take activations from the
    // closed form); the derivative a caller asks for must still hold them.
    let model = default_model().unwrap();
    let mut d = Data::new(&model);
    d.integrator = "rk4:2-3".parse().unwrap();
    let u: Vec<f64> = (0..12)
        .map(|i| if i % 2 == 0 { 0.9 } else { 0.0 })
        .collect();
    d.set_excitations(&model, &u).unwrap();
    for _ in 0..3 {
        step(&model, &mut d).unwrap();
    }
    let f = d.state_derivative(&model);
    let n = 2 * model.dof_count();
    for (i, m) in model.muscles.iter().enumerate() {
        let a = d.activation_state()[i];
        let dt = 1e-7;
        let rate = (ocular_sim::activation_at(m, a, u[i], dt) - a) / dt;
        assert!(rate.abs() > 0.1, "{}: {rate}", m.name);
        assert!(
            (f[n + i] - rate).abs() <= 1e-4 * rate.abs(),
            "{}: {} against {rate}",
            m.name,
            f[n + i]
        );
    }
}

#[test]
fn a_reset_data_runs_as_a_new_one() {
    let model = default_model().unwrap();
    let u: Vec<f64> = (0..12).map(|i| 0.05 + 0.07 * i as f64).collect();
    let run = |d: &mut Data| {
        d.set_excitations(&model, &u).unwrap();
        for _ in 0..30 {
            step(&model, d).unwrap();
        }
        d.state().to_vec()
    };
    for paths in [Paths::Exact, Paths::TABLE] {
        let mut fresh = Data::new(&model);
        fresh.integrator = Integrator::Rk4 { substeps: 4 };
        fresh.set_paths(&model, paths).unwrap();
        let mut reused = fresh.clone();
        let want = run(&mut fresh);
        run(&mut reused);
        reused.reset(&model).unwrap();
        assert_eq!(reused.time, 0.0);
        assert_eq!(reused.state(), Data::new(&model).state());
        assert_eq!(run(&mut reused), want, "{paths}");
    }
    let mut d = Data::new(&model);
    let mut smaller = model.clone();
    smaller.muscles.pop();
    assert!(d.reset(&smaller).is_err());
}
