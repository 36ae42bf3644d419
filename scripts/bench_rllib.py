#!/usr/bin/env python3
"""Sampling throughput of ocular on Ray RLlib (docs/rllib.md).

Part 1, one env runner in this process, E environments on one core, steps/s of:

* ``vector env``: ocular's native Python vector env alone (no policy), with
  excitations drawn as the untrained policy's;
* ``vector env + policy``: the same env driven by the RLlib module's forward
  pass and action sampling in a plain loop (the work any sampler must do);
* ``OcularEnvRunner``: ``sample()`` of ocular's env runner, inference in Rust;
* ``OcularEnvRunner, torch``: the same runner with inference in torch
  (``OcularTorchEnvRunner``);
* ``SingleAgentEnvRunner``: ``sample()`` of RLlib's own env runner on the same env.

Part 2, K remote env runners on a local Ray: steps/s of the whole group
sampling in parallel (``foreach_env_runner(sample)``, no learning), K = 1, 2;
and, for the machine's own ceiling, two plain processes stepping the vector
env at once against one. One runner kind at a time, as in training.

Rounds are interleaved; rates are medians over rounds and ratios medians of
the ratios within a round. Usage:
    python scripts/bench_rllib.py [--envs 8,32,128] [--seconds 1.5] [--rounds 7] [--runners …] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
import torch


def timed(fn, seconds: float) -> float:
    fn()  # warm
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += fn()
    return n / (time.perf_counter() - t0)


def part1(envs: list[int], seconds: float, rounds: int, algo: str, hidden: list[int] | None) -> dict:
    import gymnasium as gym
    from ray.rllib.core.columns import Columns
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    from ocular.rllib import TASKS, OcularEnvRunner, OcularTorchEnvRunner, config

    torch.set_num_threads(1)
    out = {}
    for e in envs:
        cfg = config(algo, env_runners=0, envs_per_runner=e, hidden=hidden)
        lean = OcularEnvRunner(config=cfg)
        lean_torch = OcularTorchEnvRunner(config=cfg)
        stock = SingleAgentEnvRunner(config=config(algo, env_runners=0, envs_per_runner=e, runner="rllib", hidden=hidden))
        venv = gym.make_vec(TASKS["fixation"], num_envs=e, vectorization_mode="vector_entry_point", **cfg.env_config)
        venv.reset(seed=0)
        rng = np.random.default_rng(0)
        module = lean.module
        module.eval()
        dist_cls = module.get_exploration_action_dist_cls()
        space = venv.single_action_space
        obs = [venv.reset(seed=0)[0]]

        def env_only() -> int:
            # Excitations distributed as the untrained policy's (a standard
            # normal, unsquashed from [-1, 1]), which the plant's cost depends on.
            for _ in range(100):
                venv.step(unsquash_action(rng.standard_normal((e, 12), dtype=np.float32), space))
            return 100 * e

        def env_policy() -> int:
            for _ in range(100):
                with torch.no_grad():
                    o = module._forward_exploration({Columns.OBS: torch.from_numpy(obs[0])})
                    d = dist_cls.from_logits(o[Columns.ACTION_DIST_INPUTS])
                    a = d.sample()
                    d.logp(a)
                obs[0] = venv.step(unsquash_action(a.numpy(), space))[0]
            return 100 * e

        def sample(r) -> int:
            # As in training: the metrics are collected after each sample
            # (else the runner's episode caches grow and slow it down).
            n = sum(len(ep) for ep in r.sample())
            r.get_metrics()
            return n

        cases = {
            "vector env": env_only,
            "vector env + policy": env_policy,
            "OcularEnvRunner": lambda: sample(lean),
            "OcularEnvRunner, torch": lambda: sample(lean_torch),
            "SingleAgentEnvRunner": lambda: sample(stock),
        }
        got: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(rounds):
            for k, fn in cases.items():
                got[k].append(timed(fn, seconds))
        out[e] = {k: statistics.median(v) for k, v in got.items()}
        # Ratios within a round, where the machine was the same.
        for name, num, den in (
            ("OcularEnvRunner / vector env", "OcularEnvRunner", "vector env"),
            ("OcularEnvRunner, torch / vector env", "OcularEnvRunner, torch", "vector env"),
            ("OcularEnvRunner, torch / vector env + policy", "OcularEnvRunner, torch", "vector env + policy"),
            ("SingleAgentEnvRunner / vector env", "SingleAgentEnvRunner", "vector env"),
        ):
            out[e][name] = statistics.median(a / b for a, b in zip(got[num], got[den]))
        row = "  ".join(f"{k} {v:8.0f}" for k, v in out[e].items() if "/" not in k)
        ratios = "  ".join(f"{out[e][k]:.2f}" for k in out[e] if "/" in k)
        print(f"E={e:<3} {row}  ratios (native/env, torch/env, torch/env+policy, rllib/env) {ratios}", flush=True)
        venv.close()
        if lean.native_off is not None:
            raise SystemExit(f"native inference is off: {lean.native_off}")
        lean.stop()
        lean_torch.stop()
        stock.stop()
    return out


def _env_process(e: int, seconds: float, q) -> None:
    import gymnasium as gym

    import ocular  # noqa: F401

    venv = gym.make_vec("ocular/Fixation-v0", num_envs=e, vectorization_mode="vector_entry_point", threads=1)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(rng.random((e, 12), dtype=np.float32))
        n += e
    q.put(n / (time.perf_counter() - t0))


def _plain(ctx, k: int, e: int, seconds: float) -> float:
    """k plain processes stepping the vector env at once: their summed steps/s."""
    q = ctx.Queue()
    ps = [ctx.Process(target=_env_process, args=(e, seconds, q)) for _ in range(k)]
    for p in ps:
        p.start()
    total = sum(q.get() for _ in ps)
    for p in ps:
        p.join()
    return total


def part2(e: int, seconds: float, rounds: int, algo: str, runners: list[str]) -> dict:
    """K = 1, 2 remote runners of each kind, and K = 1, 2 plain processes (what
    the machine gives two single-threaded workers, Ray or not), in the same
    rounds. One kind at a time: as in training, only its runners are alive."""
    import multiprocessing as mp

    import ray

    from ocular.rllib import config

    ctx = mp.get_context("spawn")
    # Three logical CPUs hold a K = 1 and a K = 2 runner group at once (on two
    # cores); a group samples only when asked.
    ray.init(num_cpus=3, include_dashboard=False, log_to_driver=False)

    def one(r) -> int:
        n = sum(len(ep) for ep in r.sample())
        r.get_metrics()
        return n

    out = {}
    try:
        for runner in runners:
            algos = {k: config(algo, env_runners=k, envs_per_runner=e, runner=runner).build_algo() for k in (1, 2)}
            got: dict = {key: [] for key in ("K=1", "K=2", "plain K=1", "plain K=2")}
            for _ in range(rounds):
                for k, a in algos.items():
                    group = a.env_runner_group
                    got[f"K={k}"].append(
                        timed(lambda g=group: sum(g.foreach_env_runner(one, local_env_runner=False)), seconds)
                    )
                for k in (1, 2):
                    got[f"plain K={k}"].append(_plain(ctx, k, e, 2 * seconds))
            for a in algos.values():
                a.stop()
            sp = [b / a for a, b in zip(got["K=1"], got["K=2"])]
            ceiling = [b / a for a, b in zip(got["plain K=1"], got["plain K=2"])]
            o = out[runner] = {
                **{k: statistics.median(v) for k, v in got.items()},
                "speedup": statistics.median(sp),
                "plain speedup": statistics.median(ceiling),
                "speedup_over_plain": statistics.median(x / c for x, c in zip(sp, ceiling)),
                "speedups": sp,
                "plain speedups": ceiling,
            }
            print(
                f"{runner}: K=1 {o['K=1']:8.0f}  K=2 {o['K=2']:8.0f}  speedup {o['speedup']:.2f}"
                f"  (rounds {min(sp):.2f}–{max(sp):.2f}); plain processes {o['plain K=1']:8.0f} {o['plain K=2']:8.0f}"
                f"  speedup {o['plain speedup']:.2f} (rounds {min(ceiling):.2f}–{max(ceiling):.2f});"
                f" ratio of the two {o['speedup_over_plain']:.2f}",
                flush=True,
            )
    finally:
        ray.shutdown()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", default="8,32,128", help="environments per runner, part 1 (default 8,32,128)")
    p.add_argument("--scale-envs", type=int, default=32, help="environments per runner, part 2 (default 32)")
    p.add_argument("--seconds", type=float, default=1.5, help="seconds per case and round (default 1.5)")
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default 7)")
    p.add_argument("--algo", default="PPO")
    p.add_argument("--hidden", help="hidden layer widths, e.g. 64,64 (default RLlib's 256,256)")
    p.add_argument("--runners", default="ocular,ocular-torch,rllib", help="part 2 runners (default ocular,ocular-torch,rllib)")
    p.add_argument("--skip", choices=("1", "2"), help="skip a part")
    p.add_argument("--json", help="write the numbers here")
    a = p.parse_args()
    hidden = [int(w) for w in a.hidden.split(",")] if a.hidden else None
    res = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs", "algo": a.algo, "hidden": hidden}
    if a.skip != "1":
        res["per_runner"] = part1([int(x) for x in a.envs.split(",")], a.seconds, a.rounds, a.algo, hidden)
    if a.skip != "2":
        res["scaling"] = part2(a.scale_envs, a.seconds, a.rounds, a.algo, a.runners.split(","))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
