//! Uniform experience replay, stored as flat f32 columns.

use rand::Rng;

use crate::nets::{NamedTensors, ACT_DIM, OBS_DIM};
use crate::RlError;

/// One sampled minibatch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Observations `[n, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions `[n, act_dim]`.
    pub action: Vec<f32>,
    /// Rewards `[n]`.
    pub reward: Vec<f32>,
    /// Next observations `[n, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// 1 where the episode terminated at this transition (masks
    /// bootstrapping), else 0; for an m-step return, 1 − γᵐ⁻¹ where it did
    /// not terminate.
    pub done: Vec<f32>,
}

/// A ring buffer of transitions; the oldest is overwritten once full.
#[derive(Debug, Clone)]
pub struct Replay {
    capacity: usize,
    pos: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

impl Replay {
    /// An empty buffer of the paper's task (27 observations, 12 actions)
    /// holding at most `capacity` transitions (memory grows as it fills).
    pub fn new(capacity: usize) -> Self {
        Self::with_dims(capacity, OBS_DIM, ACT_DIM)
    }

    /// An empty buffer of transitions with `obs_dim` observations and
    /// `act_dim` actions.
    pub fn with_dims(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            pos: 0,
            obs_dim,
            act_dim,
            obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Adds a transition (slices of the observation, action and
    /// observation widths).
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next_obs: &[f32], done: bool) {
        self.push_value(obs, action, reward, next_obs, if done { 1.0 } else { 0.0 });
    }

    /// [`Replay::push`] with the `done` column's value given (see [`Batch::done`]).
    pub fn push_value(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        d: f32,
    ) {
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.action.extend_from_slice(action);
            self.reward.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.done.push(d);
        } else {
            let (i, o, a) = (self.pos, self.obs_dim, self.act_dim);
            self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
            self.action[i * a..(i + 1) * a].copy_from_slice(action);
            self.reward[i] = reward;
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
            self.done[i] = d;
        }
        self.pos = (self.pos + 1) % self.capacity;
    }

    /// Samples `n` distinct transitions uniformly (all of them, shuffled, if
    /// fewer are held) into `out`.
    pub fn sample(&self, n: usize, rng: &mut impl Rng, out: &mut Batch) {
        let n = n.min(self.len());
        let idx = rand::seq::index::sample(rng, self.len(), n);
        out.obs.clear();
        out.action.clear();
        out.reward.clear();
        out.next_obs.clear();
        out.done.clear();
        let (o, a) = (self.obs_dim, self.act_dim);
        for i in idx.iter() {
            out.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.action
                .extend_from_slice(&self.action[i * a..(i + 1) * a]);
            out.reward.push(self.reward[i]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.done.push(self.done[i]);
        }
    }

    /// The buffer's columns as named tensors, and its write position.
    pub fn export(&self) -> (NamedTensors, usize) {
        let n = self.len();
        let mut t = NamedTensors::new();
        let (o, a) = (self.obs_dim, self.act_dim);
        t.insert("obs".into(), (vec![n, o], self.obs.clone()));
        t.insert("action".into(), (vec![n, a], self.action.clone()));
        t.insert("reward".into(), (vec![n], self.reward.clone()));
        t.insert("next_obs".into(), (vec![n, o], self.next_obs.clone()));
        t.insert("done".into(), (vec![n], self.done.clone()));
        (t, self.pos)
    }

    /// Rebuilds a buffer of the paper's widths from [`Replay::export`]'s output.
    pub fn import(t: &NamedTensors, pos: usize, capacity: usize) -> Result<Self, RlError> {
        Self::import_dims(t, pos, capacity, OBS_DIM, ACT_DIM)
    }

    /// Rebuilds a buffer of `obs_dim` observations and `act_dim` actions
    /// from [`Replay::export`]'s output.
    pub fn import_dims(
        t: &NamedTensors,
        pos: usize,
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<Self, RlError> {
        let col = |name: &str, width: usize| -> Result<Vec<f32>, RlError> {
            let (shape, v) = t.get(name).ok_or_else(|| RlError::Tensor {
                name: name.into(),
                why: "missing".into(),
            })?;
            if shape.iter().product::<usize>() != v.len() || v.len() % width != 0 {
                return Err(RlError::Tensor {
                    name: name.into(),
                    why: format!("shape {shape:?}"),
                });
            }
            Ok(v.clone())
        };
        let r = Self {
            capacity: capacity.max(1),
            pos,
            obs_dim,
            act_dim,
            obs: col("obs", obs_dim)?,
            action: col("action", act_dim)?,
            reward: col("reward", 1)?,
            next_obs: col("next_obs", obs_dim)?,
            done: col("done", 1)?,
        };
        let n = r.reward.len();
        if r.obs.len() != n * obs_dim
            || r.action.len() != n * act_dim
            || r.next_obs.len() != n * obs_dim
            || r.done.len() != n
            || n > r.capacity
            || pos >= r.capacity
        {
            return Err(RlError::Format("replay buffer columns disagree".into()));
        }
        Ok(r)
    }
}
