//! Static optimisation and gaze poses on the paper's model.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design
#![allow(clippy::needless_range_loop)] // index loops read as the formulas

use glam::DVec3;
use ocular_control::{gaze_pose, ControlError, StaticOptimizer};
use ocular_model::{default_model, Model};
use ocular_sim::{step, Data};

/// The angle between two vectors, rad, accurate near zero.
fn angle(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

fn model() -> Model {
    default_model().unwrap()
}

/// The fixation task's target for offset (dy, dz) m.
fn target(dy: f64, dz: f64) -> DVec3 {
    let m = model();
    ocular_env::Fixation::new(&m, &ocular_env::FixationConfig::default())
        .unwrap()
        .target_at_offset([dy, dz])
}

/// A target `deg` degrees to the side of the right eye's primary line of sight.
fn sideways(deg: f64) -> DVec3 {
    let m = model();
    let mut d = Data::new(&m);
    d.refresh(&m);
    let at = |n: &str| d.marker_position(&m, m.marker_index(n).unwrap());
    let (c, f) = (at("REye"), (at("RPOG") - at("REye")).normalize());
    let side = f.cross(DVec3::Y).normalize();
    let a = deg.to_radians();
    c + a.cos() * f + a.sin() * side
}

/// Targets over the training range (dy ±0.16 m, dz ±0.32 m) and the grid.
fn targets() -> Vec<DVec3> {
    let mut t = Vec::new();
    for dy in [-0.16, -0.1, 0.0, 0.1, 0.16] {
        for dz in [-0.32, -0.1, 0.0, 0.1, 0.32] {
            t.push(target(dy, dz));
        }
    }
    t
}

#[test]
fn gaze_poses_aim_both_eyes_with_listing_torsion() {
    let m = model();
    for t in targets() {
        let p = gaze_pose(&m, t).unwrap();
        let mut d = Data::new(&m);
        let mut s = d.state().to_vec();
        s[..p.q.len()].copy_from_slice(&p.q);
        d.set_state(&s).unwrap();
        d.refresh(&m);
        for (e, (c, g)) in [("REye", "RPOG"), ("LEye", "LPOG")].iter().enumerate() {
            let at = |n: &str| d.marker_position(&m, m.marker_index(n).unwrap());
            let los = at(g) - at(c);
            let err = angle(los, t - at(c));
            assert!(err < 1e-9, "{t}: eye {e} misses by {err} rad");
            assert!(p.gaze_error_rad[e] < 1e-9);
            // Listing: the rotation from primary position has no component
            // along the primary line of sight.
            let mut rest = Data::new(&m);
            rest.refresh(&m);
            let f0 = (rest.marker_position(&m, m.marker_index(g).unwrap())
                - rest.marker_position(&m, m.marker_index(c).unwrap()))
            .normalize();
            let rv = p.rotation_vector[e];
            assert!(
                rv.dot(f0).abs() < 1e-9,
                "{t}: torsional part {}",
                rv.dot(f0)
            );
        }
    }
}

#[test]
fn statics_balance_every_moment_at_the_least_effort() {
    let m = model();
    let opt = StaticOptimizer::new(&m);
    for t in targets() {
        let p = gaze_pose(&m, t).unwrap();
        let s = opt.solve(&p.q).unwrap();
        let worst = s.residual_nm.iter().fold(0.0f64, |w, r| w.max(r.abs()));
        assert!(worst <= 1e-9, "{t}: residual {worst:e} N·m");
        for (i, (a, mu)) in s.activations.iter().zip(&m.muscles).enumerate() {
            assert!(
                *a >= mu.minimum_activation.max(mu.min_control) && *a <= 1.0,
                "{t}: muscle {i} at {a}"
            );
        }
        // Optimality (p = 2, KKT): with G the moment per unit activation,
        // some multipliers λ give ∂(Σa²)/∂a_m = 2a_m = (Gᵀλ)_m on every
        // muscle strictly inside its bounds, and 2a_m ≥ (Gᵀλ)_m on those
        // at their lower bound.
        let lo: Vec<f64> = m
            .muscles
            .iter()
            .map(|mu| mu.minimum_activation.max(mu.min_control))
            .collect();
        let base = opt.net_moments(&p.q, &lo).unwrap();
        let g: Vec<Vec<f64>> = (0..m.muscles.len())
            .map(|i| {
                let mut a = lo.clone();
                a[i] += 0.5;
                let t = opt.net_moments(&p.q, &a).unwrap();
                t.iter().zip(&base).map(|(x, y)| (x - y) / 0.5).collect()
            })
            .collect();
        let hi: Vec<f64> = m.muscles.iter().map(|mu| mu.max_control.min(1.0)).collect();
        let free: Vec<usize> = (0..m.muscles.len())
            .filter(|&i| s.activations[i] > lo[i] + 1e-6 && s.activations[i] < hi[i] - 1e-6)
            .collect();
        let nd = m.dof_count();
        // Least squares for λ on the free muscles: (G_F G_Fᵀ) λ = G_F·2a_F.
        let mut mat = vec![vec![0.0; nd + 1]; nd];
        for r in 0..nd {
            for c in 0..nd {
                mat[r][c] = free.iter().map(|&i| g[i][r] * g[i][c]).sum();
            }
            mat[r][nd] = free.iter().map(|&i| g[i][r] * 2.0 * s.activations[i]).sum();
        }
        let lambda = gauss(mat);
        let scale = s.activations.iter().fold(0.0f64, |w, a| w.max(2.0 * a));
        for i in 0..m.muscles.len() {
            let gl: f64 = (0..nd).map(|k| g[i][k] * lambda[k]).sum();
            let grad = 2.0 * s.activations[i];
            if free.contains(&i) {
                assert!(
                    (grad - gl).abs() <= 1e-5 * scale,
                    "{t}: muscle {i}: 2a = {grad}, Gᵀλ = {gl}"
                );
            } else if s.activations[i] <= lo[i] + 1e-6 {
                assert!(
                    grad >= gl - 1e-5 * scale,
                    "{t}: muscle {i} at its lower bound: 2a = {grad} < Gᵀλ = {gl}"
                );
            } else {
                assert!(
                    grad <= gl + 1e-5 * scale,
                    "{t}: muscle {i} at its upper bound: 2a = {grad} > Gᵀλ = {gl}"
                );
            }
        }
    }
}

/// Solves the augmented system `m` ([A | b]) by Gaussian elimination with
/// partial pivoting.
fn gauss(mut m: Vec<Vec<f64>>) -> Vec<f64> {
    let n = m.len();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))
            .unwrap();
        m.swap(c, p);
        for r in c + 1..n {
            let f = m[r][c] / m[c][c];
            for k in c..=n {
                m[r][k] -= f * m[c][k];
            }
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        let s: f64 = (c + 1..n).map(|k| m[c][k] * x[k]).sum();
        x[c] = (m[c][n] - s) / m[c][c];
    }
    x
}

#[test]
fn the_statics_moments_are_the_plants_moment_arms_times_tendon_forces() {
    let m = model();
    let opt = StaticOptimizer::new(&m);
    let p = gaze_pose(&m, target(0.1, -0.2)).unwrap();
    let lo: Vec<f64> = m
        .muscles
        .iter()
        .map(|mu| mu.minimum_activation.max(mu.min_control))
        .collect();
    let base = opt.net_moments(&p.q, &lo).unwrap();
    let mut d = Data::new(&m);
    for i in 0..m.muscles.len() {
        let mut a = lo.clone();
        a[i] = 0.7;
        let with = opt.net_moments(&p.q, &a).unwrap();
        // The same change from the plant's moment arms and tendon forces.
        let force = |act: &[f64], d: &mut Data| {
            let mut s = d.state().to_vec();
            let nd = m.dof_count();
            s[..nd].copy_from_slice(&p.q);
            s[nd..2 * nd].iter_mut().for_each(|v| *v = 0.0);
            s[2 * nd..2 * nd + act.len()].copy_from_slice(act);
            d.set_state(&s).unwrap();
            d.refresh(&m);
            d.muscle(i).tendon_force
        };
        let df = force(&a, &mut d) - force(&lo, &mut d);
        let arms = d.moment_arms(&m, i);
        for k in 0..m.dof_count() {
            let want = arms[k] * df;
            let got = with[k] - base[k];
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1e-6),
                "muscle {i}, DoF {k}: {got:e} vs {want:e}"
            );
        }
    }
}

#[test]
fn the_plant_holds_the_static_pose_for_a_second() {
    let m = model();
    let opt = StaticOptimizer::new(&m);
    for t in [
        target(0.0, 0.0),
        target(0.1, 0.1),
        target(-0.16, 0.32),
        target(0.16, -0.32),
    ] {
        let p = gaze_pose(&m, t).unwrap();
        let s = opt.solve(&p.q).unwrap();
        let mut d = Data::new(&m);
        let nd = m.dof_count();
        let mut st = d.state().to_vec();
        st[..nd].copy_from_slice(&p.q);
        st[nd..2 * nd].iter_mut().for_each(|v| *v = 0.0);
        st[2 * nd..2 * nd + s.activations.len()].copy_from_slice(&s.activations);
        d.set_state(&st).unwrap();
        d.set_excitations(&m, &s.activations).unwrap();
        d.refresh(&m);
        let los = |d: &Data, c: &str, g: &str| {
            d.marker_position(&m, m.marker_index(g).unwrap())
                - d.marker_position(&m, m.marker_index(c).unwrap())
        };
        let start = [los(&d, "REye", "RPOG"), los(&d, "LEye", "LPOG")];
        let mut worst = 0.0f64;
        for _ in 0..100 {
            step(&m, &mut d).unwrap();
            d.refresh(&m);
            for (e, (c, g)) in [("REye", "RPOG"), ("LEye", "LPOG")].iter().enumerate() {
                worst = worst.max(angle(los(&d, c, g), start[e]).to_degrees());
            }
        }
        assert!(worst <= 0.05, "{t}: the gaze drifts {worst}° in 1 s");
    }
}

#[test]
fn unreachable_targets_and_unbalanceable_poses_give_typed_errors() {
    let m = model();
    // 60° to the side: beyond the coordinates' ±40°.
    let err = gaze_pose(&m, sideways(60.0)).unwrap_err();
    assert!(matches!(err, ControlError::Target(_)), "{err}");
    assert!(err.to_string().contains("outside its range"), "{err}");
    // Behind the head.
    let err = gaze_pose(&m, 2.0 * target(0.0, 0.0) - sideways(0.0) * 3.0).unwrap_err();
    assert!(matches!(err, ControlError::Target(_)), "{err}");
    // Muscles a thousand times weaker cannot hold a 30° gaze against the
    // orbital tissue: the error names a coordinate.
    let mut weak = m.clone();
    for mu in &mut weak.muscles {
        mu.max_isometric_force *= 1e-3;
    }
    let p = gaze_pose(&weak, sideways(30.0)).unwrap();
    let err = StaticOptimizer::new(&weak).solve(&p.q).unwrap_err();
    match &err {
        ControlError::Infeasible { coordinates, .. } => {
            assert!(
                weak.coordinates
                    .iter()
                    .any(|c| coordinates.contains(&c.name)),
                "{err}"
            )
        }
        e => panic!("expected Infeasible, got {e}"),
    }
    // Elastic tendons are refused by name.
    let mut elastic = m.clone();
    elastic.muscles[3].ignore_tendon_compliance = false;
    let err = StaticOptimizer::new(&elastic)
        .solve(&gaze_pose(&m, target(0.0, 0.0)).unwrap().q)
        .unwrap_err();
    assert!(
        matches!(err, ControlError::Model(_)) && err.to_string().contains(&m.muscles[3].name),
        "{err}"
    );
    // Bad inputs.
    assert!(StaticOptimizer::new(&m).solve(&[0.0; 2]).is_err());
    assert!(StaticOptimizer::new(&m)
        .solve(&vec![f64::NAN; m.dof_count()])
        .is_err());
    assert!(StaticOptimizer::new(&m).with_exponent(0.5).is_err());
    assert!(StaticOptimizer::new(&m).with_exponent(1.0).is_err());
}

#[test]
fn other_exponents_solve_the_power_cone_program() {
    let m = model();
    let p = gaze_pose(&m, target(0.1, 0.2)).unwrap();
    let two = StaticOptimizer::new(&m).solve(&p.q).unwrap();
    let three = StaticOptimizer::new(&m)
        .with_exponent(3.0)
        .unwrap()
        .solve(&p.q)
        .unwrap();
    let worst = three.residual_nm.iter().fold(0.0f64, |w, r| w.max(r.abs()));
    assert!(worst <= 1e-8, "residual {worst:e} N·m");
    // Each is optimal for its own exponent.
    let cubes = |a: &[f64]| a.iter().map(|v| v.powi(3)).sum::<f64>();
    assert!(three.objective <= cubes(&two.activations) * (1.0 + 1e-6));
    assert!(
        two.objective
            <= two
                .activations
                .iter()
                .zip(&three.activations)
                .map(|(_, b)| b * b)
                .sum::<f64>()
                * (1.0 + 1e-6)
    );
}

/// The controller through the environment (its default `rk4:4` and
/// tabulated paths): on the paper's 3 × 3 grid, mean deviation of both
/// eyes after step 20, a looser form of the benchmark's 0.1°/0.2°.
#[test]
fn the_fixation_controller_fixates_the_grid() {
    use ocular_control::FixationController;
    use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};
    let m = std::sync::Arc::new(model());
    let mut env = EyeEnv::new(m.clone(), FixationConfig::default()).unwrap();
    let controller = FixationController::new(&m);
    let mut cells = Vec::new();
    for dy in [-0.1, 0.0, 0.1] {
        for dz in [-0.1, 0.0, 0.1] {
            let reset = ResetOptions {
                offset: Some([dy, dz]),
                ..Default::default()
            };
            env.reset(Some(0), Some(&reset)).unwrap();
            let target = env.task().target_at(env.data().time);
            let mut devs = Vec::new();
            for k in 0..100 {
                let u = controller.excitations(env.data(), target).unwrap();
                let a: Vec<f32> = u.iter().map(|&v| v as f32).collect();
                let s = env.step(&a).unwrap();
                if k >= 20 {
                    devs.extend(s.info.deviation_deg);
                }
            }
            cells.push(devs.iter().sum::<f64>() / devs.len() as f64);
        }
    }
    let mean = cells.iter().sum::<f64>() / cells.len() as f64;
    let worst = cells.iter().fold(0.0f64, |w, c| w.max(*c));
    assert!(mean <= 0.2 && worst <= 0.4, "mean {mean}°, cells {cells:?}");
}

/// On the pursuit task the target's velocity fed forward removes the
/// lag of a controller that only chases the target's position (v/k, 0.3°
/// at 30 °/s): a smaller median deviation after the first 0.3 s on every
/// episode, and under 0.05° on the median episode (0.01° when measured).
#[test]
fn the_controller_follows_a_moving_target_with_its_velocity() {
    use ocular_control::FixationController;
    use ocular_env::{Env, EyeEnv, FixationConfig, Motion};
    let m = std::sync::Arc::new(model());
    let config = FixationConfig::moving(Motion::Pursuit);
    let mut env = EyeEnv::new(m.clone(), config.clone()).unwrap();
    let controller = FixationController::new(&m);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut tracked = Vec::new();
    for seed in 0..4 {
        let mut per = [0.0; 2];
        for (i, feed_forward) in [false, true].into_iter().enumerate() {
            env.reset(Some(seed), None).unwrap();
            let mut devs = Vec::new();
            for k in 0..config.max_steps {
                let t = env.data().time;
                let v = if feed_forward {
                    env.task().target_velocity_at(t)
                } else {
                    glam::DVec3::ZERO
                };
                let u = controller
                    .excitations_tracking(env.data(), env.task().target_at(t), v)
                    .unwrap();
                let a: Vec<f32> = u.iter().map(|&x| x as f32).collect();
                let s = env.step(&a).unwrap();
                if k >= 30 {
                    devs.push(0.5 * (s.info.deviation_deg[0] + s.info.deviation_deg[1]));
                }
            }
            per[i] = median(devs);
        }
        assert!(per[1] < per[0], "seed {seed}: {per:?}");
        tracked.push(per[1]);
    }
    assert!(median(tracked.clone()) < 0.05, "{tracked:?}");
}

/// Golden cases from `tools/opensim_golden.py --statics` (OpenSim 4.6): the
/// statics still give the activations the references started from, and
/// OpenSim, started at the pose at rest with those activations and the
/// same excitations held, keeps both lines of sight within 0.05° for 1 s.
#[test]
fn opensim_holds_the_static_pose_for_a_second() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let m = model();
    let opt = StaticOptimizer::new(&m);
    let mut cases = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("json") {
            continue;
        }
        cases += 1;
        let case: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let (dy, dz) = (case["dy"].as_f64().unwrap(), case["dz"].as_f64().unwrap());
        let s = opt
            .solve(&gaze_pose(&m, target(dy, dz)).unwrap().q)
            .unwrap();
        for (i, mu) in case["muscles"].as_array().unwrap().iter().enumerate() {
            assert_eq!(mu["name"].as_str().unwrap(), m.muscles[i].name);
            let want = mu["activation"].as_f64().unwrap();
            assert!(
                (s.activations[i] - want).abs() < 1e-9,
                "{}: {} vs {want}",
                path.display(),
                s.activations[i]
            );
        }
        let csv_path = path.with_extension("opensim.csv");
        let mut rd = csv::Reader::from_path(&csv_path).unwrap();
        let header: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
        let col = |n: &str| header.iter().position(|h| h == n).unwrap();
        let point = |r: &csv::StringRecord, marker: &str| {
            let v = |a: &str| r[col(&format!("{marker}.{a}"))].parse::<f64>().unwrap();
            DVec3::new(v("x"), v("y"), v("z"))
        };
        let rows: Vec<csv::StringRecord> = rd.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 101, "{}", csv_path.display());
        for (c, g) in [("REye", "RPOG"), ("LEye", "LPOG")] {
            let start = point(&rows[0], g) - point(&rows[0], c);
            let worst = rows
                .iter()
                .map(|r| angle(point(r, g) - point(r, c), start).to_degrees())
                .fold(0.0f64, f64::max);
            assert!(
                worst <= 0.05,
                "{}: OpenSim's {g} drifts {worst}°",
                csv_path.display()
            );
        }
    }
    assert_eq!(cases, 4, "golden cases in {}", dir.display());
}

/// The moment-arm probing the controller uses gives the same statics as
/// probing each muscle, with exact paths, at rest and turning.
#[test]
fn moment_arm_probing_equals_per_muscle_probing() {
    let m = model();
    let (slow, fast) = (
        StaticOptimizer::new(&m),
        StaticOptimizer::new(&m).with_moment_arms(true),
    );
    for (t, speed) in [(target(0.1, -0.1), 0.0), (target(-0.16, 0.32), 2.0)] {
        let p = gaze_pose(&m, t).unwrap();
        let u: Vec<f64> = (0..m.dof_count())
            .map(|k| speed * ((k % 3) as f64 - 1.0))
            .collect();
        let a = slow.solve_moving(&mut Data::new(&m), &p.q, &u).unwrap();
        let b = fast.solve_moving(&mut Data::new(&m), &p.q, &u).unwrap();
        for (x, y) in a.activations.iter().zip(&b.activations) {
            assert!((x - y).abs() < 1e-9, "{x} vs {y}");
        }
    }
}

#[test]
fn the_controller_does_its_best_where_the_muscles_cannot_hold_the_target() {
    use ocular_control::FixationController;
    // Muscles twenty times weaker cannot hold 25° to the right: the
    // controller still acts, within the bounds, and turns the eyes a good
    // part of the way.
    let m = default_model().unwrap();
    let mut weak = m.clone();
    for mu in &mut weak.muscles {
        mu.max_isometric_force *= 0.05;
    }
    let p = gaze_pose(&weak, sideways(25.0)).unwrap();
    assert!(StaticOptimizer::new(&weak).solve(&p.q).is_err());
    let c = FixationController::new(&weak);
    let mut d = ocular_sim::Data::new(&weak);
    let goal = sideways(25.0);
    for _ in 0..100 {
        let u = c.excitations(&d, goal).unwrap();
        for (x, mu) in u.iter().zip(&weak.muscles) {
            assert!(*x >= mu.min_control && *x <= mu.max_control, "{x}");
        }
        d.set_excitations(&weak, &u).unwrap();
        ocular_sim::step(&weak, &mut d).unwrap();
    }
    let p = gaze_pose(&weak, goal).unwrap();
    let (r, l) = (
        weak.coordinate_index("rab_ad_duction").unwrap(),
        weak.coordinate_index("lab_ad_duction").unwrap(),
    );
    for ci in [r, l] {
        let dof = weak.coordinates[ci].dof.unwrap();
        let got = d.q()[dof];
        let want = p.q[dof];
        println!("{got} vs {want}");
        assert!(
            got * want > 0.0 && got.abs() > 0.3 * want.abs(),
            "{got} vs {want}"
        );
    }
}
