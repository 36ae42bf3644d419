//! Evaluation statistics on synthetic traces, and the grid protocol.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly by design

use std::sync::Arc;

use ocular_rl::eval::{self, cell_stats, grid_cells, grid_table, summary, Jitter, Trace};
use ocular_rl::Policy;

fn trace(dist_m: &[[f64; 2]], dev: &[[f64; 2]]) -> Trace {
    Trace {
        target: [1.0, 0.0, 0.0],
        reward: vec![-1.0; dist_m.len()],
        distance_m: dist_m.to_vec(),
        deviation_deg: dev.to_vec(),
        activation: vec![vec![0.0; 12]; dist_m.len()],
    }
}

#[test]
fn summary_is_mean_max_min_and_population_std() {
    let s = summary(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
    assert_eq!((s.mean, s.max, s.min, s.std), (5.0, 9.0, 2.0, 2.0));
    assert!(summary(&[]).mean.is_nan());
}

#[test]
fn cell_statistics_skip_the_first_steps_and_pool_episodes() {
    // Two episodes of 4 steps; the first 2 steps are discarded.
    let a = trace(
        &[[9.0, 9.0], [9.0, 9.0], [0.01, 0.03], [0.03, 0.05]],
        &[[90.0, 90.0], [90.0, 90.0], [1.0, 2.0], [3.0, 4.0]],
    );
    let b = trace(
        &[[9.0, 9.0], [9.0, 9.0], [0.02, 0.04], [0.04, 0.04]],
        &[[90.0, 90.0], [90.0, 90.0], [2.0, 2.0], [2.0, 4.0]],
    );
    let c = cell_stats(0.1, -0.1, &[a, b], 2);
    // Right distances 1, 3, 2, 4 cm: mean 2.5, population std √1.25.
    assert!((c.r_mean_cm - 2.5).abs() < 1e-12);
    assert!((c.r_max_cm - 4.0).abs() < 1e-12 && (c.r_min_cm - 1.0).abs() < 1e-12);
    assert!((c.r_std_cm - 1.25f64.sqrt()).abs() < 1e-12);
    // Left 3, 5, 4, 4 cm.
    assert!((c.l_mean_cm - 4.0).abs() < 1e-12);
    assert!((c.l_std_cm - 0.5f64.sqrt()).abs() < 1e-12);
    // Deviations: right 1, 3, 2, 2 → 2; left 2, 4, 2, 4 → 3; both → 2.5.
    assert!((c.r_dev_deg - 2.0).abs() < 1e-12);
    assert!((c.l_dev_deg - 3.0).abs() < 1e-12);
    assert!((c.dev_deg - 2.5).abs() < 1e-12);
    assert_eq!((c.dy, c.dz, c.episodes), (0.1, -0.1, 2));
}

#[test]
fn the_table_pools_cells_and_serialises_with_the_documented_keys() {
    let cells: Vec<([f64; 2], Vec<Trace>)> = grid_cells()
        .into_iter()
        .enumerate()
        .map(|(i, c)| {
            let d = 0.01 * (i + 1) as f64;
            (c, vec![trace(&[[d, 2.0 * d]; 3], &[[1.0, 1.0]; 3])])
        })
        .collect();
    let t = grid_table(&cells, 1);
    assert_eq!(t.cells.len(), 9);
    assert!((t.overall.r_mean_cm - 5.0).abs() < 1e-12, "mean of 1..9 cm");
    assert!((t.overall.r_max_cm - 9.0).abs() < 1e-12);
    assert_eq!(t.overall.episodes, 9);
    let j: serde_json::Value = serde_json::from_str(&t.json()).unwrap();
    for key in [
        "dy",
        "dz",
        "episodes",
        "r_mean_cm",
        "r_max_cm",
        "r_min_cm",
        "r_std_cm",
        "l_mean_cm",
        "l_max_cm",
        "l_min_cm",
        "l_std_cm",
        "r_dev_deg",
        "l_dev_deg",
    ] {
        assert!(j["cells"][0].get(key).is_some(), "cells[0].{key}");
        assert!(j["overall"].get(key).is_some(), "overall.{key}");
    }
    assert_eq!(j["cells"].as_array().unwrap().len(), 9);
    assert!(t.markdown().contains("**all**"));
    assert_eq!(t.csv().lines().count(), 11);
}

#[test]
fn the_grid_puts_each_cells_targets_around_its_offset() {
    assert_eq!(grid_cells().len(), 9);
    assert!(grid_cells().contains(&[-0.1, 0.1]));
    let model = Arc::new(ocular_model::default_model().unwrap());
    let policy = Policy::load("jeyerl:paper").unwrap();
    let cells = eval::grid(&model, &policy, 2, Jitter::PAPER, 5, 3).unwrap();
    let mut nominal = None;
    for (c, traces) in &cells {
        assert_eq!(traces.len(), 2);
        for t in traces {
            assert_eq!(t.reward.len(), 5);
            if c == &[0.0, 0.0] {
                nominal.get_or_insert(t.target);
            }
        }
    }
    let n = nominal.unwrap();
    for (c, traces) in &cells {
        for t in traces {
            // Ground target = ball origin + (x, dy, dz) with the jitter.
            assert!((t.target[1] - n[1] - c[0]).abs() <= 0.02 + 1e-9);
            assert!((t.target[2] - n[2] - c[1]).abs() <= 0.02 + 1e-9);
        }
    }
    let again = eval::grid(&model, &policy, 2, Jitter::PAPER, 5, 3).unwrap();
    assert_eq!(cells, again, "same seed, same traces");
    let exact = eval::grid(&model, &policy, 1, Jitter::NONE, 5, 3).unwrap();
    let e0 = &exact.iter().find(|(c, _)| c == &[0.1, -0.1]).unwrap().1[0];
    let e_nom = exact.iter().find(|(c, _)| c == &[0.0, 0.0]).unwrap().1[0].target;
    assert!((e0.target[1] - e_nom[1] - 0.1).abs() < 1e-12);
    assert!((e0.target[2] - e_nom[2] + 0.1).abs() < 1e-12);
}
