"""Type stubs of the native module ``ocular._native``."""

from typing import Any

import numpy as np
import numpy.typing as npt

class OcularError(Exception): ...
class ModelError(OcularError): ...
class ConfigError(OcularError): ...
class InvalidActionError(OcularError): ...
class ResetNeeded(OcularError): ...
class SimulationError(OcularError): ...

def defaults() -> dict[str, Any]:
    """The fixation task's settings with Rust's defaults, as keyword arguments."""

class FixationEnv:
    def __init__(self, model: str | None = None, **kwargs: Any) -> None:
        """Keyword arguments: those of ``defaults()``, plus ``model`` (an .osim
        path) and ``tolerance`` (of the default integrator, instead of
        ``integrator``)."""
    def spec(self) -> dict[str, Any]: ...
    @property
    def observation_low(self) -> npt.NDArray[np.float32]: ...
    @property
    def observation_high(self) -> npt.NDArray[np.float32]: ...
    @property
    def observation_names(self) -> list[str]: ...
    @property
    def action_low(self) -> npt.NDArray[np.float32]: ...
    @property
    def action_high(self) -> npt.NDArray[np.float32]: ...
    @property
    def action_names(self) -> list[str]: ...
    def reset(
        self,
        seed: int | None = None,
        target: tuple[float, float, float] | None = None,
        offset: tuple[float, float] | None = None,
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]: ...
    def step(
        self, action: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]: ...
    def render(self) -> npt.NDArray[np.uint8]: ...
    def record(self, sample_ms: int | None = None) -> None: ...
    def trajectory(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def export_state(self) -> dict[str, Any]: ...
    def import_state(self, state: dict[str, Any]) -> None: ...
    def fixation_controller(self, gain: float | None = None) -> npt.NDArray[np.float32]:
        """The fixation controller's action for the current state and target."""

class FixationVecEnv:
    def __init__(
        self, num_envs: int, threads: int = 0, model: str | None = None, **kwargs: Any
    ) -> None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def threads(self) -> int: ...
    def spec(self) -> dict[str, Any]: ...
    def reset(self, seed: int | None = None) -> tuple[npt.NDArray[np.float32], dict[str, Any]]: ...
    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        dict[str, Any],
        list[tuple[npt.NDArray[np.float32], dict[str, Any]] | None],
    ]: ...
    def rollout(
        self, policy: NativePolicy, obs: npt.ArrayLike, num_timesteps: int
    ) -> dict[str, Any]:
        """Samples ``policy`` in Rust until ``num_timesteps`` steps are taken
        (next-step autoreset only); see ``FixationVectorEnv.rollout``."""

class NativePolicy:
    """A Gaussian MLP policy evaluated in Rust (RLlib's default modules)."""

    def __init__(
        self,
        layers: list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], str]],
        distribution: str,
        action_low: npt.ArrayLike,
        action_high: npt.ArrayLike,
        action_map: str = "normalize",
        seed: int = 0,
        log_std_clip: float | None = None,
    ) -> None:
        """``layers``: (weight [out, in], bias [out], activation: linear, tanh,
        relu, silu or elu); ``distribution``: diag_gaussian or
        squashed_gaussian; ``action_map``: normalize, clip or raw;
        ``log_std_clip`` c clamps log_std to [-c, c]."""
    def set_weights(
        self, layers: list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], str]]
    ) -> None: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def act_dim(self) -> int: ...
    def forward(self, obs: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Distribution inputs [batch, 2·act_dim]: mean, then log_std."""
    def sample(
        self, obs: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32]
    ]:
        """(actions, env_actions, logp, dist_inputs) for observations [batch, obs_dim]."""

class Plant:
    def __init__(self, model: str | None = None) -> None: ...
    @property
    def muscle_names(self) -> list[str]: ...
    @property
    def coordinate_names(self) -> list[str]: ...
    def simulate(
        self,
        excitations: npt.ArrayLike,
        tolerance: float = 1e-4,
        equilibrate: bool = False,
        paths: str = "exact",
        integrator: str | None = None,
    ) -> dict[str, npt.NDArray[np.float64]]: ...
