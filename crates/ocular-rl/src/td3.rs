//! TD3 (Fujimoto, van Hoof & Meger 2018): a deterministic tanh actor, twin
//! Q critics with the minimum in the target, target policy smoothing and
//! delayed actor and target updates. The actor's tanh output a ∈ [−1, 1]
//! drives the excitations (a + 1)/2.

use std::collections::HashMap;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::mlp::{Adam, Mlp, Params, Tape};
use crate::nets::{NamedTensors, ACT_DIM};
use crate::offpolicy::{
    self, init_uniform, normal, Core, CoreSpec, CriticSpec, Critics, Loaded, OffPolicyStats, Saved,
    Transition,
};
use crate::replay::Replay;
use crate::RlError;

/// Every TD3 hyperparameter. The defaults are the TD3 paper's and
/// Stable-Baselines3's (256×256 networks, batch 256, τ = 0.005, target
/// noise 0.2 clipped at 0.5, actor every second update), with SB3's SAC
/// learning rates 3·10⁻⁴.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3Config {
    /// Hidden widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Discount γ.
    pub gamma: f32,
    /// Soft-update rate τ of the target networks.
    pub tau: f32,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Critics' Adam learning rate.
    pub critic_lr: f64,
    /// Adam β₁, β₂.
    pub adam_betas: [f32; 2],
    /// Adam ε.
    pub adam_eps: f32,
    /// Standard deviation of the exploration noise, in the tanh space
    /// (twice the excitation's).
    pub exploration_noise: f32,
    /// Standard deviation of the target policy's smoothing noise.
    pub policy_noise: f32,
    /// Bound of the smoothing noise.
    pub noise_clip: f32,
    /// The actor and the targets update every this many critic updates.
    pub policy_delay: usize,
    /// Gradient updates per stored transition (the update-to-data ratio).
    pub updates_per_step: usize,
    /// Transitions taken with uniformly random excitations before the
    /// actor acts (and before the first update).
    pub random_steps: usize,
    /// Steps summed into each stored return (n-step returns; 1: the
    /// one-step TD target). The sums run within each environment's episode.
    pub n_step: usize,
    /// LayerNorm in the critics' hidden layers ([`crate::mlp::Mlp::with_layer_norm`]).
    pub critic_layer_norm: bool,
    /// Normalise the networks' inputs by the running mean and standard
    /// deviation of the observations seen ([`offpolicy::ObsNorm`]; the
    /// actor file carries them).
    pub obs_norm: bool,
    /// Threads for the matrix products (the numbers do not depend on it).
    pub threads: usize,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            replay_capacity: 1_000_000,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            adam_betas: [0.9, 0.999],
            adam_eps: 1e-8,
            exploration_noise: 0.1,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            updates_per_step: 1,
            random_steps: 1000,
            n_step: 1,
            critic_layer_norm: false,
            obs_norm: true,
            threads: 2,
        }
    }
}

impl Td3Config {
    /// Checks ranges; the message names the field.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |f: &str, why: &str| Err(RlError::Config(format!("td3.{f}: {why}")));
        offpolicy::check_common(
            "td3",
            &self.hidden,
            self.gamma,
            self.tau,
            self.batch_size,
            self.replay_capacity,
            self.threads,
        )?;
        for (f, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(f, "must be positive");
            }
        }
        if self.adam_betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return bad("adam_betas", "must be in [0, 1)");
        }
        if self.adam_eps.is_nan() || self.adam_eps <= 0.0 {
            return bad("adam_eps", "must be positive");
        }
        for (f, v) in [
            ("exploration_noise", self.exploration_noise),
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(f, "must be finite and non-negative");
            }
        }
        if self.policy_delay == 0 {
            return bad("policy_delay", "must be at least 1");
        }
        if self.updates_per_step == 0 {
            return bad("updates_per_step", "must be at least 1");
        }
        if !(1..=64).contains(&self.n_step) {
            return bad("n_step", "must be in 1..=64");
        }
        Ok(())
    }
}

/// TD3's TD target of one transition: r + γ(1 − done)·min(q₁′, q₂′).
pub fn td_target(reward: f32, done: f32, gamma: f32, q_min: f32) -> f32 {
    reward + gamma * (1.0 - done) * q_min
}

/// The target policy's smoothed action: clip(tanh(z) + clip(σε, ±c), ±1).
pub fn smoothed_action(z: f32, eps: f32, sigma: f32, clip: f32) -> f32 {
    (z.tanh() + (sigma * eps).clamp(-clip, clip)).clamp(-1.0, 1.0)
}

/// A TD3 learner: actor and its target, twin critics and theirs,
/// optimisers, replay and its random stream.
pub struct Td3 {
    config: Td3Config,
    actor: Mlp,
    actor_target: Mlp,
    actor_opt: Adam,
    critics: Critics,
    core: Core,
    scratch: Scratch,
}

impl std::fmt::Debug for Td3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.core.debug(f, "Td3", &self.config)
    }
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    act_tape: Tape,
    next_tape: Tape,
    pi_tape: Tape,
    actor_grads: Option<Params>,
    eps: Vec<f32>,
    a_next: Vec<f32>,
    a_pi: Vec<f32>,
    y: Vec<f32>,
    dz: Vec<f32>,
    g_a: Vec<f32>,
}

impl Td3Config {
    fn core(&self, obs_dim: usize) -> CoreSpec<'static> {
        CoreSpec {
            name: "td3",
            obs_dim,
            replay_capacity: self.replay_capacity,
            batch_size: self.batch_size,
            random_steps: self.random_steps,
            obs_norm: self.obs_norm,
            threads: self.threads,
            gamma: self.gamma,
            n_step: self.n_step,
        }
    }

    fn critics(&self, obs_dim: usize) -> CriticSpec<'_> {
        CriticSpec {
            obs_dim,
            hidden: &self.hidden,
            betas: self.adam_betas,
            eps: self.adam_eps,
            threads: self.threads,
            layer_norm: self.critic_layer_norm,
        }
    }
}

impl Td3 {
    /// A new learner for observations of `obs_dim` values; networks
    /// initialised from `seed` (PyTorch's default uniform initialisation).
    pub fn new(config: Td3Config, obs_dim: usize, seed: u64) -> Result<Self, RlError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut actor = Mlp::zeros(&offpolicy::sizes(obs_dim, &config.hidden, ACT_DIM));
        init_uniform(&mut actor, &mut rng);
        let critics = Critics::new(&config.critics(obs_dim), &mut rng);
        let mut actor_opt = Adam::new(actor.layers(), config.adam_betas, config.adam_eps);
        actor_opt.set_threads(config.threads);
        Ok(Self {
            actor_target: actor.clone(),
            actor_opt,
            actor,
            critics,
            core: Core::new(&config.core(obs_dim), rng)?,
            scratch: Scratch::default(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Td3Config {
        &self.config
    }

    /// The online actor (12 outputs, squashed by tanh).
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The replay buffer.
    pub fn replay(&self) -> &Replay {
        &self.core.replay
    }

    /// Gradient updates done (critic updates).
    pub fn updates(&self) -> u64 {
        self.core.updates
    }

    /// Excitations for one observation: while the buffer holds fewer than
    /// `random_steps` transitions and `explore` is set, uniform random;
    /// then the actor's, with `explore` plus Gaussian noise (clipped to
    /// the range), each mapped to (a + 1)/2.
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<[f32; ACT_DIM], RlError> {
        if let Some(a) = self.core.start_act(obs, explore)? {
            return Ok(a);
        }
        let tape = &mut self.scratch.act_tape;
        offpolicy::pass(&self.actor, tape, self.core.input(obs), 1);
        let sigma = self.config.exploration_noise;
        let z = tape.output();
        Ok(std::array::from_fn(|j| {
            let mut a = z[j].tanh();
            if explore {
                a = (a + sigma * normal(&mut self.core.rng)).clamp(-1.0, 1.0);
            }
            0.5 * (a + 1.0)
        }))
    }

    /// Stores a transition of one environment whose episodes end only by
    /// termination (`action`: the excitations taken; `terminated` stops
    /// bootstrapping): [`Self::record`] for environment 0, never truncated.
    pub fn observe(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) {
        self.record(&Transition {
            env: 0,
            obs,
            action,
            reward,
            next_obs,
            terminated,
            truncated: false,
        });
    }

    /// Stores a transition. With `n_step` > 1 the replay receives each
    /// step once the environment's next n − 1 rewards are known, and the
    /// episode's end (terminated or truncated) flushes the steps waiting.
    pub fn record(&mut self, t: &Transition<'_>) {
        self.core.record(t);
    }

    /// True once the buffer holds a batch and the random steps are done.
    pub fn ready(&self) -> bool {
        self.core.ready()
    }

    /// One critic update, and every `policy_delay`-th an actor update and
    /// the targets' soft updates.
    pub fn update(&mut self) -> OffPolicyStats {
        match self.core.pool.clone() {
            Some(pool) => pool.install(|| self.update_here()),
            None => self.update_here(),
        }
    }

    fn update_here(&mut self) -> OffPolicyStats {
        let n = self.core.sample();
        let c = &self.config;
        let threads = c.threads;
        let sc = &mut self.scratch;
        offpolicy::sample_normals(&mut self.core.rng, ACT_DIM * n, &mut sc.eps);
        let b = &self.core.batch;
        offpolicy::pass(&self.actor_target, &mut sc.next_tape, &b.next_obs, threads);
        sc.a_next.clear();
        sc.a_next.extend(
            sc.next_tape
                .output()
                .iter()
                .zip(&sc.eps)
                .map(|(&z, &e)| smoothed_action(z, e, c.policy_noise, c.noise_clip)),
        );
        let q_next = self.critics.target_min(&b.next_obs, &sc.a_next, n);
        sc.y.clear();
        sc.y.extend((0..n).map(|i| td_target(b.reward[i], b.done[i], c.gamma, q_next[i])));
        self.core.updates += 1;
        let actor_step = self.core.updates.is_multiple_of(c.policy_delay as u64);
        // The critics' targets move with the actor's, every policy_delay-th update.
        let tau = if actor_step { c.tau } else { 0.0 };
        let critic_loss = self.critics.fit(&b.obs, &b.action, &sc.y, c.critic_lr, tau);
        if !actor_step {
            return OffPolicyStats {
                critic_loss,
                ..OffPolicyStats::default()
            };
        }
        // Actor: maximise Q₁(s, tanh(z(s))).
        offpolicy::pass(&self.actor, &mut sc.pi_tape, &b.obs, threads);
        sc.a_pi.clear();
        sc.a_pi.extend(sc.pi_tape.output().iter().map(|z| z.tanh()));
        let q = self.critics.action_grad(&sc.a_pi, n, Some(0), &mut sc.g_a);
        let inv = 1.0 / n as f32;
        let actor_loss = -q.iter().sum::<f32>() * inv;
        sc.dz.clear();
        sc.dz.extend(
            sc.g_a
                .iter()
                .zip(&sc.a_pi)
                .map(|(g, a)| -inv * g * (1.0 - a * a)),
        );
        let grads = sc
            .actor_grads
            .get_or_insert_with(|| Params::zeros(self.actor.layers()));
        self.actor
            .backward(&mut sc.pi_tape, &sc.dz, Some(grads), None);
        self.actor_opt.apply_and_blend(
            &mut self.actor.params,
            grads,
            c.actor_lr,
            &mut self.actor_target.params,
            c.tau,
        );
        OffPolicyStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            ..OffPolicyStats::default()
        }
    }

    /// The actor's parameters by PyTorch `nn.Sequential` names (with the
    /// normaliser's `obs_norm.mean`/`.std`), and the metadata that
    /// [`crate::Policy`] reads.
    pub fn export_actor(&self) -> (NamedTensors, HashMap<String, String>) {
        (
            self.core.actor_tensors(&self.actor),
            offpolicy::actor_meta("td3", self.actor.sizes()),
        )
    }

    /// Saves everything needed to continue exactly.
    pub fn save(&self, dir: &Path) -> Result<(), RlError> {
        let mut saved = Saved::default();
        saved.net("actor", &self.actor, Some(&self.actor_opt));
        saved.net("actor_target", &self.actor_target, None);
        self.critics.save_into(&mut saved);
        self.core.save(dir, saved)
    }

    /// Restores a learner saved by [`Td3::save`] with the same config and
    /// observation width.
    pub fn load(config: Td3Config, obs_dim: usize, dir: &Path) -> Result<Self, RlError> {
        config.validate()?;
        let s = Loaded::read(dir)?;
        let sizes = offpolicy::sizes(obs_dim, &config.hidden, ACT_DIM);
        let actor = s.net("actor", &sizes)?;
        let mut actor_opt = s.adam("actor", &actor, config.adam_betas, config.adam_eps)?;
        actor_opt.set_threads(config.threads);
        Ok(Self {
            actor_target: s.net("actor_target", &sizes)?,
            critics: Critics::load(&config.critics(obs_dim), &s)?,
            core: Core::restore(&config.core(obs_dim), &s)?,
            actor,
            actor_opt,
            scratch: Scratch::default(),
            config,
        })
    }
}
