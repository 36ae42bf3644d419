//! Criterion benches: one environment step and one vector-environment step.

#![allow(clippy::expect_used, missing_docs)] // a bench binary; criterion_main! generates undocumented items

use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ocular_env::{Env, EyeEnv, FixationConfig, VecEnv};
use ocular_model::default_model;

fn actions(k: usize, n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| (((k / 5) * 7919 + i * 104_729) % 1000) as f32 / 1000.0)
        .collect()
}

fn bench_env(c: &mut Criterion) {
    let model = Arc::new(default_model().expect("embedded model"));
    let mut env = EyeEnv::new(model.clone(), FixationConfig::default()).expect("env");
    env.reset(Some(0), None).expect("reset");
    let mut k = 0;
    c.bench_function("env_step", |b| {
        b.iter(|| {
            let s = env.step(black_box(&actions(k, 12))).expect("step");
            k += 1;
            if s.truncated {
                env.reset(None, None).expect("reset");
            }
        })
    });
    let mut venv = VecEnv::new(model, FixationConfig::default(), 4, 0).expect("vec env");
    venv.reset(Some(0)).expect("reset");
    let mut k = 0;
    c.bench_function("vec_env_step_4_envs_all_threads", |b| {
        b.iter(|| {
            let a: Vec<f32> = (0..4).flat_map(|e| actions(k + 17 * e, 12)).collect();
            venv.step(black_box(&a)).expect("step");
            k += 1;
        })
    });
}

criterion_group!(benches, bench_env);
criterion_main!(benches);
