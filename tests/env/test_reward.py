"""The reward terms' values, recomputed from the step's errors and actions by the documented
formulas (docs/environments.md#reward), with their scales written out here: 2 m, pi rad, 5 m/s."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agv_env

WEIGHTS = {"lateral": 0.7, "heading": 0.2, "speed": 0.3, "effort": 0.05, "rate": 0.15, "alive": 2.0}


def _expected(info: dict, obs: np.ndarray, a: np.ndarray, prev: np.ndarray) -> dict[str, float]:
    i = agv_env.OBS_INDEX
    a = np.clip(a.astype(np.float64), -1.0, 1.0)
    q_lat = min(abs(info["lateral_error"]) / 2.0, 1.0)
    q_psi = float(obs[i["heading_error"]]) / math.pi
    q_v = min(abs(float(obs[i["speed_error"]])) / 5.0, 1.0)
    return {"lateral": -WEIGHTS["lateral"] * q_lat**2, "heading": -WEIGHTS["heading"] * min(q_psi**2, 1.0),
            "speed": -WEIGHTS["speed"] * q_v**2, "effort": -WEIGHTS["effort"] * 0.5 * float(a @ a),
            "rate": -WEIGHTS["rate"] * 0.25 * float(np.abs(a - prev).sum()), "alive": WEIGHTS["alive"]}


@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_reward_terms_equal_their_formulas_from_small_to_saturated_errors(mode: str) -> None:
    # a wide corridor, no loss-of-control limits and wild actions: errors from centimetres to
    # beyond every scale's saturation
    env = gym.make("agv_env/Circle-v0", action_mode=mode, reward_weights=WEIGHTS, max_lateral_error=1e3,
                   max_heading_error=None, max_slip_angle=None,
                   initial_noise={"lateral": 3.0, "heading": 0.5, "speed": 8.0})
    rng = np.random.default_rng(4)
    obs, _ = env.reset(seed=2)
    prev = None
    saturated = {"lateral": False, "speed": False}
    for k in range(600):
        a = rng.uniform(-1.6, 1.6, 2).astype(np.float32) if k % 50 < 25 else np.array([1.0, -1.0], np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated
        got = info["rewards"]
        if prev is not None:  # the first step's previous action is the reset's steady drive action
            want = _expected(info, obs, a, prev)
            for term, value in want.items():
                assert got[term] == pytest.approx(value, rel=1e-6, abs=1e-9), (k, term)
        assert reward == pytest.approx(sum(got.values()), rel=1e-12, abs=1e-12)
        saturated["lateral"] |= abs(info["lateral_error"]) > 2.0
        saturated["speed"] |= abs(obs[agv_env.OBS_INDEX["speed_error"]]) > 5.0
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
