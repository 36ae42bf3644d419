//! The environment's settings that every task shares.

use ocular_sim::{Integrator, Paths};
use serde::{Deserialize, Serialize};

/// What [`crate::EyeEnv`]'s step does when the plant fails (`"truncate"`,
/// `"error"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantFailure {
    /// End the episode: `truncated`, the observation and reward of the
    /// unchanged state, the error in [`crate::Info::plant_error`]. A training run
    /// goes on with the next episode.
    #[default]
    Truncate,
    /// Return [`crate::EnvError::Sim`] (the state unchanged).
    Error,
}

setting_names!(PlantFailure, "plant_failure", PlantFailure::Truncate => "truncate", PlantFailure::Error => "error");

/// The environment's default integrator (see [`EnvConfig::integrator`]).
pub const ENV_INTEGRATOR: Integrator = Integrator::Rk4 { substeps: 4 };

/// The settings of [`crate::EyeEnv`] itself, whatever its task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Control step, s. Default 0.01.
    pub control_step: f64,
    /// Steps per episode (then `truncated`). Default 100.
    pub max_steps: usize,
    /// Actions in [−1, 1] mapped to excitations (a + 1)/2 when true. Default false.
    pub normalized_actions: bool,
    /// Plant integrator. Default `rk4:4`: with tabulated paths, the fastest
    /// setting that holds the limits against OpenSim on the committed suite
    /// and the generated family (docs/validation.md).
    pub integrator: Integrator,
    /// How the plant computes muscle paths: exact geometry, or a shared
    /// [`ocular_sim::PathTable`], built once per process and model (0.8–3 s
    /// on a 2-vCPU VM). Default the table ([`Paths::TABLE`]).
    pub paths: Paths,
    /// What a step does when the plant fails (the integrator gives up: the
    /// model's own dynamics can run away in a tumbling globe). Default
    /// [`PlantFailure::Truncate`].
    pub plant_failure: PlantFailure,
    /// Signal-dependent motor noise: each control step every muscle's
    /// excitation e becomes e·(1 + k·ξ), ξ ~ N(0, 1) from the episode's
    /// seeded stream, clipped to [0, 1] (noise whose SD grows with the
    /// command, Harris & Wolpert 1998, Nature 394:780). k ≥ 0, dimensionless;
    /// default 0 (no noise, nothing drawn).
    pub motor_noise: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            control_step: 0.01,
            max_steps: 100,
            normalized_actions: false,
            integrator: ENV_INTEGRATOR,
            paths: Paths::TABLE,
            plant_failure: PlantFailure::default(),
            motor_noise: 0.0,
        }
    }
}
