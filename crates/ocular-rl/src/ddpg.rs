//! DDPG as the paper ran it: deterministic actor, Q critic, target networks
//! with soft updates, uniform replay, separate Adam optimisers.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::nets::{soft_update, Actor, Critic, Init, NamedTensors, ACT_DIM, OBS_DIM};
use crate::replay::{Batch, Replay};
use crate::{store, PolicyError};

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
        }
    }
}

impl DdpgConfig {
    /// Checks ranges; the message names the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |f: &str, why: &str| Err(PolicyError::Config(format!("ddpg.{f}: {why}")));
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", "must be in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must be in (0, 1]");
        }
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

    fn adam(&self) -> ModuleOptimizer {
        AdamConfig::new()
            .with_beta_1(self.adam_betas[0])
            .with_beta_2(self.adam_betas[1])
            .with_epsilon(self.adam_eps)
            .init()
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

/// A DDPG learner: networks, targets, optimisers, replay and its random stream.
pub struct Ddpg {
    config: DdpgConfig,
    device: Device,
    actor: Actor,
    critic: Critic,
    actor_target: Actor,
    critic_target: Critic,
    actor_opt: ModuleOptimizer,
    critic_opt: ModuleOptimizer,
    replay: Replay,
    rng: ChaCha8Rng,
    ou: [f32; ACT_DIM],
    batch: Batch,
    updates: u64,
    profile: UpdateProfile,
}

/// Wall time spent in each phase of [`Ddpg::update`] so far, s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateProfile {
    /// Sampling the batch and computing the TD target (target networks).
    pub target: f64,
    /// Critic forward, backward and Adam step.
    pub critic: f64,
    /// Actor forward through the critic, backward and Adam step.
    pub actor: f64,
    /// Soft updates of both target networks.
    pub soft_update: f64,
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

fn tensor2(v: &[f32], rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), device)
}

fn scalar(t: Tensor<1>) -> f32 {
    t.into_data()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .unwrap_or(f32::NAN)
}

impl Ddpg {
    /// A new learner; networks initialised from `seed`.
    pub fn new(config: DdpgConfig, seed: u64) -> Result<Self, PolicyError> {
        config.validate()?;
        let device = device();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Actor::new(&mut Init::new(&mut rng, ACTOR_ID, &device));
        let critic = Critic::new(&mut Init::new(&mut rng, CRITIC_ID, &device));
        Ok(Self {
            actor_target: actor.valid(),
            critic_target: critic.valid(),
            actor,
            critic,
            actor_opt: config.adam(),
            critic_opt: config.adam(),
            replay: Replay::new(config.replay_capacity),
            rng,
            ou: [match config.noise {
                Noise::OrnsteinUhlenbeck { mu, .. } => mu,
                _ => 0.0,
            }; ACT_DIM],
            batch: Batch::default(),
            updates: 0,
            profile: UpdateProfile::default(),
            config,
            device,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    /// The online actor.
    pub fn actor(&self) -> &Actor {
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
    pub fn act(&mut self, obs: &[f32], explore: bool) -> Result<[f32; ACT_DIM], PolicyError> {
        let mut a = act_with(&self.actor, obs, &self.device)?;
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
                    for (x, n) in a.iter_mut().zip(&mut self.ou) {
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
        if let Noise::OrnsteinUhlenbeck { mu, .. } = self.config.noise {
            self.ou = [mu; ACT_DIM];
        }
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
        let t0 = Instant::now();
        let n = self.config.batch_size;
        self.replay.sample(n, &mut self.rng, &mut self.batch);
        let n = self.batch.reward.len();
        let b = &self.batch;
        let inner = self.device.clone().inner();
        let s2 = tensor2(&b.next_obs, n, OBS_DIM, &inner);
        let r = tensor2(&b.reward, n, 1, &inner);
        let not_done = tensor2(&b.done, n, 1, &inner).neg().add_scalar(1.0);
        let q_next = self
            .critic_target
            .forward(s2.clone(), self.actor_target.forward(s2));
        let y = r + not_done * q_next.mul_scalar(self.config.gamma);
        let t1 = Instant::now();

        let s = tensor2(&b.obs, n, OBS_DIM, &self.device);
        let a = tensor2(&b.action, n, ACT_DIM, &self.device);
        let q = self.critic.forward(s.clone(), a);
        let critic_loss = (q - y.autodiff()).square().mean();
        let critic_loss_value = scalar(critic_loss.clone().inner());
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.critic);
        let critic = std::mem::replace(&mut self.critic, self.critic_target.clone());
        self.critic = self.critic_opt.step(self.config.critic_lr, critic, grads);

        let t2 = Instant::now();
        // The critic is a constant here: no weight gradients for it.
        let frozen = self.critic.clone().no_grad();
        let actor_loss = frozen
            .forward(s.clone(), self.actor.forward(s))
            .mean()
            .neg();
        let actor_loss_value = scalar(actor_loss.clone().inner());
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        let actor = std::mem::replace(&mut self.actor, self.actor_target.clone());
        self.actor = self.actor_opt.step(self.config.actor_lr, actor, grads);
        let t3 = Instant::now();

        let tau = self.config.tau;
        let t = std::mem::replace(&mut self.actor_target, self.actor.valid());
        self.actor_target = soft_update(t, &self.actor, tau);
        let t = std::mem::replace(&mut self.critic_target, self.critic.valid());
        self.critic_target = soft_update(t, &self.critic, tau);
        let t4 = Instant::now();
        self.profile.target += (t1 - t0).as_secs_f64();
        self.profile.critic += (t2 - t1).as_secs_f64();
        self.profile.actor += (t3 - t2).as_secs_f64();
        self.profile.soft_update += (t4 - t3).as_secs_f64();
        self.updates += 1;
        UpdateStats {
            critic_loss: critic_loss_value,
            actor_loss: actor_loss_value,
        }
    }

    /// Saves everything needed to continue exactly: the four networks,
    /// both optimisers' state, the replay buffer and the random stream.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        std::fs::create_dir_all(dir).map_err(|source| PolicyError::Io {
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
            serde_json::to_string(&self.ou.to_vec()).unwrap_or_default(),
        );
        store::write(&dir.join("replay.safetensors"), &replay, Some(meta))?;
        for (name, opt) in [
            ("actor_adam.bpk", &self.actor_opt),
            ("critic_adam.bpk", &self.critic_opt),
        ] {
            let bytes = opt
                .into_bytes()
                .map_err(|e| PolicyError::Format(format!("optimiser state: {e:?}")))?;
            store::write_atomic(&dir.join(name), &bytes)?;
        }
        Ok(())
    }

    /// Restores a learner saved by [`Ddpg::save`] with the same config.
    pub fn load(config: DdpgConfig, dir: &Path) -> Result<Self, PolicyError> {
        config.validate()?;
        let device = device();
        let (nets, _) = store::read(&dir.join("networks.safetensors"))?;
        let part = |p: &str| -> NamedTensors {
            nets.iter()
                .filter_map(|(k, v)| k.strip_prefix(p).map(|k| (k.to_string(), v.clone())))
                .collect()
        };
        let mut dummy = ChaCha8Rng::seed_from_u64(0);
        let inner = device.clone().inner();
        let actor = Actor::import(
            &part("actor."),
            &mut Init::new(&mut dummy, ACTOR_ID, &device),
        )?;
        let critic = Critic::import(
            &part("critic."),
            &mut Init::new(&mut dummy, CRITIC_ID, &device),
        )?;
        let actor_target = Actor::import(
            &part("actor_target."),
            &mut Init::new(&mut dummy, ACTOR_ID, &inner),
        )?;
        let critic_target = Critic::import(
            &part("critic_target."),
            &mut Init::new(&mut dummy, CRITIC_ID, &inner),
        )?;
        let (replay, meta) = store::read(&dir.join("replay.safetensors"))?;
        let get = |k: &str| -> Result<&String, PolicyError> {
            meta.get(k)
                .ok_or_else(|| PolicyError::Format(format!("replay metadata lacks {k}")))
        };
        let num = |k: &str| -> Result<u64, PolicyError> {
            get(k)?
                .parse()
                .map_err(|_| PolicyError::Format(format!("replay metadata {k}")))
        };
        let replay = Replay::import(&replay, num("pos")? as usize, config.replay_capacity)?;
        let rng = rng_from_state(get("seed_state")?)?;
        let ou_v: Vec<f32> = serde_json::from_str(get("ou")?)
            .map_err(|_| PolicyError::Format("replay metadata ou".into()))?;
        let mut ou = [0.0; ACT_DIM];
        if ou_v.len() != ACT_DIM {
            return Err(PolicyError::Format("replay metadata ou".into()));
        }
        ou.copy_from_slice(&ou_v);
        let opt = |name: &str| -> Result<ModuleOptimizer, PolicyError> {
            let path = dir.join(name);
            let bytes = std::fs::read(&path).map_err(|source| PolicyError::Io {
                path: path.display().to_string(),
                source,
            })?;
            config
                .adam()
                .from_bytes(Bytes::from_bytes_vec(bytes))
                .map_err(|e| PolicyError::Format(format!("optimiser state {name}: {e:?}")))
        };
        Ok(Self {
            actor_opt: opt("actor_adam.bpk")?,
            critic_opt: opt("critic_adam.bpk")?,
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
            device,
        })
    }
}

/// Excitations of an actor for one observation.
pub fn act_with(
    actor: &Actor,
    obs: &[f32],
    device: &Device,
) -> Result<[f32; ACT_DIM], PolicyError> {
    if obs.len() != OBS_DIM || obs.iter().any(|v| !v.is_finite()) {
        return Err(PolicyError::Observation);
    }
    let out = actor
        .forward(tensor2(obs, 1, OBS_DIM, device))
        .inner()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| PolicyError::Format(format!("{e:?}")))?;
    let mut a = [0.0; ACT_DIM];
    if out.len() != ACT_DIM {
        return Err(PolicyError::Format("actor output".into()));
    }
    a.copy_from_slice(&out);
    Ok(a)
}

fn rng_state(rng: &ChaCha8Rng) -> String {
    let seed: Vec<String> = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{}:{}:{}",
        seed.concat(),
        rng.get_stream(),
        rng.get_word_pos()
    )
}

fn rng_from_state(s: &str) -> Result<ChaCha8Rng, PolicyError> {
    let bad = || PolicyError::Format(format!("random-stream state {s:?}"));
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::Linear;

    /// Two Adam steps on y = w·x + b, against Adam's equations by hand.
    #[test]
    fn adam_steps_match_hand_computed_values() {
        let config = DdpgConfig::default();
        let dev = device();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut init = Init::new(&mut rng, 0, &dev);
        let mut layer: Linear = init.layer_from(2, 1, vec![0.5, -0.3], vec![0.1]);
        let mut opt = config.adam();
        let lr = 0.01;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let mut p = [0.5f64, -0.3, 0.1];
        let (mut m, mut v) = ([0.0f64; 3], [0.0f64; 3]);
        for (t, x) in [[1.0f32, 2.0], [3.0, -1.0]].into_iter().enumerate() {
            let y = layer.forward(tensor2(&x, 1, 2, &dev)).sum();
            let grads = GradientsParams::from_grads(y.backward(), &layer);
            layer = opt.step(lr, layer, grads);
            let g = [f64::from(x[0]), f64::from(x[1]), 1.0];
            let t = (t + 1) as i32;
            for k in 0..3 {
                m[k] = b1 * m[k] + (1.0 - b1) * g[k];
                v[k] = b2 * v[k] + (1.0 - b2) * g[k] * g[k];
                let mh = m[k] / (1.0 - b1.powi(t));
                let vh = v[k] / (1.0 - b2.powi(t));
                p[k] -= lr * mh / (vh.sqrt() + eps);
            }
        }
        let w = layer
            .weight
            .val()
            .inner()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let b = layer
            .bias
            .as_ref()
            .unwrap()
            .val()
            .inner()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (ours, want) in w.iter().chain(&b).zip(p) {
            assert!((f64::from(*ours) - want).abs() < 1e-6, "{ours} vs {want}");
        }
    }
}
