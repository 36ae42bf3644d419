//! Environments over the ocular eye plant with Gymnasium's semantics.
//!
//! * [`Env`] — `reset(seed, options) → (obs, info)` and
//!   `step(action) → (obs, reward, terminated, truncated, info)`; the time
//!   limit gives `truncated`, never `terminated`.
//! * [`EyeEnv`] runs a [`Task`]; by default the paper's task [`Fixation`]:
//!   fixate a target 1 m ahead, moved at reset; 27 observations, 12
//!   excitations, 10 ms steps, 100 steps.
//! * [`VecEnv`] — N environments over one shared `Model`, stepped in parallel
//!   with same-step autoreset.
//!
//! Layers: simulator (`ocular-sim`) → environment ([`EyeEnv`]: spaces,
//! actions, episode bookkeeping, plant failures; [`EnvConfig`]) → task
//! ([`Task`], implemented by [`Fixation`]: target sampling, observation
//! layout, reward terms).
//!
//! ```
//! use ocular_env::{Env, EyeEnv, ResetOptions};
//!
//! let mut env = EyeEnv::paper()?;
//! let options = ResetOptions { offset: Some([0.1, -0.1]), ..Default::default() };
//! let (obs, _info) = env.reset(Some(0), Some(&options))?;
//! assert_eq!(obs.len(), env.observation_space().low.len());
//! let action = vec![0.1f32; env.action_space().low.len()];
//! let mut steps = 0;
//! loop {
//!     let s = env.step(&action)?;
//!     steps += 1;
//!     if s.terminated || s.truncated {
//!         break;
//!     }
//! }
//! assert_eq!(steps, 100);
//! # Ok::<(), ocular_env::EnvError>(())
//! ```

/// `Display` and `FromStr` of a setting's enum by the names its serde form
/// uses (`#[serde(rename_all = "lowercase")]`): one spelling for the CLI,
/// config files and Python.
macro_rules! setting_names {
    ($t:ty, $field:literal, $($v:path => $n:literal),+ $(,)?) => {
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(match self {
                    $($v => $n),+
                })
            }
        }

        impl std::str::FromStr for $t {
            type Err = $crate::EnvError;

            fn from_str(s: &str) -> Result<Self, $crate::EnvError> {
                match s {
                    $($n => Ok($v),)+
                    other => Err($crate::EnvError::InvalidConfig {
                        field: $field,
                        why: format!(
                            "must be {}, not '{other}'",
                            [$(concat!("'", $n, "'")),+].join(" or ")
                        ),
                    }),
                }
            }
        }
    };
}

mod config;
mod env;
mod fixation;
pub mod motion;
mod spaces;
mod task;
mod vec_env;

pub use config::{EnvConfig, PlantFailure, ENV_INTEGRATOR};
pub use env::{EnvSnapshot, EnvState, EyeEnv};
pub use fixation::{
    Fixation, FixationConfig, ObsLayout, ObservationKind, PrecisionReward, RewardKind,
    RewardWeights,
};
pub use motion::{Motion, MotionConfig};
pub use ocular_sim::{Integrator, Paths};
pub use spaces::BoxSpace;
pub use task::{Info, ResetOptions, RewardTerms, Step, Task};
pub use vec_env::{AutoReset, VecEnv, VecStep};

use thiserror::Error;

/// Errors of the environment API. On error the environment state is unchanged.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EnvError {
    /// The action has the wrong number of elements.
    #[error("action has {got} elements, expected {expected}")]
    ActionLength {
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An action element is NaN or infinite.
    #[error("action element {index} ({name}) is not finite: {value}")]
    NonFiniteAction {
        /// Element index.
        index: usize,
        /// Element name.
        name: String,
        /// The value.
        value: f32,
    },
    /// `step` was called before `reset` or after the episode ended.
    #[error("the episode has ended (or never started): call reset()")]
    NeedsReset,
    /// A configuration or reset option is invalid.
    #[error("invalid {field}: {why}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What is wrong.
        why: String,
    },
    /// The model lacks something the task needs.
    #[error("model lacks {0}")]
    Model(String),
    /// The plant failed (non-finite state, integrator failure) under
    /// [`PlantFailure::Error`].
    #[error("simulation failed: {0}")]
    Sim(#[from] ocular_sim::SimError),
}

/// Gymnasium's environment contract.
pub trait Env {
    /// Starts an episode; `seed` reseeds the environment's random stream.
    /// Without a seed the stream continues; an environment never seeded
    /// starts from a time-based seed, as Gymnasium does.
    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&ResetOptions>,
    ) -> Result<(Vec<f32>, Info), EnvError>;
    /// Applies one action for one control step.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
    /// The observation space.
    fn observation_space(&self) -> &BoxSpace;
    /// The action space.
    fn action_space(&self) -> &BoxSpace;
}
