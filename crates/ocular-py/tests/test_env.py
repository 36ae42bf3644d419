"""The Python package: Gymnasium contract, determinism, parity with Rust, errors, vector env."""

from __future__ import annotations

import csv
import os
import pickle
import subprocess
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ocular

ROOT = Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "crates" / "ocular-sim" / "tests" / "golden"


def ocular_bin() -> Path:
    p = Path(os.environ.get("OCULAR_BIN", ROOT / "target" / "release" / "ocular"))
    if not p.exists():
        subprocess.run(["cargo", "build", "--release", "-p", "ocular-cli"], cwd=ROOT, check=True)
    return p


def actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 12)).astype(np.float32)


@pytest.mark.parametrize("env_id", ["ocular/Fixation-v0", "ocular/FixationJEyeRL-v0"])
def test_check_env_passes_without_warnings(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped)
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (27,)
    assert env.action_space.dtype == np.float32 and env.action_space.shape == (12,)


def test_rgb_array_render() -> None:
    env = gym.make("ocular/Fixation-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    a = np.full(12, 0.05, dtype=np.float32)
    a[0] = 1.0
    for _ in range(10):
        env.step(a)
    assert not np.array_equal(env.render(), frame)
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(render_mode="human")


def test_same_seed_same_episode() -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = gym.make("ocular/Fixation-v0")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions(30):
            obs, *_ = env.step(a)
            out.append(obs)
        return out

    a, b, c = run(5), run(5), run(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0][:3], c[0][:3])


def test_episode_truncates_after_100_steps_and_never_terminates() -> None:
    env = gym.make("ocular/Fixation-v0")
    env.reset(seed=0)
    for k, a in enumerate(actions(100), start=1):
        _, reward, terminated, truncated, info = env.step(a)
        assert not terminated
        assert truncated == (k == 100)
        assert isinstance(reward, float) and info["step"] == k
    assert set(info["reward_terms"]) == {
        "right_target", "left_target", "pog_pog", "vertical", "crossed",
        "deviation_deg", "vergence_error_deg", "effort", "total",
    }


def test_trajectory_equals_the_rust_cli_for_the_same_actions() -> None:
    acts = actions(25, seed=3)
    env = ocular.FixationEnv()
    obs, _ = env.reset(seed=0, options={"target": (1.0, 0.0, 0.0)})
    names = env.observation_names
    rows = [obs]
    for a in acts:
        rows.append(env.step(a)[0])
    with tempfile.TemporaryDirectory() as d:
        inp, out = Path(d) / "in.csv", Path(d) / "out.csv"
        with open(inp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(env._env.action_names and [n.removesuffix(".excitation") for n in env._env.action_names])
            for a in acts:
                w.writerow([repr(float(v)) for v in a])
        spec = env._env.spec()  # the environment's plant setting, given to the CLI
        cmd = [str(ocular_bin()), "simulate", "--excitations", str(inp), "--out", str(out)]
        cmd += ["--integrator", spec["integrator"], "--paths", spec["paths"]]
        subprocess.run(cmd, check=True, capture_output=True)
        with open(out) as f:
            table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    for k, (obs, row) in enumerate(zip(rows, table)):
        for i, n in enumerate(names[3:], start=3):
            assert obs[i] == pytest.approx(float(row[n]), abs=2e-6), f"row {k} {n}"


def test_plant_simulate_equals_the_cli() -> None:
    exc = np.loadtxt(GOLDEN / "pulse_step.excitations.csv", delimiter=",", skiprows=1)
    ours = ocular.Plant().simulate(exc)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out.csv"
        subprocess.run([str(ocular_bin()), "simulate", "--excitations", str(GOLDEN / "pulse_step.excitations.csv"), "--out", str(out)], check=True, capture_output=True)
        with open(out) as f:
            table = list(csv.DictReader(f))
    for name in ["rab_ad_duction", "lab_ad_duction.speed", "rLR.tendon_force", "RPOG.z"]:
        np.testing.assert_allclose(ours[name], [float(r[name]) for r in table], rtol=0, atol=1e-9)


def test_variants_reach_the_plant_and_the_environments_and_survive_pickling() -> None:
    exc = np.loadtxt(GOLDEN / "pulse_step.excitations.csv", delimiter=",", skiprows=1)
    specs = ["recess:rMR:5", "resect:rLR:5"]
    ours = ocular.Plant(variant=specs).simulate(exc)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out.csv"
        cmd = [str(ocular_bin()), "simulate", "--excitations", str(GOLDEN / "pulse_step.excitations.csv"),
               "--out", str(out), "--variant", specs[0], "--variant", specs[1]]
        subprocess.run(cmd, check=True, capture_output=True)
        with open(out) as f:
            table = list(csv.DictReader(f))
    # The CSV holds 13 significant digits.
    np.testing.assert_allclose(ours["rab_ad_duction"], [float(r["rab_ad_duction"]) for r in table], rtol=0, atol=1e-9)
    assert not np.array_equal(ours["rab_ad_duction"], ocular.Plant().simulate(exc)["rab_ad_duction"])

    env = gym.make("ocular/Fixation-v0", variant="cn6:right").unwrapped
    env.reset(seed=2)
    for _ in range(5):
        env.step(np.full(12, 0.4, dtype=np.float32))
    copy = pickle.loads(pickle.dumps(env))
    assert copy._env.spec()["variant"] == ["cn6:right"]
    for _ in range(5):
        a = env.step(np.full(12, 0.4, dtype=np.float32))
        b = copy.step(np.full(12, 0.4, dtype=np.float32))
        np.testing.assert_array_equal(a[0], b[0])
    vec = ocular.FixationVectorEnv(2, variant=["cn6:right"])
    vec.reset(seed=1)
    with pytest.raises(ocular.ConfigError, match="rZZ"):
        ocular.Plant(variant="weaken:rZZ:0.5")
    with pytest.raises(ocular.ConfigError, match="equator"):
        ocular.FixationEnv(variant=["recess:rMR:11"])
    with pytest.raises(ocular.ConfigError):
        ocular.Plant(variant=3)


def test_plant_with_elastic_tendons_equilibrates_like_opensim() -> None:
    damped = GOLDEN / "compliant" / "damped"
    plant = ocular.Plant(str(damped / "model.osim"))
    exc = np.loadtxt(damped / "pulse_step.excitations.csv", delimiter=",", skiprows=1)[:3]
    start = plant.simulate(exc)["rLR.fiber_length"][0]
    assert start == 0.1  # initializeState(): default_fiber_length
    eq = plant.simulate(exc, equilibrate=True)["rLR.fiber_length"][0]
    assert eq == pytest.approx(0.04287816028039443, abs=1e-9)  # OpenSim's equilibrateMuscles


def test_fixation_env_runs_a_model_with_elastic_tendons() -> None:
    from gymnasium.utils.env_checker import check_env

    env = ocular.FixationEnv(model=str(GOLDEN / "compliant" / "undamped" / "model.osim"))
    check_env(env, skip_render_check=True)
    env.reset(seed=1)
    for _ in range(5):
        obs, reward, terminated, truncated, _ = env.step(np.full(12, 0.3, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)


def test_the_upat_model_gives_spaces_that_follow_it() -> None:
    # Six muscles on the right eye, the left eye coupled to it.
    upat = str(ROOT / "models" / "upat" / "UPAT_Eye_Model_Passive_Pulleys_v4.osim")
    env = gym.make("ocular/Fixation-v0", model=upat, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.observation_space.shape == (21,) and env.action_space.shape == (6,)
    obs, _ = env.reset(seed=2)
    a = np.full(6, 0.05, dtype=np.float32)
    a[0] = 0.6
    for _ in range(20):
        obs, reward, _, _, info = env.step(a)
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    # The right eye turned (r_eye_add_abd) and the left followed.
    assert abs(obs[9]) > 1e-3 and obs[9] == obs[12]
    assert env.render().shape[2] == 3
    ego = gym.make("ocular/Fixation-v0", model=upat, observation="egocentric")
    assert ego.observation_space.shape == (26,)


def test_bad_inputs_raise_typed_errors() -> None:
    env = ocular.FixationEnv()
    with pytest.raises(ocular.ResetNeeded):
        env.step(np.zeros(12, dtype=np.float32))
    env.reset(seed=0)
    bad = np.full(12, 0.5, dtype=np.float32)
    bad[3] = np.nan
    with pytest.raises(ocular.InvalidActionError):
        env.step(bad)
    with pytest.raises(ocular.InvalidActionError):
        env.step(np.zeros(11, dtype=np.float32))
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(layout="sideways")
    with pytest.raises(ocular.ConfigError):
        env.reset(seed=0, options={"target": (1.0, 9.0, 0.0)})
    with pytest.raises(ocular.ModelError):
        ocular.FixationEnv(model="/nonexistent/model.osim")
    assert issubclass(ocular.InvalidActionError, ocular.OcularError)
    # Out-of-range finite actions are clipped and counted, not errors.
    _, _, _, _, info = env.step(np.full(12, 2.0, dtype=np.float32))
    assert info["clipped"] == 12


def test_a_plant_failure_truncates_the_episode_with_the_reason_in_info() -> None:
    # A tolerance no step can meet makes the integrator give up at once, as it
    # does when the model's dynamics run away in a tumbling globe.
    env = ocular.FixationEnv(tolerance=1e-300)
    obs0, info0 = env.reset(seed=0)
    assert "plant_error" not in info0
    obs, reward, terminated, truncated, info = env.step(np.full(12, 0.5, dtype=np.float32))
    assert truncated and not terminated
    assert "step size fell below" in info["plant_error"]
    np.testing.assert_array_equal(obs, obs0)
    assert np.isfinite(reward)
    with pytest.raises(ocular.ResetNeeded):
        env.step(np.full(12, 0.5, dtype=np.float32))
    assert env._env.spec()["plant_failure"] == "truncate"
    strict = ocular.FixationEnv(tolerance=1e-300, plant_failure="error")
    strict.reset(seed=0)
    with pytest.raises(ocular.SimulationError):
        strict.step(np.full(12, 0.5, dtype=np.float32))
    # The setting survives pickling (the spec re-creates the environment).
    assert pickle.loads(pickle.dumps(strict))._env.spec()["plant_failure"] == "error"
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(plant_failure="ignore")


def test_motor_noise_is_seeded_and_survives_pickling() -> None:
    env = gym.make("ocular/Saccade-v0", motor_noise=0.2).unwrapped
    env.reset(seed=4)
    for _ in range(5):
        env.step(np.full(12, 0.3, dtype=np.float32))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(10):
        a = env.step(np.full(12, 0.3, dtype=np.float32))
        b = copy.step(np.full(12, 0.3, dtype=np.float32))
        np.testing.assert_array_equal(a[0], b[0])
    quiet = gym.make("ocular/Saccade-v0").unwrapped
    quiet.reset(seed=4)
    noisy = gym.make("ocular/Saccade-v0", motor_noise=0.2).unwrapped
    noisy.reset(seed=4)
    u = np.full(12, 0.3, dtype=np.float32)
    assert not np.array_equal(quiet.step(u)[0], noisy.step(u)[0])
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(motor_noise=-1.0)


def test_pickled_env_continues_identically() -> None:
    env = gym.make("ocular/Fixation-v0").unwrapped
    env.reset(seed=7)
    for a in actions(10):
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions(20, seed=1):
        x, y = env.step(a), clone.step(a)
        assert np.array_equal(x[0], y[0]) and x[1] == y[1]


def test_native_vector_env_autoresets_in_the_same_step() -> None:
    venv = gym.make_vec("ocular/Fixation-v0", num_envs=3, vectorization_mode="vector_entry_point", max_steps=4)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=11)
    assert obs.shape == (3, 27) and obs.dtype == np.float32
    for k in range(4):
        obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all()
    assert info["final_obs"][0].shape == (27,)
    assert np.all(obs[:, 9:15] == 0.0), "autoreset observation starts at rest"
    venv.close()


def test_native_next_step_autoreset_matches_gymnasiums_sync_vector_env() -> None:
    native = gym.make_vec(
        "ocular/Fixation-v0", num_envs=2, vectorization_mode="vector_entry_point", max_steps=4, autoreset_mode="next_step"
    )
    assert native.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    sync = gym.make_vec("ocular/Fixation-v0", num_envs=2, vectorization_mode="sync", max_steps=4)
    assert sync.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    np.testing.assert_array_equal(native.reset(seed=3)[0], sync.reset(seed=3)[0])
    resets = 0
    for a in actions(11, seed=2):
        batch = np.stack([a, a[::-1]])
        n, s = native.step(batch), sync.step(batch)
        for x, y in zip(n[:4], s[:4]):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6)
        resets += int(not n[1].any() and not n[3].any() and n[4]["step"][0] == 0)
    assert resets == 2, "11 steps of 4-step episodes: two reset steps"
    with pytest.raises(ocular.ConfigError, match="autoreset_mode"):
        ocular.FixationVectorEnv(num_envs=1, autoreset_mode="disabled")


def test_vector_env_matches_single_envs_with_offset_seeds() -> None:
    venv = ocular.FixationVectorEnv(num_envs=2, threads=2)
    vobs, _ = venv.reset(seed=40)
    singles = [ocular.FixationEnv() for _ in range(2)]
    sobs = [e.reset(seed=40 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    acts = actions(10, seed=9)
    for a in acts:
        batch = np.stack([a, a[::-1]])
        vobs, *_ = venv.step(batch)
        sobs = [singles[0].step(a)[0], singles[1].step(a[::-1])[0]]
        np.testing.assert_array_equal(vobs, np.stack(sobs))


def test_async_vector_env_works_with_pickled_envs() -> None:
    venv = gym.vector.AsyncVectorEnv([lambda: gym.make("ocular/Fixation-v0")] * 2)
    obs, _ = venv.reset(seed=0)
    obs, *_ = venv.step(venv.action_space.sample())
    assert obs.shape == (2, 27)
    venv.close()


def test_short_stable_baselines3_training_run_completes(tmp_path: Path) -> None:
    sb3 = pytest.importorskip("stable_baselines3") if os.environ.get("OCULAR_ALLOW_NO_SB3") else __import__("stable_baselines3")
    from stable_baselines3.common.logger import configure

    env = gym.make("ocular/Fixation-v0", max_steps=50)
    model = sb3.TD3("MlpPolicy", env, learning_starts=200, train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu", verbose=0)
    # Without a logger of its own, SB3 leaves an empty SB3-<time> folder in the system's temp dir.
    model.set_logger(configure(str(tmp_path), []))
    model.learn(total_timesteps=1000)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


def test_tabulated_paths_pass_check_env_and_track_the_exact_plant() -> None:
    env = gym.make("ocular/Fixation-v0", paths="table")
    check_env(env.unwrapped)
    assert ocular._native.FixationEnv(paths="table").spec()["paths"] == "table:25"
    exc = np.loadtxt(GOLDEN / "pulse_step.excitations.csv", delimiter=",", skiprows=1)
    plant = ocular.Plant()
    exact = plant.simulate(exc, tolerance=1e-8)
    table = plant.simulate(exc, tolerance=1e-8, paths="table")
    for eye in ["R", "L"]:
        for axis in "xyz":
            col = f"{eye}POG.{axis}"
            # 1e-4 m at 1 m is 0.006°: the table's paths change gaze far less than
            # the 0.05° OpenSim agreement.
            np.testing.assert_allclose(table[col], exact[col], rtol=0, atol=1e-4)
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(paths="tables")


def test_the_integrator_can_be_chosen_and_is_kept_in_the_spec() -> None:
    env = gym.make("ocular/Fixation-v0", paths="table", integrator="rk4:2-3")
    check_env(env.unwrapped)
    assert env.unwrapped._env.spec()["integrator"] == "rk4:2-3"
    again = pickle.loads(pickle.dumps(env.unwrapped))
    assert again._env.spec()["integrator"] == "rk4:2-3"
    assert ocular._native.FixationEnv().spec()["integrator"] == "rk4:4"
    assert ocular._native.FixationEnv().spec()["paths"] == "table:25"
    exc = np.loadtxt(GOLDEN / "pulse_step.excitations.csv", delimiter=",", skiprows=1)
    plant = ocular.Plant()
    reference = plant.simulate(exc, tolerance=1e-8)
    fast = plant.simulate(exc, integrator="rk4:2-3", paths="table")
    for eye in ["R", "L"]:
        for axis in "xyz":
            col = f"{eye}POG.{axis}"
            # 0.05° of gaze is 8.7e-4 m at 1 m.
            np.testing.assert_allclose(fast[col], reference[col], rtol=0, atol=8.7e-4)
    for bad in [{"integrator": "rk4:3-2"}, {"integrator": "rk9"}, {"integrator": "rk4:3", "tolerance": 1e-4}]:
        with pytest.raises(ocular.ConfigError):
            ocular.FixationEnv(**bad)
    with pytest.raises(ocular.ConfigError):
        ocular._native.FixationVecEnv(2, integrator="nope")


def test_precision_task_and_egocentric_observation_by_name() -> None:
    env = gym.make("ocular/Fixation-v0", reward="precision", observation="egocentric")
    check_env(env.unwrapped)
    assert env.observation_space.shape == (32,)
    obs, info = env.reset(seed=0, options={"offset": [0.1, -0.2]})
    # The eyes at rest look along +x; the target lies (1, 0.1, -0.23) m from the right eye.
    assert np.isclose(obs[0], np.arctan2(-0.23, 1.0), atol=1e-6)
    _, reward, _, _, info = env.step(np.full(12, 0.05, dtype=np.float32))
    terms = info["reward_terms"]
    d = terms["deviation_deg"]
    expect = -(0.5 * sum(np.log1p(x / 0.1) + 0.1 * x for x in d)
               + 0.1 * max(0.0, abs(terms["vergence_error_deg"]) - 1.0))
    assert np.isclose(reward, expect, rtol=1e-9)
    assert env.unwrapped._env.spec()["reward"] == "precision"
    assert ocular._native.defaults()["precision"]["scale_deg"] == 0.1
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(observation="allocentric")
    with pytest.raises(ocular.ConfigError):
        ocular.FixationEnv(precision={"scale_deg": -1.0})


def test_the_fixation_controller_acts_like_a_policy_through_gymnasium() -> None:
    """The controller on a wrapped, normalised-action env fixates an off-centre
    target: mean deviation after step 20 well under a degree."""
    env = gym.make("ocular/Fixation-v0", normalized_actions=True, reward="precision")
    controller = ocular.FixationController(env)
    obs, info = env.reset(seed=0, options={"offset": (0.1, -0.1)})
    devs = []
    for step in range(60):
        action = controller(obs, info)
        assert action.shape == (12,) and action.dtype == np.float32
        assert np.all(action >= -1.0) and np.all(action <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        if step >= 20:
            devs.extend(info["deviation_deg"])
    assert np.mean(devs) < 0.2, np.mean(devs)
    with pytest.raises(ocular.ConfigError):
        ocular.FixationController(env, gain=0.0)
    with pytest.raises(ocular.ConfigError):
        ocular.FixationController(object())


@pytest.mark.parametrize(
    ("env_id", "steps"),
    [("ocular/Saccade-v0", 200), ("ocular/Pursuit-v0", 300), ("ocular/Vergence-v0", 200)],
)
def test_moving_target_tasks_pass_check_env_and_move_their_target(env_id: str, steps: int) -> None:
    """The movement tasks by name: Gymnasium's checks, the episode length, a
    target that moves, the controller following it, and pickling mid-episode."""
    env = gym.make(env_id)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (32,)
    controller = ocular.FixationController(env)
    obs, info = env.reset(seed=1)
    targets, devs, pending = [tuple(info["target"])], [], None
    for k in range(steps):
        obs, _, terminated, truncated, info = env.step(controller(obs, info))
        targets.append(tuple(info["target"]))
        devs.append(np.mean(info["deviation_deg"]))
        if pending is not None:
            assert np.array_equal(obs, pending)
            pending = None
        if k == 50:
            # A pickled copy takes the next step exactly as the original.
            copy = pickle.loads(pickle.dumps(env.unwrapped))
            pending = copy.step(controller(obs, info))[0]
        assert not terminated
    assert truncated
    assert len(set(targets)) > 2
    # Settled within 0.2° on the median step, whatever the target does.
    assert np.median(devs) < 0.2, np.median(devs)
    with pytest.raises(ocular.ConfigError):
        gym.make(env_id, movement={"interval_s": [0.5, 0.1]})


def test_an_env_records_sub_step_trajectories() -> None:
    """record(1): ten rows per step plus the reset's, with the target's columns;
    a sample that does not divide the control step is a ConfigError."""
    env = gym.make("ocular/Saccade-v0")
    with pytest.raises(ocular.ConfigError):
        env.unwrapped.record(3)
    env.unwrapped.record(1)
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    traj = env.unwrapped.trajectory()
    assert len(traj["time"]) == 51
    assert np.allclose(np.diff(traj["time"]), 1e-3)
    assert {"target.x", "RPOG.z", "rab_ad_duction"} <= set(traj)
