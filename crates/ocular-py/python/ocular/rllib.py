"""ocular on Ray RLlib: train RLlib's PPO or SAC on any ocular task and variant.

Command line::

    python -m ocular.rllib --algo PPO --task fixation --iterations 20 --env-runners 2

connects to the Ray cluster named by ``--address`` or ``RAY_ADDRESS`` (else
starts a local Ray), writes ``OUT/result.json`` (one object per iteration),
``OUT/run.json`` (the run's settings) and ``OUT/checkpoint`` (RLlib's
checkpoint), and prints one line per iteration. ``python -m ocular.rllib
--help`` lists every option.

From Python, :func:`config` builds the RLlib ``AlgorithmConfig`` (for
``algo.train()``, Tune, or your own changes) and :func:`train` runs it.

Every env runner builds its environments itself, from the Gymnasium id
``ocular:ocular/<Task>-v0`` (``gymnasium.make_vec`` imports ``ocular`` in the
runner's process): only the id and keyword arguments travel. The environments
are ocular's native vector environment in next-step autoreset mode, and
:class:`OcularEnvRunner` samples them with a lean loop, the policy's network
evaluated in Rust (see its docstring); ``runner="ocular-torch"`` evaluates it
in torch, and ``runner="rllib"`` uses RLlib's own ``SingleAgentEnvRunner`` on
the same environments instead.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import torch
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

from ocular import _native

#: Task name → registered Gymnasium id (the ``ocular:`` prefix imports ocular
#: in whichever process makes the environment).
TASKS = {
    "fixation": "ocular:ocular/Fixation-v0",
    "jeyerl": "ocular:ocular/FixationJEyeRL-v0",
    "saccade": "ocular:ocular/Saccade-v0",
    "pursuit": "ocular:ocular/Pursuit-v0",
    "vergence": "ocular:ocular/Vergence-v0",
}
ALGOS = ("PPO", "SAC")
#: The per-runner step counts, under ``result["env_runners"]``.
RUNNER_STEPS = "ocular_env_steps_per_runner"


class CountRunnerSteps(RLlibCallback):
    """Logs each env runner's sampled steps under its worker index (lifetime sums)."""

    def on_sample_end(self, *, env_runner: Any, metrics_logger: Any, samples: list, **kwargs: Any) -> None:
        steps = sum(len(e) for e in samples)
        metrics_logger.log_value((RUNNER_STEPS, str(env_runner.worker_index)), steps, reduce="lifetime_sum")


#: torch activation modules → the native policy's activation names.
_ACTIVATIONS = {
    torch.nn.Tanh: "tanh",
    torch.nn.ReLU: "relu",
    torch.nn.SiLU: "silu",
    torch.nn.Identity: "linear",
}


def _mlp_layers(seq: Any) -> list[tuple[np.ndarray, np.ndarray, str]] | None:
    """(weight, bias, activation) of a torch ``Sequential`` of Linear layers,
    each followed by at most one activation; None for anything else."""
    layers: list[list[Any]] = []
    for m in seq:
        if type(m) is torch.nn.Linear and m.bias is not None:
            layers.append([m.weight.detach().cpu().numpy().astype(np.float32),
                           m.bias.detach().cpu().numpy().astype(np.float32), "linear"])
        elif type(m) in _ACTIVATIONS and layers and layers[-1][2] == "linear":
            layers[-1][2] = _ACTIVATIONS[type(m)]
        elif type(m) is torch.nn.ELU and m.alpha == 1.0 and layers and layers[-1][2] == "linear":
            layers[-1][2] = "elu"
        else:
            return None
    return [(w, b, a) for w, b, a in layers]


def native_layers(module: Any) -> list[tuple[np.ndarray, np.ndarray, str]] | None:
    """The exploration network of RLlib's default PPO or SAC module as
    (weight, bias, activation) layers, or None where the module is another
    (a custom class, a stateful or layer-normed encoder, a free log-std head)."""
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    from ray.rllib.algorithms.sac.torch.default_sac_torch_rl_module import DefaultSACTorchRLModule
    from ray.rllib.core.models.torch.encoder import TorchActorCriticEncoder, TorchMLPEncoder
    from ray.rllib.core.models.torch.heads import TorchMLPHead

    if type(module) is DefaultPPOTorchRLModule:
        enc = module.encoder
        if type(enc) is not TorchActorCriticEncoder:
            return None
        enc = enc.actor_encoder
    elif type(module) is DefaultSACTorchRLModule:
        enc = module.pi_encoder
    else:
        return None
    if type(enc) is not TorchMLPEncoder or type(module.pi) is not TorchMLPHead:
        return None
    body, head = _mlp_layers(enc.net.mlp), _mlp_layers(module.pi.net.mlp)
    if body is None or head is None:
        return None
    return body + head


class OcularEnvRunner(SingleAgentEnvRunner):
    """RLlib's single-agent env runner with a lean sampling loop for ocular.

    RLlib's loop runs its connector pipelines and appends to every episode one
    step at a time; with ocular's plant at ~50 µs a step that bookkeeping costs
    more than the physics. This loop does per step only what the default
    pipelines do for a flat Box observation and action: observations to a
    tensor, the module's exploration forward pass, a sample and its log-
    probability from the module's action distribution, unsquash or clip for the
    environment; it stores the step in arrays and builds the episode chunks
    once per ``sample()`` call. Episodes, metrics, weights and states are
    RLlib's.

    With native inference (the default, :attr:`native_inference`) the module's
    exploration network is copied at every ``sample()`` into an
    ``ocular._native.NativePolicy`` and the whole rollout, network, action
    draws and plant, runs in Rust with the GIL released
    (``FixationVectorEnv.rollout``). This holds for RLlib's default PPO and
    SAC modules (MLP encoder and head, a diagonal or squashed Gaussian); the
    copy is checked against the module's own forward pass on the current
    observations each time, and any other module, or a mismatch, falls back
    to the torch loop. Actions are drawn from the runner's own seeded stream
    (from the runner's seed); a squashed Gaussian's log-probability is
    computed from the draw before squashing (exact, where RLlib's ``logp``
    of the squashed action clamps it near ±1).

    Where that would change results it steps aside to RLlib's own loop: when
    the config adds env-to-module or module-to-env connectors, for
    ``num_episodes`` or random-action sampling, and without exploration. Per-
    step episode callbacks (``on_episode_step``, ``on_episode_start``,
    ``on_episode_end``) are not called by the lean loop, and its episodes
    carry no infos; ``on_sample_end`` is called.
    Environment i of runner w is seeded with ``seed + w·E + i``.
    """

    def __init__(self, *, config: AlgorithmConfig, **kwargs: Any) -> None:
        super().__init__(config=config, **kwargs)
        self._lean_ok = (
            config._env_to_module_connector is None
            and config._module_to_env_connector is None
            and config.add_default_connectors_to_env_to_module_pipeline
            and config.add_default_connectors_to_module_to_env_pipeline
            and self.module is not None
            and self.env is not None
            and getattr(self.env.unwrapped.metadata.get("autoreset_mode"), "value", None) == "NextStep"
        )
        self._lean: dict[str, Any] | None = None
        self._native: Any = None
        #: Why native inference is off, once it is (None while it is on).
        self.native_off: str | None = None if self.native_inference else "native_inference is False"

    def _sample(
        self,
        *,
        num_timesteps: int | None = None,
        num_episodes: int | None = None,
        explore: bool,
        random_actions: bool = False,
        force_reset: bool = False,
    ) -> list[SingleAgentEpisode]:
        if not (self._lean_ok and num_timesteps is not None and explore and not random_actions):
            if self._lean is not None:
                # RLlib's loop has not seen the lean loop's episodes: start afresh.
                self._lean = None
                self._needs_initial_reset = True
            return super()._sample(
                num_timesteps=num_timesteps,
                num_episodes=num_episodes,
                explore=explore,
                random_actions=random_actions,
                force_reset=force_reset,
            )
        return self._lean_sample(num_timesteps, force_reset)

    def _lean_reset(self) -> None:
        venv = self.env.unwrapped
        seed = None
        if self._seed is not None:
            seed = int(self.config.seed) + (self.worker_index or 0) * self.num_envs
        obs, _ = venv.reset(seed=seed)
        n = self.num_envs
        self._lean = {
            "obs": np.asarray(obs, dtype=np.float32),
            "pending": np.zeros(n, dtype=bool),
            "ids": [uuid.uuid4().hex for _ in range(n)],
            "t0": [0] * n,
        }
        self._ongoing_episodes_for_metrics.clear()
        self._needs_initial_reset = False

    #: Run the module's exploration network in Rust where it is one RLlib's
    #: default MLP modules (see the class docstring).
    native_inference = True

    def _native_policy(self) -> Any:
        """The native copy of the module with its current weights, or None."""
        if self.native_off is not None:
            return None
        from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian, TorchSquashedGaussian

        layers = native_layers(self.module)
        dist = {TorchDiagGaussian: "diag_gaussian", TorchSquashedGaussian: "squashed_gaussian"}.get(
            self.module.get_exploration_action_dist_cls()
        )
        if layers is None or dist is None:
            self.native_off = "the module is not one of RLlib's default MLP modules with a Gaussian"
            return None
        if self._native is None:
            space = self.env.single_action_space
            mapping = "normalize" if self.config.normalize_actions else "clip" if self.config.clip_actions else "raw"
            entropy = np.random.SeedSequence(None if self._seed is None else [self._seed]).generate_state(2, np.uint32)
            self._native = _native.NativePolicy(
                layers, dist, space.low.astype(np.float32), space.high.astype(np.float32), mapping,
                int(entropy[0]) << 32 | int(entropy[1]),
                float(self.module.pi.log_std_clip_param_const) if self.module.pi.clip_log_std else None,
            )
        else:
            self._native.set_weights(layers)
        # The copy must give the module's own distribution inputs.
        obs = self._lean["obs"]
        with torch.no_grad():
            ref = self.module._forward_exploration({Columns.OBS: torch.from_numpy(obs).to(self._device)})
        ref = ref[Columns.ACTION_DIST_INPUTS].cpu().numpy()
        if not np.allclose(self._native.forward(obs), ref, rtol=1e-4, atol=1e-4):
            self.native_off = "the native forward pass differs from the module's"
            return None
        return self._native

    def _lean_sample(self, num_timesteps: int, force_reset: bool) -> list[SingleAgentEpisode]:
        if force_reset or self._needs_initial_reset or self._lean is None:
            self._lean_reset()
        st = self._lean
        policy = self._native_policy()
        if policy is not None:
            r = self.env.unwrapped.rollout(policy, st["obs"], num_timesteps)
            st["obs"] = r["obs"][-1].copy()
            st["pending"] = (r["terminated"][-1] | r["truncated"][-1]) & ~r["reset"][-1]
            return self._lean_episodes(
                r["obs"], r["actions"], r["logp"], r["dist_inputs"], r["rewards"],
                r["terminated"], r["truncated"], r["reset"], int(r["timesteps"]),
            )
        venv = self.env.unwrapped
        n = self.num_envs
        space = self.env.single_action_space
        dist_cls = self.module.get_exploration_action_dist_cls()
        runners = self.config.num_env_runners or 1
        obs_rows, act_rows, logp_rows, dist_rows, rew_rows, term_rows, trunc_rows, reset_rows = ([] for _ in range(8))
        ts = 0
        lifetime = self.num_env_steps_sampled_lifetime // runners
        # forward_exploration switches the module to eval (and back) on every
        # call; switch once for the whole sample instead.
        was_training = self.module.training
        self.module.eval()
        try:
            ts = self._lean_loop(num_timesteps, lifetime, runners, dist_cls, space, venv, n, obs_rows, act_rows,
                                 logp_rows, dist_rows, rew_rows, term_rows, trunc_rows, reset_rows)
        finally:
            if was_training:
                self.module.train()
        obs_rows.append(st["obs"])
        return self._lean_episodes(
            np.stack(obs_rows),
            np.stack(act_rows),
            np.stack(logp_rows),
            np.stack(dist_rows),
            np.stack(rew_rows),
            np.stack(term_rows),
            np.stack(trunc_rows),
            np.stack(reset_rows),
            ts,
        )

    def _lean_loop(self, num_timesteps, lifetime, runners, dist_cls, space, venv, n, obs_rows, act_rows,
                   logp_rows, dist_rows, rew_rows, term_rows, trunc_rows, reset_rows) -> int:
        st = self._lean
        ts = 0
        while ts < num_timesteps:
            obs = st["obs"]
            with torch.no_grad():
                # The module is in eval mode (see _lean_sample): this is its
                # forward_exploration without the mode switches.
                out = self.module._forward_exploration(
                    {Columns.OBS: torch.from_numpy(obs).to(self._device)}, t=(lifetime + ts) * runners
                )
                dist = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
                actions = dist.sample()
                logp = dist.logp(actions)
            a = actions.cpu().numpy()
            if self.config.normalize_actions:
                a_env = unsquash_action(a, space)
            elif self.config.clip_actions:
                a_env = clip_action(a, space)
            else:
                a_env = a
            was_reset = st["pending"]
            next_obs, rew, term, trunc, _ = venv.step(a_env)
            obs_rows.append(obs)
            act_rows.append(a)
            logp_rows.append(logp.cpu().numpy())
            dist_rows.append(out[Columns.ACTION_DIST_INPUTS].cpu().numpy())
            rew_rows.append(rew)
            term_rows.append(term)
            trunc_rows.append(trunc)
            reset_rows.append(was_reset)
            ts += int(n - was_reset.sum())
            st["obs"] = np.asarray(next_obs, dtype=np.float32)
            st["pending"] = np.logical_or(term, trunc) & ~was_reset
        return ts

    def _lean_episodes(self, obs, act, logp, dist, rew, term, trunc, was_reset, ts) -> list[SingleAgentEpisode]:
        """Cuts the [S, E] step arrays into episode chunks, one env at a time."""
        st = self._lean
        steps = act.shape[0]
        done_chunks: list[SingleAgentEpisode] = []
        ongoing: list[SingleAgentEpisode] = []
        seq = self._weights_seq_no

        def chunk(i: int, a: int, b: int, terminated: bool, truncated: bool) -> SingleAgentEpisode:
            # Steps a..b-1 of env i; observations a..b (b is the one after the last step).
            k = b - a
            ep = SingleAgentEpisode(
                id_=st["ids"][i],
                observations=obs[a : b + 1, i].copy(),
                infos=[{} for _ in range(k + 1)],
                actions=act[a:b, i].copy(),
                rewards=rew[a:b, i].copy(),
                extra_model_outputs={
                    Columns.ACTION_LOGP: logp[a:b, i].copy(),
                    Columns.ACTION_DIST_INPUTS: dist[a:b, i].copy(),
                    "weights_seq_no": np.full(k, seq),
                },
                terminated=terminated,
                truncated=truncated,
                t_started=st["t0"][i],
                len_lookback_buffer=0,
                observation_space=self.env.single_observation_space,
                action_space=self.env.single_action_space,
            )
            st["t0"][i] += k
            return ep

        events = was_reset | term | trunc
        for i in range(self.num_envs):
            start = 0
            for s in np.flatnonzero(events[:, i]):
                if was_reset[s, i]:
                    # The step that reset env i: a new episode starts after it.
                    st["ids"][i] = uuid.uuid4().hex
                    st["t0"][i] = 0
                else:
                    done_chunks.append(chunk(i, start, s + 1, bool(term[s, i]), bool(trunc[s, i])))
                start = s + 1
            if start < steps:
                ep = chunk(i, start, steps, False, False)
                ongoing.append(ep)
                self._ongoing_episodes_for_metrics[ep.id_].append(ep)
        self._done_episodes_for_metrics.extend(done_chunks)
        self._log_env_steps(metric=self._metrics_num_env_steps_sampled, num_steps=ts)
        self._increase_sampled_metrics(ts, len(done_chunks))
        return done_chunks + ongoing


class OcularTorchEnvRunner(OcularEnvRunner):
    """:class:`OcularEnvRunner` with the module's inference in torch, step by step."""

    native_inference = False


#: ``runner`` names → env runner classes.
RUNNERS = {"ocular": OcularEnvRunner, "ocular-torch": OcularTorchEnvRunner, "rllib": SingleAgentEnvRunner}


def env_kwargs(
    *,
    reward: str | None = None,
    variants: list[str] | None = None,
    motor_noise: float | None = None,
    max_steps: int | None = None,
    model: str | None = None,
    env_threads: int = 1,
) -> dict[str, Any]:
    """The keyword arguments every env runner passes to ``gymnasium.make_vec``."""
    kw: dict[str, Any] = {"threads": env_threads, "autoreset_mode": "next_step"}
    if reward is not None:
        kw["reward"] = reward
    if variants:
        kw["variant"] = list(variants)
    if motor_noise:
        kw["motor_noise"] = float(motor_noise)
    if max_steps is not None:
        kw["max_steps"] = int(max_steps)
    if model is not None:
        kw["model"] = str(model)
    return kw


def config(
    algo: str = "PPO",
    task: str = "fixation",
    *,
    env_runners: int = 2,
    envs_per_runner: int = 32,
    rollout_fragment_length: int = 100,
    seed: int = 0,
    runner: str = "ocular",
    restart_delay_s: float = 1.0,
    lr: float | None = None,
    hidden: list[int] | None = None,
    **env: Any,
) -> AlgorithmConfig:
    """The RLlib ``AlgorithmConfig`` that ``python -m ocular.rllib`` trains.

    ``algo`` is ``"PPO"`` or ``"SAC"``; ``task`` a key of :data:`TASKS`;
    ``env`` goes to :func:`env_kwargs` (``reward``, ``variants``,
    ``motor_noise``, ``max_steps``, ``model``, ``env_threads``).
    ``hidden`` sets the hidden layer widths of every network (RLlib's default
    is [256, 256]). ``runner`` is a key of :data:`RUNNERS`: ``"ocular"``
    (:class:`OcularEnvRunner`), ``"ocular-torch"`` or ``"rllib"``.
    PPO trains on batches of ``env_runners × envs_per_runner ×
    rollout_fragment_length`` steps. Failed env runners are restarted
    (``restart_delay_s`` after the failure is seen) and training goes on.
    """
    algo = algo.upper()
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    if runner not in RUNNERS:
        raise ValueError(f"runner must be one of {sorted(RUNNERS)}, got {runner!r}")
    if env_runners < 0 or envs_per_runner < 1 or rollout_fragment_length < 1:
        raise ValueError("env_runners ≥ 0, envs_per_runner ≥ 1 and rollout_fragment_length ≥ 1")
    if algo == "PPO":
        from ray.rllib.algorithms.ppo import PPOConfig

        cfg: AlgorithmConfig = PPOConfig()
        batch = max(env_runners, 1) * envs_per_runner * rollout_fragment_length
        cfg = cfg.training(
            train_batch_size_per_learner=batch,
            minibatch_size=min(batch, 512),
            num_epochs=10,
            lr=lr if lr is not None else 3e-4,
            gamma=0.99,
            lambda_=0.95,
        )
    else:
        from ray.rllib.algorithms.sac import SACConfig

        cfg = SACConfig()
        if lr is not None:
            cfg = cfg.training(actor_lr=lr, critic_lr=lr, alpha_lr=lr)
    cfg = (
        cfg.environment(TASKS[task], env_config=env_kwargs(**env))
        .env_runners(
            num_env_runners=env_runners,
            num_envs_per_env_runner=envs_per_runner,
            rollout_fragment_length=rollout_fragment_length,
            gym_env_vectorize_mode="vector_entry_point",
            env_runner_cls=RUNNERS[runner],
            num_cpus_per_env_runner=1,
        )
        .callbacks(CountRunnerSteps)
        .rl_module(model_config={} if hidden is None else {"fcnet_hiddens": list(hidden)})
        .fault_tolerance(
            restart_failed_env_runners=True,
            max_num_env_runner_restarts=1000,
            delay_between_env_runner_restarts_s=restart_delay_s,
        )
        .debugging(seed=seed)
    )
    return cfg


def _get(d: dict[str, Any], *keys: str, default: Any = None) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _or_previous(x: float | None, previous: dict[str, Any] | None, key: str) -> float | None:
    return x if x is not None or previous is None else previous.get(key)


def iteration_record(result: dict[str, Any], algo: Any, previous: dict[str, Any] | None) -> dict[str, Any]:
    """One result.json entry from an RLlib ``train()`` result."""
    er = result.get("env_runners", {})
    steps = int(_get(result, "num_env_steps_sampled_lifetime", default=0) or 0)
    prev_steps = previous["env_steps_sampled"] if previous else 0
    this_iter = steps - prev_steps
    wall = float(result.get("time_this_iter_s") or 0.0)
    per_runner = {str(k): int(v) for k, v in sorted((er.get(RUNNER_STEPS) or {}).items(), key=lambda kv: int(kv[0]))}
    prev_runner = previous["env_steps_per_runner"] if previous else {}
    group = algo.env_runner_group
    return {
        "iteration": int(result["training_iteration"]),
        "env_steps_sampled": steps,
        "env_steps_this_iter": this_iter,
        # RLlib's means over the last 100 episodes; an iteration that ends
        # none keeps the previous window.
        "episode_return_mean": _or_previous(_finite(er.get("episode_return_mean")), previous, "episode_return_mean"),
        "episode_len_mean": _or_previous(_finite(er.get("episode_len_mean")), previous, "episode_len_mean"),
        "episodes_this_iter": int(er.get("num_episodes") or 0),
        "time_this_iter_s": wall,
        "env_steps_per_s": this_iter / wall if wall > 0 else None,
        "sample_time_s": _finite(_get(result, "timers", "env_runner_sampling_timer")),
        "env_steps_per_runner": per_runner,
        "env_steps_per_runner_this_iter": {k: v - prev_runner.get(k, 0) for k, v in per_runner.items()},
        # The default module's losses, where the learner updated it.
        "losses": {
            k: _finite(v)
            for k, v in sorted((_get(result, "learners", "default_policy", default={}) or {}).items())
            if k.endswith("loss") and _finite(v) is not None
        },
        "healthy_env_runners": group.num_healthy_remote_workers() if group is not None else 0,
        "env_runner_restarts": int(_get(result, "fault_tolerance", "num_remote_worker_restarts", default=0) or 0),
    }


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    os.replace(tmp, path)


def train(cfg: AlgorithmConfig, iterations: int, out: str | Path, *, log: Any = sys.stdout) -> list[dict[str, Any]]:
    """Builds ``cfg``'s algorithm, trains ``iterations`` iterations and saves a checkpoint.

    Writes ``out/result.json`` after every iteration and ``out/checkpoint`` at
    the end; returns the result.json entries. Ray must be initialised.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    algo = cfg.build_algo()
    records: list[dict[str, Any]] = []
    try:
        for _ in range(iterations):
            rec = iteration_record(algo.train(), algo, records[-1] if records else None)
            records.append(rec)
            _write_json(out / "result.json", records)
            ret = rec["episode_return_mean"]
            rate = rec["env_steps_per_s"]
            print(
                f"iter {rec['iteration']:>4}/{iterations}  steps {rec['env_steps_sampled']:>9}  "
                f"return {'—' if ret is None else f'{ret:10.2f}'}  "
                f"{'—' if rate is None else f'{rate:8.0f}'} steps/s  "
                f"runners {rec['healthy_env_runners']}",
                file=log,
                flush=True,
            )
        algo.save_to_path(str((out / "checkpoint").resolve()))
    finally:
        algo.stop()
    return records


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m ocular.rllib",
        description="Train RLlib's PPO or SAC on an ocular task, locally or on a Ray cluster.",
        epilog="Connects to the cluster at --address or $RAY_ADDRESS if given, else starts a local Ray. "
        "Writes OUT/result.json (one object per iteration), OUT/run.json and OUT/checkpoint.",
    )
    p.add_argument("--algo", choices=ALGOS, default="PPO", type=str.upper)
    p.add_argument("--task", choices=sorted(TASKS), default="fixation")
    p.add_argument("--iterations", type=int, default=10, help="training iterations (default 10)")
    p.add_argument("--env-runners", type=int, default=2, help="remote env runners, one CPU each (default 2)")
    p.add_argument("--envs-per-runner", type=int, default=32, help="environments per runner (default 32)")
    p.add_argument("--rollout-fragment-length", type=int, default=100, help="steps per environment per sample (default 100)")
    p.add_argument("--reward", help="reward: paper, precision or jeyerl (default: the task's)")
    p.add_argument("--variant", action="append", default=[], help="clinical variant, e.g. cn6:right (repeatable)")
    p.add_argument("--motor-noise", type=float, default=0.0, help="signal-dependent motor noise k (default 0)")
    p.add_argument("--max-steps", type=int, help="episode length in 10 ms steps (default: the task's)")
    p.add_argument("--model", help=".osim model (default: the paper's)")
    p.add_argument("--lr", type=float, help="learning rate (default: PPO 3e-4, SAC RLlib's)")
    p.add_argument("--hidden", help="hidden layer widths, e.g. 64,64 (default RLlib's 256,256)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--runner",
        choices=sorted(RUNNERS),
        default="ocular",
        help="ocular's lean env runner with inference in Rust (default), the same with inference in torch "
        "(ocular-torch), or RLlib's own (rllib)",
    )
    p.add_argument("--out", default="rllib-run", help="output directory (default rllib-run)")
    p.add_argument("--address", help="Ray cluster address (default $RAY_ADDRESS, else a local Ray)")
    p.add_argument("--num-cpus", type=int, help="CPUs of a local Ray (default: all)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.iterations < 1:
        print("error: --iterations must be at least 1", file=sys.stderr)
        return 2
    import ray

    try:
        cfg = config(
            args.algo,
            args.task,
            env_runners=args.env_runners,
            envs_per_runner=args.envs_per_runner,
            rollout_fragment_length=args.rollout_fragment_length,
            seed=args.seed,
            runner=args.runner,
            lr=args.lr,
            hidden=[int(w) for w in args.hidden.split(",")] if args.hidden else None,
            reward=args.reward,
            variants=args.variant,
            motor_noise=args.motor_noise,
            max_steps=args.max_steps,
            model=str(Path(args.model).resolve()) if args.model else None,
        )
        # Fail here, not in a remote runner, on bad environment arguments.
        import gymnasium as gym

        gym.make_vec(TASKS[args.task], num_envs=1, vectorization_mode="vector_entry_point", **cfg.env_config).close()
    except Exception as e:  # noqa: BLE001 - reported, not raised
        print(f"error: {e}", file=sys.stderr)
        return 2
    address = args.address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _write_json(out / "run.json", {**vars(args), "ray": ray.__version__, "env_config": dict(cfg.env_config)})
    try:
        train(cfg, args.iterations, out)
    finally:
        ray.shutdown()
    print(f"wrote {out / 'result.json'} and {out / 'checkpoint'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
