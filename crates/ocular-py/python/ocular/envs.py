"""Gymnasium adapters over the native environments."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import Env, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native


def _options(options: dict[str, Any] | None) -> dict[str, Any]:
    """Reset options: ``target`` (ball_tx, ball_ty, ball_tz) or ``offset`` (dy, dz), metres."""
    if not options:
        return {}
    unknown = set(options) - {"target", "offset"}
    if unknown:
        raise _native.ConfigError(f"unknown reset options: {sorted(unknown)}")
    out: dict[str, Any] = {}
    if options.get("target") is not None:
        out["target"] = tuple(float(v) for v in options["target"])
    if options.get("offset") is not None:
        out["offset"] = tuple(float(v) for v in options["offset"])
    return out


class FixationEnv(Env):
    """The paper's fixation task: 27 observations, 12 excitations, 10 ms steps, 100 steps.

    Keyword arguments (all optional) are those of ``ocular._native.FixationEnv``;
    ``ocular._native.defaults()`` lists them with Rust's defaults:
    ``model`` (path to an .osim; default: the embedded paper model), ``layout``
    (``"paper"`` or ``"jeyerl"``), ``observation`` (``"paper"``, or
    ``"egocentric"``: 32 values, each eye's gaze error in its own frame, its
    angles, speeds and activations), ``reward`` (``"paper"``, ``"jeyerl"`` or
    ``"precision"``: angular, for precise fixation, parameters in ``precision``:
    any of ``deviation``, ``scale_deg``, ``linear``, ``vergence``,
    ``vergence_margin_deg``, ``effort``), ``control_step``, ``max_steps``,
    ``dy_range``, ``dz_range``, ``nominal_target``, ``weights`` (any of
    ``right_target``, ``left_target``, ``pog_pog``, ``vertical``, ``crossed``),
    ``normalized_actions``, ``tolerance`` (of the default integrator), ``paths`` (``"exact"``, or ``"table"`` / ``"table:N"`` for
    tabulated muscle paths: faster, see docs/validation.md), ``plant_failure``
    (``"truncate"``: a step where the plant fails ends the episode as truncated, the
    reason in ``info["plant_error"]``; ``"error"``: it raises ``SimulationError``),
    ``integrator`` (a spec of ``ocular simulate --integrator``, e.g. ``"rk4:4"``,
    the default: the fastest within the OpenSim accuracy limits with tabulated
    paths; instead of ``tolerance``), ``motor_noise`` (signal-dependent
    excitation noise: each step every excitation e becomes e(1 + kξ),
    ξ ~ N(0, 1), from the episode's seeded stream; default 0), ``variant`` (a
    clinical variant spec or a list of them, applied to the model in order:
    ``"weaken:rLR:0.5"``, ``"palsy:rSO"``, ``"cn3:right"``, ``"cn4:left"``,
    ``"cn6:right"``, ``"resect:rMR:5"``, ``"recess:rMR:5"``; see ``ocular
    model --help``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise _native.ConfigError(f"render_mode {render_mode!r} is not available (use 'rgb_array')")
        self.render_mode = render_mode
        self._env = _native.FixationEnv(**kwargs)
        self.observation_space = spaces.Box(
            self._env.observation_low, self._env.observation_high, dtype=np.float32
        )
        self.action_space = spaces.Box(self._env.action_low, self._env.action_high, dtype=np.float32)
        self.observation_names: list[str] = self._env.observation_names
        self.action_names: list[str] = self._env.action_names

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and not getattr(self, "_seeded", False):
            # Gymnasium's convention: an unseeded first reset draws its seed.
            seed = int(self.np_random.integers(0, 2**63))
        self._seeded = True
        return self._env.reset(seed, **_options(options))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._env.step(np.asarray(action, dtype=np.float32))

    def record(self, sample_ms: int | None = 1) -> None:
        """Record each episode every ``sample_ms`` ms from the next reset (``None`` stops);
        the trajectory has ``ocular simulate``'s columns and the target's."""
        self._env.record(sample_ms)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The recorded trajectory since the last reset, column by column (SI units)."""
        return self._env.trajectory()

    def render(self) -> np.ndarray | None:
        """The current frame as an (height, width, 3) uint8 array when render_mode is 'rgb_array'."""
        if self.render_mode == "rgb_array":
            return self._env.render()
        return None

    def __getstate__(self) -> dict[str, Any]:
        return {
            "spec": self._env.spec(),
            "render_mode": self.render_mode,
            "state": self._env.export_state(),
            "seeded": getattr(self, "_seeded", False),
        }

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__init__(render_mode=d["render_mode"], **d["spec"])
        self._env.import_state(d["state"])
        self._seeded = d["seeded"]


class FixationVectorEnv(VectorEnv):
    """N fixation environments stepped in parallel in Rust (the GIL is released).

    ``autoreset_mode`` is one of Gymnasium's modes:

    * ``SAME_STEP`` (default): when an episode ends, the returned observation
      starts the next episode and ``info["final_obs"]`` / ``info["final_info"]``
      (masked by ``info["_final_obs"]``) hold the last one;
    * ``NEXT_STEP``: the step that ends an episode returns its last
      observation; the next step resets that environment, ignoring its action,
      and returns the first observation with reward 0 (what RLlib's env
      runners expect).

    Environment i is seeded with ``seed + i``. ``threads`` 0 uses every core.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        threads: int = 0,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        **kwargs: Any,
    ) -> None:
        if render_mode is not None:
            raise _native.ConfigError(f"render_mode {render_mode!r} is not available")
        modes = {"samestep": AutoresetMode.SAME_STEP, "nextstep": AutoresetMode.NEXT_STEP}
        key = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else str(autoreset_mode)
        mode = modes.get(key.replace("_", "").lower())
        if mode is None:
            raise _native.ConfigError(f"autoreset_mode must be 'same_step' or 'next_step', got {autoreset_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        native = "same_step" if mode is AutoresetMode.SAME_STEP else "next_step"
        self._env = _native.FixationVecEnv(num_envs, threads, native, **kwargs)
        self.num_envs = num_envs
        one = _native.FixationEnv(**kwargs)
        self.single_observation_space = spaces.Box(one.observation_low, one.observation_high, dtype=np.float32)
        self.single_action_space = spaces.Box(one.action_low, one.action_high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise _native.ConfigError("the vector env takes no reset options")
        if isinstance(seed, list):
            raise _native.ConfigError("give one seed: environment i gets seed + i")
        return self._env.reset(seed)

    def rollout(self, policy: _native.NativePolicy, obs: np.ndarray, num_timesteps: int) -> dict[str, Any]:
        """Samples ``policy`` on every environment, in Rust with the GIL
        released, until ``num_timesteps`` steps are taken (a step that only
        resets an environment does not count). Next-step autoreset only.

        ``obs`` [N, obs_dim] is where the environments are (what the last
        ``reset`` or step returned). Returns arrays over the S steps taken:
        ``obs`` [S + 1, N, obs_dim] (row S is where they are now),
        ``actions`` (as drawn) and ``env_actions`` (as stepped) [S, N, A],
        ``logp`` [S, N], ``dist_inputs`` [S, N, 2A], ``rewards``,
        ``terminated``, ``truncated`` and ``reset`` [S, N], and ``timesteps``.
        No infos are made.
        """
        return self._env.rollout(policy, np.asarray(obs, dtype=np.float32), int(num_timesteps))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, rewards, terminated, truncated, info, finals = self._env.step(np.asarray(actions, dtype=np.float32))
        ended = np.array([f is not None for f in finals], dtype=bool)
        if ended.any():
            final_obs = np.empty(self.num_envs, dtype=object)
            final_info = np.empty(self.num_envs, dtype=object)
            for i, f in enumerate(finals):
                if f is not None:
                    final_obs[i], final_info[i] = f
            info["final_obs"] = final_obs
            info["_final_obs"] = ended
            info["final_info"] = final_info
            info["_final_info"] = ended
        return obs, rewards, terminated, truncated, info
