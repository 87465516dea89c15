"""Loss of control ends the episode: a spun vehicle is a failure even inside a wide corridor
(docs/environments.md#episode-end)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agv_env
from agv_env import layout as L
from agv_env.envs import TrackingVectorEnv


def _bang_bang(k: int) -> np.ndarray:
    # full steering voltage flipped every 0.3 s at full drive: the heading step's 25 m corridor
    # holds a vehicle that this throws into a spin
    return np.array([1.0 if (k // 30) % 2 else -1.0, 1.0], np.float32)


@pytest.mark.parametrize("params", ["thesis", "thesis_perturbed"])
def test_a_vehicle_spun_by_bang_bang_steering_terminates_as_a_loss_of_control(params: str) -> None:
    env = gym.make("agv_env/ConstantHeading-v0", params=params)
    env.reset(seed=0)
    for k in range(2000):
        _, reward, terminated, truncated, info = env.step(_bang_bang(k))
        if terminated or truncated:
            break
    assert terminated and info["termination"] == "loss_of_control"
    assert abs(info["lateral_error"]) < env.unwrapped.core.max_lateral_error  # the corridor would not have ended it
    s = env.unwrapped.core.S[0]
    slip = math.atan2(abs(s[L.S_VY]), s[L.S_VX])
    assert abs(info["heading_error"]) > math.pi / 2 or slip > 0.6
    assert info["rewards"]["alive"] == 0.0 and reward == pytest.approx(sum(info["rewards"].values()))


def test_without_the_limits_the_same_spin_runs_on_until_it_leaves_the_corridor() -> None:
    env = gym.make("agv_env/ConstantHeading-v0", max_heading_error=None, max_slip_angle=None)
    env.reset(seed=0)
    spun_at = None
    for k in range(2000):
        _, _, terminated, _, info = env.step(_bang_bang(k))
        if spun_at is None and abs(info["heading_error"]) > math.pi / 2:
            spun_at = k
        if terminated:
            break
    assert info["termination"] == "corridor" and spun_at is not None and k > spun_at + 10


def test_each_limit_alone_trips_and_names_the_reason() -> None:
    # a heading error just past the limit at the start: terminated on the first step
    env = gym.make("agv_env/Circle-v0", max_heading_error=0.3, initial_noise=0.0)
    env.reset(seed=0, options={"heading_offset": 0.35})
    *_, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert terminated and info["termination"] == "loss_of_control"
    # the slip limit alone: a sideways velocity of tan(0.2) * vx trips a 0.15 rad limit, not 0.3
    for limit, trips in ((0.15, True), (0.3, False)):
        env = gym.make("agv_env/Circle-v0", max_heading_error=None, max_slip_angle=limit, action_mode="ideal")
        env.reset(seed=0)
        core = env.unwrapped.core
        core.S[0, L.S_VY] = math.tan(0.2) * core.S[0, L.S_VX]
        *_, terminated, _, info = env.step(np.zeros(2, np.float32))
        assert terminated == trips and info["termination"] == ("loss_of_control" if trips else "")


def test_the_slip_limit_is_not_judged_near_standstill() -> None:
    env = gym.make("agv_env/Circle-v0", max_heading_error=None, action_mode="ideal", speed=0.5)
    env.reset(seed=0, options={"speed": 0.5})
    core = env.unwrapped.core
    core.S[0, L.S_VY] = 0.45  # 42 degrees of "slip" at 0.5 m/s: a slow turn's geometry
    *_, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert not terminated and core.S[0, L.S_VX] < L.SLIP_MIN_SPEED


def test_vector_env_terminates_the_spun_sub_env_only_with_the_single_envs_reason() -> None:
    venv = TrackingVectorEnv(3, scenario="constant_heading", params="thesis")
    venv.reset(seed=[0, 1, 2])
    single = gym.make("agv_env/ConstantHeading-v0")
    single.reset(seed=0)
    for k in range(2000):
        a = np.zeros((3, 2), np.float32)
        a[0] = _bang_bang(k)
        _, _, term, _, info = venv.step(a)
        *_, s_term, _, s_info = single.step(a[0])
        assert term[0] == s_term
        if term[0]:
            break
    assert term[0] and not term[1:].any()
    assert info["termination"][0] == s_info["termination"] == "loss_of_control"


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, "wide"])
def test_bad_limits_are_refused_with_the_key_named(bad: object) -> None:
    with pytest.raises(ValueError, match="max_heading_error"):
        gym.make("agv_env/Circle-v0", max_heading_error=bad)
    with pytest.raises(ValueError, match="max_slip_angle"):
        gym.make("agv_env/Circle-v0", max_slip_angle=bad)
    with pytest.raises(ValueError, match="max_slip_angle must be below pi/2"):
        gym.make("agv_env/Circle-v0", max_slip_angle=1.6)


# the thesis's tuned laws and the default baselines keep control on every named scenario and
# both fixed vehicles, and none of them stalls below the training recipe's half the reference
# speed; some hand-set and tuned baselines do spin in the heading step (the benchmark reports
# those as failures)
KEEP_CONTROL = ("stsmc-ga", "stsmc-pso", "fopid-ga", "fopid-pso", "pid-pso", "lqr", "mpc", "pure-pursuit", "stanley")


@pytest.mark.slow
@pytest.mark.parametrize("name", KEEP_CONTROL)
def test_no_shipped_keeping_preset_trips_the_limits_or_stalls_on_any_named_scenario(name: str) -> None:
    from train.registry import make_controller

    policy = make_controller(name, "voltage")
    for scenario in agv_env.NAMED_SCENARIOS:
        for params in ("thesis", "thesis_perturbed"):
            if hasattr(policy, "reset"):
                policy.reset()
            env = TrackingVectorEnv(2, scenario=scenario, params=params, min_speed_ratio=0.5)
            obs, _ = env.reset(seed=[0, 1])
            start, alive = np.ones(2, bool), np.ones(2, bool)
            while alive.any():
                a, _ = policy.predict(obs, episode_start=start, deterministic=True)
                start[:] = False
                obs, _, term, trunc, info = env.step(np.asarray(a).reshape(2, 2))
                lost = alive & term & np.isin(info.get("termination", np.full(2, "")), ("loss_of_control", "stall"))
                assert not lost.any(), (scenario, params)
                alive &= ~(term | trunc)
