//! `ocular eval --task saccade|pursuit|vergence`: a policy on the moving
//! targets, recorded every millisecond, with the eye-movement metrics of
//! `ocular analyze` and the task's accuracy.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result};
use glam::DVec3;
use ocular_analysis::{AnalysisOptions, EyeSamples, Trajectory};
use ocular_env::{Env, EyeEnv, FixationConfig, Motion};
use ocular_model::Model;
use ocular_rl::train::episode_seed;
use ocular_rl::Policy;
use rayon::prelude::*;
use serde::Serialize;

/// Sample interval of the recorded trajectories, ms.
pub const SAMPLE_MS: u32 = 1;

/// After a target jump, the time the eyes are given before their
/// deviation counts as fixation error, s (a saccade of 30° lasts ~90 ms).
pub const SETTLE_S: f64 = 0.2;

/// One recorded episode.
pub struct Episode {
    /// The trajectory's columns ([`EyeEnv::trajectory_columns`]).
    pub columns: Vec<String>,
    /// Its rows, every [`SAMPLE_MS`] ms.
    pub rows: Vec<Vec<f64>>,
}

impl Episode {
    fn col(&self, name: &str) -> Result<usize> {
        self.columns
            .iter()
            .position(|c| c == name)
            .with_context(|| format!("the recorded trajectory lacks column {name}"))
    }

    fn point(&self, row: &[f64], c: usize) -> [f64; 3] {
        [row[c], row[c + 1], row[c + 2]]
    }

    /// The episode as an analysis trajectory.
    pub fn trajectory(&self) -> Result<Trajectory> {
        let time = self.col("time")?;
        let target = self.col("target.x")?;
        let eye = |centre: &str, pog: &str, side: &str| -> Result<EyeSamples> {
            let (c, p) = (
                self.col(&format!("{centre}.x"))?,
                self.col(&format!("{pog}.x"))?,
            );
            let q: Vec<usize> = ["in_ex_cyclotorsion", "ab_ad_duction", "infra_supra_duction"]
                .iter()
                .map(|n| self.col(&format!("{side}{n}")))
                .collect::<Result<_>>()?;
            Ok(EyeSamples {
                centre_m: self.rows.iter().map(|r| self.point(r, c)).collect(),
                pog_m: self.rows.iter().map(|r| self.point(r, p)).collect(),
                angles_rad: Some(
                    self.rows
                        .iter()
                        .map(|r| [r[q[0]], r[q[1]], r[q[2]]])
                        .collect(),
                ),
            })
        };
        Ok(Trajectory::new(
            self.rows.iter().map(|r| r[time]).collect(),
            eye("REye", "RPOG", "r")?,
            eye("LEye", "LPOG", "l")?,
            Some(self.rows.iter().map(|r| self.point(r, target)).collect()),
        )?)
    }

    /// Per row: each eye's angle between its line of sight and the target
    /// (degrees), the eyes' and the target's horizontal vergence (degrees).
    fn geometry(&self) -> Result<Vec<([f64; 2], f64, f64)>> {
        let (rc, rp) = (self.col("REye.x")?, self.col("RPOG.x")?);
        let (lc, lp) = (self.col("LEye.x")?, self.col("LPOG.x")?);
        let t = self.col("target.x")?;
        let azimuth = |g: DVec3| g.z.atan2(g.x);
        Ok(self
            .rows
            .iter()
            .map(|r| {
                let v = |c: usize| DVec3::from(self.point(r, c));
                let target = v(t);
                let gaze = [v(rp) - v(rc), v(lp) - v(lc)];
                let to = [target - v(rc), target - v(lc)];
                let dev = [
                    gaze[0].angle_between(to[0]).to_degrees(),
                    gaze[1].angle_between(to[1]).to_degrees(),
                ];
                let eyes = (azimuth(gaze[1]) - azimuth(gaze[0])).to_degrees();
                let wanted = (azimuth(to[1]) - azimuth(to[0])).to_degrees();
                (dev, eyes, wanted)
            })
            .collect())
    }
}

/// Runs `episodes` episodes of `motion` with `motor_noise` (episode k
/// seeded as training seeds it), recording every [`SAMPLE_MS`] ms, in parallel.
pub fn run(
    model: &Arc<Model>,
    policy: &Policy,
    motion: Motion,
    motor_noise: f64,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Episode>> {
    let config = FixationConfig {
        layout: policy.layout,
        observation: policy.observation,
        motor_noise,
        ..FixationConfig::moving(motion)
    };
    let mut env = EyeEnv::new(model.clone(), config)?;
    env.record(Some(SAMPLE_MS))?;
    (0..episodes)
        .into_par_iter()
        .map_init(
            || env.clone(),
            |env, k| -> Result<Episode> {
                let (mut obs, _) = env.reset(Some(episode_seed(seed, k)), None)?;
                loop {
                    let a = policy.act_env(env, &obs)?;
                    let s = env.step(&a)?;
                    obs = s.obs;
                    if let Some(e) = s.info.plant_error {
                        anyhow::bail!("episode {k}: the plant failed: {e}");
                    }
                    if s.terminated || s.truncated {
                        break;
                    }
                }
                Ok(Episode {
                    columns: env.trajectory_columns(),
                    rows: env.trajectory().to_vec(),
                })
            },
        )
        .collect()
}

/// Mean, SD and largest value of a sample (zeros when empty).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Largest value.
    pub max: f64,
    /// Sample size.
    pub n: usize,
}

fn stats(v: &[f64]) -> Stats {
    if v.is_empty() {
        return Stats::default();
    }
    let s = ocular_rl::eval::summary(v);
    Stats {
        mean: s.mean,
        std: s.std,
        max: v.iter().fold(f64::MIN, |m, x| m.max(*x)),
        n: v.len(),
    }
}

/// The task's accuracy over all episodes.
#[derive(Debug, Clone, Serialize)]
pub struct Accuracy {
    /// The task.
    pub task: String,
    /// The policy.
    pub policy: String,
    /// Episodes.
    pub episodes: usize,
    /// Both eyes' deviation from the target (degrees) on the samples
    /// 0.2 s or more after the episode's start and each target
    /// jump (pursuit: after the start only).
    pub deviation_deg: Stats,
    /// |eyes' vergence − the target's| (degrees) on the same samples.
    pub vergence_error_deg: Stats,
    /// Saccade tasks: each eye's deviation from the target at the end of
    /// each saccade (degrees; the saccades of the analysis).
    pub landing_error_deg: Option<Stats>,
    /// Saccades whose peak velocity is within ±25 % of the human main
    /// sequence, among those of 5–20°: (inside, all).
    pub main_sequence_5_20: (usize, usize),
}

/// Writes the analysis of all episodes, `task.json` and the first
/// episode's `trajectory.csv` into `dir`; returns the accuracy.
pub fn write(
    dir: &Path,
    motion: Motion,
    policy: &Policy,
    episodes: &[Episode],
) -> Result<Accuracy> {
    let trajectories: Vec<Trajectory> = episodes
        .iter()
        .map(Episode::trajectory)
        .collect::<Result<_>>()?;
    let opts = AnalysisOptions::default();
    let summary = ocular_analysis::analyze_episodes_to_dir(&trajectories, dir, &opts)?;
    let (mut dev, mut verg, mut landing) = (Vec::new(), Vec::new(), Vec::new());
    let (mut inside, mut all) = (0, 0);
    for (ep, traj) in episodes.iter().zip(&trajectories) {
        let geo = ep.geometry()?;
        let (time, tx) = (ep.col("time")?, ep.col("target.x")?);
        let mut since = 0.0;
        for (k, r) in ep.rows.iter().enumerate() {
            // A pursuit target moves every sample: only the start counts.
            if motion != Motion::Pursuit && k > 0 && ep.rows[k - 1][tx..tx + 3] != r[tx..tx + 3] {
                since = r[time];
            }
            if r[time] - since >= SETTLE_S {
                dev.extend(geo[k].0);
                verg.push((geo[k].1 - geo[k].2).abs());
            }
        }
        for s in ocular_analysis::saccades(traj, &opts.saccade) {
            let end = s.offset_s();
            let k = ep
                .rows
                .iter()
                .position(|r| r[time] >= end - 1e-9)
                .unwrap_or(ep.rows.len() - 1);
            let e = match s.eye {
                ocular_analysis::Eye::Right => 0,
                ocular_analysis::Eye::Left => 1,
            };
            landing.push(geo[k].0[e]);
            if (5.0..=20.0).contains(&s.amplitude_deg) {
                all += 1;
                inside += usize::from(ocular_analysis::human::peak_velocity_in_band(
                    s.amplitude_deg,
                    s.peak_velocity_deg_s,
                ));
            }
        }
    }
    let accuracy = Accuracy {
        task: motion.to_string(),
        policy: policy.source.clone(),
        episodes: episodes.len(),
        deviation_deg: stats(&dev),
        vergence_error_deg: stats(&verg),
        landing_error_deg: (motion == Motion::Saccade).then(|| stats(&landing)),
        main_sequence_5_20: (inside, all),
    };
    let json = serde_json::json!({ "accuracy": accuracy, "analysis": summary });
    std::fs::write(dir.join("task.json"), serde_json::to_string_pretty(&json)?)?;
    if let Some(first) = episodes.first() {
        let mut text = first.columns.join(",");
        text.push('\n');
        for r in &first.rows {
            let line: Vec<String> = r.iter().map(|v| format!("{v:.12e}")).collect();
            text.push_str(&line.join(","));
            text.push('\n');
        }
        std::fs::write(dir.join("trajectory.csv"), text)?;
    }
    Ok(accuracy)
}
