"""`python -m ocular.rllib` on a Ray cluster started apart from it, found
through RAY_ADDRESS, as docs/rllib.md sets one up (here a one-node cluster)."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

if os.environ.get("OCULAR_ALLOW_NO_RAY"):
    pytest.importorskip("ray.rllib")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_joins_the_cluster_at_ray_address(tmp_path: Path) -> None:
    ray_bin = str(Path(sys.executable).parent / "ray")
    port = _free_port()
    # Ray's socket paths must stay short: a temp dir directly under /tmp.
    temp = tempfile.mkdtemp(prefix="ocr", dir="/tmp")
    head = subprocess.Popen(
        [ray_bin, "start", "--head", "--block", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
         "--disable-usage-stats", f"--temp-dir={temp}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while subprocess.run([ray_bin, "status", f"--address={address}"], capture_output=True).returncode != 0:
            assert head.poll() is None, "the head node stopped"
            assert time.time() < deadline, "the head node did not come up"
            time.sleep(1)
        out = tmp_path / "run"
        env = {**os.environ, "RAY_ADDRESS": address}
        p = subprocess.run(
            [sys.executable, "-m", "ocular.rllib", "--iterations", "1", "--env-runners", "2", "--envs-per-runner", "2",
             "--rollout-fragment-length", "20", "--out", str(out)],
            capture_output=True, text=True, timeout=600, env=env,
        )
        assert p.returncode == 0, p.stderr[-3000:]
        assert "Connected to Ray cluster" in p.stderr + p.stdout
        rows = json.loads((out / "result.json").read_text())
        assert rows[0]["env_steps_per_runner_this_iter"] == {"1": 40, "2": 40}
    finally:
        head.terminate()
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            head.kill()
        shutil.rmtree(temp, ignore_errors=True)
