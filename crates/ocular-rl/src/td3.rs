//! TD3 (Fujimoto, van Hoof & Meger 2018): a deterministic tanh actor, twin
//! Q critics with the minimum in the target, target policy smoothing and
//! delayed actor and target updates. The actor's tanh output a ∈ [−1, 1]
//! drives the excitations (a + 1)/2.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::mlp::{Adam, Mlp, Params, Tape};
use crate::nets::{NamedTensors, ACT_DIM};
use crate::offpolicy::{self, init_uniform, normal, Critics, ObsNorm, OffPolicyStats};
use crate::replay::{Batch, Replay};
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
    obs_dim: usize,
    actor: Mlp,
    actor_target: Mlp,
    actor_opt: Adam,
    critics: Critics,
    norm: Option<ObsNorm>,
    replay: Replay,
    rng: ChaCha8Rng,
    batch: Batch,
    scratch: Scratch,
    pool: Option<Arc<rayon::ThreadPool>>,
    updates: u64,
}

impl std::fmt::Debug for Td3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Td3")
            .field("config", &self.config)
            .field("replay", &self.replay.len())
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    obs: Vec<f32>,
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

/// A network on `obs` (row-major, `net`'s input width per row).
fn pass(net: &Mlp, tape: &mut Tape, obs: &[f32], threads: usize) {
    let width = net.sizes()[0];
    tape.prepare(net, obs.len() / width);
    tape.set_threads(threads);
    tape.set_input(0, width, obs);
    net.forward(tape);
}

impl Td3 {
    /// A new learner for observations of `obs_dim` values; networks
    /// initialised from `seed` (PyTorch's default uniform initialisation).
    pub fn new(config: Td3Config, obs_dim: usize, seed: u64) -> Result<Self, RlError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut actor = Mlp::zeros(&offpolicy::sizes(obs_dim, &config.hidden, ACT_DIM));
        init_uniform(&mut actor, &mut rng);
        let critics = Critics::new(
            obs_dim,
            &config.hidden,
            config.adam_betas,
            config.adam_eps,
            config.threads,
            &mut rng,
        );
        let mut actor_opt = Adam::new(actor.layers(), config.adam_betas, config.adam_eps);
        actor_opt.set_threads(config.threads);
        Ok(Self {
            actor_target: actor.clone(),
            actor_opt,
            actor,
            critics,
            norm: config.obs_norm.then(|| ObsNorm::new(obs_dim)),
            replay: Replay::with_dims(config.replay_capacity, obs_dim, ACT_DIM),
            rng,
            batch: Batch::default(),
            scratch: Scratch::default(),
            pool: offpolicy::pool(config.threads, "td3")?,
            updates: 0,
            obs_dim,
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
        &self.replay
    }

    /// Gradient updates done (critic updates).
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Excitations for one observation: while the buffer holds fewer than
    /// `random_steps` transitions and `explore` is set, uniform random;
    /// then the actor's, with `explore` plus Gaussian noise (clipped to
    /// the range), each mapped to (a + 1)/2.
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<[f32; ACT_DIM], RlError> {
        if obs.len() != self.obs_dim || obs.iter().any(|v| !v.is_finite()) {
            return Err(RlError::Observation);
        }
        let mut out = [0.0; ACT_DIM];
        if explore && self.replay.len() < self.config.random_steps {
            out.iter_mut().for_each(|x| *x = self.rng.random::<f32>());
            return Ok(out);
        }
        let sc = &mut self.scratch;
        sc.obs.clear();
        sc.obs.extend_from_slice(obs);
        if let Some(n) = &self.norm {
            n.apply(&mut sc.obs);
        }
        let obs = &sc.obs;
        let tape = &mut sc.act_tape;
        pass(&self.actor, tape, obs, 1);
        for (x, z) in out.iter_mut().zip(tape.output()) {
            let mut a = z.tanh();
            if explore {
                a = (a + self.config.exploration_noise * normal(&mut self.rng)).clamp(-1.0, 1.0);
            }
            *x = 0.5 * (a + 1.0);
        }
        Ok(out)
    }

    /// Stores a transition (`action`: the excitations taken); `terminated`
    /// stops bootstrapping, a time limit does not.
    pub fn observe(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) {
        if let Some(n) = &mut self.norm {
            n.update(obs);
        }
        self.replay.push(obs, action, reward, next_obs, terminated);
    }

    /// True once the buffer holds a batch and the random steps are done.
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.config.batch_size.max(self.config.random_steps)
    }

    /// One critic update, and every `policy_delay`-th an actor update and
    /// the targets' soft updates.
    pub fn update(&mut self) -> OffPolicyStats {
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.update_here()),
            None => self.update_here(),
        }
    }

    fn update_here(&mut self) -> OffPolicyStats {
        let n = self.config.batch_size.min(self.replay.len());
        self.replay.sample(n, &mut self.rng, &mut self.batch);
        if let Some(norm) = &self.norm {
            norm.apply(&mut self.batch.obs);
            norm.apply(&mut self.batch.next_obs);
        }
        let c = &self.config;
        let threads = c.threads;
        let sc = &mut self.scratch;
        offpolicy::sample_normals(&mut self.rng, ACT_DIM * n, &mut sc.eps);
        let b = &self.batch;
        pass(&self.actor_target, &mut sc.next_tape, &b.next_obs, threads);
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
        self.updates += 1;
        let actor_step = self.updates.is_multiple_of(c.policy_delay as u64);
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
        pass(&self.actor, &mut sc.pi_tape, &b.obs, threads);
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

    /// The actor's parameters by PyTorch `nn.Sequential` names, and the
    /// metadata that [`crate::Policy`] reads.
    pub fn export_actor(&self) -> (NamedTensors, HashMap<String, String>) {
        (
            offpolicy::actor_tensors(&self.actor, self.norm.as_ref()),
            offpolicy::actor_meta("td3", self.actor.sizes()),
        )
    }

    /// Saves everything needed to continue exactly.
    pub fn save(&self, dir: &Path) -> Result<(), RlError> {
        let mut nets = NamedTensors::new();
        offpolicy::put(&mut nets, "actor.", self.actor.export());
        offpolicy::put(&mut nets, "actor_target.", self.actor_target.export());
        let mut opts = NamedTensors::new();
        let (m, step) = self.actor_opt.export();
        offpolicy::put(&mut opts, "actor.", m);
        let mut meta = HashMap::from([("actor_adam_step".to_string(), step.to_string())]);
        self.critics.save_into(&mut nets, &mut opts, &mut meta);
        offpolicy::save_norm(&mut meta, self.norm.as_ref());
        offpolicy::save_state(
            dir,
            &nets,
            &opts,
            meta,
            &self.replay,
            &self.rng,
            self.updates,
        )
    }

    /// Restores a learner saved by [`Td3::save`] with the same config and
    /// observation width.
    pub fn load(config: Td3Config, obs_dim: usize, dir: &Path) -> Result<Self, RlError> {
        config.validate()?;
        let s = offpolicy::load_state(dir, config.replay_capacity, obs_dim)?;
        let sizes = offpolicy::sizes(obs_dim, &config.hidden, ACT_DIM);
        let actor = Mlp::import(&sizes, &offpolicy::part(&s.nets, "actor."))?;
        let actor_target = Mlp::import(&sizes, &offpolicy::part(&s.nets, "actor_target."))?;
        let mut actor_opt = Adam::import(
            actor.layers(),
            config.adam_betas,
            config.adam_eps,
            &offpolicy::part(&s.opts, "actor."),
            s.num("actor_adam_step")?,
        )?;
        actor_opt.set_threads(config.threads);
        let critics = Critics::load(
            obs_dim,
            &config.hidden,
            config.adam_betas,
            config.adam_eps,
            config.threads,
            &s,
        )?;
        Ok(Self {
            norm: offpolicy::load_norm(&s, config.obs_norm, obs_dim)?,
            pool: offpolicy::pool(config.threads, "td3")?,
            actor,
            actor_target,
            actor_opt,
            critics,
            updates: s.num("updates")?,
            replay: s.replay,
            rng: s.rng,
            batch: Batch::default(),
            scratch: Scratch::default(),
            obs_dim,
            config,
        })
    }
}
