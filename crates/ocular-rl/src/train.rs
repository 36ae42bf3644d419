//! Training a learner (the paper's DDPG, or SAC) on the fixation task,
//! with milestones, learning curves and resumable checkpoints.
//!
//! Output directory:
//! * `config.toml` — the full configuration the run used;
//! * `log.jsonl` — one [`EpisodeLog`] per line;
//! * `milestones/NNN.safetensors` — the actor each time an episode's return
//!   beat every earlier one (PyTorch names, loadable by `--policy`), listed in
//!   `milestones.json`;
//! * `actor.safetensors` — the latest actor;
//! * `curve.jsonl` — with `eval_every`, the deterministic policy's mean
//!   deviation on the paper's 3×3 grid against episodes, environment steps
//!   and wall-clock time ([`CurvePoint`]);
//! * `checkpoint/` — networks, optimisers, replay and random state, every
//!   `checkpoint_every` episodes and at the end; `--resume` continues from it.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use ocular_env::{
    Env, EyeEnv, FixationConfig, Integrator, Motion, MotionConfig, ObsLayout, ObservationKind,
    Paths, PlantFailure, PrecisionReward, RewardKind,
};
use ocular_model::Model;
use serde::{Deserialize, Serialize};

use crate::ddpg::{Ddpg, DdpgConfig};
use crate::eval::{cell_stats, grid, grid_table, random_returns, Jitter};
use crate::nets::NamedTensors;
use crate::offpolicy::Transition;
use crate::sac::{Sac, SacConfig};
use crate::td3::{Td3, Td3Config};
use crate::{store, Policy, RlError};

/// Which learner a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum AgentKind {
    /// The paper's DDPG (`[ddpg]`), its networks and hyperparameters.
    #[default]
    #[serde(rename = "ddpg-paper")]
    DdpgPaper,
    /// Soft actor-critic (`[sac]`).
    #[serde(rename = "sac")]
    Sac,
    /// TD3 (`[td3]`).
    #[serde(rename = "td3")]
    Td3,
}

impl std::fmt::Display for AgentKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            AgentKind::DdpgPaper => "ddpg-paper",
            AgentKind::Sac => "sac",
            AgentKind::Td3 => "td3",
        })
    }
}

impl std::str::FromStr for AgentKind {
    type Err = RlError;

    fn from_str(s: &str) -> Result<Self, RlError> {
        match s {
            "ddpg-paper" | "ddpg" => Ok(AgentKind::DdpgPaper),
            "sac" => Ok(AgentKind::Sac),
            "td3" => Ok(AgentKind::Td3),
            other => Err(RlError::Config(format!(
                "agent: must be 'ddpg-paper', 'sac' or 'td3', not '{other}'"
            ))),
        }
    }
}

/// A learner of either kind, as the trainer drives it.
enum Agent {
    Ddpg(Box<Ddpg>),
    Sac(Box<Sac>),
    Td3(Box<Td3>),
}

impl Agent {
    fn new(config: &TrainConfig, obs_dim: usize) -> Result<Self, RlError> {
        Ok(match config.agent {
            AgentKind::DdpgPaper => {
                Agent::Ddpg(Box::new(Ddpg::new(config.ddpg.clone(), config.seed)?))
            }
            AgentKind::Sac => Agent::Sac(Box::new(Sac::new(
                config.sac.clone(),
                obs_dim,
                config.seed,
            )?)),
            AgentKind::Td3 => Agent::Td3(Box::new(Td3::new(
                config.td3.clone(),
                obs_dim,
                config.seed,
            )?)),
        })
    }

    fn load(config: &TrainConfig, obs_dim: usize, dir: &Path) -> Result<Self, RlError> {
        Ok(match config.agent {
            AgentKind::DdpgPaper => Agent::Ddpg(Box::new(Ddpg::load(config.ddpg.clone(), dir)?)),
            AgentKind::Sac => Agent::Sac(Box::new(Sac::load(config.sac.clone(), obs_dim, dir)?)),
            AgentKind::Td3 => Agent::Td3(Box::new(Td3::load(config.td3.clone(), obs_dim, dir)?)),
        })
    }

    fn act(&mut self, env: usize, obs: &[f32]) -> Result<[f32; 12], RlError> {
        match self {
            Agent::Ddpg(a) => a.act_env(env, obs, true),
            Agent::Sac(a) => a.act(obs, true),
            Agent::Td3(a) => a.act(obs, true),
        }
    }

    fn start_episodes(&mut self, n: usize) {
        if let Agent::Ddpg(a) = self {
            a.start_episodes(n);
        }
    }

    fn record(&mut self, t: &Transition<'_>) {
        match self {
            Agent::Ddpg(a) => a.observe(t.obs, t.action, t.reward, t.next_obs, t.terminated),
            Agent::Sac(a) => a.record(t),
            Agent::Td3(a) => a.record(t),
        }
    }

    fn ready(&self) -> bool {
        match self {
            Agent::Ddpg(a) => a.ready(),
            Agent::Sac(a) => a.ready(),
            Agent::Td3(a) => a.ready(),
        }
    }

    fn updates_per_step(&self) -> usize {
        match self {
            Agent::Ddpg(a) => a.config().updates_per_step,
            Agent::Sac(a) => a.config().updates_per_step,
            Agent::Td3(a) => a.config().updates_per_step,
        }
    }

    /// One update: critic loss and, when the actor was updated, its loss.
    fn update(&mut self) -> (f32, Option<f32>) {
        match self {
            Agent::Ddpg(a) => {
                let u = a.update();
                (u.critic_loss, Some(u.actor_loss))
            }
            Agent::Sac(a) => {
                let u = a.update();
                (u.critic_loss, u.actor_loss)
            }
            Agent::Td3(a) => {
                let u = a.update();
                (u.critic_loss, u.actor_loss)
            }
        }
    }

    fn updates(&self) -> u64 {
        match self {
            Agent::Ddpg(a) => a.updates(),
            Agent::Sac(a) => a.updates(),
            Agent::Td3(a) => a.updates(),
        }
    }

    fn save(&self, dir: &Path) -> Result<(), RlError> {
        match self {
            Agent::Ddpg(a) => a.save(dir),
            Agent::Sac(a) => a.save(dir),
            Agent::Td3(a) => a.save(dir),
        }
    }

    /// The actor's tensors and the metadata of its architecture.
    fn actor(&self) -> (NamedTensors, HashMap<String, String>) {
        match self {
            Agent::Ddpg(a) => (a.actor().export(), HashMap::new()),
            Agent::Sac(a) => a.export_actor(),
            Agent::Td3(a) => a.export_actor(),
        }
    }
}

/// The task settings a training run may change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Observation layout: "paper" or "jeyerl".
    pub layout: ObsLayout,
    /// Observation: "paper" (27 elements in `layout`'s order) or
    /// "egocentric" (32, each eye's gaze error in its own frame, angles,
    /// speeds and activations).
    pub observation: ObservationKind,
    /// Reward formula: "paper", "jeyerl" or "precision".
    pub reward: RewardKind,
    /// Parameters of the precision reward (`[task.precision]`).
    pub precision: PrecisionReward,
    /// Steps per episode. Paper: 100.
    pub max_steps: usize,
    /// Half-range of the vertical target offset, m. Paper: 0.16.
    pub dy_range: f64,
    /// Half-range of the horizontal target offset, m. Paper: 0.32.
    pub dz_range: f64,
    /// Muscle paths of the plant: "exact", or "table" / "table:N" (faster,
    /// interpolated from the exact geometry; see `ocular simulate --help`).
    pub paths: String,
    /// Plant integrator: "rk4:4" (the environment's default: with tabulated
    /// paths the fastest within the accuracy limits), or any spec of
    /// `ocular simulate --help`, e.g. "tsit5:1e-4" (the simulator's default).
    pub integrator: String,
    /// When the plant fails (the model's dynamics can run away in a
    /// tumbling globe): "truncate" the episode (default) or stop with an "error".
    pub plant_failure: PlantFailure,
    /// Signal-dependent motor noise: the excitation's SD as a fraction of
    /// the excitation (Harris & Wolpert 1998). Default 0.
    pub motor_noise: f64,
    /// Clinical variants of the model, in order ("weaken:rLR:0.5",
    /// "cn6:right", …; `ocular_sim::variant`). The model given to
    /// [`Trainer::start`] must have them applied (the CLI does).
    pub variants: Vec<String>,
    /// How the target moves: "fixed" (the paper's task), "saccade",
    /// "pursuit" or "vergence".
    pub motion: Motion,
    /// The moving targets' ranges (`[task.movement]`).
    pub movement: MotionConfig,
}

impl Default for TaskConfig {
    fn default() -> Self {
        let f = FixationConfig::default();
        Self {
            layout: f.layout,
            observation: f.observation,
            reward: f.reward,
            precision: f.precision,
            max_steps: f.max_steps,
            dy_range: f.dy_range,
            dz_range: f.dz_range,
            paths: f.paths.to_string(),
            integrator: f.integrator.to_string(),
            plant_failure: f.plant_failure,
            motor_noise: f.motor_noise,
            variants: Vec::new(),
            motion: f.motion,
            movement: f.movement,
        }
    }
}

impl TaskConfig {
    /// The environment configuration.
    pub fn fixation(&self) -> Result<FixationConfig, RlError> {
        let paths: Paths = self
            .paths
            .parse()
            .map_err(|e| RlError::Config(format!("task.paths: {e}")))?;
        let integrator: Integrator = self
            .integrator
            .parse()
            .map_err(|e| RlError::Config(format!("task.integrator: {e}")))?;
        Ok(FixationConfig {
            layout: self.layout,
            observation: self.observation,
            reward: self.reward,
            precision: self.precision,
            max_steps: self.max_steps,
            dy_range: self.dy_range,
            dz_range: self.dz_range,
            paths,
            integrator,
            plant_failure: self.plant_failure,
            motor_noise: self.motor_noise,
            motion: self.motion,
            movement: self.movement.clone(),
            ..FixationConfig::default()
        })
    }
}

/// A training run's whole configuration (TOML: top-level keys, `[task]`, `[ddpg]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Episodes to train. Paper: 10 000.
    pub episodes: usize,
    /// Seed of the networks, replay sampling, noise and targets.
    pub seed: u64,
    /// Full checkpoint every this many episodes (and at the end); a
    /// multiple of `num_envs`.
    pub checkpoint_every: usize,
    /// Environments feeding the learner in lockstep: each runs its own
    /// episode (episodes k, k + 1, … of a round start together), and each
    /// step of the round stores one transition per environment and makes
    /// `ddpg.updates_per_step` updates per transition, so the replay ratio is
    /// the paper's. Paper: 1.
    pub num_envs: usize,
    /// The learner: "ddpg-paper" (the paper's DDPG, `[ddpg]`), "sac"
    /// (`[sac]`) or "td3" (`[td3]`).
    pub agent: AgentKind,
    /// Every this many episodes (0: never), evaluate the deterministic
    /// policy on the paper's 3×3 grid (one episode per cell, no jitter,
    /// statistics after step 20) into `curve.jsonl`. A multiple of `num_envs`.
    pub eval_every: usize,
    /// The task.
    pub task: TaskConfig,
    /// The paper's DDPG.
    pub ddpg: DdpgConfig,
    /// SAC.
    pub sac: SacConfig,
    /// TD3.
    pub td3: Td3Config,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            episodes: 10_000,
            seed: 0,
            checkpoint_every: 100,
            num_envs: 1,
            agent: AgentKind::DdpgPaper,
            eval_every: 0,
            task: TaskConfig::default(),
            ddpg: DdpgConfig::default(),
            sac: SacConfig::default(),
            td3: Td3Config::default(),
        }
    }
}

/// The presets' TOML (`presets/*.toml` in this crate).
const PRESETS: [(AgentKind, &str); 3] = [
    (AgentKind::Sac, include_str!("../presets/sac.toml")),
    (AgentKind::Td3, include_str!("../presets/td3.toml")),
    (
        AgentKind::DdpgPaper,
        include_str!("../presets/ddpg-paper.toml"),
    ),
];

impl TrainConfig {
    /// The preset of a learner (`presets/<agent>.toml`): SAC and TD3 on the
    /// precision task with the egocentric observation, 3 000 episodes and
    /// learning curves; the paper's DDPG on the paper's task, 10 000 episodes.
    pub fn preset(agent: AgentKind) -> Self {
        PRESETS
            .iter()
            .find(|(k, _)| *k == agent)
            .and_then(|(_, text)| Self::from_toml(text).ok())
            .unwrap_or_default()
    }

    /// The configuration a command starts from: the file when given (with
    /// `agent` replacing its learner), else `agent`'s preset, else the
    /// paper's defaults.
    pub fn choose(file: Option<&Path>, agent: Option<AgentKind>) -> Result<Self, RlError> {
        let mut c = match (file, agent) {
            (Some(p), _) => Self::load(p)?,
            (None, Some(k)) => Self::preset(k),
            (None, None) => Self::default(),
        };
        if let Some(k) = agent {
            c.agent = k;
        }
        Ok(c)
    }

    /// Parses TOML; unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, RlError> {
        let c: Self = toml::from_str(text).map_err(|e| RlError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> Result<Self, RlError> {
        let text = std::fs::read_to_string(path).map_err(|source| RlError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| RlError::Config(format!("{}: {e}", path.display())))
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), RlError> {
        if self.checkpoint_every == 0 {
            return Err(RlError::Config("checkpoint_every: must be positive".into()));
        }
        if !(1..=256).contains(&self.num_envs) {
            return Err(RlError::Config("num_envs: must be in 1..=256".into()));
        }
        if !self.checkpoint_every.is_multiple_of(self.num_envs) {
            return Err(RlError::Config(format!(
                "checkpoint_every ({}) must be a multiple of num_envs ({})",
                self.checkpoint_every, self.num_envs
            )));
        }
        if !self.eval_every.is_multiple_of(self.num_envs) {
            return Err(RlError::Config(format!(
                "eval_every ({}) must be a multiple of num_envs ({})",
                self.eval_every, self.num_envs
            )));
        }
        self.task.fixation()?;
        if self.task.max_steps == 0 {
            return Err(RlError::Config("task.max_steps: must be positive".into()));
        }
        match self.agent {
            AgentKind::DdpgPaper => {
                if self.task.observation != ObservationKind::Paper {
                    return Err(RlError::Config(
                        "task.observation: the paper's DDPG takes the paper's observation".into(),
                    ));
                }
                self.ddpg.validate()
            }
            AgentKind::Sac => self.sac.validate(),
            AgentKind::Td3 => self.td3.validate(),
        }
    }
}

/// One line of `log.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Episode index, from 0.
    pub episode: usize,
    /// Cumulative reward of the episode.
    pub reward: f64,
    /// Mean critic loss over the episode's updates (none before the first update).
    pub critic_loss: Option<f64>,
    /// Mean actor loss over the episode's updates.
    pub actor_loss: Option<f64>,
    /// Mean deviation angle of both eyes over the episode's last step, degrees.
    pub final_deviation_deg: f64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Gradient updates so far.
    pub updates: u64,
    /// Environment steps per second in this episode (wall clock, including updates).
    pub steps_per_s: f64,
    /// True when this episode's reward set a new best (a milestone was saved).
    pub milestone: bool,
}

/// One line of `curve.jsonl`: the deterministic policy on the paper's grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Episodes done.
    pub episodes: usize,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Training wall-clock time so far, s (evaluations excluded).
    pub wall_s: f64,
    /// Mean deviation of both eyes over the grid after step 20, degrees.
    pub grid_deg: f64,
    /// The worst cell's mean deviation, degrees.
    pub worst_cell_deg: f64,
    /// Mean deviation after step 20 over [`CURVE_RANDOM_EPISODES`] episodes
    /// with targets from the training distribution (episode k's target
    /// seed `episode_seed(seed + 1, k)`, as phase 1), degrees.
    #[serde(default)]
    pub random_deg: f64,
}

/// Episodes with targets from the training distribution in each point of
/// the learning curve.
pub const CURVE_RANDOM_EPISODES: usize = 9;

/// A saved milestone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Milestone {
    /// Milestone number, from 0.
    pub index: usize,
    /// The episode that set it.
    pub episode: usize,
    /// That episode's cumulative reward.
    pub reward: f64,
    /// File, relative to the run directory.
    pub file: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Progress {
    episodes_done: usize,
    env_steps: u64,
    #[serde(default)]
    wall_s: f64,
    best: Option<f64>,
    milestones: Vec<Milestone>,
}

/// A training run in an output directory.
pub struct Trainer {
    config: TrainConfig,
    dir: PathBuf,
    model: Arc<Model>,
    envs: Vec<EyeEnv>,
    agent: Agent,
    progress: Progress,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("dir", &self.dir)
            .field("episodes_done", &self.progress.episodes_done)
            .finish_non_exhaustive()
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RlError + '_ {
    move |source| RlError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The seed of episode `k`'s target (SplitMix64 of the run seed and `k`).
pub fn episode_seed(seed: u64, k: usize) -> u64 {
    let mut z = seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Metadata written into an actor file.
pub fn actor_metadata(layout: ObsLayout, extra: &[(&str, String)]) -> HashMap<String, String> {
    let mut m = HashMap::new();
    m.insert("format".into(), "ocular-actor".into());
    m.insert("layout".into(), layout.to_string());
    for (k, v) in extra {
        m.insert((*k).into(), v.clone());
    }
    m
}

impl Trainer {
    /// Starts a new run in `dir` (created; it must not hold a run already).
    pub fn start(config: TrainConfig, model: Arc<Model>, dir: &Path) -> Result<Self, RlError> {
        config.validate()?;
        crate::check_muscles(&model)?;
        if dir.join("checkpoint").exists() || dir.join("log.jsonl").exists() {
            return Err(RlError::Config(format!(
                "{} already holds a training run; use --resume or another --out",
                dir.display()
            )));
        }
        std::fs::create_dir_all(dir.join("milestones")).map_err(io(dir))?;
        store::write_atomic(&dir.join("config.toml"), config.to_toml().as_bytes())?;
        std::fs::write(dir.join("log.jsonl"), b"").map_err(io(dir))?;
        let envs = make_envs(&model, &config)?;
        let agent = Agent::new(&config, obs_dim(&envs))?;
        Ok(Self {
            config,
            dir: dir.to_path_buf(),
            model,
            envs,
            agent,
            progress: Progress {
                episodes_done: 0,
                env_steps: 0,
                wall_s: 0.0,
                best: None,
                milestones: Vec::new(),
            },
        })
    }

    /// Continues the run in `dir` from its last checkpoint; `episodes`, when
    /// given, replaces the configured total.
    pub fn resume(model: Arc<Model>, dir: &Path, episodes: Option<usize>) -> Result<Self, RlError> {
        let mut config = TrainConfig::load(&dir.join("config.toml"))?;
        if let Some(n) = episodes {
            config.episodes = n;
        }
        let ck = checkpoint_dir(dir).ok_or_else(|| {
            RlError::Config(format!(
                "{} has no checkpoint to resume from",
                dir.display()
            ))
        })?;
        let text = std::fs::read_to_string(ck.join("progress.json")).map_err(io(&ck))?;
        let progress: Progress =
            serde_json::from_str(&text).map_err(|e| RlError::Format(e.to_string()))?;
        let envs = make_envs(&model, &config)?;
        let agent = Agent::load(&config, obs_dim(&envs), &ck)?;
        // The log, the curve and the milestones go back to the checkpoint,
        // so the resumed run writes what an uninterrupted one would have.
        let log_path = dir.join("log.jsonl");
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        let kept: String = log
            .lines()
            .take(progress.episodes_done)
            .map(|l| format!("{l}\n"))
            .collect();
        store::write_atomic(&log_path, kept.as_bytes())?;
        let curve_path = dir.join("curve.jsonl");
        if let Ok(curve) = std::fs::read_to_string(&curve_path) {
            let kept: String = curve
                .lines()
                .filter(|l| {
                    serde_json::from_str::<CurvePoint>(l)
                        .is_ok_and(|p| p.episodes <= progress.episodes_done)
                })
                .map(|l| format!("{l}\n"))
                .collect();
            store::write_atomic(&curve_path, kept.as_bytes())?;
        }
        let t = Self {
            config,
            dir: dir.to_path_buf(),
            model,
            envs,
            agent,
            progress,
        };
        t.write_milestones()?;
        store::write_atomic(&dir.join("config.toml"), t.config.to_toml().as_bytes())?;
        Ok(t)
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Gradient updates so far.
    pub fn updates(&self) -> u64 {
        self.agent.updates()
    }

    /// Training wall-clock time so far, s (evaluations excluded; across resumes).
    pub fn wall_s(&self) -> f64 {
        self.progress.wall_s
    }

    /// The current actor as a deterministic policy.
    pub fn policy(&self) -> Result<Policy, RlError> {
        let (tensors, meta) = self.actor_file_meta(&[]);
        Policy::from_tensors(&tensors, &meta, &self.dir.display().to_string())
    }

    /// The actor's tensors and an actor file's metadata (with `extra`).
    fn actor_file_meta(&self, extra: &[(&str, String)]) -> (NamedTensors, HashMap<String, String>) {
        let (tensors, arch) = self.agent.actor();
        let mut meta = actor_metadata(self.config.task.layout, extra);
        meta.insert(
            "observation".into(),
            self.config.task.observation.to_string(),
        );
        meta.extend(arch);
        (tensors, meta)
    }

    /// Episodes done.
    pub fn episodes_done(&self) -> usize {
        self.progress.episodes_done
    }

    /// Milestones so far.
    pub fn milestones(&self) -> &[Milestone] {
        &self.progress.milestones
    }

    /// True when the configured episodes are done.
    pub fn finished(&self) -> bool {
        self.progress.episodes_done >= self.config.episodes
    }

    /// Runs the next round: `num_envs` episodes in lockstep (fewer if the
    /// run has fewer left; one with the paper's settings) — acting, storing,
    /// `updates_per_step` updates per stored transition once the buffer holds
    /// a batch — then logs them in episode order, saves a milestone for each
    /// that beats the best so far, and a checkpoint when due.
    pub fn run_round(&mut self) -> Result<Vec<EpisodeLog>, RlError> {
        let k0 = self.progress.episodes_done;
        let n = self
            .config
            .num_envs
            .min(self.config.episodes.saturating_sub(k0))
            .max(1);
        let t0 = Instant::now();
        let mut obs = Vec::with_capacity(n);
        for (i, env) in self.envs.iter_mut().take(n).enumerate() {
            let (o, _) = env
                .reset(Some(episode_seed(self.config.seed, k0 + i)), None)
                .map_err(|e| RlError::Config(format!("reset: {e}")))?;
            obs.push(o);
        }
        self.agent.start_episodes(n);
        let mut total = vec![0.0; n];
        let mut dev: Vec<Option<f64>> = vec![None; n];
        let (mut closs, mut aloss, mut nupd, mut nact, mut steps) = (0.0, 0.0, 0u64, 0u64, 0u64);
        while dev.iter().any(Option::is_none) {
            let mut stored = 0;
            for i in 0..n {
                if dev[i].is_some() {
                    continue;
                }
                let a = self.agent.act(i, &obs[i])?;
                let s = self.envs[i]
                    .step(&a)
                    .map_err(|e| RlError::Config(format!("step: {e}")))?;
                total[i] += s.reward;
                steps += 1;
                stored += 1;
                self.agent.record(&Transition {
                    env: i,
                    obs: &obs[i],
                    action: &a,
                    reward: s.reward as f32,
                    next_obs: &s.obs,
                    terminated: s.terminated,
                    truncated: s.truncated,
                });
                if s.terminated || s.truncated {
                    dev[i] = Some(0.5 * (s.info.deviation_deg[0] + s.info.deviation_deg[1]));
                }
                obs[i] = s.obs;
            }
            if self.agent.ready() {
                for _ in 0..self.agent.updates_per_step() * stored {
                    let (c, a) = self.agent.update();
                    closs += f64::from(c);
                    nupd += 1;
                    if let Some(a) = a {
                        aloss += f64::from(a);
                        nact += 1;
                    }
                }
            }
        }
        let elapsed = t0.elapsed().as_secs_f64();
        self.progress.wall_s += elapsed;
        let rate = steps as f64 / elapsed.max(1e-9);
        let mean = |x: f64, n: u64| (n > 0).then(|| x / n as f64);
        let mut logs = Vec::with_capacity(n);
        let path = self.dir.join("log.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        for (i, (&total, dev)) in total.iter().zip(&dev).enumerate() {
            let k = k0 + i;
            self.progress.episodes_done += 1;
            let milestone = self.progress.best.is_none_or(|b| total > b);
            if milestone {
                self.progress.best = Some(total);
                let index = self.progress.milestones.len();
                let file = format!("milestones/{index:03}.safetensors");
                let (tensors, meta) = self
                    .actor_file_meta(&[("episode", k.to_string()), ("reward", total.to_string())]);
                store::write(&self.dir.join(&file), &tensors, Some(meta))?;
                self.progress.milestones.push(Milestone {
                    index,
                    episode: k,
                    reward: total,
                    file,
                });
                self.write_milestones()?;
            }
            let log = EpisodeLog {
                episode: k,
                reward: total,
                critic_loss: mean(closs, nupd),
                actor_loss: mean(aloss, nact),
                final_deviation_deg: dev.unwrap_or(f64::NAN),
                env_steps: self.progress.env_steps + (i as u64 + 1) * steps / n as u64,
                updates: self.agent.updates(),
                steps_per_s: rate,
                milestone,
            };
            let line = serde_json::to_string(&log).map_err(|e| RlError::Format(e.to_string()))?;
            writeln!(f, "{line}").map_err(io(&path))?;
            logs.push(log);
        }
        self.progress.env_steps += steps;
        if self.config.eval_every > 0
            && self
                .progress
                .episodes_done
                .is_multiple_of(self.config.eval_every)
        {
            self.evaluate()?;
        }
        if self
            .progress
            .episodes_done
            .is_multiple_of(self.config.checkpoint_every)
            || self.finished()
        {
            self.checkpoint()?;
        }
        Ok(logs)
    }

    /// Evaluates the current policy on the grid and appends the point to
    /// `curve.jsonl`.
    pub fn evaluate(&self) -> Result<CurvePoint, RlError> {
        let policy = self.policy()?;
        let cells = grid(
            &self.model,
            &policy,
            1,
            Jitter::NONE,
            self.config.task.max_steps,
            self.config.seed,
        )?;
        let table = grid_table(&cells, 20);
        let random = random_returns(
            &self.model,
            &policy,
            CURVE_RANDOM_EPISODES,
            self.config.task.max_steps,
            self.config.seed.wrapping_add(1),
        )?;
        let point = CurvePoint {
            random_deg: cell_stats(f64::NAN, f64::NAN, &random, 20).dev_deg,
            episodes: self.progress.episodes_done,
            env_steps: self.progress.env_steps,
            wall_s: self.progress.wall_s,
            grid_deg: table.overall.dev_deg,
            worst_cell_deg: table
                .cells
                .iter()
                .map(|c| c.dev_deg)
                .fold(f64::NEG_INFINITY, f64::max),
        };
        let path = self.dir.join("curve.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        let line = serde_json::to_string(&point).map_err(|e| RlError::Format(e.to_string()))?;
        writeln!(f, "{line}").map_err(io(&path))?;
        Ok(point)
    }

    fn write_milestones(&self) -> Result<(), RlError> {
        let text = serde_json::to_string_pretty(&self.progress.milestones)
            .map_err(|e| RlError::Format(e.to_string()))?;
        store::write_atomic(&self.dir.join("milestones.json"), text.as_bytes())
    }

    /// Writes a full checkpoint and the latest actor. The checkpoint goes to
    /// `checkpoint.new/` first and replaces `checkpoint/` by renames, so a
    /// kill at any moment leaves one complete checkpoint.
    pub fn checkpoint(&self) -> Result<(), RlError> {
        let new = self.dir.join("checkpoint.new");
        let cur = self.dir.join("checkpoint");
        let old = self.dir.join("checkpoint.old");
        if new.exists() {
            std::fs::remove_dir_all(&new).map_err(io(&new))?;
        }
        self.agent.save(&new)?;
        let text =
            serde_json::to_string(&self.progress).map_err(|e| RlError::Format(e.to_string()))?;
        store::write_atomic(&new.join("progress.json"), text.as_bytes())?;
        if cur.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old).map_err(io(&old))?;
            }
            std::fs::rename(&cur, &old).map_err(io(&cur))?;
        }
        std::fs::rename(&new, &cur).map_err(io(&new))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        let (tensors, meta) =
            self.actor_file_meta(&[("episode", self.progress.episodes_done.to_string())]);
        store::write(&self.dir.join("actor.safetensors"), &tensors, Some(meta))
    }
}

fn make_envs(model: &Arc<Model>, config: &TrainConfig) -> Result<Vec<EyeEnv>, RlError> {
    crate::check_muscles(model)?;
    let fixation = config.task.fixation()?;
    (0..config.num_envs)
        .map(|_| {
            EyeEnv::new(model.clone(), fixation.clone())
                .map_err(|e| RlError::Config(format!("task: {e}")))
        })
        .collect()
}

fn obs_dim(envs: &[EyeEnv]) -> usize {
    envs.first()
        .map_or(crate::nets::OBS_DIM, |e| e.observation_space().low.len())
}

fn checkpoint_dir(dir: &Path) -> Option<PathBuf> {
    ["checkpoint", "checkpoint.old"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.join("progress.json").exists())
}
