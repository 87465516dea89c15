"""Property-based tests (hypothesis): random valid configurations construct and step with their
invariants holding; random invalid ones raise ValueError naming the field and the valid range."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import agv_env  # noqa: E402
from agv_env import layout as L  # noqa: E402
from agv_env.core import TERMINATION_REASONS  # noqa: E402
from agv_env.params import VehicleParams  # noqa: E402

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    derandomize=True)
BASE = VehicleParams.preset("thesis")


@st.composite
def vehicles(draw: Any) -> VehicleParams:
    """Vehicles within physical ranges: cars from a compact to a van."""
    return dataclasses.replace(
        BASE, mass=draw(st.floats(600.0, 4000.0)), yaw_inertia=draw(st.floats(400.0, 8000.0)),
        lf=draw(st.floats(0.8, 2.0)), lr=draw(st.floats(0.8, 2.2)),
        cornering_stiffness_front=draw(st.floats(2e4, 1.6e5)), cornering_stiffness_rear=draw(st.floats(2e4, 1.6e5)),
        friction=draw(st.floats(0.3, 1.0)))


def _pair(lo: float, hi: float) -> Any:
    return st.tuples(st.floats(lo, hi), st.floats(lo, hi)).map(lambda p: (min(p), max(p)))


SCENARIO_OPTIONS = st.one_of(
    st.tuples(st.just("sine_heading"), st.fixed_dictionaries({"amplitude": st.floats(0.01, 0.15),
                                                              "speed": st.floats(5.0, 35.0)})),
    st.tuples(st.just("constant_heading"), st.fixed_dictionaries({"speed": st.floats(5.0, 35.0)})),
    st.tuples(st.just("circle"), st.fixed_dictionaries({"radius": st.floats(20.0, 200.0),
                                                        "speed": st.floats(3.0, 20.0)})),
    st.tuples(st.just("double_lane_change"), st.fixed_dictionaries({"speed": st.floats(5.0, 25.0)})),
    st.tuples(st.just("figure_eight"), st.fixed_dictionaries({"speed": st.floats(3.0, 12.0)})),
    st.tuples(st.just("random_road"), st.fixed_dictionaries({
        "speed": _pair(5.0, 30.0), "segment_length": _pair(5.0, 100.0),
        "max_curvature": st.floats(0.005, 0.1), "max_curvature_rate": st.floats(0.001, 0.03),
        "max_lateral_accel": st.floats(1.0, 8.0), "speed_profile": st.sampled_from(["constant", "curvature"])})),
    st.tuples(st.just("waypoints"), st.lists(st.floats(-15.0, 15.0), min_size=5, max_size=9).map(
        lambda ys: {"points": [[30.0 * k, y] for k, y in enumerate(ys)], "speed": 8.0})),
)


@st.composite
def configs(draw: Any) -> dict[str, Any]:
    scenario, options = draw(SCENARIO_OPTIONS)
    control = draw(st.sampled_from([20.0, 50.0, 100.0, 200.0]))
    cfg: dict[str, Any] = {
        "scenario": scenario, **options,
        "action_mode": draw(st.sampled_from(list(agv_env.ACTION_MODES))),
        "tyre_model": draw(st.sampled_from(list(agv_env.TYRE_MODELS))),
        "params": draw(vehicles()), "control_frequency": control,
        "physics_frequency": control * draw(st.sampled_from([1, 2, 4])),
        "horizon": draw(st.floats(0.5, 30.0)),
        "initial_noise": draw(st.fixed_dictionaries({"lateral": st.floats(0, 1.0), "heading": st.floats(0, 0.3),
                                                     "speed": st.floats(0, 2.0)})),
    }
    if draw(st.booleans()):
        cfg["randomize"] = draw(st.one_of(st.just(True), st.fixed_dictionaries(
            {"mass": _pair(700.0, 3500.0), "cornering_stiffness_front": _pair(3e4, 1.2e5)})))
    return cfg


def _check_invariants(env: Any, obs: np.ndarray) -> None:
    u = env.unwrapped
    space = u.observation_space
    assert np.all(np.isfinite(obs)) and np.all(obs >= space.low) and np.all(obs <= space.high)
    core = u.core
    s = core.S[0]
    p = core.env_params[0]
    v_no_load = p.drive.no_load_speed * p.wheel_radius / p.drive.gear_ratio  # [m/s]
    assert abs(s[L.S_VX]) <= 1.05 * v_no_load + 0.5  # never faster than the motor can turn
    assert abs(s[L.S_DELTA]) <= p.max_steer_angle + 1e-9  # inside the steering stops
    if u.config["action_mode"] != "ideal":  # the drivers limit the currents
        assert abs(s[L.S_SI]) <= p.steering.max_current * (1 + 1e-6) + 1e-9
        assert abs(s[L.S_DI]) <= p.drive.max_current * (1 + 1e-6) + 1e-9


@SETTINGS
@given(cfg=configs(), seed=st.integers(0, 2**31 - 1), actions=st.sampled_from(["uniform", "bang_bang", "hold"]))
def test_valid_configurations_construct_and_step_with_invariants(cfg: dict[str, Any], seed: int,
                                                                 actions: str) -> None:
    env = gym.make("agv_env/Tracking-v0", **cfg)
    obs, _ = env.reset(seed=seed)
    _check_invariants(env, obs)
    rng = np.random.default_rng(seed)
    a = np.array([0.2, 0.5])
    for k in range(150):
        if actions == "uniform":
            a = rng.uniform(-1, 1, 2)
        elif actions == "bang_bang" and k % 25 == 0:
            a = np.sign(rng.uniform(-1, 1, 2))
        obs, reward, terminated, truncated, info = env.step(a)
        _check_invariants(env, obs)
        assert type(reward) is float and math.isfinite(reward)
        if terminated:
            assert info["termination"] in TERMINATION_REASONS
        if terminated or truncated:
            obs, _ = env.reset()


@SETTINGS
@given(mode=st.sampled_from(list(agv_env.ACTION_MODES)), v0=st.floats(0.0, 45.0), steer=st.sampled_from([-1.0, 1.0]),
       drive=st.sampled_from([-1.0, 0.0, 1.0]))
def test_extremes_full_voltage_from_rest_and_zero_at_speed_keep_the_limits(mode: str, v0: float, steer: float,
                                                                         drive: float) -> None:
    env = gym.make("agv_env/RandomRoad-v0", action_mode=mode, max_lateral_error=1e4, horizon=8.0,
                   tyre_model="saturated")
    obs, _ = env.reset(seed=0, options={"speed": v0})
    for _ in range(800):
        obs, _, terminated, truncated, _ = env.step(np.array([steer, drive]))
        _check_invariants(env, obs)
        if terminated or truncated:
            break


# --- invalid configurations ----------------------------------------------------------------------
BAD_VALUES = st.sampled_from([-1.0, 0.0, float("nan"), float("inf"), -float("inf")])


@SETTINGS
@given(field=st.sampled_from(["mass", "yaw_inertia", "lf", "lr", "cornering_stiffness_front"]), value=BAD_VALUES)
def test_non_physical_vehicle_parameters_raise_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(BASE, **{field: value})


@SETTINGS
@given(key=st.sampled_from(["control_frequency", "physics_frequency", "horizon", "max_lateral_error"]),
       value=BAD_VALUES)
def test_zero_negative_or_nan_frequencies_and_lengths_raise(key: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"{key} must be a finite number > 0"):
        gym.make("agv_env/Circle-v0", **{key: value})


@SETTINGS
@given(points=st.one_of(st.just([]), st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=3),
                        st.integers(4, 8).map(lambda n: [[1.0, 2.0]] * n)))
def test_empty_short_or_duplicate_waypoints_raise(points: list[Any]) -> None:
    with pytest.raises(ValueError, match="waypoints"):
        gym.make("agv_env/Tracking-v0", scenario="waypoints", points=points)


@SETTINGS
@given(option=st.sampled_from(["speed", "segment_length"]), lo=st.floats(1.0, 50.0), gap=st.floats(0.1, 20.0))
def test_road_option_with_low_above_high_raises(option: str, lo: float, gap: float) -> None:
    with pytest.raises(ValueError, match=f"random_road {option} must satisfy 0 < low <= high"):
        gym.make("agv_env/RandomRoad-v0", **{option: (lo + gap, lo)})


@SETTINGS
@given(key=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=3, max_size=12))
def test_unknown_keys_raise_listing_the_valid_ones(key: str) -> None:
    if key in agv_env.default_config() or key in ("amplitude", "speed", "frequency", "thesis_literal", "heading"):
        return
    with pytest.raises(ValueError, match=f"unknown keyword '{key}'.*valid keywords"):
        gym.make("agv_env/SineHeading-v0", **{key: 1.0})


@SETTINGS
@given(spec=st.fixed_dictionaries({"mass": st.tuples(st.floats(1000, 2000), st.floats(1, 999))}))
def test_randomize_range_with_low_above_high_raises(spec: dict[str, Any]) -> None:
    lo, hi = spec["mass"]
    with pytest.raises(ValueError, match=r"randomize\['mass'\] must be finite with low <= high"):
        gym.make("agv_env/Circle-v0", randomize={"mass": (lo, lo - hi)})
