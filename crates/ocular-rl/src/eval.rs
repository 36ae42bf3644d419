//! The paper's two test phases and their statistics.
//!
//! * Phase 1 ([`random_returns`]): a policy over episodes with the training
//!   distribution of targets → cumulative rewards.
//! * Phase 2 ([`grid`] + [`grid_table`]): a policy on the 3×3 grid of target
//!   offsets (dy, dz ∈ {−0.1, 0, 0.1} m), by default with the paper code's
//!   jitter, then the PoG–target distance and deviation statistics after the
//!   first 20 steps (the paper's Table 2).
//!
//! Standard deviations are population ones (divide by n), as numpy's default.

use std::sync::Arc;

use ocular_env::{Env, EyeEnv, FixationConfig, ResetOptions};
use ocular_model::Model;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::train::episode_seed;
use crate::{Policy, RlError};

/// One evaluated episode, step by step (after each step).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Target coordinates (ball_tx, ball_ty, ball_tz), m.
    pub target: [f64; 3],
    /// Reward of each step.
    pub reward: Vec<f64>,
    /// PoG–target distance of each step, right and left eye, m.
    pub distance_m: Vec<[f64; 2]>,
    /// Deviation angle of each step, right and left eye, degrees.
    pub deviation_deg: Vec<[f64; 2]>,
    /// Activation of each muscle (model order rLR … lIO) after each step.
    pub activation: Vec<Vec<f64>>,
}

impl Trace {
    /// Cumulative reward.
    pub fn total_reward(&self) -> f64 {
        self.reward.iter().sum()
    }
}

fn env_err(e: ocular_env::EnvError) -> RlError {
    RlError::Config(format!("environment: {e}"))
}

/// Runs one episode of `policy` from `reset`.
pub fn run_episode(
    env: &mut EyeEnv,
    policy: &Policy,
    seed: u64,
    reset: Option<&ResetOptions>,
) -> Result<Trace, RlError> {
    let (mut obs, info) = env.reset(Some(seed), reset).map_err(env_err)?;
    let mut t = Trace {
        target: info.target,
        reward: Vec::new(),
        distance_m: Vec::new(),
        deviation_deg: Vec::new(),
        activation: Vec::new(),
    };
    let n = env.model().muscles.len();
    loop {
        let a = policy.act_env(env, &obs)?;
        let s = env.step(&a).map_err(env_err)?;
        t.reward.push(s.reward);
        t.distance_m.push(s.info.distance_m);
        t.deviation_deg.push(s.info.deviation_deg);
        t.activation
            .push((0..n).map(|i| env.data().muscle(i).activation).collect());
        obs = s.obs;
        if s.terminated || s.truncated {
            return Ok(t);
        }
    }
}

fn env_for(model: &Arc<Model>, policy: &Policy, max_steps: usize) -> Result<EyeEnv, RlError> {
    crate::check_muscles(model)?;
    EyeEnv::new(
        model.clone(),
        FixationConfig {
            layout: policy.layout,
            observation: policy.observation,
            max_steps,
            ..FixationConfig::default()
        },
    )
    .map_err(env_err)
}

/// Phase 1: `episodes` episodes with the training distribution of targets
/// (episode k reset with seed `episode_seed(seed, k)`), in parallel.
pub fn random_returns(
    model: &Arc<Model>,
    policy: &Policy,
    episodes: usize,
    max_steps: usize,
    seed: u64,
) -> Result<Vec<Trace>, RlError> {
    let env = env_for(model, policy, max_steps)?;
    (0..episodes)
        .into_par_iter()
        .map_init(
            || env.clone(),
            |env, k| run_episode(env, policy, episode_seed(seed, k), None),
        )
        .collect()
}

/// Target jitter of the grid protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Jitter {
    /// Range of the target's distance ahead (ball_tx), m. Paper code: [0.99, 1.01].
    pub x: [f64; 2],
    /// Half-range of the uniform offset added to dy and dz, m. Paper code: 0.01.
    pub yz: f64,
}

impl Jitter {
    /// The paper code's jitter.
    pub const PAPER: Jitter = Jitter {
        x: [0.99, 1.01],
        yz: 0.01,
    };
    /// No jitter: the target exactly at (1, dy, dz).
    pub const NONE: Jitter = Jitter {
        x: [1.0, 1.0],
        yz: 0.0,
    };
}

/// The paper's grid: dy, dz ∈ {−0.1, 0, 0.1} m, dy-major.
pub fn grid_cells() -> Vec<[f64; 2]> {
    let v = [-0.1, 0.0, 0.1];
    v.iter()
        .flat_map(|&dy| v.iter().map(move |&dz| [dy, dz]))
        .collect()
}

/// Phase 2: `per_cell` episodes in each grid cell; returns, per cell, its
/// (dy, dz) and traces. Deterministic in `seed` whatever the thread count.
#[allow(clippy::type_complexity)]
pub fn grid(
    model: &Arc<Model>,
    policy: &Policy,
    per_cell: usize,
    jitter: Jitter,
    max_steps: usize,
    seed: u64,
) -> Result<Vec<([f64; 2], Vec<Trace>)>, RlError> {
    if !(jitter.x[0] <= jitter.x[1] && jitter.yz >= 0.0) {
        return Err(RlError::Config("jitter: empty range".into()));
    }
    let env = env_for(model, policy, max_steps)?;
    let cells = grid_cells();
    let jobs: Vec<(usize, usize)> = (0..cells.len())
        .flat_map(|c| (0..per_cell).map(move |k| (c, k)))
        .collect();
    let traces: Vec<Trace> = jobs
        .par_iter()
        .map_init(
            || env.clone(),
            |env, &(c, k)| {
                let s = episode_seed(seed, c * 1_000_003 + k);
                let mut rng = ChaCha8Rng::seed_from_u64(s);
                let mut u = |lo: f64, hi: f64| {
                    if hi > lo {
                        rng.random_range(lo..=hi)
                    } else {
                        lo
                    }
                };
                let [dy, dz] = cells[c];
                let target = [
                    u(jitter.x[0], jitter.x[1]),
                    dy + u(-jitter.yz, jitter.yz),
                    dz + u(-jitter.yz, jitter.yz),
                ];
                let opts = ResetOptions {
                    target: Some(target),
                    ..ResetOptions::default()
                };
                run_episode(env, policy, s, Some(&opts))
            },
        )
        .collect::<Result<_, _>>()?;
    let mut out: Vec<([f64; 2], Vec<Trace>)> = cells.iter().map(|&c| (c, Vec::new())).collect();
    for ((c, _), t) in jobs.iter().zip(traces) {
        out[*c].1.push(t);
    }
    Ok(out)
}

/// Mean, max, min and population std of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
    /// Minimum.
    pub min: f64,
    /// Standard deviation (population).
    pub std: f64,
}

/// Summary of `x` (all NaN when empty).
pub fn summary(x: &[f64]) -> Summary {
    if x.is_empty() {
        return Summary {
            mean: f64::NAN,
            max: f64::NAN,
            min: f64::NAN,
            std: f64::NAN,
        };
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    Summary {
        mean,
        max: x.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min: x.iter().copied().fold(f64::INFINITY, f64::min),
        std: var.sqrt(),
    }
}

/// One row of the paper's Table 2 (the keys of `table.json`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellStats {
    /// Vertical offset of the cell, m (NaN for the overall row).
    pub dy: f64,
    /// Horizontal offset of the cell, m.
    pub dz: f64,
    /// Episodes.
    pub episodes: usize,
    /// Right eye PoG–target distance, cm.
    pub r_mean_cm: f64,
    /// Maximum, cm.
    pub r_max_cm: f64,
    /// Minimum, cm.
    pub r_min_cm: f64,
    /// Standard deviation, cm.
    pub r_std_cm: f64,
    /// Left eye PoG–target distance, cm.
    pub l_mean_cm: f64,
    /// Maximum, cm.
    pub l_max_cm: f64,
    /// Minimum, cm.
    pub l_min_cm: f64,
    /// Standard deviation, cm.
    pub l_std_cm: f64,
    /// Right eye mean deviation angle, degrees.
    pub r_dev_deg: f64,
    /// Left eye mean deviation angle, degrees.
    pub l_dev_deg: f64,
    /// Right eye deviation std, degrees.
    pub r_dev_std_deg: f64,
    /// Left eye deviation std, degrees.
    pub l_dev_std_deg: f64,
    /// Both eyes' mean deviation, degrees.
    pub dev_deg: f64,
    /// Both eyes' deviation std, degrees.
    pub dev_std_deg: f64,
}

/// The paper's Table 2 from grid traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Per cell, dy-major.
    pub cells: Vec<CellStats>,
    /// All cells pooled.
    pub overall: CellStats,
    /// Steps discarded at the start of each episode.
    pub discard_steps: usize,
}

/// Statistics of the steps after the first `discard` of each trace.
pub fn cell_stats(dy: f64, dz: f64, traces: &[Trace], discard: usize) -> CellStats {
    let (mut d, mut a) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
    for t in traces {
        for (dist, dev) in t.distance_m.iter().zip(&t.deviation_deg).skip(discard) {
            for e in 0..2 {
                d[e].push(100.0 * dist[e]);
                a[e].push(dev[e]);
            }
        }
    }
    let (r, l) = (summary(&d[0]), summary(&d[1]));
    let (ra, la) = (summary(&a[0]), summary(&a[1]));
    let both: Vec<f64> = a[0].iter().chain(&a[1]).copied().collect();
    let b = summary(&both);
    CellStats {
        dy,
        dz,
        episodes: traces.len(),
        r_mean_cm: r.mean,
        r_max_cm: r.max,
        r_min_cm: r.min,
        r_std_cm: r.std,
        l_mean_cm: l.mean,
        l_max_cm: l.max,
        l_min_cm: l.min,
        l_std_cm: l.std,
        r_dev_deg: ra.mean,
        l_dev_deg: la.mean,
        r_dev_std_deg: ra.std,
        l_dev_std_deg: la.std,
        dev_deg: b.mean,
        dev_std_deg: b.std,
    }
}

/// Table 2 from the output of [`grid`].
pub fn grid_table(cells: &[([f64; 2], Vec<Trace>)], discard: usize) -> Table {
    let rows = cells
        .iter()
        .map(|([dy, dz], t)| cell_stats(*dy, *dz, t, discard))
        .collect();
    let all: Vec<Trace> = cells.iter().flat_map(|(_, t)| t.iter().cloned()).collect();
    Table {
        cells: rows,
        overall: cell_stats(f64::NAN, f64::NAN, &all, discard),
        discard_steps: discard,
    }
}

/// The paper's Table 2 (Iskander & Hossny 2022), distance in cm: rows of
/// (dy, dz, R mean, L mean, R max, L max, R min, L min, R std, L std); the
/// last row (NaN offsets) is "Overall". The text gives 6.1 ± 2.2 cm ≈ 3.5° ± 1.25°.
pub const PAPER_TABLE2: [[f64; 10]; 10] = [
    [0.0, 0.0, 5.4, 7.7, 7.0, 8.2, 3.6, 7.3, 0.8, 0.2],
    [0.0, 0.1, 8.2, 7.7, 8.6, 8.1, 7.6, 7.5, 0.2, 0.12],
    [0.0, -0.1, 4.6, 3.2, 6.4, 4.9, 1.4, 0.4, 1.5, 0.9],
    [0.1, 0.0, 6.8, 5.1, 7.5, 5.7, 5.4, 4.4, 0.6, 0.3],
    [0.1, 0.1, 3.8, 3.0, 5.1, 3.9, 3.2, 1.9, 0.3, 0.4],
    [0.1, -0.1, 2.0, 3.9, 2.8, 4.3, 1.4, 3.4, 0.4, 0.2],
    [-0.1, 0.0, 1.5, 9.7, 2.2, 10.3, 1.2, 9.2, 0.3, 0.3],
    [-0.1, 0.1, 2.6, 7.6, 3.4, 8.6, 2.1, 7.0, 0.2, 0.3],
    [-0.1, -0.1, 5.3, 6.5, 6.3, 7.4, 0.7, 2.6, 0.9, 0.9],
    [f64::NAN, f64::NAN, 4.5, 6.1, 8.6, 10.3, 0.7, 0.45, 2.2, 2.2],
];

/// The paper's reported mean deviation angle and its spread, degrees.
pub const PAPER_DEVIATION_DEG: (f64, f64) = (3.5, 1.25);

impl Table {
    /// Markdown table, one row per cell and the overall row.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| dy (m) | dz (m) | episodes | R mean (cm) | R max | R min | R std | L mean (cm) | L max | L min | L std | R dev (°) | L dev (°) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        let row = |c: &CellStats, label: Option<&str>| {
            let (dy, dz) = match label {
                Some(l) => (l.to_string(), String::new()),
                None => (format!("{:+.2}", c.dy), format!("{:+.2}", c.dz)),
            };
            format!(
                "| {dy} | {dz} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} |\n",
                c.episodes,
                c.r_mean_cm,
                c.r_max_cm,
                c.r_min_cm,
                c.r_std_cm,
                c.l_mean_cm,
                c.l_max_cm,
                c.l_min_cm,
                c.l_std_cm,
                c.r_dev_deg,
                c.r_dev_std_deg,
                c.l_dev_deg,
                c.l_dev_std_deg
            )
        };
        for c in &self.cells {
            s.push_str(&row(c, None));
        }
        s.push_str(&row(&self.overall, Some("**all**")));
        s
    }

    /// CSV with the `table.json` keys as header; the overall row has empty dy, dz.
    pub fn csv(&self) -> String {
        let mut s = String::from("dy,dz,episodes,r_mean_cm,r_max_cm,r_min_cm,r_std_cm,l_mean_cm,l_max_cm,l_min_cm,l_std_cm,r_dev_deg,l_dev_deg,r_dev_std_deg,l_dev_std_deg,dev_deg,dev_std_deg\n");
        for c in self.cells.iter().chain(std::iter::once(&self.overall)) {
            let f = |v: f64| {
                if v.is_nan() {
                    String::new()
                } else {
                    format!("{v}")
                }
            };
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                f(c.dy),
                f(c.dz),
                c.episodes,
                c.r_mean_cm,
                c.r_max_cm,
                c.r_min_cm,
                c.r_std_cm,
                c.l_mean_cm,
                c.l_max_cm,
                c.l_min_cm,
                c.l_std_cm,
                c.r_dev_deg,
                c.l_dev_deg,
                c.r_dev_std_deg,
                c.l_dev_std_deg,
                c.dev_deg,
                c.dev_std_deg
            ));
        }
        s
    }

    /// `table.json`: `{"cells": [...], "overall": {...}, "discard_steps": n}`
    /// (the overall row's dy and dz are null).
    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}
