"""A stall ends the episode when ``min_speed_ratio`` is set: a vehicle that stops or backs up
beside its path is not tracking it (docs/environments.md#episode-end)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from agv_env import layout as L
from agv_env.envs import TrackingVectorEnv


def _steer_and_brake(env_id: str, ratio: float | None) -> tuple[float, bool, bool, dict]:
    """STSMC default steers; the drive is held at full reverse voltage from the start."""
    from train.registry import make_controller

    policy = make_controller("stsmc-default", "voltage")
    env = gym.make(env_id, min_speed_ratio=ratio)
    obs, _ = env.reset(seed=0)
    start = np.array([True])
    terminated = truncated = False
    while not (terminated or truncated):
        a, _ = policy.predict(obs, episode_start=start, deterministic=True)
        start[:] = False
        a = np.asarray(a, np.float32).reshape(2)
        a[1] = -1.0
        obs, reward, terminated, truncated, info = env.step(a)
    return float(reward), bool(terminated), bool(truncated), info


@pytest.mark.parametrize("env_id", ["agv_env/ConstantHeading-v0", "agv_env/Circle-v0"])
def test_braking_at_full_voltage_from_speed_terminates_as_a_stall_at_the_ratio(env_id: str) -> None:
    reward, terminated, _, info = _steer_and_brake(env_id, 0.5)
    assert terminated and info["termination"] == "stall"
    # the first step below half the reference speed, not later
    assert info["speed"] < 0.5 * info["speed_ref"] < info["speed"] + 0.1
    assert abs(info["heading_error"]) < math.pi / 2 and info["t"] > 1.0  # it drove on, in control, until then
    assert info["rewards"]["alive"] == 0.0 and reward == pytest.approx(sum(info["rewards"].values()))


def test_without_the_limit_a_vehicle_backs_up_beside_its_path_to_the_horizon() -> None:
    # the shortcut the limit closes: the path's lateral error stays small at -10 m/s
    _, terminated, truncated, info = _steer_and_brake("agv_env/ConstantHeading-v0", None)
    assert truncated and not terminated and info["t"] == pytest.approx(20.0) and info["termination"] == ""
    assert info["speed"] < -5.0 and abs(info["lateral_error"]) < 0.5 and info["rewards"]["alive"] == 1.0


def test_the_default_never_stalls_a_start_from_rest_and_the_limit_judges_the_first_step() -> None:
    full = np.array([0.0, 1.0], np.float32)  # full drive voltage from rest
    env = gym.make("agv_env/SineHeading-v0")
    env.reset(seed=0, options={"speed": 0.0})
    for _ in range(200):
        *_, terminated, _, info = env.step(full)
        assert not terminated
    assert 0.0 < info["speed"] < 0.5 * info["speed_ref"]  # still slow: a limit would have ended it
    env = gym.make("agv_env/SineHeading-v0", min_speed_ratio=0.5)
    env.reset(seed=0, options={"speed": 0.0})
    *_, terminated, _, info = env.step(full)
    assert terminated and info["termination"] == "stall"


def test_a_stall_that_skids_is_a_loss_of_control() -> None:
    env = gym.make("agv_env/Circle-v0", min_speed_ratio=0.5, max_slip_angle=0.15, action_mode="ideal")
    env.reset(seed=0, options={"speed": 5.0})  # a third of the 15 m/s reference
    core = env.unwrapped.core
    core.S[0, L.S_VY] = math.tan(0.4) * core.S[0, L.S_VX]  # decays to about 0.28 rad in the step
    *_, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert terminated and info["termination"] == "loss_of_control"
    assert math.atan2(core.S[0, L.S_VY], core.S[0, L.S_VX]) > 0.15


def test_vector_env_stalls_the_braked_sub_env_only_as_the_single_env_does() -> None:
    # a straight path: the others hold their steady drive voltage and go straight on
    venv = TrackingVectorEnv(3, scenario="constant_heading", heading=0.0, min_speed_ratio=0.5, initial_noise=0.0)
    venv.reset(seed=[0, 1, 2])
    single = gym.make("agv_env/ConstantHeading-v0", heading=0.0, min_speed_ratio=0.5, initial_noise=0.0)
    single.reset(seed=0)
    brake = np.zeros((3, 2), np.float32)
    brake[:, 1] = venv.core.S[:, L.S_A1]  # the steady action of the start
    brake[0, 1] = -1.0
    for _ in range(2000):
        _, reward, term, _, info = venv.step(brake)
        _, s_reward, s_term, _, s_info = single.step(brake[0])
        assert term[0] == s_term and reward[0] == s_reward
        if term.any():
            break
    assert term[0] and not term[1:].any()
    assert info["termination"][0] == s_info["termination"] == "stall"


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.5, 1.5, math.nan, math.inf, "half"])
def test_bad_ratios_are_refused_with_the_key_and_the_range_named(bad: object) -> None:
    with pytest.raises(ValueError, match="min_speed_ratio"):
        gym.make("agv_env/Circle-v0", min_speed_ratio=bad)


def test_a_highway_env_id_stalls_the_same_way() -> None:
    pytest.importorskip("highway_env")
    import agv_env.highway  # noqa: F401  (registers the ids)

    env = gym.make("agv_env/HighwayLaneKeeping-v0", min_speed_ratio=0.5)
    env.reset(seed=0)
    terminated = truncated = False
    while not (terminated or truncated):
        *_, terminated, truncated, info = env.step(np.array([0.0, -1.0], np.float32))
    assert terminated and info["termination"] == "stall" and info["speed"] < 0.5 * info["speed_ref"]
