//! Criterion benches: one static optimisation (gaze pose and QP, exact
//! paths), and one fixation-controller step on the environment's plant
//! (`rk4:4`, tabulated paths) beside the plant's own control step there.

#![allow(clippy::expect_used, missing_docs)] // a bench binary; criterion_main! generates undocumented items

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ocular_control::{gaze_pose, FixationController, StaticOptimizer};
use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};

fn bench(c: &mut Criterion) {
    let model = ocular_model::default_model().expect("embedded model");
    let task = ocular_env::Fixation::new(&model, &FixationConfig::default()).expect("task");
    let target = task.target_at_offset([0.1, -0.1]);
    c.bench_function("gaze_pose", |b| {
        b.iter(|| gaze_pose(&model, black_box(target)).expect("pose"))
    });
    let opt = StaticOptimizer::new(&model);
    c.bench_function("statics_exact_paths", |b| {
        b.iter(|| {
            let pose = gaze_pose(&model, black_box(target)).expect("pose");
            opt.solve(&pose.q).expect("statics")
        })
    });
    let arc = std::sync::Arc::new(model.clone());
    let mut env = EyeEnv::new(arc, FixationConfig::default()).expect("env");
    let reset = ResetOptions {
        offset: Some([0.1, -0.1]),
        ..Default::default()
    };
    env.reset(Some(0), Some(&reset)).expect("reset");
    let controller = FixationController::new(&model);
    // Mid-saccade: five steps in.
    for _ in 0..5 {
        let u = controller.excitations(env.data(), target).expect("control");
        let a: Vec<f32> = u.iter().map(|&v| v as f32).collect();
        env.step(&a).expect("step");
    }
    c.bench_function("controller_step_env_plant", |b| {
        b.iter(|| {
            controller
                .excitations(black_box(env.data()), target)
                .expect("control")
        })
    });
    let u = controller.excitations(env.data(), target).expect("control");
    let a: Vec<f32> = u.iter().map(|&v| v as f32).collect();
    let state = env.export_state();
    c.bench_function("env_step_same_state", |b| {
        b.iter(|| {
            env.import_state(&state).expect("import");
            env.step(black_box(&a)).expect("step")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
