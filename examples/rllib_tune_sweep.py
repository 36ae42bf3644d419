#!/usr/bin/env python3
"""A Ray Tune sweep of RLlib PPO on ocular: seeds × rewards × clinical variants.

Every trial is one PPO run on the fixation task (ocular.rllib.config), with
its own env runners; Tune places the trials on whatever cluster Ray is
connected to. Locally:

    python examples/rllib_tune_sweep.py --iterations 20

On a cluster (docs/rllib.md): start Ray on every machine, then on the head
node

    RAY_ADDRESS=auto python examples/rllib_tune_sweep.py --iterations 200 --env-runners 8

It prints the best trial by mean episode return and writes a table of every
trial's last result to OUT/sweep.csv.
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

import ray
from ray import tune
from ray.rllib.algorithms.ppo import PPO

from ocular.rllib import config


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=10, help="PPO iterations per trial (default 10)")
    p.add_argument("--seeds", type=int, default=2, help="seeds per setting (default 2)")
    p.add_argument("--rewards", default="paper,precision", help="rewards to sweep (default paper,precision)")
    p.add_argument("--variants", default="none,cn6:right", help="clinical variants to sweep; 'none' is the healthy plant")
    p.add_argument("--env-runners", type=int, default=1, help="env runners per trial (default 1)")
    p.add_argument("--envs-per-runner", type=int, default=8)
    p.add_argument("--max-concurrent", type=int, default=0, help="trials at once (default: as many as the CPUs allow)")
    p.add_argument("--out", default="rllib-sweep", help="output directory (default rllib-sweep)")
    p.add_argument("--num-cpus", type=int, help="CPUs of a local Ray (default: all)")
    a = p.parse_args()

    if os.environ.get("RAY_ADDRESS"):
        ray.init()
    else:
        ray.init(num_cpus=a.num_cpus, include_dashboard=False)

    variants = [[] if v == "none" else [v] for v in a.variants.split(",")]
    cfg = config("PPO", "fixation", env_runners=a.env_runners, envs_per_runner=a.envs_per_runner)
    # Tune expands every grid_search: seeds × rewards × variants trials.
    cfg = cfg.environment(
        env_config={
            **cfg.env_config,
            "reward": tune.grid_search(a.rewards.split(",")),
            "variant": tune.grid_search(variants),
        }
    ).debugging(seed=tune.grid_search(list(range(a.seeds))))

    out = Path(a.out).resolve()
    tuner = tune.Tuner(
        PPO,  # the class: naming it "PPO" would import every RLlib algorithm
        param_space=cfg,
        tune_config=tune.TuneConfig(max_concurrent_trials=a.max_concurrent or None),
        run_config=tune.RunConfig(
            name="ocular-sweep",
            storage_path=str(out),
            stop={"training_iteration": a.iterations},
            checkpoint_config=tune.CheckpointConfig(checkpoint_at_end=True),
            verbose=1,
        ),
    )
    results = tuner.fit()

    rows = []
    for r in results:
        env = r.config["env_config"]
        rows.append(
            {
                "seed": r.config["seed"],
                "reward": env["reward"],
                "variant": "+".join(env["variant"]) or "none",
                "iterations": r.metrics.get("training_iteration"),
                "env_steps": r.metrics.get("num_env_steps_sampled_lifetime"),
                "episode_return_mean": float(r.metrics.get("env_runners", {}).get("episode_return_mean", "nan")),
                "error": repr(r.error) if r.error else "",
            }
        )
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    for row in rows:
        print(row)
    best = results.get_best_result(metric="env_runners/episode_return_mean", mode="max")
    print("best:", best.config["env_config"]["reward"], best.config["env_config"]["variant"], "seed", best.config["seed"])
    print(f"wrote {out / 'sweep.csv'}")
    ray.shutdown()


if __name__ == "__main__":
    main()
