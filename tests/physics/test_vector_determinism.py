"""Determinism, the vector env and the SB3 adapter, and the fast path against the interpreter."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import agv_env  # noqa: F401
from agv_env import INFO_FIELDS


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[np.ndarray, list[float]]:
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if terminated or truncated:
            break
    return np.array(out), rewards


@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_same_seed_same_trajectory_bit_for_bit(mode: str) -> None:
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (300, 2)).astype(np.float32)
    kwargs = {"action_mode": mode, "randomize": True, "obs_noise": 0.001}
    o1, r1 = rollout(gym.make("agv_env/FigureEight-v0", **kwargs), 7, actions)
    o2, r2 = rollout(gym.make("agv_env/FigureEight-v0", **kwargs), 7, actions)
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2


@pytest.mark.parametrize("n", [5, 11])  # the serial kernels (up to _backend.SERIAL_MAX_ENVS), the parallel ones
@pytest.mark.parametrize("env_id", ["agv_env/SineHeading-v0", "agv_env/DoubleLaneChange-v0"])
def test_vector_sub_env_i_equals_single_env_seed_plus_i(env_id: str, n: int) -> None:
    from agv_env import _backend

    seed, steps = 11, 120
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.3, (steps, n, 2)).astype(np.float32)
    kwargs = {"action_mode": "setpoint", "randomize": True}
    envs = gym.make_vec(env_id, num_envs=n, **kwargs)
    assert (envs.unwrapped.core.kernels.step.__name__ == "_step_impl_parallel") == (n > _backend.SERIAL_MAX_ENVS)
    vobs, _ = envs.reset(seed=seed)
    vec = [vobs]
    for k in range(steps):
        vobs, *_ = envs.step(actions[k])
        vec.append(vobs)
    vec_arr = np.array(vec)
    for i in range(n):
        single, _ = rollout(gym.make(env_id, **kwargs), seed + i, actions[:, i])
        np.testing.assert_array_equal(single, vec_arr[: len(single), i])


def test_vector_env_is_native_and_autoresets_next_step() -> None:
    envs = gym.make_vec("agv_env/Circle-v0", num_envs=3, action_mode="ideal", max_lateral_error=0.5)
    assert type(envs.unwrapped).__name__ == "TrackingVectorEnv"
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert obs.shape == (3, 19) and obs.dtype == np.float32
    steer = np.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0]], np.float32)  # env 1 leaves the corridor
    for _ in range(200):
        obs, rewards, terminated, truncated, info = envs.step(steer)
        if terminated[1]:
            break
    assert terminated[1] and not terminated[0] and not terminated[2]
    assert set(INFO_FIELDS) <= set(info) and info["_lateral_error"].all()
    assert abs(info["lateral_error"][1]) > 0.5
    t_before = info["t"].copy()
    obs, rewards, terminated, truncated, info = envs.step(steer)
    assert info["t"][1] == 0.0 and rewards[1] == 0.0 and not terminated[1]  # reset, action ignored
    assert info["t"][0] == pytest.approx(t_before[0] + 0.01)
    assert envs.observation_space.contains(obs)
    with pytest.raises(ValueError, match="not finite"):
        envs.step(np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]], np.float32))
    envs.close()


def test_vector_env_rewards_info_and_bounds_at_scale() -> None:
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=256)
    obs, _ = envs.reset(seed=3)
    for _ in range(30):
        obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        np.testing.assert_allclose(rewards, sum(info["rewards"].values()))
    assert rewards.dtype == np.float64 and terminated.dtype == np.bool_


def test_sb3_adapter_matches_vector_env_and_reports_terminal_obs() -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    from agv_env.sb3 import TrackingVecEnv

    n = 4
    venv = TrackingVecEnv(n, scenario="circle", action_mode="ideal", max_lateral_error=0.5)
    venv.seed(5)
    obs = venv.reset()
    single = gym.make("agv_env/Circle-v0", action_mode="ideal", max_lateral_error=0.5)
    for i in range(n):
        o, _ = single.reset(seed=5 + i)
        np.testing.assert_array_equal(obs[i], o)
    actions = np.zeros((n, 2), np.float32)
    actions[2, 0] = -1.0
    for _ in range(200):
        obs, rewards, dones, infos = venv.step(actions)
        if dones[2]:
            break
    assert dones[2] and "terminal_observation" in infos[2] and infos[2]["TimeLimit.truncated"] is False
    assert abs(infos[2]["terminal_observation"][3]) == pytest.approx(0.5)
    assert infos[2]["t"] > 0 and obs[2][3] != infos[2]["terminal_observation"][3]  # already reset
    norm = VecNormalize(TrackingVecEnv(2, scenario="sine_heading"))
    norm.reset()
    o, r, d, _ = norm.step(np.zeros((2, 2), np.float32))
    assert o.shape == (2, 19) and np.all(np.isfinite(o))


def test_sb3_adapter_truncation_flag() -> None:
    from agv_env.sb3 import TrackingVecEnv

    venv = TrackingVecEnv(2, scenario="constant_heading", heading=0.0, action_mode="ideal", horizon=0.05)
    venv.reset()
    for _ in range(5):
        _, _, dones, infos = venv.step(np.zeros((2, 2), np.float32))
    assert dones.all() and infos[0]["TimeLimit.truncated"] is True


_REFERENCE_SCRIPT = r"""
import json, sys
import numpy as np
import gymnasium as gym
import agv_env
out = {}
for mode in ("voltage", "setpoint", "ideal"):
    envs = gym.make_vec("agv_env/FigureEight-v0", num_envs=2, action_mode=mode, randomize=True)
    envs.reset(seed=4)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(400):
        obs, rew, term, trunc, info = envs.step(rng.uniform(-0.4, 0.4, (2, 2)))
        rows.append(np.concatenate([envs.unwrapped.core.S.ravel(), rew]).tolist())
    out[mode] = rows
json.dump(out, sys.stdout)
"""


def _run_reference(disable_jit: bool) -> dict[str, np.ndarray]:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable_jit else "0")
    res = subprocess.run([sys.executable, "-c", _REFERENCE_SCRIPT], env=env, capture_output=True, text=True,
                         check=True, timeout=600)
    return {k: np.array(v) for k, v in json.loads(res.stdout).items()}


@pytest.mark.slow
def test_compiled_kernels_equal_the_plain_interpreter_run() -> None:
    """Speed never changes results: the numba-compiled (parallel) path and the same source run
    by the plain Python interpreter (NUMBA_DISABLE_JIT=1) agree to 1e-9 over 400 steps."""
    fast = _run_reference(disable_jit=False)
    plain = _run_reference(disable_jit=True)
    for mode in fast:
        np.testing.assert_allclose(fast[mode], plain[mode], rtol=1e-9, atol=1e-9, err_msg=mode)
        assert np.abs(fast[mode]).max() > 1.0


def test_serial_and_parallel_kernels_agree_bitwise() -> None:
    from agv_env import _kernels as K

    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=64, action_mode="voltage")
    envs.reset(seed=0)
    core = envs.unwrapped.core
    s0 = core.S.copy()
    actions = np.random.default_rng(2).uniform(-1, 1, (64, 2))
    outs = []
    for kernel in (K.step_serial, K.step_parallel):
        core.S[:] = s0
        kernel(core.S, core.P, core.bank, core.meta, core.kernel_config, actions, core.no_skip, core.obs, core.out,
               core.flags)
        outs.append((core.S.copy(), core.obs.copy(), core.out.copy()))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)


def test_params_per_sub_env_match_single_envs_of_each_vehicle() -> None:
    """``params=[...]``, one vehicle per sub-env: sub-env i is bit for bit the single env of
    params[i] reset with seed + i (the benchmark runs all its parameter sets in one vector env)."""
    from agv_env import VehicleParams

    light = dataclasses.replace(VehicleParams.preset("thesis"), mass=900.0)
    vehicles = ["thesis", "thesis_perturbed", light]
    envs = gym.make_vec("agv_env/DoubleLaneChange-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        params=vehicles, horizon=2.0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(200, 3, 2)).astype(np.float32)
    obs, _ = envs.reset(seed=7)
    batch, done = [obs], []
    for a in actions:
        obs, _, terminated, truncated, _ = envs.step(a)
        batch.append(obs)
        done.append(terminated | truncated)
    for i, p in enumerate(vehicles):
        env = gym.make("agv_env/DoubleLaneChange-v0", params=p, horizon=2.0)
        o, _ = env.reset(seed=7 + i)
        single = [o]
        for a in actions:
            o, _, terminated, truncated, _ = env.step(a[i])
            single.append(o)
            if terminated or truncated:
                break
        end = int(np.argmax(np.array(done)[:, i])) + 2  # up to the step that ended it (then autoreset)
        assert len(single) == end > 20
        np.testing.assert_array_equal(np.array(single), np.array(batch)[:end, i])
    with pytest.raises(ValueError, match="params lists 3 vehicles but there are 2 sub-envs"):
        gym.make_vec("agv_env/Circle-v0", num_envs=2, vectorization_mode="vector_entry_point", params=vehicles)
    with pytest.raises(ValueError, match="one preset name or VehicleParams per sub-env"):
        gym.make("agv_env/Circle-v0", params=[])
    with pytest.raises(ValueError, match="unknown params preset 'moon'; valid presets: thesis"):
        gym.make_vec("agv_env/Circle-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     params=["thesis", "moon"])


def test_termination_reasons_in_vector_env_and_sb3_adapter() -> None:
    """info["termination"] per sub-env: "corridor" for those that left it, "non_finite" for a
    state made NaN, masked by "_termination"; the SB3 adapter reports the same per env."""
    from agv_env import layout as L
    from agv_env.sb3 import TrackingVecEnv

    n = 8
    actions = np.tile([[1.0, 1.0]], (n, 1))
    actions[::2] = 0.0  # odd sub-envs steer full left and leave the corridor; even ones stay
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=n, max_lateral_error=0.5)
    sb3 = TrackingVecEnv(num_envs=n, max_lateral_error=0.5)
    envs.reset(seed=0)
    sb3.seed(0)
    sb3.reset()
    for t in range(400):
        if t == 5:
            envs.unwrapped.core.S[2, L.S_VX] = np.nan
            sb3.core.S[2, L.S_VX] = np.nan
        _, _, terminated, _, infos = envs.step(actions)
        sb3.step_async(actions)
        _, _, dones, sb3_infos = sb3.step_wait()
        if t == 5:
            assert list(np.flatnonzero(terminated)) == [2] and list(np.flatnonzero(dones)) == [2]
            assert infos["termination"][2] == "non_finite" and infos["_termination"][2]
            assert sb3_infos[2]["termination"] == "non_finite"
            continue
        if terminated.any():
            for i in np.flatnonzero(terminated):
                assert infos["termination"][i] == "corridor"
                assert sb3_infos[i]["termination"] == "corridor"
            assert not terminated[::2].any()
            assert (infos["termination"][~terminated] == "").all() and (infos["_termination"] == terminated).all()
            return
    pytest.fail("no sub-env left its corridor")
