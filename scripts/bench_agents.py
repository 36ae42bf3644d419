#!/usr/bin/env python3
"""Side-by-side learners on the same task, machine and wall-clock budget.

Runs Stable-Baselines3's SAC or TD3 on ``ocular/Fixation-v0`` with the
precision reward and the egocentric observation (``--sb3 sac|td3``), or
ocular's own learner through ``ocular train`` (``--ocular sac|td3|ddpg-paper``),
for ``--minutes`` of training, and records the learning curve exactly as
``ocular train --eval-every`` does: the deterministic policy on the paper's
3×3 grid (one episode per cell, target exactly at (1, dy, dz) m, mean
deviation of both eyes after step 20), against training wall-clock time
(evaluations excluded) and environment steps, into ``DIR/curve.jsonl``.

``--table DIR…`` then reads several such run directories and prints the
deviation each reached after 1, 5, 10, 20 and 30 minutes (the last
evaluation at or before each; on the grid, and on nine targets from the
training distribution), as a Markdown table, and draws the curves
into ``curves.png`` when matplotlib is installed.

SB3 is a test dependency (``scripts/test`` installs it); its networks are
set to ocular's (256×256), batch 256, one update per step, its other
settings its defaults; torch runs on 2 threads.

    python scripts/bench_agents.py --sb3 sac --minutes 5 --seed 0 --out runs/sb3-sac-0
    python scripts/bench_agents.py --ocular sac --minutes 5 --seed 0 --out runs/ocular-sac-0
    python scripts/bench_agents.py --table runs/*
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASK = {"reward": "precision", "observation": "egocentric", "normalized_actions": True}
CELLS = [(dy, dz) for dy in (-0.1, 0.0, 0.1) for dz in (-0.1, 0.0, 0.1)]
MARKS_MIN = (1, 5, 10, 20, 30)


M64 = (1 << 64) - 1


def episode_seed(seed: int, k: int) -> int:
    """ocular_rl::train::episode_seed: SplitMix64 of the run seed and k."""
    z = (seed ^ (k * 0x9E3779B97F4A7C15)) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def episode_deviations(env, act, **reset) -> list[float]:
    """Both eyes' deviations (degrees) after step 20 of one episode of ``act``."""
    obs, _ = env.reset(**reset)
    devs = []
    for step in range(100):
        obs, _, terminated, truncated, info = env.step(act(obs))
        if step >= 20:
            devs.extend(info["deviation_deg"])
        if terminated or truncated:
            break
    return devs


def random_deviation(env, act, seed: int, episodes: int = 9) -> float:
    """Mean deviation after step 20 on training-distribution targets, as
    ``curve.jsonl``'s ``random_deg`` (episode k reset with ``episode_seed(seed + 1, k)``)."""
    import numpy as np

    devs = []
    for k in range(episodes):
        devs.extend(episode_deviations(env, act, seed=episode_seed(seed + 1, k)))
    return float(np.mean(devs))


def grid_deviation(env, act) -> tuple[float, float]:
    """Mean and worst-cell deviation (degrees) of ``act(obs)`` on the grid."""
    import numpy as np

    cells = [
        float(np.mean(episode_deviations(env, act, seed=0, options={"target": [1.0, dy, dz]})))
        for dy, dz in CELLS
    ]
    return float(np.mean(cells)), max(cells)


def run_sb3(algo: str, minutes: float, seed: int, out: Path, every_s: float) -> None:
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    import ocular  # noqa: F401  (registers the environments)

    torch.set_num_threads(2)
    env = gym.make("ocular/Fixation-v0", **TASK)
    probe = gym.make("ocular/Fixation-v0", **TASK)
    kwargs = dict(policy_kwargs={"net_arch": [256, 256]}, batch_size=256, seed=seed, verbose=0)
    if algo == "sac":
        model = SAC("MlpPolicy", env, **kwargs)
    else:
        noise = NormalActionNoise(np.zeros(12), 0.1 * np.ones(12))
        model = TD3("MlpPolicy", env, action_noise=noise, **kwargs)
    out.mkdir(parents=True, exist_ok=True)
    curve = open(out / "curve.jsonl", "w")

    class Clock(BaseCallback):
        """Stops at the budget; evaluates every ``every_s`` of training time."""

        def __init__(self) -> None:
            super().__init__()
            self.train_s = 0.0
            self.next_eval = every_s
            self.t = time.perf_counter()

        def _on_step(self) -> bool:
            now = time.perf_counter()
            self.train_s += now - self.t
            if self.train_s >= self.next_eval or self.train_s >= 60 * minutes:
                self.next_eval += every_s
                policy = lambda o: model.predict(o, deterministic=True)[0]  # noqa: E731
                mean, worst = grid_deviation(probe, policy)
                point = {
                    "random_deg": random_deviation(probe, policy, seed),
                    "episodes": self.num_timesteps // 100,
                    "env_steps": self.num_timesteps,
                    "wall_s": self.train_s,
                    "grid_deg": mean,
                    "worst_cell_deg": worst,
                }
                curve.write(json.dumps(point) + "\n")
                curve.flush()
            self.t = time.perf_counter()
            return self.train_s < 60 * minutes

    model.learn(total_timesteps=10**8, callback=Clock())


def run_ocular(agent: str, minutes: float, seed: int, out: Path) -> None:
    binary = Path(os.environ.get("OCULAR_BIN", ROOT / "target" / "release" / "ocular"))
    subprocess.run(
        [str(binary), "train", "--agent", agent, "--episodes", "1000000",
         "--seed", str(seed), "--eval-every", "20", "--minutes", str(minutes),
         "--quiet", "--out", str(out)],
        check=True,
    )


def table(dirs: list[Path]) -> None:
    rows, curves = [], []
    for d in dirs:
        points = [json.loads(l) for l in open(d / "curve.jsonl")]
        marks = []
        for m in MARKS_MIN:
            before = [p for p in points if p["wall_s"] <= 60 * m]
            reached = points and points[-1]["wall_s"] >= 60 * m - 30
            if before and reached:
                p = before[-1]
                rnd = f" / {p['random_deg']:.2f}" if "random_deg" in p else ""
                marks.append(f"{p['grid_deg']:.2f}{rnd}")
            else:
                marks.append("")
        rate = points[-1]["env_steps"] / max(points[-1]["wall_s"], 1e-9)
        rows.append((d.name, marks, rate))
        curves.append((d.name, points))
    print("grid / training-distribution targets, mean deviation (°)\n")
    print("| run | " + " | ".join(f"{m} min" for m in MARKS_MIN) + " | steps/s |")
    print("|---|" + "---|" * (len(MARKS_MIN) + 1))
    for name, marks, rate in rows:
        print(f"| {name} | " + " | ".join(marks) + f" | {rate:.0f} |")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, points in curves:
        axes[0].plot([p["wall_s"] / 60 for p in points], [p["grid_deg"] for p in points], label=name)
        axes[1].plot([p["env_steps"] for p in points], [p["grid_deg"] for p in points], label=name)
    for ax, xl in zip(axes, ["training time (min)", "environment steps"]):
        ax.set_xlabel(xl)
        ax.set_ylabel("grid deviation (°)")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(dirs[0].parent / "curves.png", dpi=120)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--sb3", choices=["sac", "td3"])
    g.add_argument("--ocular", choices=["sac", "td3", "ddpg-paper"])
    g.add_argument("--table", nargs="+", type=Path)
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every-s", type=float, default=20.0, help="SB3: evaluation interval, s of training")
    p.add_argument("--out", type=Path)
    a = p.parse_args()
    if a.table:
        table(a.table)
        return
    if a.out is None:
        sys.exit("--out is required")
    if a.sb3:
        run_sb3(a.sb3, a.minutes, a.seed, a.out, a.every_s)
    else:
        run_ocular(a.ocular, a.minutes, a.seed, a.out)


if __name__ == "__main__":
    main()
