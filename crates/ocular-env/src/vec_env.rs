//! N environments over one shared Model, stepped in parallel.
//!
//! Autoreset is Gymnasium's *same-step* mode: when an environment's episode
//! ends, the step returns the first observation of its next episode, and the
//! last observation and info of the finished one in `final_obs` /
//! `final_info`. Environment i is seeded with `seed + i` at `reset(Some(seed))`;
//! later autoresets continue each environment's own random stream, so results
//! do not depend on the number of threads.

use std::sync::Arc;

use ocular_model::Model;
use rayon::prelude::*;

use crate::{BoxSpace, Env, EnvError, EyeEnv, FixationConfig, Info};

/// The outcome of one vector step.
#[derive(Debug, Clone, PartialEq)]
pub struct VecStep {
    /// Observations, row-major N × obs_dim.
    pub obs: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f64>,
    /// Ended by the task.
    pub terminated: Vec<bool>,
    /// Ended by the time limit.
    pub truncated: Vec<bool>,
    /// Per-environment info (of the new episode after an autoreset).
    pub infos: Vec<Info>,
    /// The last observation of an episode that ended this step.
    pub final_obs: Vec<Option<Vec<f32>>>,
    /// The last info of an episode that ended this step.
    pub final_info: Vec<Option<Info>>,
}

/// A vector of [`EyeEnv`]s.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<EyeEnv>,
    pool: rayon::ThreadPool,
    threads: usize,
}

impl VecEnv {
    /// `n` environments over `model`, stepped on `threads` threads (0: all cores).
    pub fn new(
        model: Arc<Model>,
        config: FixationConfig,
        n: usize,
        threads: usize,
    ) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::InvalidConfig {
                field: "num_envs",
                why: "must be at least 1".into(),
            });
        }
        let envs = (0..n)
            .map(|_| EyeEnv::new(model.clone(), config.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| EnvError::InvalidConfig {
                field: "threads",
                why: e.to_string(),
            })?;
        let threads = pool.current_num_threads();
        Ok(Self {
            envs,
            pool,
            threads,
        })
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Threads used.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The single environment's observation space.
    pub fn observation_space(&self) -> &BoxSpace {
        self.envs[0].observation_space()
    }

    /// The single environment's action space.
    pub fn action_space(&self) -> &BoxSpace {
        self.envs[0].action_space()
    }

    /// The environments.
    pub fn envs(&self) -> &[EyeEnv] {
        &self.envs
    }

    /// Resets every environment; returns the N × obs_dim observations.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Vec<Info>), EnvError> {
        let results: Vec<_> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .enumerate()
                .map(|(i, e)| e.reset(seed.map(|s| s.wrapping_add(i as u64)), None))
                .collect()
        });
        let mut obs = Vec::new();
        let mut infos = Vec::new();
        for r in results {
            let (o, i) = r?;
            obs.extend(o);
            infos.push(i);
        }
        Ok((obs, infos))
    }

    /// Steps every environment with its row of `actions` (N × act_dim).
    pub fn step(&mut self, actions: &[f32]) -> Result<VecStep, EnvError> {
        let a = self.action_space().len();
        if actions.len() != a * self.envs.len() {
            return Err(EnvError::ActionLength {
                expected: a * self.envs.len(),
                got: actions.len(),
            });
        }
        let results: Vec<_> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(actions.par_chunks(a))
                .map(|(e, act)| {
                    let s = e.step(act)?;
                    if s.terminated || s.truncated {
                        let (o, i) = e.reset(None, None)?;
                        Ok::<_, EnvError>((o, i, s, true))
                    } else {
                        Ok((s.obs.clone(), s.info.clone(), s, false))
                    }
                })
                .collect()
        });
        let n = self.envs.len();
        let mut out = VecStep {
            obs: Vec::with_capacity(n * self.observation_space().len()),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            infos: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
            final_info: Vec::with_capacity(n),
        };
        for r in results {
            let (o, i, s, ended) = r?;
            out.obs.extend(o);
            out.rewards.push(s.reward);
            out.terminated.push(s.terminated);
            out.truncated.push(s.truncated);
            out.infos.push(i);
            if ended {
                out.final_obs.push(Some(s.obs));
                out.final_info.push(Some(s.info));
            } else {
                out.final_obs.push(None);
                out.final_info.push(None);
            }
        }
        Ok(out)
    }
}
