//! Criterion benches: one 10 ms control step (the default integrator with
//! exact and tabulated paths, RK4 × 6, and the fastest fixed-step setting,
//! `rk4:2-3` with tables) and one evaluation (exact and
//! tabulated paths), the muscle curves, and sphere wrapping.

#![allow(clippy::expect_used, missing_docs)] // a bench binary; criterion_main! generates undocumented items

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use glam::DVec3;
use ocular_model::default_model;
use ocular_sim::load::{BenchLoad, XorShift64};
use ocular_sim::wrap::wrap_sphere;
use ocular_sim::{step, Data, Integrator, Paths};

fn bench_step(c: &mut Criterion) {
    let model = default_model().expect("embedded model");
    for (name, integ, paths) in [
        ("step_10ms_default", Integrator::default(), Paths::Exact),
        (
            "step_10ms_default_table",
            Integrator::default(),
            Paths::TABLE,
        ),
        (
            "step_10ms_rk4x6",
            Integrator::Rk4 { substeps: 6 },
            Paths::Exact,
        ),
        (
            "step_10ms_rk4_2_3_table",
            Integrator::Rk4Paced { fewest: 2, most: 3 },
            Paths::TABLE,
        ),
    ] {
        // Built outside the timing (shared by later Data).
        paths.table(&model).expect("table");
        // RL-like load: 100-step episodes from rest, uniform random
        // excitations held for 5 steps, the same 80 episodes (fixed xorshift
        // streams) over and over, so that every run times the same load
        // however many iterations criterion takes.
        let mut d = Data::new(&model);
        d.integrator = integ;
        d.set_paths(&model, paths).expect("table");
        let mut k = 0u64;
        let mut load = BenchLoad::new(XorShift64::episode(1), 12, 0.05);
        c.bench_function(name, |b| {
            b.iter(|| {
                if k.is_multiple_of(100) {
                    d = Data::new(&model);
                    d.integrator = integ;
                    d.set_paths(&model, paths).expect("table");
                    load = BenchLoad::new(XorShift64::episode(k / 100 % 80 + 1), 12, 0.05);
                }
                k += 1;
                d.set_excitations(&model, load.next_step()).expect("valid");
                step(&model, black_box(&mut d)).expect("no episode of the load runs away");
            })
        });
    }
}

fn bench_evaluation(c: &mut Criterion) {
    let model = default_model().expect("embedded model");
    let mut d = Data::new(&model);
    let u: Vec<f64> = (0..12).map(|i| 0.2 + 0.05 * i as f64).collect();
    d.set_excitations(&model, &u).expect("valid");
    for _ in 0..10 {
        step(&model, &mut d).expect("finite");
    }
    let s = d.state().to_vec();
    c.bench_function("one_evaluation_all_muscles", |b| {
        b.iter(|| {
            d.set_state(black_box(&s)).expect("finite");
            d.refresh(&model);
        })
    });
    d.set_paths(&model, Paths::TABLE).expect("table");
    c.bench_function("one_evaluation_all_muscles_table", |b| {
        b.iter(|| {
            d.set_state(black_box(&s)).expect("finite");
            d.refresh(&model);
        })
    });
}

fn bench_curves(c: &mut Criterion) {
    let model = default_model().expect("embedded model");
    let m = &model.muscles[0];
    c.bench_function("muscle_curves_fal_fpe_fv", |b| {
        let mut x = 0.8;
        b.iter(|| {
            x = if x > 1.3 { 0.8 } else { x + 0.001 };
            black_box(m.active_force_length.eval(black_box(x)).value)
                + black_box(m.fiber_force_length.eval(black_box(x)).value)
                + black_box(m.force_velocity.value(black_box(x - 1.0) * 0.01))
        })
    });
}

fn bench_wrap(c: &mut Criterion) {
    c.bench_function("wrap_sphere", |b| {
        let mut z = -0.01;
        b.iter(|| {
            z = if z > 0.01 { -0.01 } else { z + 1e-5 };
            wrap_sphere(
                black_box(DVec3::new(-0.0102, 0.0003, 0.012 + z)),
                black_box(DVec3::new(0.008, 0.0, 0.0105)),
                0.012,
                None,
            )
        })
    });
}

criterion_group!(
    benches,
    bench_step,
    bench_evaluation,
    bench_curves,
    bench_wrap
);
criterion_main!(benches);
