//! Policies for evaluation and rendering: an ocular actor file, a training
//! run directory, or the paper's trained actor.

use std::path::Path;

use ocular_env::ObsLayout;

use crate::{store, JEyeRLActor, RlError, JEYERL_ACTOR_SAFETENSORS};

/// A deterministic policy: the paper's actor architecture with some weights,
/// and the observation layout it was trained on.
#[derive(Debug, Clone)]
pub struct Policy {
    /// The network (plain-Rust forward; the same architecture ocular trains).
    pub actor: JEyeRLActor,
    /// Observation layout the network expects.
    pub layout: ObsLayout,
    /// Where it came from, for reports.
    pub source: String,
}

impl Policy {
    /// Loads a policy from a spec:
    /// * `jeyerl:paper` — the paper's trained actor (embedded), jEyeRL layout;
    /// * `jeyerl:FILE.safetensors` — a jEyeRL actor file, jEyeRL layout;
    /// * `FILE.safetensors` — an ocular actor (milestone or `actor.safetensors`),
    ///   layout from its metadata;
    /// * `DIR` — a training run: its `actor.safetensors`.
    pub fn load(spec: &str) -> Result<Self, RlError> {
        if let Some(rest) = spec.strip_prefix("jeyerl:") {
            let actor = if rest == "paper" {
                JEyeRLActor::from_safetensors(JEYERL_ACTOR_SAFETENSORS)?
            } else {
                JEyeRLActor::load(Path::new(rest))?
            };
            return Ok(Self {
                actor,
                layout: ObsLayout::JEyeRL,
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
        let layout = match meta.get("layout").map(String::as_str) {
            Some("jeyerl") => ObsLayout::JEyeRL,
            Some("paper") | None => ObsLayout::Paper,
            Some(other) => {
                return Err(RlError::Format(format!(
                    "{}: unknown layout {other:?}",
                    path.display()
                )))
            }
        };
        Ok(Self {
            actor: JEyeRLActor::from_tensors(&tensors)?,
            layout,
            source: path.display().to_string(),
        })
    }

    /// Excitations for an observation in [`Policy::layout`].
    pub fn act(&self, obs: &[f32]) -> Result<[f32; 12], RlError> {
        self.actor.act(obs)
    }
}
