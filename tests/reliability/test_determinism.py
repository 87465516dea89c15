"""Determinism everywhere: the same seed gives the same trajectory in a fresh process, in
``gym.make_vec``'s sync, async and native modes, through SB3's SubprocVecEnv, and after a
pickle round trip mid-episode."""

from __future__ import annotations

import hashlib
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401

ROOT = Path(__file__).resolve().parents[2]
ACTIONS = np.random.default_rng(42).uniform(-0.4, 0.4, size=(150, 2)).astype(np.float32)
CORE_IDS = ("agv_env/RandomRoad-v0", "agv_env/SineHeading-v0")

_ROLLOUT = """
import hashlib, sys
import gymnasium as gym
import numpy as np
import agv_env
env_id, seed = sys.argv[1], int(sys.argv[2])
actions = np.random.default_rng(42).uniform(-0.4, 0.4, size=(150, 2)).astype(np.float32)
env = gym.make(env_id, randomize=True)
obs, _ = env.reset(seed=seed)
h = hashlib.sha256(obs.tobytes())
for a in actions:
    obs, r, te, tr, info = env.step(a)
    h.update(obs.tobytes()); h.update(np.float64(r).tobytes())
    if te or tr:
        obs, _ = env.reset()
print(h.hexdigest())
"""


def _digest(env_id: str, seed: int) -> str:
    env = gym.make(env_id, randomize=True)
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256(obs.tobytes())
    for a in ACTIONS:
        obs, r, te, tr, _ = env.step(a)
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
        if te or tr:
            obs, _ = env.reset()
    return h.hexdigest()


@pytest.mark.parametrize("env_id", [*CORE_IDS, "agv_env/Highway-v0"])
def test_a_fresh_process_gives_the_same_trajectory(env_id: str) -> None:
    out = subprocess.run([sys.executable, "-c", _ROLLOUT, env_id, "11"], capture_output=True, text=True,
                         check=True, cwd=ROOT, timeout=300).stdout.strip()
    assert out == _digest(env_id, 11)
    assert _digest(env_id, 11) != _digest(env_id, 12)


def _single_trajectories(env_id: str, seed: int, n: int, steps: int) -> np.ndarray:
    out = np.zeros((n, steps + 1, 19 if env_id in CORE_IDS else 21), np.float32)
    for i in range(n):
        env = gym.make(env_id, randomize=True)
        out[i, 0], _ = env.reset(seed=seed + i)
        for k in range(steps):
            out[i, k + 1], _, te, tr, _ = env.step(ACTIONS[k])
            assert not (te or tr)
    return out


@pytest.mark.parametrize(("env_id", "modes", "n", "steps"), [
    (CORE_IDS[0], ("native", "sync", "async"), 3, 60),
    (CORE_IDS[1], ("native", "sync", "async"), 3, 60),
    ("agv_env/Highway-v0", ("sync", "async"), 2, 40),  # no native vector env: each sub-env owns a road
])
def test_make_vec_modes_agree_with_single_envs(env_id: str, modes: tuple[str, ...], n: int, steps: int) -> None:
    expected = _single_trajectories(env_id, 5, n, steps)
    for mode in modes:
        kwargs = {} if mode == "native" else {"vectorization_mode": mode}
        envs = gym.make_vec(env_id, num_envs=n, randomize=True, **kwargs)
        obs, _ = envs.reset(seed=5)
        got = [obs]
        for k in range(steps):
            obs, *_ = envs.step(np.tile(ACTIONS[k], (n, 1)))
            got.append(obs)
        envs.close()
        np.testing.assert_array_equal(np.stack(got, axis=1), expected, err_msg=mode)


def test_parallel_vector_env_with_autoresets_agrees_with_single_envs() -> None:
    """More than SERIAL_MAX_ENVS sub-envs (the parallel kernels), short episodes: every sub-env's
    autoresets draw and build new roads (several in one call, shared among the threads), and each
    sub-env still follows a single env of its seed that resets itself, bit for bit."""
    from agv_env._backend import SERIAL_MAX_ENVS

    n, steps, kwargs = SERIAL_MAX_ENVS + 4, 130, {"randomize": True, "horizon": 0.4}
    actions = np.random.default_rng(8).uniform(-0.4, 0.4, (steps, n, 2)).astype(np.float32)
    envs = gym.make_vec("agv_env/RandomRoad-v0", num_envs=n, **kwargs)
    assert envs.unwrapped.core.kernels.origin == "jit"
    obs, _ = envs.reset(seed=5)
    got, ends = [obs], 0
    for k in range(steps):
        obs, _, te, tr, _ = envs.step(actions[k])
        got.append(obs)
        ends += int(np.sum(te | tr))
    assert ends >= 2 * n
    for i in range(n):
        env = gym.make("agv_env/RandomRoad-v0", **kwargs)
        expected, done = [env.reset(seed=5 + i)[0]], False
        for k in range(steps):
            if done:
                expected.append(env.reset()[0])
                done = False
            else:
                o, _, te, tr, _ = env.step(actions[k, i])
                expected.append(o)
                done = te or tr
        np.testing.assert_array_equal(np.stack(got)[:, i], np.stack(expected), err_msg=f"sub-env {i}")


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["agv_env/RandomRoad-v0", "agv_env/Racetrack-v0"])
def test_sb3_subproc_vec_env_agrees_with_single_envs(env_id: str) -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    n, steps = 2, 50
    expected = _single_trajectories(env_id, 3, n, steps)
    # "module:id": a fresh worker process imports agv_env (which registers the ids) before the lookup
    venv = make_vec_env(f"agv_env:{env_id}", n_envs=n, seed=3, vec_env_cls=SubprocVecEnv,
                        env_kwargs={"randomize": True})
    got = [venv.reset()]
    for k in range(steps):
        obs, *_ = venv.step(np.tile(ACTIONS[k], (n, 1)).astype(np.float32))
        got.append(obs)
    venv.close()
    np.testing.assert_array_equal(np.stack(got, axis=1), expected)


@pytest.mark.parametrize("env_id", [*CORE_IDS, "agv_env/Highway-v0", "agv_env/HighwayLaneKeeping-v0"])
def test_envs_pickle_mid_episode_and_continue_identically(env_id: str) -> None:
    env = gym.make(env_id, randomize=True)
    env.reset(seed=2)
    for a in ACTIONS[:40]:
        env.step(a)
    twin = pickle.loads(pickle.dumps(env))
    for a in ACTIONS[40:]:
        o1, r1, te1, tr1, i1 = env.step(a)
        o2, r2, te2, tr2, i2 = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1) == (r2, te2, tr2) and i1 == i2
        if te1 or tr1:
            break


def test_vector_env_pickles_mid_episode_and_continues_identically() -> None:
    envs = gym.make_vec("agv_env/RandomRoad-v0", num_envs=4, randomize=True)
    envs.reset(seed=0)
    for a in ACTIONS[:30]:
        envs.step(np.tile(a, (4, 1)))
    twin = pickle.loads(pickle.dumps(envs))
    for a in ACTIONS[30:90]:
        o1, r1, *_ = envs.step(np.tile(a, (4, 1)))
        o2, r2, *_ = twin.step(np.tile(a, (4, 1)))
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
