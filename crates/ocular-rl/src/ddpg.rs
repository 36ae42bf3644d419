//! DDPG as the paper ran it: deterministic actor, Q critic, target networks
//! with soft updates, uniform replay, separate Adam optimisers.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::actor::{actor_layers, ActorNet, ActorTape};
use crate::kernels::amx::PackedWeight;
use crate::mlp::{grads_for, Adam, LayerSpec, Mlp, Params, Precision, Tape};
use crate::nets::{Actor, Critic, Init, NamedTensors, ACT_DIM, CRITIC_HIDDEN, OBS_DIM};
use crate::replay::{Batch, Replay};
use crate::{store, RlError};

/// Exploration noise added to the actor's excitations while training
/// (the result is clipped to [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Noise {
    /// No noise: the paper's code.
    None,
    /// Independent N(0, σ²) per excitation and step.
    Gaussian {
        /// Standard deviation (excitation units).
        sigma: f32,
    },
    /// Ornstein–Uhlenbeck: x ← x + θ(μ − x)·dt + σ·√dt·N(0, 1), per excitation.
    OrnsteinUhlenbeck {
        /// Mean reversion rate, 1/s.
        theta: f32,
        /// Volatility, 1/√s.
        sigma: f32,
        /// Long-run mean.
        mu: f32,
        /// Time step, s (the control step).
        dt: f32,
    },
}

impl Noise {
    /// Where an episode's Ornstein–Uhlenbeck state starts (its mean; 0 for
    /// the other kinds, which do not read it).
    fn ou_start(&self) -> f32 {
        match *self {
            Noise::OrnsteinUhlenbeck { mu, .. } => mu,
            _ => 0.0,
        }
    }
}

/// How the TD target treats the end of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Bootstrap {
    /// y = r + γ(1 − terminated)·Q′: `terminated` stops bootstrapping, a time
    /// limit (`truncated`) does not, since the state could go on.
    MaskTerminated,
    /// y = r + γ·Q′ always: the paper's code.
    Unmasked,
}

/// Every DDPG hyperparameter, with the paper's values as defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgConfig {
    /// Discount γ. Paper: 0.99.
    pub gamma: f32,
    /// Soft-update rate τ of the target networks. Paper: 0.01.
    pub tau: f32,
    /// Replay capacity, transitions. Paper: 10⁶.
    pub replay_capacity: usize,
    /// Minibatch size. Paper: 64.
    pub batch_size: usize,
    /// Actor Adam learning rate. Paper: 10⁻³.
    pub actor_lr: f64,
    /// Critic Adam learning rate. Paper: 10⁻³.
    pub critic_lr: f64,
    /// Adam β₁, β₂ and ε (PyTorch's defaults 0.9, 0.999, 10⁻⁸).
    pub adam_betas: [f32; 2],
    /// Adam ε.
    pub adam_eps: f32,
    /// Gradient updates per environment step once the buffer holds a batch. Paper: 1.
    pub updates_per_step: usize,
    /// Exploration noise. Paper's code: none.
    pub noise: Noise,
    /// TD-target treatment of episode ends.
    pub bootstrap: Bootstrap,
    /// Threads for the critic's matrix products. The numbers do not depend
    /// on it (the kernels split outputs, not sums); 2 uses both cores of a
    /// 2-core machine, since the environment step is ~2 % of a training step.
    pub threads: usize,
    /// Number format of the critic's matrix products: `f32` (default, as
    /// the paper's PyTorch) or `bf16` (AMX tiles, f32 sums and state; about
    /// twice the learner's speed where the CPU has AMX-BF16, other numbers).
    pub precision: Precision,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            tau: 0.01,
            replay_capacity: 1_000_000,
            batch_size: 64,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            adam_betas: [0.9, 0.999],
            adam_eps: 1e-8,
            updates_per_step: 1,
            noise: Noise::None,
            bootstrap: Bootstrap::MaskTerminated,
            threads: 2,
            precision: Precision::F32,
        }
    }
}

impl DdpgConfig {
    /// Checks ranges; the message names the field.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |f: &str, why: &str| Err(RlError::Config(format!("ddpg.{f}: {why}")));
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must be in (0, 1]");
        }
        if !(1..=256).contains(&self.threads) {
            return bad("threads", "must be in 1..=256");
        }
        self.precision
            .check()
            .map_err(|e| RlError::Config(format!("ddpg.precision: {e}")))?;
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive");
        }
        if self.replay_capacity < self.batch_size {
            return bad("replay_capacity", "must hold at least one batch");
        }
        if !(self.actor_lr > 0.0 && self.actor_lr.is_finite()) {
            return bad("actor_lr", "must be positive");
        }
        if !(self.critic_lr > 0.0 && self.critic_lr.is_finite()) {
            return bad("critic_lr", "must be positive");
        }
        if self.adam_betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return bad("adam_betas", "must be in [0, 1)");
        }
        if self.adam_eps.is_nan() || self.adam_eps <= 0.0 {
            return bad("adam_eps", "must be positive");
        }
        match self.noise {
            Noise::None => {}
            Noise::Gaussian { sigma } if sigma >= 0.0 && sigma.is_finite() => {}
            Noise::OrnsteinUhlenbeck {
                theta,
                sigma,
                mu,
                dt,
            } if theta >= 0.0
                && sigma >= 0.0
                && mu.is_finite()
                && dt > 0.0
                && sigma.is_finite() => {}
            _ => {
                return bad(
                    "noise",
                    "parameters must be finite and non-negative (dt > 0)",
                )
            }
        }
        Ok(())
    }

    fn adam(&self, layers: &[LayerSpec]) -> Adam {
        let mut a = Adam::new(layers, self.adam_betas, self.adam_eps);
        a.set_threads(self.threads);
        a
    }
}

/// Losses of one gradient update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Critic mean-squared TD error.
    pub critic_loss: f32,
    /// Actor loss, −mean Q(s, μ(s)).
    pub actor_loss: f32,
}

/// The network device: burn's Flex CPU backend with autodiff.
pub fn device() -> Device {
    Device::flex().autodiff()
}

const ACTOR_ID: u64 = 0;
const CRITIC_ID: u64 = 1000;

/// Layer widths of the critic: (27 + 12) → 1024 → 512 → 300 → 1.
pub const CRITIC_SIZES: [usize; 5] = [
    OBS_DIM + ACT_DIM,
    CRITIC_HIDDEN[0],
    CRITIC_HIDDEN[1],
    CRITIC_HIDDEN[2],
    1,
];

/// A DDPG learner: networks, targets, optimisers, replay and its random stream.
///
/// The networks run on ocular's own passes ([`crate::mlp`], [`crate::actor`]);
/// burn's modules ([`crate::nets`]) draw the initial weights and are the
/// reference the tests check those passes against.
pub struct Ddpg {
    config: DdpgConfig,
    actor: ActorNet,
    critic: Mlp,
    actor_target: ActorNet,
    critic_target: Mlp,
    actor_opt: Adam,
    critic_opt: Adam,
    scratch: Scratch,
    /// Workers for multi-threaded matrix products (flush-to-zero set in each).
    pool: Option<Arc<rayon::ThreadPool>>,
    replay: Replay,
    rng: ChaCha8Rng,
    /// One Ornstein–Uhlenbeck state per environment.
    ou: Vec<[f32; ACT_DIM]>,
    batch: Batch,
    updates: u64,
    profile: UpdateProfile,
}

/// Wall time spent in each phase of [`Ddpg::update`] so far, s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateProfile {
    /// Sampling the batch, the TD target (target networks at s′) and the
    /// critic's and actor's forward passes at s (side by side on two threads).
    pub forward: f64,
    /// Critic loss and backward pass (parameter gradients).
    pub critic_backward: f64,
    /// Critic Adam step with the target critic's soft update.
    pub critic_adam: f64,
    /// Updated critic forward at the actor's actions and back to ∂Q/∂a.
    pub actor_through_critic: f64,
    /// Actor backward pass, Adam step and the target actor's soft update.
    pub actor_backward: f64,
}

impl UpdateProfile {
    /// Every phase, by name, in update order.
    pub fn phases(&self) -> [(&'static str, f64); 5] {
        [
            ("forward", self.forward),
            ("critic_backward", self.critic_backward),
            ("critic_adam", self.critic_adam),
            ("actor_through_critic", self.actor_through_critic),
            ("actor_backward", self.actor_backward),
        ]
    }

    /// Per-phase differences `self − earlier`, divided by `n`.
    pub fn since(&self, earlier: &UpdateProfile, n: f64) -> UpdateProfile {
        let d = |a: f64, b: f64| (a - b) / n;
        UpdateProfile {
            forward: d(self.forward, earlier.forward),
            critic_backward: d(self.critic_backward, earlier.critic_backward),
            critic_adam: d(self.critic_adam, earlier.critic_adam),
            actor_through_critic: d(self.actor_through_critic, earlier.actor_through_critic),
            actor_backward: d(self.actor_backward, earlier.actor_backward),
        }
    }
}

impl std::fmt::Debug for Ddpg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ddpg")
            .field("config", &self.config)
            .field("replay", &self.replay.len())
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

/// Reused buffers of the update.
#[derive(Debug, Clone)]
struct Scratch {
    tape: Tape,
    target_tape: Tape,
    actor_tape: ActorTape,
    target_actor_tape: ActorTape,
    act_tape: ActorTape,
    grads: Params,
    actor_grads: Params,
    y: Vec<f32>,
    dq: Vec<f32>,
    /// At bf16: the critic's weights packed for W·X and Wᵀ·δ, and the target
    /// critic's for W·X; `packed` says they match the networks (set after
    /// each change the update makes, cleared with a new scratch).
    packed_critic: Vec<PackedWeight>,
    packed_target: Vec<PackedWeight>,
    packed: bool,
}

impl Scratch {
    // Each update sets the critic tapes' thread counts for its phases.
    fn new() -> Self {
        // The actor's products (at most 64 × 256 × 64) are too small to
        // split: on two threads its backward pass took twice as long.
        Self {
            tape: Tape::default(),
            target_tape: Tape::default(),
            actor_tape: ActorTape::default(),
            target_actor_tape: ActorTape::default(),
            act_tape: ActorTape::default(),
            grads: grads_for(&CRITIC_SIZES),
            actor_grads: Params::zeros(&actor_layers()),
            y: Vec::new(),
            dq: Vec::new(),
            packed_critic: Vec::new(),
            packed_target: Vec::new(),
            packed: false,
        }
    }
}

fn tensor2(v: &[f32], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), device)
}

impl Ddpg {
    /// A new learner; networks initialised from `seed`.
    pub fn new(config: DdpgConfig, seed: u64) -> Result<Self, RlError> {
        config.validate()?;
        let device = device().inner();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Drawn through burn's layers: PyTorch's default initialisation from
        // ocular's seeded stream.
        let actor = Actor::new(&mut Init::new(&mut rng, ACTOR_ID, &device));
        let actor = ActorNet::import(&actor.export())?;
        let critic = Critic::new(&mut Init::new(&mut rng, CRITIC_ID, &device));
        let critic = Mlp::import(&CRITIC_SIZES, &critic.export())?;
        Ok(Self {
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            actor_opt: config.adam(actor.layers()),
            critic_opt: config.adam(critic.layers()),
            actor,
            critic,
            scratch: Scratch::new(),
            pool: crate::offpolicy::pool(config.threads, "ddpg")?,
            replay: Replay::new(config.replay_capacity),
            rng,
            ou: vec![[config.noise.ou_start(); ACT_DIM]],
            batch: Batch::default(),
            updates: 0,
            profile: UpdateProfile::default(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    /// The online actor.
    pub fn actor(&self) -> &ActorNet {
        &self.actor
    }

    /// The replay buffer.
    pub fn replay(&self) -> &Replay {
        &self.replay
    }

    /// Gradient updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Where update time went (since creation or load).
    pub fn profile(&self) -> UpdateProfile {
        self.profile
    }

    /// Excitations for one observation; with `explore`, plus the configured
    /// noise, clipped to [0, 1].
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<[f32; ACT_DIM], RlError> {
        self.act_env(0, obs, explore)
    }

    /// [`Ddpg::act`] for environment `env` of those started by
    /// [`Ddpg::start_episodes`] (each has its own OU process; Gaussian draws
    /// come from the one stream in call order).
    pub fn act_env(
        &mut self,
        env: usize,
        obs: &[f32],
        explore: bool,
    ) -> Result<[f32; ACT_DIM], RlError> {
        if env >= self.ou.len() {
            return Err(RlError::Config(format!(
                "environment {env} not started ({} running)",
                self.ou.len()
            )));
        }
        if obs.len() != OBS_DIM || obs.iter().any(|v| !v.is_finite()) {
            return Err(RlError::Observation);
        }
        let tape = &mut self.scratch.act_tape;
        self.actor.forward(obs, tape);
        let mut a = [0.0; ACT_DIM];
        a.copy_from_slice(tape.actions());
        if explore {
            match self.config.noise {
                Noise::None => {}
                Noise::Gaussian { sigma } => {
                    for x in &mut a {
                        *x += sigma * sample_normal(&mut self.rng);
                    }
                }
                Noise::OrnsteinUhlenbeck {
                    theta,
                    sigma,
                    mu,
                    dt,
                } => {
                    for (x, n) in a.iter_mut().zip(&mut self.ou[env]) {
                        *n += theta * (mu - *n) * dt
                            + sigma * dt.sqrt() * sample_normal(&mut self.rng);
                        *x += *n;
                    }
                }
            }
            a.iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
        }
        Ok(a)
    }

    /// Resets per-episode exploration state (the OU process).
    pub fn start_episode(&mut self) {
        self.start_episodes(1);
    }

    /// Resets exploration state for `n` environments starting episodes
    /// together (one OU process each).
    pub fn start_episodes(&mut self, n: usize) {
        self.ou = vec![[self.config.noise.ou_start(); ACT_DIM]; n.max(1)];
    }

    /// Stores a transition; `terminated` masks bootstrapping unless the
    /// config says [`Bootstrap::Unmasked`].
    pub fn observe(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) {
        let done = terminated && self.config.bootstrap == Bootstrap::MaskTerminated;
        self.replay.push(obs, action, reward, next_obs, done);
    }

    /// True once the buffer holds a batch.
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.config.batch_size
    }

    /// One gradient update of critic then actor, and the soft target updates.
    pub fn update(&mut self) -> UpdateStats {
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.update_here()),
            None => self.update_here(),
        }
    }

    /// The update as the algorithm reads: a batch; the TD target and the
    /// online passes; the critic's gradient and Adam step (with its target's
    /// soft update); the actor's gradient through the updated critic and its
    /// Adam step (with its target's). Each phase is timed into the profile.
    fn update_here(&mut self) -> UpdateStats {
        let mut lap = Lap::start();
        self.sample_batch();
        self.forward_passes();
        self.profile.forward += lap.next();
        let critic_loss = self.critic_backward();
        self.profile.critic_backward += lap.next();
        self.critic_adam();
        self.profile.critic_adam += lap.next();
        let actor_loss = self.actor_through_critic();
        self.profile.actor_through_critic += lap.next();
        self.actor_backward_and_adam();
        self.profile.actor_backward += lap.next();
        self.updates += 1;
        UpdateStats {
            critic_loss,
            actor_loss,
        }
    }

    /// Draws the batch; at bf16, packs the critics' weights the first time.
    fn sample_batch(&mut self) {
        self.replay
            .sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        let sc = &mut self.scratch;
        if self.config.precision == Precision::Bf16 && !sc.packed {
            self.critic.pack(&mut sc.packed_critic, true);
            self.critic_target.pack(&mut sc.packed_target, false);
            sc.packed = true;
        }
    }

    /// The TD target y = r + γ(1 − done)·Q′(s′, μ′(s′)), and the online
    /// Q(s, a) and μ(s). They need nothing from each other: on two threads
    /// they run side by side, each whole on one core.
    fn forward_passes(&mut self) {
        let b = &self.batch;
        let n = b.reward.len();
        let gamma = self.config.gamma;
        let precision = self.config.precision;
        let bf16 = precision == Precision::Bf16;
        let sc = &mut self.scratch;
        let (packed_critic, packed_target) = if bf16 {
            (Some(&sc.packed_critic[..]), Some(&sc.packed_target[..]))
        } else {
            (None, None)
        };
        let (actor_target, critic_target) = (&self.actor_target, &self.critic_target);
        let (target_tape, target_actor_tape, y) =
            (&mut sc.target_tape, &mut sc.target_actor_tape, &mut sc.y);
        let td_target = || {
            actor_target.forward(&b.next_obs, target_actor_tape);
            target_tape.prepare(critic_target, n);
            target_tape.set_threads(1);
            target_tape.set_precision(precision);
            target_tape.set_input(0, OBS_DIM, &b.next_obs);
            target_tape.set_input_features(OBS_DIM, target_actor_tape.actions());
            critic_target.forward_packed(target_tape, packed_target);
            y.clear();
            y.extend(
                (0..n).map(|k| b.reward[k] + (1.0 - b.done[k]) * (target_tape.output()[k] * gamma)),
            );
        };
        let (actor, critic) = (&self.actor, &self.critic);
        let (tape, actor_tape) = (&mut sc.tape, &mut sc.actor_tape);
        let online = || {
            tape.prepare(critic, n);
            tape.set_threads(1);
            tape.set_precision(precision);
            tape.set_input(0, OBS_DIM, &b.obs);
            tape.set_input(OBS_DIM, ACT_DIM, &b.action);
            critic.forward_packed(tape, packed_critic);
            // The actor is not changed by the critic's step: its forward
            // pass for its own update can run now.
            actor.forward(&b.obs, actor_tape);
        };
        if self.config.threads > 1 {
            rayon::join(td_target, online);
        } else {
            let (mut td_target, mut online) = (td_target, online);
            td_target();
            online();
        }
        sc.tape.set_threads(self.config.threads);
    }

    /// The critic's loss, the mean squared TD error, and its gradient
    /// (∂/∂Q = 2(Q − y)/n) into the scratch gradients.
    fn critic_backward(&mut self) -> f32 {
        let sc = &mut self.scratch;
        let n = self.batch.reward.len();
        let mut sq = 0.0f32;
        sc.dq.clear();
        for (&q, &y) in sc.tape.output().iter().zip(&sc.y) {
            let e = q - y;
            sq += e * e;
            sc.dq.push(2.0 * e / n as f32);
        }
        let packed_critic =
            (self.config.precision == Precision::Bf16).then_some(&sc.packed_critic[..]);
        self.critic.backward_packed(
            &mut sc.tape,
            &sc.dq,
            Some(&mut sc.grads),
            None,
            packed_critic,
        );
        sq / n as f32
    }

    /// The critic's Adam step. The target critic is not read again in this
    /// update, so its soft update rides on the Adam pass (and at bf16 the
    /// same pass packs the new weights).
    fn critic_adam(&mut self) {
        let sc = &mut self.scratch;
        let tau = self.config.tau;
        if self.config.precision == Precision::Bf16 {
            self.critic_opt.apply_blend_and_pack(
                &mut self.critic.params,
                &sc.grads,
                self.config.critic_lr,
                &mut self.critic_target.params,
                tau,
                &mut sc.packed_critic,
                &mut sc.packed_target,
            );
            // With the weights packed, the actor's products through the
            // critic take less time than splitting them over threads costs.
            sc.tape.set_threads(1);
        } else {
            self.critic_opt.apply_and_blend(
                &mut self.critic.params,
                &sc.grads,
                self.config.critic_lr,
                &mut self.critic_target.params,
                tau,
            );
        }
    }

    /// The actor's loss, −mean Q(s, μ(s)) through the updated critic, and
    /// its gradient with respect to the actions (the critic is a constant
    /// here: only ∂Q/∂a flows back).
    fn actor_through_critic(&mut self) -> f32 {
        let n = self.batch.reward.len();
        let sc = &mut self.scratch;
        let packed_critic =
            (self.config.precision == Precision::Bf16).then_some(&sc.packed_critic[..]);
        sc.tape.set_input_features(OBS_DIM, sc.actor_tape.actions());
        self.critic.forward_packed(&mut sc.tape, packed_critic);
        let actor_loss = -sc.tape.output().iter().sum::<f32>() / n as f32;
        sc.dq.clear();
        sc.dq.resize(n, -1.0 / n as f32);
        self.critic.backward_packed(
            &mut sc.tape,
            &sc.dq,
            None,
            Some(OBS_DIM..OBS_DIM + ACT_DIM),
            packed_critic,
        );
        actor_loss
    }

    /// The actor's gradient from ∂Q/∂a, its Adam step and its target's soft
    /// update in the same pass.
    fn actor_backward_and_adam(&mut self) {
        let sc = &mut self.scratch;
        self.actor.backward(
            &mut sc.actor_tape,
            sc.tape.input_grad_features(OBS_DIM..OBS_DIM + ACT_DIM),
            &mut sc.actor_grads,
        );
        self.actor_opt.apply_and_blend(
            &mut self.actor.params,
            &sc.actor_grads,
            self.config.actor_lr,
            &mut self.actor_target.params,
            self.config.tau,
        );
    }

    /// Saves everything needed to continue exactly: the four networks,
    /// both optimisers' state, the replay buffer and the random stream.
    pub fn save(&self, dir: &Path) -> Result<(), RlError> {
        std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        let mut nets = NamedTensors::new();
        for (p, t) in [
            ("actor.", self.actor.export()),
            ("actor_target.", self.actor_target.export()),
            ("critic.", self.critic.export()),
            ("critic_target.", self.critic_target.export()),
        ] {
            nets.extend(t.into_iter().map(|(k, v)| (format!("{p}{k}"), v)));
        }
        store::write(&dir.join("networks.safetensors"), &nets, None)?;
        let (replay, pos) = self.replay.export();
        let mut meta = HashMap::new();
        meta.insert("pos".to_string(), pos.to_string());
        meta.insert("seed_state".to_string(), rng_state(&self.rng));
        meta.insert("updates".to_string(), self.updates.to_string());
        meta.insert(
            "ou".to_string(),
            serde_json::to_string(&self.ou.concat()).unwrap_or_default(),
        );
        store::write(&dir.join("replay.safetensors"), &replay, Some(meta))?;
        for (name, opt) in [
            ("actor_adam.safetensors", &self.actor_opt),
            ("critic_adam.safetensors", &self.critic_opt),
        ] {
            let (moments, step) = opt.export();
            let meta = HashMap::from([("step".to_string(), step.to_string())]);
            store::write(&dir.join(name), &moments, Some(meta))?;
        }
        Ok(())
    }

    /// Restores a learner saved by [`Ddpg::save`] with the same config.
    pub fn load(config: DdpgConfig, dir: &Path) -> Result<Self, RlError> {
        config.validate()?;
        let (nets, _) = store::read(&dir.join("networks.safetensors"))?;
        let part = |p: &str| -> NamedTensors {
            nets.iter()
                .filter_map(|(k, v)| k.strip_prefix(p).map(|k| (k.to_string(), v.clone())))
                .collect()
        };
        let actor = ActorNet::import(&part("actor."))?;
        let critic = Mlp::import(&CRITIC_SIZES, &part("critic."))?;
        let actor_target = ActorNet::import(&part("actor_target."))?;
        let critic_target = Mlp::import(&CRITIC_SIZES, &part("critic_target."))?;
        let (replay, meta) = store::read(&dir.join("replay.safetensors"))?;
        let get = |k: &str| -> Result<&String, RlError> {
            meta.get(k)
                .ok_or_else(|| RlError::Format(format!("replay metadata lacks {k}")))
        };
        let num = |k: &str| -> Result<u64, RlError> {
            get(k)?
                .parse()
                .map_err(|_| RlError::Format(format!("replay metadata {k}")))
        };
        let replay = Replay::import(&replay, num("pos")? as usize, config.replay_capacity)?;
        let rng = rng_from_state(get("seed_state")?)?;
        let ou_v: Vec<f32> = serde_json::from_str(get("ou")?)
            .map_err(|_| RlError::Format("replay metadata ou".into()))?;
        if ou_v.is_empty() || !ou_v.len().is_multiple_of(ACT_DIM) {
            return Err(RlError::Format("replay metadata ou".into()));
        }
        let ou: Vec<[f32; ACT_DIM]> = ou_v
            .chunks_exact(ACT_DIM)
            .map(|c| std::array::from_fn(|i| c[i]))
            .collect();
        let adam = |name: &str, layers: &[LayerSpec]| -> Result<Adam, RlError> {
            let (moments, meta) = store::read(&dir.join(name))?;
            let step = meta
                .get("step")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| RlError::Format(format!("{name} lacks its step")))?;
            let mut a = Adam::import(layers, config.adam_betas, config.adam_eps, &moments, step)?;
            a.set_threads(config.threads);
            Ok(a)
        };
        Ok(Self {
            actor_opt: adam("actor_adam.safetensors", actor.layers())?,
            critic_opt: adam("critic_adam.safetensors", critic.layers())?,
            scratch: Scratch::new(),
            pool: crate::offpolicy::pool(config.threads, "ddpg")?,
            actor,
            critic,
            actor_target,
            critic_target,
            replay,
            rng,
            ou,
            batch: Batch::default(),
            profile: UpdateProfile::default(),
            updates: num("updates")?,
            config,
        })
    }
}

/// Seconds between successive calls, for the update's profile.
struct Lap(Instant);

impl Lap {
    fn start() -> Self {
        Lap(Instant::now())
    }

    /// Seconds since the start or the last call.
    fn next(&mut self) -> f64 {
        let now = Instant::now();
        let dt = (now - self.0).as_secs_f64();
        self.0 = now;
        dt
    }
}

/// Excitations of an actor for one observation.
pub fn act_with(actor: &Actor, obs: &[f32], device: &Device) -> Result<[f32; ACT_DIM], RlError> {
    if obs.len() != OBS_DIM || obs.iter().any(|v| !v.is_finite()) {
        return Err(RlError::Observation);
    }
    let out = actor
        .forward(tensor2(obs, 1, OBS_DIM, device))
        .inner()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| RlError::Format(format!("{e:?}")))?;
    let mut a = [0.0; ACT_DIM];
    if out.len() != ACT_DIM {
        return Err(RlError::Format("actor output".into()));
    }
    a.copy_from_slice(&out);
    Ok(a)
}

pub(crate) fn rng_state(rng: &ChaCha8Rng) -> String {
    let seed: Vec<String> = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{}:{}:{}",
        seed.concat(),
        rng.get_stream(),
        rng.get_word_pos()
    )
}

pub(crate) fn rng_from_state(s: &str) -> Result<ChaCha8Rng, RlError> {
    let bad = || RlError::Format(format!("random-stream state {s:?}"));
    let mut it = s.split(':');
    let (seed, stream, pos) = (
        it.next().ok_or_else(bad)?,
        it.next().ok_or_else(bad)?,
        it.next().ok_or_else(bad)?,
    );
    if seed.len() != 64 {
        return Err(bad());
    }
    let mut bytes = [0u8; 32];
    for (i, b) in bytes.iter_mut().enumerate() {
        *b = u8::from_str_radix(&seed[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    let mut rng = ChaCha8Rng::from_seed(bytes);
    rng.set_stream(stream.parse().map_err(|_| bad())?);
    rng.set_word_pos(pos.parse().map_err(|_| bad())?);
    Ok(rng)
}

fn sample_normal(rng: &mut ChaCha8Rng) -> f32 {
    StandardNormal.sample(rng)
}
