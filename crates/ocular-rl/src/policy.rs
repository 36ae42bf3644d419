//! Policies for evaluation and rendering: an ocular actor file, a training
//! run directory, or the paper's trained actor.

use std::collections::HashMap;
use std::path::Path;

use ocular_env::{ObsLayout, ObservationKind};

use crate::mlp::{Mlp, Tape};
use crate::nets::{NamedTensors, ACT_DIM};
use crate::{store, JEyeRLActor, RlError, JEYERL_ACTOR_SAFETENSORS};

/// The network of a [`Policy`].
#[derive(Debug, Clone)]
pub enum PolicyNet {
    /// The paper's actor architecture (DDPG's), sigmoid excitations.
    JEyeRL(Box<JEyeRLActor>),
    /// A ReLU MLP whose first 12 outputs are squashed as (tanh(z) + 1)/2:
    /// a SAC actor's mode (its other 12 outputs, the log standard
    /// deviations, are unused) or a TD3 actor.
    MlpTanh {
        /// The network.
        net: Mlp,
        /// Mean and standard deviation that normalise its input
        /// (clip((o − mean)/std, ±10)), when it was trained so.
        norm: Option<(Vec<f32>, Vec<f32>)>,
    },
    /// The model-based fixation controller
    /// ([`ocular_control::FixationController`]): it acts on the plant's
    /// state and the task's target, not on the observation.
    FixationController {
        /// Speed gain k, 1/s.
        gain: f64,
    },
}

/// A deterministic policy: a network and the observation it was trained on.
#[derive(Debug, Clone)]
pub struct Policy {
    /// The network.
    pub net: PolicyNet,
    /// Observation layout the network expects (of the paper's observation).
    pub layout: ObsLayout,
    /// The observation the network expects.
    pub observation: ObservationKind,
    /// Where it came from, for reports.
    pub source: String,
}

impl Policy {
    /// Loads a policy from a spec:
    /// * `jeyerl:paper` — the paper's trained actor (embedded), jEyeRL layout;
    /// * `jeyerl:FILE.safetensors` — a jEyeRL actor file, jEyeRL layout;
    /// * `FILE.safetensors` — an ocular actor (milestone or `actor.safetensors`),
    ///   layout from its metadata;
    /// * `DIR` — a training run: its `actor.safetensors`;
    /// * `controller:fixation` — the model-based fixation controller
    ///   (`controller:fixation:K` with speed gain K, 1/s).
    pub fn load(spec: &str) -> Result<Self, RlError> {
        if let Some(rest) = spec.strip_prefix("controller:") {
            let gain = match rest.strip_prefix("fixation") {
                Some("") => ocular_control::FixationController::DEFAULT_GAIN,
                Some(g) => g
                    .strip_prefix(':')
                    .and_then(|g| g.parse::<f64>().ok())
                    .filter(|g| *g > 0.0 && *g <= 200.0)
                    .ok_or_else(|| {
                        RlError::Config(format!(
                            "{spec}: expected controller:fixation or controller:fixation:K, K in (0, 200] 1/s"
                        ))
                    })?,
                None => {
                    return Err(RlError::Config(format!(
                        "{spec}: unknown controller (there is controller:fixation)"
                    )))
                }
            };
            return Ok(Self {
                net: PolicyNet::FixationController { gain },
                layout: ObsLayout::Paper,
                observation: ObservationKind::Egocentric,
                source: spec.to_string(),
            });
        }
        if let Some(rest) = spec.strip_prefix("jeyerl:") {
            let actor = if rest == "paper" {
                JEyeRLActor::from_safetensors(JEYERL_ACTOR_SAFETENSORS)?
            } else {
                JEyeRLActor::load(Path::new(rest))?
            };
            return Ok(Self {
                net: PolicyNet::JEyeRL(Box::new(actor)),
                layout: ObsLayout::JEyeRL,
                observation: ObservationKind::Paper,
                source: spec.to_string(),
            });
        }
        let mut path = Path::new(spec).to_path_buf();
        if path.is_dir() {
            path = path.join("actor.safetensors");
        }
        let bytes = std::fs::read(&path).map_err(|source| RlError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let (tensors, meta) = store::from_bytes(&bytes)?;
        Self::from_tensors(&tensors, &meta, &path.display().to_string())
    }

    /// A policy from an actor's tensors and the metadata of an ocular
    /// actor file (`arch`, `sizes`, `layout`, `observation`).
    pub fn from_tensors(
        tensors: &NamedTensors,
        meta: &HashMap<String, String>,
        source: &str,
    ) -> Result<Self, RlError> {
        let bad = |what: &str, v: &str| RlError::Format(format!("{source}: unknown {what} {v:?}"));
        let layout = match meta.get("layout").map(String::as_str) {
            Some(v) => v.parse().map_err(|_| bad("layout", v))?,
            None => ObsLayout::Paper,
        };
        let observation = match meta.get("observation").map(String::as_str) {
            Some(v) => v.parse().map_err(|_| bad("observation", v))?,
            None => ObservationKind::Paper,
        };
        let net = match meta.get("arch").map(String::as_str) {
            None | Some("jeyerl") => {
                PolicyNet::JEyeRL(Box::new(JEyeRLActor::from_tensors(tensors)?))
            }
            Some("mlp-tanh") => {
                let sizes = meta.get("sizes").map(String::as_str).unwrap_or_default();
                let sizes: Vec<usize> = sizes
                    .split(',')
                    .map(|w| w.trim().parse().map_err(|_| bad("sizes", sizes)))
                    .collect::<Result<_, _>>()?;
                if sizes.len() < 2 || sizes[sizes.len() - 1] < ACT_DIM {
                    return Err(bad("sizes", &format!("{sizes:?}")));
                }
                let norm = match (tensors.get("obs_norm.mean"), tensors.get("obs_norm.std")) {
                    (Some((_, m)), Some((_, s)))
                        if m.len() == sizes[0]
                            && s.len() == sizes[0]
                            && s.iter().all(|&v| v > 0.0 && v.is_finite())
                            && m.iter().all(|v| v.is_finite()) =>
                    {
                        Some((m.clone(), s.clone()))
                    }
                    (None, None) => None,
                    _ => return Err(bad("obs_norm", "of another width or not finite")),
                };
                PolicyNet::MlpTanh {
                    net: Mlp::import(&sizes, tensors)?,
                    norm,
                }
            }
            Some(other) => return Err(bad("arch", other)),
        };
        Ok(Self {
            net,
            layout,
            observation,
            source: source.to_string(),
        })
    }

    /// Observation length the network expects.
    pub fn obs_dim(&self) -> usize {
        match &self.net {
            PolicyNet::JEyeRL(_) => crate::nets::OBS_DIM,
            PolicyNet::MlpTanh { net, .. } => net.sizes()[0],
            // The egocentric observation it asks for (it reads the plant instead).
            PolicyNet::FixationController { .. } => 32,
        }
    }

    /// Excitations for the environment's current state: the observation
    /// for a network, the plant's state and the task's target for the
    /// controller.
    pub fn act_env(&self, env: &ocular_env::EyeEnv, obs: &[f32]) -> Result<[f32; 12], RlError> {
        match &self.net {
            PolicyNet::FixationController { gain } => {
                let c = ocular_control::FixationController::new(env.model())
                    .with_gain(*gain)
                    .and_then(|c| c.with_control_step(env.env_config().control_step))
                    .map_err(|e| RlError::Config(e.to_string()))?;
                let u = c
                    .excitations_tracking(
                        env.data(),
                        env.task().target_at(env.data().time),
                        env.task().target_velocity_at(env.data().time),
                    )
                    .map_err(|e| RlError::Config(format!("controller:fixation: {e}")))?;
                if u.len() != ACT_DIM {
                    return Err(RlError::Config(format!(
                        "controller:fixation: {} muscles, not {ACT_DIM}",
                        u.len()
                    )));
                }
                Ok(std::array::from_fn(|i| u[i] as f32))
            }
            _ => self.act(obs),
        }
    }

    /// Excitations for an observation in [`Policy::layout`] (the
    /// controller needs the environment: [`Policy::act_env`]).
    pub fn act(&self, obs: &[f32]) -> Result<[f32; 12], RlError> {
        match &self.net {
            PolicyNet::FixationController { .. } => Err(RlError::Config(
                "controller:fixation acts on the plant's state: call act_env".into(),
            )),
            PolicyNet::JEyeRL(a) => a.act(obs),
            PolicyNet::MlpTanh { net, norm } => {
                if obs.len() != net.sizes()[0] || obs.iter().any(|v| !v.is_finite()) {
                    return Err(RlError::Observation);
                }
                let mut x = obs.to_vec();
                if let Some((mean, std)) = norm {
                    crate::offpolicy::normalise(&mut x, mean, std);
                }
                let mut tape = Tape::default();
                tape.set_threads(1);
                tape.prepare(net, 1);
                tape.set_input(0, x.len(), &x);
                net.forward(&mut tape);
                let z = tape.output();
                Ok(std::array::from_fn(|j| 0.5 * (z[j].tanh() + 1.0)))
            }
        }
    }
}
