"""ocular on Ray RLlib: the lean env runner against the environment, PPO on a
local Ray with two env runners, and a killed runner replaced."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("OCULAR_ALLOW_NO_RAY"):
    pytest.importorskip("ray.rllib")

import gymnasium as gym  # noqa: E402
import ray  # noqa: E402
from ray.rllib.utils.spaces.space_utils import unsquash_action  # noqa: E402

import ocular  # noqa: E402
from ocular.rllib import OcularEnvRunner, OcularTorchEnvRunner, config, main  # noqa: E402


def _replay(episodes, env_ids: list[list[str]], kwargs: dict, seed: int, space) -> float:
    """Replays env i's episodes (ids env_ids[i], in order) on a FixationEnv
    seeded seed + i; returns the largest observation or reward mismatch."""
    chunks: dict[str, list] = {}
    for ep in episodes:
        chunks.setdefault(ep.id_, []).append(ep)
    plain = {k: v for k, v in kwargs.items() if k not in ("threads", "autoreset_mode")}
    worst = 0.0
    for i, ids in enumerate(env_ids):
        env = ocular.FixationEnv(**plain)
        for j, eid in enumerate(ids):
            obs, _ = env.reset(seed=seed + i if j == 0 else None)
            cs = sorted(chunks[eid], key=lambda c: c.t_started)
            np.testing.assert_allclose(cs[0].get_observations(0), obs, atol=1e-6)
            t = 0
            for c in cs:
                assert c.t_started == t, "chunks continue where the last one stopped"
                acts = c.get_actions()
                for k in range(len(c)):
                    o, r, term, trunc, _ = env.step(unsquash_action(acts[k], space))
                    worst = max(worst, float(np.abs(o - c.get_observations(k + 1)).max()), abs(r - c.get_rewards(k)))
                    assert (term or trunc) == (c.is_done and k == len(c) - 1)
                t += len(c)
    return worst


@pytest.mark.parametrize("cls", [OcularEnvRunner, OcularTorchEnvRunner])
@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_lean_runner_chunks_replay_on_the_environment(algo: str, cls) -> None:
    # Fragments of 30 steps over 20-step episodes: chunks cut mid-episode,
    # resets on the step after an episode ends, episodes across sample() calls.
    # Inference in Rust (the default) and in torch.
    cfg = config(algo, env_runners=0, envs_per_runner=3, rollout_fragment_length=30, seed=7, max_steps=20)
    runner = cls(config=cfg)
    assert runner._lean_ok
    calls = [runner.sample() for _ in range(3)]
    episodes = [e for c in calls for e in c]
    assert all(sum(len(e) for e in c) == 90 for c in calls)
    # The first call: each env's first episode (done), then its second (ongoing).
    done, ongoing = calls[0][:3], calls[0][3:]
    assert all(e.is_done and len(e) == 20 for e in done) and len(ongoing) == 3
    env_ids = [[d.id_, o.id_] for d, o in zip(done, ongoing)]
    # Env i of the local runner (worker 0) is seeded 7 + i.
    space = runner.env.single_action_space
    assert _replay(episodes, env_ids, cfg.env_config, 7, space) < 1e-5
    lengths: dict[str, int] = {}
    for e in episodes:
        lengths[e.id_] = lengths.get(e.id_, 0) + len(e)
    assert all(lengths[e.id_] == 20 for e in episodes if e.is_done), "every finished episode has its 20 steps"
    for e in episodes:
        assert set(e.extra_model_outputs) >= {"action_logp", "action_dist_inputs"}
        assert np.all(np.isfinite(e.get_extra_model_outputs("action_logp")))
    m = runner.get_metrics()
    assert m["num_episodes"].peek() == sum(e.is_done for e in episodes)
    assert (runner.native_off is None) == (cls is OcularEnvRunner), runner.native_off
    runner.stop()


def _module_dist(runner, obs: np.ndarray):
    """The module's own distribution inputs and distribution at obs (torch)."""
    import torch
    from ray.rllib.core.columns import Columns

    with torch.no_grad():
        d = runner.module._forward_exploration({Columns.OBS: torch.from_numpy(obs)})[Columns.ACTION_DIST_INPUTS]
    return d.numpy(), runner.module.get_exploration_action_dist_cls().from_logits(d)


@pytest.mark.parametrize(
    "algo,model_config",
    [("PPO", {}), ("SAC", {}), ("PPO", {"fcnet_hiddens": [64, 32, 16], "fcnet_activation": "relu"}),
     ("PPO", {"fcnet_activation": "silu", "head_fcnet_hiddens": [32], "head_fcnet_activation": "elu"})],
)
def test_native_policy_matches_the_module(algo: str, model_config: dict) -> None:
    import torch

    cfg = config(algo, env_runners=0, envs_per_runner=4, seed=1).rl_module(model_config=model_config)
    runner = OcularEnvRunner(config=cfg)
    runner.sample()
    assert runner.native_off is None
    pol = runner._native
    obs = np.random.default_rng(0).uniform(-2, 2, (256, 27)).astype(np.float32)
    dist_cls = runner.module.get_exploration_action_dist_cls()
    space = runner.env.single_action_space
    # Draws, their environment actions and log-probabilities (at the initial
    # weights, where a squashed Gaussian's draws are not all saturated).
    actions, env_actions, logp, dist_inputs = pol.sample(obs)
    np.testing.assert_allclose(dist_inputs, _module_dist(runner, obs)[0], rtol=1e-5, atol=2e-6)
    np.testing.assert_allclose(env_actions, unsquash_action(actions, space), atol=1e-6)
    assert np.all((env_actions >= space.low) & (env_actions <= space.high))
    tlp = dist_cls.from_logits(torch.from_numpy(dist_inputs)).logp(torch.from_numpy(actions)).numpy()
    if algo == "SAC":
        # RLlib's logp of a squashed action unsquashes it (clamped near ±1):
        # compare where that is exact.
        assert np.all(np.abs(actions) <= 1.0)
        inner = np.abs(actions).max(axis=1) < 0.95
        assert inner.sum() >= 10
        np.testing.assert_allclose(logp[inner], tlp[inner], rtol=1e-4, atol=1e-3)
    else:
        np.testing.assert_allclose(logp, tlp, rtol=1e-5, atol=1e-4)
    # Trained modules are not at their initial weights: perturb them; the next
    # sample() copies them.
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in runner.module.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))
    runner.sample()
    assert runner.native_off is None
    # f32 sums in another order: agreement to ~1e-6 of the outputs' scale.
    ref = _module_dist(runner, obs)[0]
    np.testing.assert_allclose(pol.forward(obs), ref, rtol=1e-5, atol=2e-6 * np.abs(ref).max())
    runner.stop()


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_native_draws_follow_the_modules_distribution(algo: str) -> None:
    # 40 000 draws at one observation: per-dimension mean and standard deviation
    # of the (pre-squash, for SAC via atanh) Gaussian against the module's.
    runner = OcularEnvRunner(config=config(algo, env_runners=0, envs_per_runner=2, seed=2))
    runner.sample()
    n = 40_000
    obs = np.tile(np.random.default_rng(1).uniform(-1, 1, (1, 27)).astype(np.float32), (n, 1))
    ref, _ = _module_dist(runner, obs[:1])
    mean, std = ref[0, :12], np.exp(ref[0, 12:])
    if algo == "SAC":
        std = np.exp(np.clip(ref[0, 12:], -5, 2))
    a, _, _, _ = runner._native.sample(obs)
    u = np.arctanh(np.clip(a.astype(np.float64), -1 + 1e-7, 1 - 1e-7)) if algo == "SAC" else a.astype(np.float64)
    # 5 standard errors; the atanh of a saturated f32 tanh loses the tails.
    assert np.all(np.abs(u.mean(0) - mean) < 5 * std / np.sqrt(n) + (0.01 if algo == "SAC" else 0))
    assert np.all(np.abs(u.std(0) / std - 1) < (0.02 if algo == "SAC" else 5 / np.sqrt(2 * n)))
    runner.stop()


def test_native_runner_is_reproducible_from_the_seed() -> None:
    def actions(seed: int) -> np.ndarray:
        r = OcularEnvRunner(config=config("PPO", env_runners=0, envs_per_runner=3, rollout_fragment_length=25, seed=seed))
        eps = r.sample() + r.sample()
        r.stop()
        # Chunks come in a fixed order (finished, then ongoing, env by env).
        return np.concatenate([e.get_actions() for e in eps], axis=None)

    a, b, c = actions(5), actions(5), actions(6)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_runner_falls_back_to_torch_for_other_modules() -> None:
    # A layer-normed encoder is not a plain MLP: the torch loop samples it.
    cfg = config("PPO", env_runners=0, envs_per_runner=2, seed=3, max_steps=10).rl_module(
        model_config={"fcnet_use_layernorm": True}
    )
    runner = OcularEnvRunner(config=cfg)
    eps = runner.sample(num_timesteps=20)
    assert sum(len(e) for e in eps) == 20
    assert runner.native_off is not None and runner._native is None
    runner.stop()


def test_native_policy_reports_bad_input() -> None:
    w, b = np.zeros((24, 27), np.float32), np.zeros(24, np.float32)
    low, high = np.zeros(12, np.float32), np.ones(12, np.float32)
    pol = ocular._native.NativePolicy([(w, b, "linear")], "diag_gaussian", low, high)
    for bad in (
        lambda: ocular._native.NativePolicy([(w, b, "sigmoid")], "diag_gaussian", low, high),
        lambda: ocular._native.NativePolicy([(w, b, "linear")], "beta", low, high),
        lambda: ocular._native.NativePolicy([(w, b[:5], "linear")], "diag_gaussian", low, high),
        lambda: ocular._native.NativePolicy([(w, b, "linear")], "diag_gaussian", low[:6], high[:6]),
        lambda: ocular._native.NativePolicy([(w, b, "linear")], "diag_gaussian", high, low),
        lambda: ocular._native.NativePolicy([(w * np.nan, b, "linear")], "diag_gaussian", low, high),
        lambda: ocular._native.NativePolicy([], "diag_gaussian", low, high),
        lambda: pol.forward(np.zeros((2, 5), np.float32)),
        lambda: pol.set_weights([(w[:, :5], b, "linear")]),
    ):
        with pytest.raises(ValueError):
            bad()
    same = ocular.FixationVectorEnv(2, threads=1)
    with pytest.raises(ocular.ConfigError, match="next_step"):
        same.rollout(pol, same.reset(seed=0)[0], 10)
    nxt = ocular.FixationVectorEnv(2, threads=1, autoreset_mode="next_step")
    with pytest.raises(ocular.ConfigError, match="shape"):
        nxt.rollout(pol, np.zeros((3, 27), np.float32), 10)


def test_lean_runner_hands_over_to_rllibs_loop_and_back() -> None:
    # num_episodes sampling is RLlib's loop on the same next-step env; the lean
    # loop resets and goes on after it.
    runner = OcularEnvRunner(config=config("PPO", env_runners=0, envs_per_runner=2, seed=3, max_steps=10))
    a = runner.sample(num_timesteps=20)
    b = runner.sample(num_episodes=3)
    c = runner.sample(num_timesteps=20)
    assert sum(len(e) for e in a) == 20 and sum(len(e) for e in c) == 20
    assert len(b) >= 3 and all(e.is_done and len(e) == 10 for e in b)
    assert all(e.t_started == 0 for e in c), "the lean loop starts new episodes after RLlib's"
    # Random actions are RLlib's loop too, on freshly reset episodes.
    d = runner.sample(num_timesteps=20, random_actions=True)
    assert sum(len(e) for e in d) == 20 and all(e.t_started == 0 for e in d)
    assert runner.get_metrics()["num_episodes"].peek() == sum(e.is_done for e in a + b + c + d)
    runner.stop()


def _read(out: Path) -> list[dict]:
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_cli_two_ppo_iterations_on_two_env_runners(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ocular.rllib", "--algo", "PPO", "--iterations", "2", "--env-runners", "2",
           "--envs-per-runner", "2", "--rollout-fragment-length", "60", "--max-steps", "50", "--num-cpus", "2",
           "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "iter    2/2" in p.stdout
    rows = _read(out)
    assert [r["iteration"] for r in rows] == [1, 2]
    for r in rows:
        per = r["env_steps_per_runner_this_iter"]
        assert set(per) == {"1", "2"} and all(v > 0 for v in per.values()), per
        assert sum(per.values()) == r["env_steps_this_iter"] == 2 * 2 * 60
        assert r["env_steps_per_s"] > 0
    assert rows[1]["env_steps_sampled"] == rows[0]["env_steps_sampled"] + rows[1]["env_steps_this_iter"]
    assert {"policy_loss", "vf_loss"} <= set(rows[1]["losses"]), rows[1]["losses"]
    # 60 steps per environment and iteration over 50-step episodes: episodes end in both.
    assert all(math.isfinite(r["episode_return_mean"]) for r in rows)
    assert (out / "checkpoint" / "rllib_checkpoint.json").exists()
    run = json.loads((out / "run.json").read_text())
    assert run["env_config"]["autoreset_mode"] == "next_step"


def test_cli_reports_bad_arguments_before_starting_ray(tmp_path: Path) -> None:
    p = subprocess.run(
        [sys.executable, "-m", "ocular.rllib", "--variant", "palsy:XX", "--out", str(tmp_path / "x")],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 2 and "palsy:XX" in p.stderr
    assert not (tmp_path / "x").exists()


def test_killed_env_runner_is_replaced_and_training_goes_on(local_ray) -> None:
    algo = config("PPO", env_runners=2, envs_per_runner=2, rollout_fragment_length=50, restart_delay_s=0.5).build_algo()
    try:
        from ocular.rllib import iteration_record

        rec = iteration_record(algo.train(), algo, None)
        pids = dict(algo.env_runner_group.foreach_env_runner(lambda r: (r.worker_index, os.getpid()), local_env_runner=False))
        assert sorted(pids) == [1, 2]
        os.kill(pids[1], signal.SIGKILL)
        time.sleep(1.0)
        recs = [rec]
        # The others sample the whole batch until the new process is up
        # (three iterations on the 2-vCPU VM).
        deadline = time.time() + 120
        while time.time() < deadline:
            recs.append(iteration_record(algo.train(), algo, recs[-1]))
            if recs[-1]["healthy_env_runners"] == 2 and recs[-1]["env_runner_restarts"] >= 1 and all(
                v > 0 for v in recs[-1]["env_steps_per_runner_this_iter"].values()
            ) and len(recs[-1]["env_steps_per_runner_this_iter"]) == 2:
                break
        last = recs[-1]
        assert last["env_runner_restarts"] >= 1
        assert last["healthy_env_runners"] == 2
        new = dict(algo.env_runner_group.foreach_env_runner(lambda r: (r.worker_index, os.getpid()), local_env_runner=False))
        assert new[1] != pids[1] and new[2] == pids[2]
        assert all(v > 0 for v in last["env_steps_per_runner_this_iter"].values())
        assert all(r["env_steps_this_iter"] == 200 for r in recs), "no iteration lost its batch"
    finally:
        algo.stop()


def test_tune_sweep_example_runs_every_trial(tmp_path: Path) -> None:
    example = Path(__file__).resolve().parents[3] / "examples" / "rllib_tune_sweep.py"
    cmd = [sys.executable, str(example), "--iterations", "1", "--seeds", "1", "--rewards", "precision",
           "--variants", "none,cn6:right", "--envs-per-runner", "2", "--num-cpus", "2", "--out", str(tmp_path)]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    import csv

    with open(tmp_path / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["variant"] for r in rows) == ["cn6:right", "none"]
    assert all(r["error"] == "" and r["iterations"] == "1" and math.isfinite(float(r["episode_return_mean"])) for r in rows)


def test_iteration_record_by_hand() -> None:
    from ocular.rllib import RUNNER_STEPS, iteration_record

    class Group:
        def num_healthy_remote_workers(self) -> int:
            return 2

    class Algo:
        env_runner_group = Group()

    first = {
        "training_iteration": 1,
        "num_env_steps_sampled_lifetime": 400,
        "time_this_iter_s": 2.0,
        "env_runners": {"episode_return_mean": -12.5, "episode_len_mean": 100.0, "num_episodes": 2,
                        RUNNER_STEPS: {"2": 150, "1": 250}},
        "timers": {"env_runner_sampling_timer": 1.5},
        "fault_tolerance": {"num_remote_worker_restarts": 0},
    }
    r1 = iteration_record(first, Algo(), None)
    assert r1["env_steps_this_iter"] == 400 and r1["env_steps_per_s"] == 200.0
    assert list(r1["env_steps_per_runner"]) == ["1", "2"]
    assert r1["env_steps_per_runner_this_iter"] == {"1": 250, "2": 150}
    second = {
        "training_iteration": 2,
        "num_env_steps_sampled_lifetime": 1000,
        "time_this_iter_s": 4.0,
        "env_runners": {"episode_return_mean": float("nan"), RUNNER_STEPS: {"1": 500, "2": 500}},
        "fault_tolerance": {"num_remote_worker_restarts": 1},
    }
    r2 = iteration_record(second, Algo(), r1)
    assert r2["env_steps_this_iter"] == 600 and r2["env_steps_per_s"] == 150.0
    assert r2["env_steps_per_runner_this_iter"] == {"1": 250, "2": 350}
    assert r2["episode_return_mean"] == -12.5 and r2["episode_len_mean"] == 100.0, "no episode ended: the last window"
    assert r2["episodes_this_iter"] == 0 and r2["env_runner_restarts"] == 1 and r2["sample_time_s"] is None


def test_sac_learns_from_the_lean_runners_episodes(local_ray, tmp_path: Path) -> None:
    from ocular.rllib import train

    cfg = config("SAC", env_runners=1, envs_per_runner=2, rollout_fragment_length=50, max_steps=50)
    cfg = cfg.training(num_steps_sampled_before_learning_starts=100, train_batch_size_per_learner=64)
    rows = train(cfg, 3, tmp_path)
    # SAC's iterations sample 100 steps (2 × 50) at least, more while they
    # fill RLlib's minimum iteration time.
    steps = [r["env_steps_sampled"] for r in rows]
    assert steps[0] >= 100 and all(b > a and (b - a) % 100 == 0 for a, b in zip(steps, steps[1:]))
    assert all(r["env_steps_this_iter"] == sum(r["env_steps_per_runner_this_iter"].values()) for r in rows)
    # Learning starts after 100 steps: the critic and the actor were updated.
    assert {"qf_loss", "policy_loss"} <= set(rows[-1]["losses"]), rows[-1]["losses"]
    assert all(math.isfinite(r["episode_return_mean"]) for r in rows)
    assert (tmp_path / "checkpoint" / "rllib_checkpoint.json").exists()
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved == rows
