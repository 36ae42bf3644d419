//! Soft actor-critic (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms
//! and Applications": twin Q critics with target networks and a learned
//! entropy temperature) for the eye plant: a squashed-Gaussian actor whose
//! tanh output a ∈ [−1, 1] drives the excitations (a + 1)/2.
//!
//! The networks are [`crate::mlp`] chains of any widths, so one learner
//! serves every observation (the paper's 27, the egocentric 32).

use std::collections::HashMap;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::mlp::{Adam, Mlp, Params, Tape};
use crate::nets::{NamedTensors, ACT_DIM};
use crate::offpolicy::{
    self, init_uniform, sample_normals, Core, CoreSpec, CriticSpec, Critics, Loaded,
    OffPolicyStats, Saved, ScalarAdam, Transition, LOG_STD_MAX, LOG_STD_MIN,
};
use crate::replay::Replay;
use crate::RlError;

/// Every SAC hyperparameter. The defaults are Stable-Baselines3's (256×256
/// networks, batch 256, τ = 0.005, learning rates 3·10⁻⁴, one update per
/// step, temperature learned towards an entropy of −12) except where
/// measured otherwise on this task (docs/training.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Discount γ.
    pub gamma: f32,
    /// Soft-update rate τ of the target critics.
    pub tau: f32,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Critics' Adam learning rate.
    pub critic_lr: f64,
    /// Temperature (log α) Adam learning rate.
    pub alpha_lr: f64,
    /// Adam β₁, β₂.
    pub adam_betas: [f32; 2],
    /// Adam ε.
    pub adam_eps: f32,
    /// Initial temperature α.
    pub init_alpha: f32,
    /// Entropy the temperature steers towards, nats (in the tanh space);
    /// `None`: −(number of excitations).
    pub target_entropy: Option<f32>,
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

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            replay_capacity: 1_000_000,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            adam_betas: [0.9, 0.999],
            adam_eps: 1e-8,
            init_alpha: 1.0,
            target_entropy: None,
            updates_per_step: 1,
            random_steps: 1000,
            n_step: 1,
            critic_layer_norm: false,
            obs_norm: true,
            threads: 2,
        }
    }
}

impl SacConfig {
    /// Checks ranges; the message names the field.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |f: &str, why: &str| Err(RlError::Config(format!("sac.{f}: {why}")));
        offpolicy::check_common(
            "sac",
            &self.hidden,
            self.gamma,
            self.tau,
            self.batch_size,
            self.replay_capacity,
            self.threads,
        )?;
        for (f, lr) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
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
        if !(self.init_alpha > 0.0 && self.init_alpha.is_finite()) {
            return bad("init_alpha", "must be positive");
        }
        if self.target_entropy.is_some_and(|h| !h.is_finite()) {
            return bad("target_entropy", "must be finite");
        }
        if self.updates_per_step == 0 {
            return bad("updates_per_step", "must be at least 1");
        }
        if !(1..=64).contains(&self.n_step) {
            return bad("n_step", "must be in 1..=64");
        }
        Ok(())
    }

    fn adam(&self, net: &Mlp) -> Adam {
        let mut a = Adam::new(net.layers(), self.adam_betas, self.adam_eps);
        a.set_threads(self.threads);
        a
    }
}

/// The squashed Gaussian of a batch: from the actor's output `z`
/// (`[2A × n]` feature-major: means, then log standard deviations) and
/// standard normal draws `eps` (`[A × n]`), the actions a = tanh(μ + σε)
/// (`[A × n]`) and their log-densities in the tanh space (`[n]`).
pub fn squash(z: &[f32], eps: &[f32], act: usize, a: &mut Vec<f32>, logp: &mut Vec<f32>) {
    let n = eps.len() / act;
    a.clear();
    a.resize(act * n, 0.0);
    logp.clear();
    logp.resize(n, -0.5 * (2.0 * std::f32::consts::PI).ln() * act as f32);
    for j in 0..act {
        for i in 0..n {
            let (mu, ls) = (
                z[j * n + i],
                z[(act + j) * n + i].clamp(LOG_STD_MIN, LOG_STD_MAX),
            );
            let e = eps[j * n + i];
            let u = mu + ls.exp() * e;
            a[j * n + i] = u.tanh();
            // ln(1 − tanh²u) = 2(ln 2 − u − softplus(−2u)), stable for any u.
            let log_det = 2.0 * (std::f32::consts::LN_2 - u - softplus(-2.0 * u));
            logp[i] += -0.5 * e * e - ls - log_det;
        }
    }
}

/// The gradient of L = Σᵢ c·log π(aᵢ) + Σⱼᵢ g[j, i]·a[j, i] with respect
/// to the actor's output `z` (the reparameterised path through ε held
/// fixed), into `dz` (`[2A × n]`). Where the log standard deviation is
/// clamped its gradient is zero.
pub fn squash_backward(
    z: &[f32],
    eps: &[f32],
    a: &[f32],
    c: f32,
    g: &[f32],
    act: usize,
    dz: &mut Vec<f32>,
) {
    let n = eps.len() / act;
    dz.clear();
    dz.resize(2 * act * n, 0.0);
    for j in 0..act {
        for i in 0..n {
            let k = j * n + i;
            let raw = z[(act + j) * n + i];
            let ls = raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
            let se = ls.exp() * eps[k];
            // ∂ log π/∂u = 2a (from −ln(1 − a²)); ∂a/∂u = 1 − a².
            let du = c * 2.0 * a[k] + g[k] * (1.0 - a[k] * a[k]);
            dz[k] = du;
            dz[(act + j) * n + i] = if raw == ls { du * se - c } else { 0.0 };
        }
    }
}

/// SAC's TD target of one transition: r + γ(1 − done)(min(q₁′, q₂′) − α·log π′).
pub fn td_target(reward: f32, done: f32, gamma: f32, q_min: f32, alpha: f32, logp: f32) -> f32 {
    reward + gamma * (1.0 - done) * (q_min - alpha * logp)
}

/// The gradient of the temperature loss −log α · (mean log π + H̄) with
/// respect to log α.
pub fn temperature_grad(mean_logp: f32, target_entropy: f32) -> f32 {
    -(mean_logp + target_entropy)
}

fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// A SAC learner: actor, twin critics and their targets, optimisers,
/// temperature, replay and its random stream.
pub struct Sac {
    config: SacConfig,
    actor: Mlp,
    actor_opt: Adam,
    critics: Critics,
    log_alpha: f32,
    alpha_opt: ScalarAdam,
    core: Core,
    scratch: Scratch,
}

impl std::fmt::Debug for Sac {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.core.debug(f, "Sac", &self.config)
    }
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    act_tape: Tape,
    next_tape: Tape,
    pi_tape: Tape,
    actor_grads: Option<Params>,
    eps_next: Vec<f32>,
    eps_pi: Vec<f32>,
    a_next: Vec<f32>,
    logp_next: Vec<f32>,
    a_pi: Vec<f32>,
    logp_pi: Vec<f32>,
    y: Vec<f32>,
    dz: Vec<f32>,
    g_a: Vec<f32>,
}

impl SacConfig {
    fn core(&self, obs_dim: usize) -> CoreSpec<'static> {
        CoreSpec {
            name: "sac",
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

impl Sac {
    /// A new learner for observations of `obs_dim` values; networks
    /// initialised from `seed` (PyTorch's default uniform initialisation).
    pub fn new(config: SacConfig, obs_dim: usize, seed: u64) -> Result<Self, RlError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut actor = Mlp::zeros(&offpolicy::sizes(obs_dim, &config.hidden, 2 * ACT_DIM));
        init_uniform(&mut actor, &mut rng);
        let critics = Critics::new(&config.critics(obs_dim), &mut rng);
        Ok(Self {
            actor_opt: config.adam(&actor),
            actor,
            critics,
            log_alpha: config.init_alpha.ln(),
            alpha_opt: ScalarAdam::new(config.adam_betas, config.adam_eps),
            core: Core::new(&config.core(obs_dim), rng)?,
            scratch: Scratch::default(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// The actor (outputs: 12 means, then 12 log standard deviations).
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The replay buffer.
    pub fn replay(&self) -> &Replay {
        &self.core.replay
    }

    /// Gradient updates done.
    pub fn updates(&self) -> u64 {
        self.core.updates
    }

    /// The temperature α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Excitations for one observation: while the buffer holds fewer than
    /// `random_steps` transitions and `explore` is set, uniform random;
    /// then with `explore` a draw of the policy, without it its mode
    /// (tanh of the mean), each mapped to (a + 1)/2.
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<[f32; ACT_DIM], RlError> {
        if let Some(a) = self.core.start_act(obs, explore)? {
            return Ok(a);
        }
        let tape = &mut self.scratch.act_tape;
        offpolicy::pass(&self.actor, tape, self.core.input(obs), 1);
        let z = tape.output();
        Ok(std::array::from_fn(|j| {
            let u = if explore {
                let ls = z[ACT_DIM + j].clamp(LOG_STD_MIN, LOG_STD_MAX);
                z[j] + ls.exp() * offpolicy::normal(&mut self.core.rng)
            } else {
                z[j]
            };
            0.5 * (u.tanh() + 1.0)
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

    /// One gradient update: critics, actor, temperature, target critics.
    pub fn update(&mut self) -> OffPolicyStats {
        match self.core.pool.clone() {
            Some(pool) => pool.install(|| self.update_here()),
            None => self.update_here(),
        }
    }

    fn update_here(&mut self) -> OffPolicyStats {
        let n = self.core.sample();
        let sc = &mut self.scratch;
        sample_normals(&mut self.core.rng, ACT_DIM * n, &mut sc.eps_next);
        sample_normals(&mut self.core.rng, ACT_DIM * n, &mut sc.eps_pi);
        let alpha = self.log_alpha.exp();
        let threads = self.config.threads;
        let b = &self.core.batch;

        // TD target: y = r + γ(1 − done)(min Q′(s′, a′) − α log π(a′|s′)).
        offpolicy::pass(&self.actor, &mut sc.next_tape, &b.next_obs, threads);
        squash(
            sc.next_tape.output(),
            &sc.eps_next,
            ACT_DIM,
            &mut sc.a_next,
            &mut sc.logp_next,
        );
        let q_next = self.critics.target_min(&b.next_obs, &sc.a_next, n);
        sc.y.clear();
        let gamma = self.config.gamma;
        sc.y.extend((0..n).map(|i| {
            td_target(
                b.reward[i],
                b.done[i],
                gamma,
                q_next[i],
                alpha,
                sc.logp_next[i],
            )
        }));
        let critic_loss = self.critics.fit(
            &b.obs,
            &b.action,
            &sc.y,
            self.config.critic_lr,
            self.config.tau,
        );

        // Actor: minimise mean(α log π(a|s) − min Q(s, a)), a = tanh(μ + σε).
        offpolicy::pass(&self.actor, &mut sc.pi_tape, &b.obs, threads);
        squash(
            sc.pi_tape.output(),
            &sc.eps_pi,
            ACT_DIM,
            &mut sc.a_pi,
            &mut sc.logp_pi,
        );
        let q_pi = self.critics.min_and_action_grad(&sc.a_pi, n, &mut sc.g_a);
        let inv = 1.0 / n as f32;
        let actor_loss = (0..n).map(|i| alpha * sc.logp_pi[i] - q_pi[i]).sum::<f32>() * inv;
        // g_a holds ∂(Σ min Q)/∂a; the loss has −min Q/n.
        sc.g_a.iter_mut().for_each(|g| *g *= -inv);
        squash_backward(
            sc.pi_tape.output(),
            &sc.eps_pi,
            &sc.a_pi,
            alpha * inv,
            &sc.g_a,
            ACT_DIM,
            &mut sc.dz,
        );
        let grads = sc
            .actor_grads
            .get_or_insert_with(|| Params::zeros(self.actor.layers()));
        sc.pi_tape.set_threads(threads);
        self.actor
            .backward(&mut sc.pi_tape, &sc.dz, Some(grads), None);
        self.actor_opt
            .apply(&mut self.actor.params, grads, self.config.actor_lr);

        // Temperature: minimise −log α · mean(log π + H̄).
        let target = self.config.target_entropy.unwrap_or(-(ACT_DIM as f32));
        let mean_logp = sc.logp_pi.iter().sum::<f32>() * inv;
        self.alpha_opt.step(
            &mut self.log_alpha,
            temperature_grad(mean_logp, target),
            self.config.alpha_lr,
        );
        self.core.updates += 1;
        OffPolicyStats {
            critic_loss,
            actor_loss: Some(actor_loss),
            alpha: Some(alpha),
            entropy: Some(-mean_logp),
        }
    }

    /// The actor's parameters by PyTorch `nn.Sequential` names (with the
    /// normaliser's `obs_norm.mean`/`.std`), and the metadata that
    /// [`crate::Policy`] reads.
    pub fn export_actor(&self) -> (NamedTensors, HashMap<String, String>) {
        (
            self.core.actor_tensors(&self.actor),
            offpolicy::actor_meta("sac", self.actor.sizes()),
        )
    }

    /// Saves everything needed to continue exactly.
    pub fn save(&self, dir: &Path) -> Result<(), RlError> {
        let mut saved = Saved::default();
        saved.net("actor", &self.actor, Some(&self.actor_opt));
        self.critics.save_into(&mut saved);
        saved
            .meta
            .insert("log_alpha".into(), self.log_alpha.to_string());
        saved
            .meta
            .insert("alpha_adam".into(), self.alpha_opt.export());
        self.core.save(dir, saved)
    }

    /// Restores a learner saved by [`Sac::save`] with the same config and
    /// observation width.
    pub fn load(config: SacConfig, obs_dim: usize, dir: &Path) -> Result<Self, RlError> {
        config.validate()?;
        let s = Loaded::read(dir)?;
        let actor = s.net(
            "actor",
            &offpolicy::sizes(obs_dim, &config.hidden, 2 * ACT_DIM),
        )?;
        let mut actor_opt = s.adam("actor", &actor, config.adam_betas, config.adam_eps)?;
        actor_opt.set_threads(config.threads);
        let log_alpha: f32 = s
            .get("log_alpha")?
            .parse()
            .map_err(|_| RlError::Format("checkpoint log_alpha".into()))?;
        Ok(Self {
            critics: Critics::load(&config.critics(obs_dim), &s)?,
            alpha_opt: ScalarAdam::import(
                config.adam_betas,
                config.adam_eps,
                s.get("alpha_adam")?,
            )?,
            core: Core::restore(&config.core(obs_dim), &s)?,
            actor,
            actor_opt,
            log_alpha,
            scratch: Scratch::default(),
            config,
        })
    }
}
