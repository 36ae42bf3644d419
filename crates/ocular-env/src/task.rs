//! The interface between [`crate::EyeEnv`] and a task: what the task draws
//! at reset, observes, rewards and reports.

use ocular_model::Model;
use ocular_render::FrameState;
use ocular_sim::Data;
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, EnvError};

/// Options of `reset`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ResetOptions {
    /// Target coordinates exactly (ball_tx, ball_ty, ball_tz), m; no random offset.
    pub target: Option<[f64; 3]>,
    /// Offset (dy, dz) from the nominal target, m, instead of a random one.
    pub offset: Option<[f64; 2]>,
}

/// The reward's terms before weighting, and the total.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// ‖RPOG − target‖², m².
    pub right_target: f64,
    /// ‖LPOG − target‖², m².
    pub left_target: f64,
    /// ‖RPOG − LPOG‖ (paper, m) or its square (jEyeRL, m²).
    pub pog_pog: f64,
    /// (RPOG.y − LPOG.y)², m².
    pub vertical: f64,
    /// The crossing (paper, precision) or divergence (jEyeRL) indicator, 0 or 1.
    pub crossed: f64,
    /// Deviation angle of the right and left eye, degrees.
    pub deviation_deg: [f64; 2],
    /// Vergence error, degrees: the eyes' vergence minus the target's
    /// (precision reward only; 0 otherwise).
    pub vergence_error_deg: f64,
    /// Mean squared excitation of the step.
    pub effort: f64,
    /// The weighted sum with its sign: the reward.
    pub total: f64,
}

/// What `reset` and `step` report besides the observation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Info {
    /// Steps taken in this episode.
    pub step: usize,
    /// Simulated time in this episode, s.
    pub time: f64,
    /// Target position in ground, m.
    pub target: [f64; 3],
    /// PoG–target distance, right and left eye, m.
    pub distance_m: [f64; 2],
    /// Angle between eye-centre→PoG and eye-centre→target, right and left, degrees.
    pub deviation_deg: [f64; 2],
    /// Horizontal vergence, degrees (positive when the lines of sight converge).
    pub vergence_deg: f64,
    /// Intorsion of the right and left eye, degrees.
    pub torsion_deg: [f64; 2],
    /// Tendon force of each muscle (model order), N.
    pub muscle_force_n: Vec<f64>,
    /// Reward terms of this step (zero after reset).
    pub reward_terms: RewardTerms,
    /// Action elements clipped into range this step.
    pub clipped: usize,
    /// Action elements clipped so far this episode.
    pub clipped_total: usize,
    /// Observation elements clipped to the space's bounds this step (a globe
    /// turned beyond ±2π on a coordinate).
    pub obs_clipped: usize,
    /// Why the plant failed, on the step it failed ([`crate::PlantFailure::Truncate`]).
    pub plant_error: Option<String>,
}

/// The outcome of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// Reward of the step.
    pub reward: f64,
    /// Ended by the task (never, for fixation).
    pub terminated: bool,
    /// Ended by the time limit, or by a plant failure ([`Info::plant_error`]).
    pub truncated: bool,
    /// Diagnostics.
    pub info: Info,
}

/// A task on the eye plant. [`crate::EyeEnv`] keeps the Gymnasium
/// bookkeeping (spaces of actions, episodes, the plant, failures); the task
/// says where the eyes should look and how well they do.
///
/// The plant's output caches are fresh (`Data::refresh`) whenever `observe`,
/// `reward`, `terminated` or `frame_state` is called.
pub trait Task: Clone + std::fmt::Debug + Send {
    /// The observation space on `model` (fixed for the task's lifetime).
    fn observation_space(&self, model: &Model) -> BoxSpace;
    /// Starts an episode: draws from `rng` (or takes from `options`) what
    /// the episode needs. On error the task is unchanged.
    fn reset(&mut self, rng: &mut ChaCha8Rng, options: &ResetOptions) -> Result<(), EnvError>;
    /// Appends the observation of `data` to `obs` and fills the task's
    /// fields of `info`; returns how many observation elements it clipped
    /// to the space's bounds.
    fn observe(&self, model: &Model, data: &Data, obs: &mut Vec<f32>, info: &mut Info) -> usize;
    /// The reward terms of `data`.
    fn reward(&self, model: &Model, data: &Data) -> RewardTerms;
    /// Whether the task ended the episode (`terminated`). Default: never.
    fn terminated(&self, _model: &Model, _data: &Data) -> bool {
        false
    }
    /// What a rendered frame of `data` shows.
    fn frame_state(&self, model: &Model, data: &Data) -> FrameState;
    /// The episode's task state as numbers (for [`crate::EnvState`]).
    fn export(&self) -> Vec<f64>;
    /// Restores a state from [`Task::export`]; on error nothing changes.
    fn import(&mut self, state: &[f64]) -> Result<(), EnvError>;
    /// Where the eyes should look at episode time `time` (s), ground, m, if
    /// the task has a target (recorded trajectories carry it). Default: none.
    fn target_at_time(&self, _time: f64) -> Option<[f64; 3]> {
        None
    }
}
