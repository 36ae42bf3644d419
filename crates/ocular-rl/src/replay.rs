//! Uniform experience replay, stored as flat f32 columns.

use rand::Rng;

use crate::nets::{NamedTensors, ACT_DIM, OBS_DIM};
use crate::RlError;

/// One sampled minibatch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Observations `[n, 27]`.
    pub obs: Vec<f32>,
    /// Actions `[n, 12]`.
    pub action: Vec<f32>,
    /// Rewards `[n]`.
    pub reward: Vec<f32>,
    /// Next observations `[n, 27]`.
    pub next_obs: Vec<f32>,
    /// 1 where the episode terminated at this transition (masks bootstrapping), else 0.
    pub done: Vec<f32>,
}

/// A ring buffer of transitions; the oldest is overwritten once full.
#[derive(Debug, Clone)]
pub struct Replay {
    capacity: usize,
    pos: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

impl Replay {
    /// An empty buffer holding at most `capacity` transitions (memory grows as it fills).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            pos: 0,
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

    /// Adds a transition (slices of 27, 12 and 27 values).
    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next_obs: &[f32], done: bool) {
        let d = if done { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.action.extend_from_slice(action);
            self.reward.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.done.push(d);
        } else {
            let i = self.pos;
            self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(obs);
            self.action[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(action);
            self.reward[i] = reward;
            self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(next_obs);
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
        for i in idx.iter() {
            out.obs
                .extend_from_slice(&self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            out.action
                .extend_from_slice(&self.action[i * ACT_DIM..(i + 1) * ACT_DIM]);
            out.reward.push(self.reward[i]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            out.done.push(self.done[i]);
        }
    }

    /// The buffer's columns as named tensors, and its write position.
    pub fn export(&self) -> (NamedTensors, usize) {
        let n = self.len();
        let mut t = NamedTensors::new();
        t.insert("obs".into(), (vec![n, OBS_DIM], self.obs.clone()));
        t.insert("action".into(), (vec![n, ACT_DIM], self.action.clone()));
        t.insert("reward".into(), (vec![n], self.reward.clone()));
        t.insert("next_obs".into(), (vec![n, OBS_DIM], self.next_obs.clone()));
        t.insert("done".into(), (vec![n], self.done.clone()));
        (t, self.pos)
    }

    /// Rebuilds a buffer from [`Replay::export`]'s output.
    pub fn import(t: &NamedTensors, pos: usize, capacity: usize) -> Result<Self, RlError> {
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
            obs: col("obs", OBS_DIM)?,
            action: col("action", ACT_DIM)?,
            reward: col("reward", 1)?,
            next_obs: col("next_obs", OBS_DIM)?,
            done: col("done", 1)?,
        };
        let n = r.reward.len();
        if r.obs.len() != n * OBS_DIM
            || r.action.len() != n * ACT_DIM
            || r.next_obs.len() != n * OBS_DIM
            || r.done.len() != n
            || n > r.capacity
            || pos >= r.capacity
        {
            return Err(RlError::Format("replay buffer columns disagree".into()));
        }
        Ok(r)
    }
}
