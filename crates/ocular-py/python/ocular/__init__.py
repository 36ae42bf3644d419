"""ocular: the paper's binocular eye plant (Iskander & Hossny 2022) as Gymnasium environments.

The physics runs in Rust (``ocular._native``); this package only adapts it to
Gymnasium. Importing it registers:

* ``ocular/Fixation-v0`` — the paper's task (paper observation order and reward);
* ``ocular/FixationJEyeRL-v0`` — the same with the observation order and reward
  of the paper's code (jEyeRL), so its trained actor can be run.
* ``ocular/Saccade-v0``, ``ocular/Pursuit-v0``, ``ocular/Vergence-v0`` — the
  fixation task with a moving target (``motion``: jumps of 2–30° at random
  times; ramps of 5–30 °/s and sinusoids of 0.1–1 Hz; depths of 0.25–2 m),
  2 s episodes (3 s for pursuit), the egocentric observation and the
  precision reward; every fixation keyword still applies, and ``movement``
  sets the schedules' ranges.

``ocular.FixationController`` (``ocular.controllers``) is the model-based
fixation controller, used like a policy on any of them.

Each has a native vector entry point: ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")``.
"""

from gymnasium.envs.registration import register, registry

from ._native import (
    ConfigError,
    InvalidActionError,
    ModelError,
    OcularError,
    Plant,
    ResetNeeded,
    SimulationError,
)
from .controllers import FixationController
from .envs import FixationEnv, FixationVectorEnv

__all__ = [
    "ConfigError",
    "FixationController",
    "FixationEnv",
    "FixationVectorEnv",
    "InvalidActionError",
    "ModelError",
    "OcularError",
    "Plant",
    "ResetNeeded",
    "SimulationError",
]

_MOVING = {"observation": "egocentric", "reward": "precision"}
_VARIANTS = {
    "ocular/Fixation-v0": {},
    "ocular/FixationJEyeRL-v0": {"layout": "jeyerl", "reward": "jeyerl"},
    # As FixationConfig::moving in Rust.
    "ocular/Saccade-v0": {"motion": "saccade", "max_steps": 200, **_MOVING},
    "ocular/Pursuit-v0": {"motion": "pursuit", "max_steps": 300, **_MOVING},
    "ocular/Vergence-v0": {"motion": "vergence", "max_steps": 200, **_MOVING},
}

for _id, _kwargs in _VARIANTS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="ocular.envs:FixationEnv",
            vector_entry_point="ocular.envs:FixationVectorEnv",
            kwargs=dict(_kwargs),
        )
