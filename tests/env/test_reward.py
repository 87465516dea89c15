"""The reward terms' values, recomputed from the step's errors and actions by the documented
formulas (docs/environments.md#reward), with their default scales written out here: 2 m, pi rad,
5 m/s, and with other ``reward_scales`` and ``reward_shapes``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agv_env

WEIGHTS = {"lateral": 0.7, "heading": 0.2, "speed": 0.3, "effort": 0.05, "rate": 0.15, "alive": 2.0}
DEFAULT_SCALES = {"lateral": 2.0, "heading": math.pi, "speed": 5.0}


def _expected(info: dict, obs: np.ndarray, a: np.ndarray, prev: np.ndarray, scales: dict,
              shapes: dict) -> dict[str, float]:
    i = agv_env.OBS_INDEX
    a = np.clip(a.astype(np.float64), -1.0, 1.0)
    errors = {"lateral": info["lateral_error"], "heading": float(obs[i["heading_error"]]),
              "speed": float(obs[i["speed_error"]])}
    power = {name: {"absolute": 1.0, "sqrt": 0.5}.get(shapes.get(name, "squared"), 2.0) for name in errors}
    q = {name: min(abs(e) / scales[name], 1.0) ** power[name] for name, e in errors.items()}
    return {"lateral": -WEIGHTS["lateral"] * q["lateral"], "heading": -WEIGHTS["heading"] * q["heading"],
            "speed": -WEIGHTS["speed"] * q["speed"], "effort": -WEIGHTS["effort"] * 0.5 * float(a @ a),
            "rate": -WEIGHTS["rate"] * 0.25 * float(np.abs(a - prev).sum()), "alive": WEIGHTS["alive"]}


@pytest.mark.parametrize(("mode", "scales", "shapes"), [
    ("voltage", None, None), ("setpoint", None, None), ("ideal", None, None),
    ("voltage", {"lateral": 0.5, "heading": 0.3, "speed": 1.5}, None),
    ("setpoint", {"heading": 0.3}, {"lateral": "absolute", "heading": "absolute", "speed": "absolute"}),
    ("voltage", {"lateral": 1.0}, {"lateral": "sqrt", "heading": "absolute", "speed": "sqrt"}),
])
def test_reward_terms_equal_their_formulas_from_small_to_saturated_errors(mode: str, scales: dict | None,
                                                                          shapes: dict | None) -> None:
    # a wide corridor, no loss-of-control limits and wild actions: errors from centimetres to
    # beyond every scale's saturation
    kwargs = {"reward_scales": scales or {}, "reward_shapes": shapes or {}}
    scales = {**DEFAULT_SCALES, **(scales or {})}
    env = gym.make("agv_env/Circle-v0", action_mode=mode, reward_weights=WEIGHTS, max_lateral_error=1e3, **kwargs,
                   max_heading_error=None, max_slip_angle=None,
                   initial_noise={"lateral": 3.0, "heading": 0.5, "speed": 8.0})
    rng = np.random.default_rng(4)
    obs, _ = env.reset(seed=2)
    prev = None
    saturated = {"lateral": False, "heading": False, "speed": False}
    for k in range(600):
        a = rng.uniform(-1.6, 1.6, 2).astype(np.float32) if k % 50 < 25 else np.array([1.0, -1.0], np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated
        got = info["rewards"]
        if prev is not None:  # the first step's previous action is the reset's steady drive action
            want = _expected(info, obs, a, prev, scales, shapes or {})
            for term, value in want.items():
                assert got[term] == pytest.approx(value, rel=1e-6, abs=1e-9), (k, term)
        assert reward == pytest.approx(sum(got.values()), rel=1e-12, abs=1e-12)
        saturated["lateral"] |= abs(info["lateral_error"]) > scales["lateral"]
        # (a wrapped heading error never reaches the default's pi: that cap is only reachable below it)
        heading = abs(obs[agv_env.OBS_INDEX["heading_error"]])
        saturated["heading"] |= scales["heading"] >= math.pi or heading > scales["heading"]
        saturated["speed"] |= abs(obs[agv_env.OBS_INDEX["speed_error"]]) > scales["speed"]
        prev = np.clip(a.astype(np.float64), -1.0, 1.0)
    assert all(saturated.values()), saturated  # the caps were exercised


def test_a_terminating_step_keeps_its_tracking_terms_but_no_alive_bonus_and_a_non_finite_one_pays_none() -> None:
    env = gym.make("agv_env/Circle-v0", action_mode="ideal", max_lateral_error=0.5)
    env.reset(seed=0, options={"lateral_offset": 0.45})
    for _ in range(200):
        _, reward, terminated, _, info = env.step(np.array([-1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["termination"] == "corridor"
    assert info["rewards"]["alive"] == 0.0 and info["rewards"]["lateral"] < 0.0
    assert reward == pytest.approx(sum(info["rewards"].values()))
    env.unwrapped.core.S[0, agv_env.layout.S_VY] = np.nan
    _, reward, terminated, _, info = env.step(np.zeros(2, np.float32))
    assert terminated and info["termination"] == "non_finite" and reward == 0.0
    assert all(v == 0.0 for v in info["rewards"].values())
