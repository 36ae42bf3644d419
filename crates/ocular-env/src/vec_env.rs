//! N environments over one shared Model, stepped in parallel.
//!
//! Autoreset follows one of Gymnasium's modes ([`AutoReset`]). In the default
//! *same-step* mode, when an environment's episode ends, the step returns the
//! first observation of its next episode, and the last observation and info of
//! the finished one in `final_obs` / `final_info`. In *next-step* mode the step
//! that ends an episode returns its last observation, and the next step resets
//! that environment instead of stepping it (its action is ignored, its reward
//! is 0). Environment i is seeded with `seed + i` at `reset(Some(seed))`;
//! later autoresets continue each environment's own random stream, so results
//! do not depend on the number of threads.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use ocular_model::Model;

use crate::{BoxSpace, Env, EnvError, EyeEnv, FixationConfig, Info};

/// When a finished environment starts its next episode (Gymnasium's
/// `AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutoReset {
    /// Reset within the step that ends the episode; the last observation goes
    /// to [`VecStep::final_obs`].
    #[default]
    SameStep,
    /// Reset on the following step, which ignores that environment's action
    /// and returns the first observation with reward 0.
    NextStep,
}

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
    /// Per-environment info (of the new episode after a same-step autoreset).
    pub infos: Vec<Info>,
    /// The last observation of an episode that ended this step (same-step
    /// mode only; always `None` in next-step mode).
    pub final_obs: Vec<Option<Vec<f32>>>,
    /// The last info of an episode that ended this step (same-step mode only).
    pub final_info: Vec<Option<Info>>,
    /// Environments this step reset instead of stepping (next-step mode).
    pub reset: Vec<bool>,
}

/// A vector of [`EyeEnv`]s.
///
/// Scheduling: the calling thread and `threads − 1` pool workers take
/// environments one at a time from a shared counter until all are stepped.
/// The caller works instead of waiting for a hand-off, and the adaptive
/// integrator's uneven step costs even out; each environment's numbers do not
/// depend on which thread stepped it.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<Mutex<EyeEnv>>,
    obs_dim: usize,
    act_dim: usize,
    /// Workers besides the caller (none for one thread).
    pool: Option<rayon::ThreadPool>,
    threads: usize,
    autoreset: AutoReset,
    /// Next-step mode: environments whose episode ended on the last step.
    pending: Vec<bool>,
}

/// Runs `f(i, env)` for every environment, on the caller and the pool.
fn for_each_env<R: Send>(
    envs: &[Mutex<EyeEnv>],
    pool: Option<&rayon::ThreadPool>,
    threads: usize,
    f: impl Fn(usize, &mut EyeEnv) -> R + Sync,
) -> Vec<R> {
    let slots: Vec<Mutex<Option<R>>> = envs.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let work = || loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        let Some(cell) = envs.get(i) else { break };
        // Each index is taken once, so these locks never contend; a panic
        // elsewhere poisons nothing that is read afterwards but the env itself.
        let mut env = cell.lock().unwrap_or_else(|p| p.into_inner());
        let r = f(i, &mut env);
        *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
    };
    match pool {
        Some(pool) if envs.len() > 1 => pool.in_place_scope(|s| {
            for _ in 1..threads.min(envs.len()) {
                s.spawn(|_| work());
            }
            work();
        }),
        _ => work(),
    }
    slots
        .into_iter()
        .map(|s| s.into_inner().unwrap_or_else(|p| p.into_inner()))
        .collect::<Option<Vec<R>>>()
        .unwrap_or_default()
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
            .map(|_| EyeEnv::new(model.clone(), config.clone()).map(Mutex::new))
            .collect::<Result<Vec<_>, _>>()?;
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads - 1)
                    .build()
                    .map_err(|e| EnvError::InvalidConfig {
                        field: "threads",
                        why: e.to_string(),
                    })?,
            )
        } else {
            None
        };
        let (obs_dim, act_dim) = {
            let e = envs[0].lock().unwrap_or_else(|p| p.into_inner());
            (e.observation_space().len(), e.action_space().len())
        };
        Ok(Self {
            pending: vec![false; envs.len()],
            envs,
            obs_dim,
            act_dim,
            pool,
            threads,
            autoreset: AutoReset::SameStep,
        })
    }

    /// The same vector with autoreset `mode`.
    pub fn with_autoreset(mut self, mode: AutoReset) -> Self {
        self.autoreset = mode;
        self
    }

    /// The autoreset mode.
    pub fn autoreset(&self) -> AutoReset {
        self.autoreset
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
    pub fn observation_space(&self) -> BoxSpace {
        self.with_env(0, |e| e.observation_space().clone())
    }

    /// The single environment's action space.
    pub fn action_space(&self) -> BoxSpace {
        self.with_env(0, |e| e.action_space().clone())
    }

    /// Runs `f` on environment `i` (panics if `i` is out of range, like indexing).
    pub fn with_env<R>(&self, i: usize, f: impl FnOnce(&EyeEnv) -> R) -> R {
        f(&self.envs[i].lock().unwrap_or_else(|p| p.into_inner()))
    }

    /// Resets every environment; returns the N × obs_dim observations.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(Vec<f32>, Vec<Info>), EnvError> {
        let results = for_each_env(&self.envs, self.pool.as_ref(), self.threads, |i, e| {
            e.reset(seed.map(|s| s.wrapping_add(i as u64)), None)
        });
        let mut obs = Vec::new();
        let mut infos = Vec::new();
        self.pending.iter_mut().for_each(|p| *p = false);
        for r in results {
            let (o, i) = r?;
            obs.extend(o);
            infos.push(i);
        }
        Ok((obs, infos))
    }

    /// Steps every environment with its row of `actions` (N × act_dim).
    pub fn step(&mut self, actions: &[f32]) -> Result<VecStep, EnvError> {
        let a = self.act_dim;
        if actions.len() != a * self.envs.len() {
            return Err(EnvError::ActionLength {
                expected: a * self.envs.len(),
                got: actions.len(),
            });
        }
        let same_step = self.autoreset == AutoReset::SameStep;
        let pending = &self.pending;
        // (observation, info, the step if one was taken, whether it ended
        // and was reset in the same step)
        let results = for_each_env(&self.envs, self.pool.as_ref(), self.threads, |k, e| {
            if pending[k] {
                let (o, i) = e.reset(None, None)?;
                return Ok::<_, EnvError>((o, i, None, false));
            }
            let s = e.step(&actions[k * a..(k + 1) * a])?;
            if same_step && (s.terminated || s.truncated) {
                let (o, i) = e.reset(None, None)?;
                Ok((o, i, Some(s), true))
            } else {
                Ok((s.obs.clone(), s.info.clone(), Some(s), false))
            }
        });
        let n = self.envs.len();
        let mut out = VecStep {
            obs: Vec::with_capacity(n * self.obs_dim),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            infos: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
            final_info: Vec::with_capacity(n),
            reset: Vec::with_capacity(n),
        };
        // A failed step leaves `pending` as it was: the caller must reset.
        let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
        for (k, (o, i, s, ended)) in results.into_iter().enumerate() {
            out.obs.extend(o);
            out.infos.push(i);
            out.reset.push(s.is_none());
            let Some(s) = s else {
                self.pending[k] = false;
                out.rewards.push(0.0);
                out.terminated.push(false);
                out.truncated.push(false);
                out.final_obs.push(None);
                out.final_info.push(None);
                continue;
            };
            out.rewards.push(s.reward);
            out.terminated.push(s.terminated);
            out.truncated.push(s.truncated);
            self.pending[k] = !same_step && (s.terminated || s.truncated);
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
