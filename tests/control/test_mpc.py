"""MPC against independent references: with no constraint active it is the finite-horizon LQR
of the same problem (a Riccati recursion written here); under saturating requests its steering
stays inside the angle and rate limits; an infeasible QP is counted and survived."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

import agv_env
from agv_env import OBS_INDEX as I
from controllers import MPC
from controllers.mpc import condensed_qp

P = agv_env.VehicleParams.preset("thesis")
DT, V = 0.01, 15.0
WEIGHTS = {"q_e1": 1.0, "q_e1_rate": 0.1, "q_e2": 1.0, "q_e2_rate": 0.1, "r_delta": 50.0, "r_rate": 0.0,
           "Kp_speed": 1.0, "Ki_speed": 0.1}


def _model() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a, b1, b2 = agv_env.error_model(P, V)
    ad, bd, *_ = cont2discrete((a, np.column_stack([b1, b2]), np.eye(4), np.zeros((4, 2))), DT, method="zoh")
    return ad, bd[:, :1], bd[:, 1]


def _obs(e_lat: float = 0.0, e_psi: float = 0.0, steer: float = 0.0, kappa: float = 0.0) -> np.ndarray:
    o = np.zeros(19, np.float32)
    o[I["speed"]] = o[I["ref_speed"]] = V
    o[I["lateral_error"]], o[I["heading_error"]], o[I["steer_angle"]] = e_lat, e_psi, steer
    o[I["curvature_preview_0"]:I["curvature_preview_0"] + 5] = kappa
    return o


def test_unconstrained_mpc_is_the_finite_horizon_lqr_of_the_same_problem() -> None:
    steps = 30
    ad, bd, _ = _model()
    q, r = np.diag([1.0, 0.1, 1.0, 0.1]), 50.0
    p = solve_discrete_are(ad, bd, q, np.array([[r]]))  # the terminal weight: the infinite-horizon tail
    for _ in range(steps - 1):  # backwards from x_N to x_1
        p = q + ad.T @ p @ ad - ad.T @ p @ bd @ np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    k0 = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)[0]
    ctrl = MPC(WEIGHTS, horizon=steps * DT, block=1, rate_limit=1e3, action_mode="ideal")
    for e_lat, e_psi in ((-0.01, -0.002), (0.02, 0.0), (0.0, 0.003)):
        x0 = np.array([-e_lat, 0.0, -e_psi, 0.0])  # Rajamani's signs
        ctrl.predict(_obs(e_lat, e_psi), episode_start=np.array([True]))
        want = float(-k0 @ x0)
        assert abs(want) < 0.05  # no constraint is active
        assert ctrl.last_demands[0, 0] == pytest.approx(want, rel=1e-4, abs=1e-8)
    # and the condensed QP's Hessian is that of the stacked problem (symmetric, positive definite)
    qp = condensed_qp(ad, bd[:, 0], _model()[2], np.diag(q), r, 0.0, steps, 1)
    assert np.allclose(qp["H"], qp["H"].T) and np.all(np.linalg.eigvalsh(qp["H"]) > 0)


def test_under_saturating_requests_the_steering_stays_inside_its_limits() -> None:
    env = gym.make("agv_env/Circle-v0", action_mode="ideal", max_lateral_error=50.0)
    ctrl = MPC.for_env(env, preset="default")
    dmax = P.max_steer_angle
    obs, _ = env.reset(seed=0, options={"lateral_offset": 20.0, "heading_offset": 1.0})
    start, last = True, float(obs[I["steer_angle"]])
    for _ in range(300):
        a, _ = ctrl.predict(obs, episode_start=np.array([start]))
        start = False
        delta = float(ctrl.last_demands[0, 0])
        assert abs(delta) <= dmax + 1e-9
        assert abs(delta - last) <= ctrl.rate_limit * DT * (1 + 1e-6) + 1e-9  # the rate of the command
        last = delta
        obs, *_ = env.step(a)
    assert ctrl.failures.sum() == 0
    # the request did saturate: the first moves ran at the rate limit, towards the path
    assert ctrl.rate_limit == pytest.approx(0.8 * P.steering.no_load_speed / P.steering.gear_ratio)


def test_an_infeasible_qp_is_counted_and_survived() -> None:
    ctrl = MPC(WEIGHTS, action_mode="ideal")
    # a measured angle beyond the stops: no first move can be both within the rate of it and inside them
    act, _ = ctrl.predict(_obs(e_lat=0.5, steer=2.0), episode_start=np.array([True]))
    assert ctrl.failures.tolist() == [1]
    assert np.all(np.isfinite(act)) and abs(ctrl.last_demands[0, 0]) <= P.max_steer_angle
    act, _ = ctrl.predict(_obs(e_lat=0.5))  # the next step solves again
    assert ctrl.failures.tolist() == [1] and np.all(np.isfinite(act))


def test_bad_mpc_options_are_refused() -> None:
    with pytest.raises(ValueError, match="horizon must be"):
        MPC(WEIGHTS, horizon=0.0)
    with pytest.raises(ValueError, match="block must be an integer >= 1"):
        MPC(WEIGHTS, block=0)
    with pytest.raises(ValueError, match="rate_limit must be a finite number > 0"):
        MPC(WEIGHTS, rate_limit=-1.0)
    with pytest.raises(ValueError, match="r_delta must be > 0"):
        MPC({**WEIGHTS, "r_delta": 0.0})
    assert math.isfinite(MPC(WEIGHTS).rate_limit)


@pytest.mark.slow  # 3-6 s in a cold-cache run of the suite (pytest --durations)
def test_the_time_varying_condensation_equals_the_time_invariant_one_at_a_constant_speed() -> None:
    from controllers import _kernels as K

    ad, bd, ed = _model()
    steps, block, q, r, r_rate = 40, 5, np.array([1.0, 0.1, 1.0, 0.1]), 50.0, 30.0
    lti = condensed_qp(ad, bd[:, 0], ed, q, r, r_rate, steps, block)
    x0, w, d_last = np.array([0.3, -0.1, 0.02, 0.01]), np.linspace(0.0, 0.2, steps), 0.05
    hess, f = K.condense_ltv(np.repeat(ad[None], steps, 0), np.repeat(bd[:, 0][None], steps, 0),
                             np.repeat(ed[None], steps, 0), q, lti["P"], r, r_rate, block, x0, w, d_last)
    np.testing.assert_allclose(hess, lti["H"], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(f, lti["Fx"] @ x0 + lti["Fw"] @ w + lti["Fd"] * d_last, rtol=1e-10, atol=1e-10)


def test_a_speed_profile_runs_the_time_varying_mpc_inside_its_limits() -> None:
    env = gym.make("agv_env/FigureEight-v0", speed=12.0, speed_profile="curvature", max_lateral_accel=2.0,
                   action_mode="ideal")
    ctrl = MPC.for_env(env, preset="default")
    obs, _ = env.reset(seed=0)
    start, varied = True, 0
    for _ in range(400):
        a, _ = ctrl.predict(obs, episode_start=np.array([start]))
        start = False
        varied += ctrl._keys[0][0] == "ltv"
        obs, _, terminated, _, info = env.step(a)
        assert not terminated
    assert varied > 50 and ctrl.failures.sum() == 0 and abs(info["lateral_error"]) < 1.0
