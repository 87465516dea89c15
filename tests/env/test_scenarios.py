"""A reference per vehicle: procedural roads, scenario lists, and one episode length everywhere."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agv_env
from agv_env import layout as L
from agv_env._kernels import curvature_limit
from agv_env.envs import TrackingVectorEnv
from agv_env.evaluation import rollout
from agv_env.params import VehicleParams
from agv_env.roads import RoadOptions, road_arguments
from agv_env.sb3 import TrackingVecEnv
from controllers import STSMC

MIX = ["circle", "double_lane_change", "figure_eight", "sine_heading", "random_road"]


def _actions(n: int, steps: int, seed: int = 5) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (steps, n, 2))


def test_sub_env_of_a_scenario_list_equals_a_single_env_of_the_scenario_it_drew() -> None:
    n, steps, seed = 10, 150, 40
    envs = gym.make_vec("agv_env/Tracking-v0", num_envs=n, scenario=MIX, action_mode="setpoint")
    obs_v, info_v = envs.reset(seed=seed)
    drawn = [envs.unwrapped.core.scenario_of(i) for i in range(n)]
    assert len(set(drawn)) >= 3  # the sub-envs really run different paths at once
    acts = _actions(n, steps)
    traj_v, rew_v = [obs_v], []
    for k in range(steps):
        o, r, *_ = envs.step(acts[k])
        traj_v.append(o)
        rew_v.append(r)
    for i, name in enumerate(drawn):
        env = gym.make("agv_env/Tracking-v0", scenario=name, action_mode="setpoint")
        o, info = env.reset(seed=seed + i)
        assert info["scenario_id"] == 0.0 and info_v["scenario_id"][i] == MIX.index(name)
        np.testing.assert_array_equal(o, traj_v[0][i])
        for k in range(steps):
            o, r, term, trunc, _ = env.step(acts[k, i])
            np.testing.assert_array_equal(o, traj_v[k + 1][i], err_msg=f"{name} step {k}")
            assert r == rew_v[k][i]
            if term or trunc:  # the vector env autoresets here
                break


def test_scenario_weights_and_per_name_options() -> None:
    envs = TrackingVectorEnv(400, scenario=["circle", "figure_eight"], scenario_weights=[3, 1],
                             scenario_options={"circle": {"radius": 80.0}})
    envs.reset(seed=0)
    names = [envs.core.scenario_of(i) for i in range(400)]
    assert 0.68 < names.count("circle") / 400 < 0.82
    i = names.index("circle")
    table = envs.core.table(i)
    assert np.hypot(table[:, L.R_X], table[:, L.R_Y] - 80.0).max() == pytest.approx(80.0, rel=1e-4)
    with pytest.raises(ValueError, match="one per scenario"):
        TrackingVectorEnv(2, scenario=["circle", "figure_eight"], scenario_weights=[1.0])
    with pytest.raises(ValueError, match="is not a listed scenario"):
        TrackingVectorEnv(2, scenario=["circle", "figure_eight"], scenario_options={"sine_heading": {}})
    with pytest.raises(ValueError, match="give options per name"):
        TrackingVectorEnv(2, scenario=["circle", "figure_eight"], radius=3.0)
    with pytest.raises(ValueError, match=r"valid scenarios: .*random_road"):
        gym.make("agv_env/Tracking-v0", scenario=["circle", "moon"])


def test_random_road_same_seed_same_road_different_seed_different_road() -> None:
    env = gym.make("agv_env/RandomRoad-v0")
    env.reset(seed=7)
    a = env.unwrapped.reference.table.copy()
    env.reset(seed=7)
    np.testing.assert_array_equal(env.unwrapped.reference.table, a)
    env.reset(seed=8)
    assert not np.array_equal(env.unwrapped.reference.table, a)
    env.reset()  # a new road at every reset
    b = env.unwrapped.reference.table.copy()
    env.reset()
    assert not np.array_equal(env.unwrapped.reference.table, b)
    # a vector env draws sub-env i's road from seed + i, like the single env
    envs = TrackingVectorEnv(3, scenario="random_road")
    envs.reset(seed=6)
    np.testing.assert_array_equal(envs.core.table(1), a)


@pytest.mark.parametrize("profile", ["constant", "curvature"])
def test_curvature_and_curvature_rate_bounds_hold_on_1000_roads(profile: str) -> None:
    envs = TrackingVectorEnv(1000, scenario="random_road", speed_profile=profile)
    envs.reset(seed=123)
    core = envs.core
    opts = RoadOptions(speed_profile=profile)
    p = VehicleParams()
    args = road_arguments(opts, p)
    worst_rate = worst_steer = 0.0
    for i in range(1000):
        t = core.table(i)
        kappa, v = t[:, L.R_KAPPA], t[:, L.R_V]
        cap = v.max()
        assert opts.speed[0] - 1e-9 <= cap <= opts.speed[1] + 1e-9
        assert np.abs(kappa).max() <= curvature_limit(args, cap) * (1 + 1e-9)
        ds = np.hypot(np.diff(t[:, L.R_X]), np.diff(t[:, L.R_Y]))
        worst_rate = max(worst_rate, float((np.abs(np.diff(kappa)) / ds).max()))
        # never impossible: the steady-state road-wheel angle stays within half the stops
        steer = np.abs(kappa) * (p.wheelbase + p.understeer_gradient * v**2)
        worst_steer = max(worst_steer, float(steer.max()))
        if profile == "curvature":
            assert (v**2 * np.abs(kappa)).max() <= opts.max_lateral_accel * (1 + 1e-4)  # v, kappa interpolated apart
    assert worst_rate <= opts.max_curvature_rate * 1.02  # chords are shorter than arcs
    assert worst_steer <= 0.5 * p.max_steer_angle * (1 + 1e-9)


@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_stsmc_default_stays_on_99_percent_of_200_random_roads(mode: str) -> None:
    ctrl = STSMC.from_preset("default", action_mode=mode)
    traces = rollout(ctrl, list(range(200)), scenario="random_road", action_mode=mode)
    assert traces["terminated"].mean() <= 0.01, np.flatnonzero(traces["terminated"])


def test_random_road_options_are_validated() -> None:
    with pytest.raises(ValueError, match="low <= high"):
        gym.make("agv_env/RandomRoad-v0", speed=(20.0, 10.0))
    with pytest.raises(ValueError, match="options of scenario 'random_road': speed, speed_profile"):
        gym.make("agv_env/RandomRoad-v0", radius=3.0)
    with pytest.raises(ValueError, match="speed_profile"):
        gym.make("agv_env/RandomRoad-v0", speed_profile="fast")
    with pytest.raises(ValueError, match="max_curvature_rate must be a finite number > 0"):
        gym.make("agv_env/RandomRoad-v0", max_curvature_rate=float("nan"))


def _episode_lengths(kind: str, steps: int, **kwargs) -> list[int]:  # type: ignore[no-untyped-def]
    """Steps to the first episode end in the single env, the gym.make_vec env or the SB3 adapter
    (a corridor wide enough that only the time limit ends it)."""
    kwargs["max_lateral_error"] = 1e6
    if kind == "single":
        make_kwargs = dict(kwargs)
        env = gym.make("agv_env/Circle-v0", **make_kwargs)
        env.reset(seed=0)
        for k in range(steps):
            _, _, term, trunc, _ = env.step(np.zeros(2, np.float32))
            if term or trunc:
                return [k + 1]
        return [steps]
    if kind == "vector":
        envs = gym.make_vec("agv_env/Circle-v0", num_envs=2, **kwargs)
        envs.reset(seed=0)
        for k in range(steps):
            _, _, term, trunc, _ = envs.step(np.zeros((2, 2), np.float32))
            if (term | trunc).any():
                return [k + 1]
        return [steps]
    venv = TrackingVecEnv(2, scenario="circle", **kwargs)
    venv.reset()
    for k in range(steps):
        _, _, dones, _ = venv.step(np.zeros((2, 2), np.float32))
        if dones.any():
            return [k + 1]
    return [steps]


@pytest.mark.parametrize(("kwargs", "expected"), [
    ({}, 2000), ({"horizon": 3.0}, 300), ({"horizon": 30.0}, 3000), ({"max_episode_steps": 150}, 150),
    ({"horizon": 1.0, "max_episode_steps": 500}, 100), ({"horizon": 2.0, "control_frequency": 50.0}, 100),
])
@pytest.mark.parametrize("kind", ["single", "vector", "sb3"])
def test_horizon_and_max_episode_steps_agree_in_every_env_kind(kind: str, kwargs: dict, expected: int) -> None:
    assert _episode_lengths(kind, 4000, **kwargs) == [expected]


def test_new_id_is_registered_with_a_vector_entry_point() -> None:
    spec = gym.spec("agv_env/RandomRoad-v0")
    assert spec.vector_entry_point is not None and spec.max_episode_steps is None
    assert "random_road" in agv_env.SCENARIO_NAMES


def test_both_checkers_are_clean_on_a_scenario_mix() -> None:
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    kwargs = {"scenario": ["random_road", "circle", "constant_heading"], "randomize": True}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("agv_env/Tracking-v0", **kwargs).unwrapped, skip_render_check=True)
        sb3_check_env(gym.make("agv_env/Tracking-v0", **kwargs), warn=True)
