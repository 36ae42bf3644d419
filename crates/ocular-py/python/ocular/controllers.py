"""Model-based controllers that act on ocular environments like a policy.

``FixationController`` drives both eyes onto the target: each step a static
optimisation of the activations at a commanded turning speed, with the
activation dynamics inverted (docs/control.md). It reads the plant's state
from the environment it is bound to (the observation alone does not carry
every muscle's state), so it works with any observation and reward::

    env = gymnasium.make("ocular/Fixation-v0", reward="precision")
    controller = FixationController(env)
    obs, info = env.reset(seed=0)
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(controller(obs, info))
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _native


class FixationController:
    """The fixation controller bound to one ocular environment.

    ``env``: an ``ocular.FixationEnv`` or any Gymnasium wrapper of one (as
    ``gymnasium.make`` returns); ``gain``: the commanded speed per radian of
    gaze error, 1/s (default 100, at most 200).
    """

    def __init__(self, env: Any, gain: float | None = None) -> None:
        native = getattr(getattr(env, "unwrapped", env), "_env", None)
        if not isinstance(native, _native.FixationEnv):
            raise _native.ConfigError(
                "FixationController needs an ocular fixation environment (ocular.FixationEnv or a wrapper of one)"
            )
        if gain is not None and not 0.0 < float(gain) <= 200.0:
            raise _native.ConfigError(f"gain {gain}: must be in (0, 200] 1/s")
        self._env = native
        self.gain = None if gain is None else float(gain)

    def act(self) -> np.ndarray:
        """The action for the environment's current state, in its action space."""
        return self._env.fixation_controller(self.gain)

    def __call__(self, obs: Any = None, info: Any = None) -> np.ndarray:
        """Like a policy: ``action = controller(obs, info)`` (both unused: the
        controller reads the plant)."""
        return self.act()
