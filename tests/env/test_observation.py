"""The reference fields of the observation against the references' own formulas: curvature
preview, reference yaw rate and yaw acceleration, reference speed and acceleration; the heading
error's wrap at +-pi; and the body model's blend into the kinematic bicycle at low speed."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agv_env
from agv_env import OBS_INDEX as I
from agv_env import layout as L

PREVIEW = (0.0, 0.25, 0.5, 0.75, 1.0)


def test_sine_heading_reference_fields_follow_the_profile_in_time() -> None:
    a, v = math.radians(5.0), 30.0
    env = gym.make("agv_env/SineHeading-v0", action_mode="ideal")
    obs, _ = env.reset(seed=0)
    for k in range(1, 301):
        obs, *_ = env.step(np.zeros(2, np.float32))
        t = 0.01 * k
        assert obs[I["ref_yaw_rate"]] == pytest.approx(a * math.cos(t), abs=2e-6)
        assert obs[I["ref_yaw_accel"]] == pytest.approx(-a * math.sin(t), abs=2e-6)
        assert obs[I["ref_speed"]] == pytest.approx(v) and obs[I["ref_accel"]] == 0.0
        for j, tau in enumerate(PREVIEW):  # curvature = psi_d' / v_d, previewed in time
            assert obs[I[f"curvature_preview_{j}"]] == pytest.approx(a * math.cos(t + tau) / v, abs=2e-7)


def test_circle_reference_fields_are_constant() -> None:
    radius, speed = 40.0, 12.0
    env = gym.make("agv_env/Circle-v0", radius=radius, speed=speed, action_mode="ideal")
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step(np.array([math.atan(2.68 / radius) / env.unwrapped.params.max_steer_angle, 0.0],
                                    np.float32))
        assert obs[I["ref_yaw_rate"]] == pytest.approx(speed / radius, rel=1e-5)
        assert obs[I["ref_yaw_accel"]] == pytest.approx(0.0, abs=1e-6)
        assert obs[I["ref_speed"]] == pytest.approx(speed) and obs[I["ref_accel"]] == pytest.approx(0.0, abs=1e-6)
        for j in range(len(PREVIEW)):
            assert obs[I[f"curvature_preview_{j}"]] == pytest.approx(1.0 / radius, rel=1e-5)


def test_curvature_limited_speed_and_its_acceleration() -> None:
    a_lat, cap = 2.0, 12.0
    env = gym.make("agv_env/FigureEight-v0", speed=cap, speed_profile="curvature", max_lateral_accel=a_lat,
                   action_mode="ideal")
    obs, _ = env.reset(seed=0, options={"lateral_offset": 0.0, "heading_offset": 0.0})
    table = env.unwrapped.core.table(0)
    dt = env.unwrapped.core.reference.dt
    kappa, v = table[:, L.R_KAPPA], table[:, L.R_V]
    # (the profile is made on the arc-length grid, then both are resampled onto the time grid)
    np.testing.assert_allclose(v, np.minimum(cap, np.sqrt(a_lat / np.maximum(np.abs(kappa), 1e-9))), rtol=1e-3)
    np.testing.assert_allclose(table[:, L.R_VD], np.gradient(v, dt), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(table[:, L.R_PSID], kappa * v, rtol=1e-9)
    np.testing.assert_allclose(table[:, L.R_PSIDD], np.gradient(kappa * v, dt), rtol=1e-6, atol=1e-9)
    # at the reset the vehicle sits on the path's first point: the observation reads row 0
    assert obs[I["ref_speed"]] == pytest.approx(v[0], rel=1e-6)
    assert obs[I["ref_accel"]] == pytest.approx(table[0, L.R_VD], rel=1e-5, abs=1e-6)
    assert obs[I["ref_yaw_rate"]] == pytest.approx(table[0, L.R_PSID], rel=1e-5, abs=1e-6)
    for j, tau in enumerate(PREVIEW):  # the preview walks the table at the path's own timing
        assert obs[I[f"curvature_preview_{j}"]] == pytest.approx(np.interp(tau / dt, np.arange(len(kappa)), kappa),
                                                                 rel=1e-5, abs=1e-7)


@pytest.mark.parametrize(("offset", "expected"), [(math.pi - 0.01, -(math.pi - 0.01)), (math.pi + 0.2, math.pi - 0.2),
                                                  (-math.pi - 0.2, -(math.pi - 0.2)), (2 * math.pi + 0.1, -0.1)])
def test_heading_error_wraps_into_minus_pi_to_pi(offset: float, expected: float) -> None:
    env = gym.make("agv_env/Circle-v0", action_mode="ideal", initial_noise=0.0)  # starts on the path's heading
    obs, info = env.reset(seed=0, options={"heading_offset": offset})
    assert obs[I["heading_error"]] == pytest.approx(expected, abs=1e-6)
    assert info["heading_error"] == pytest.approx(expected, abs=1e-9)
    assert env.observation_space.contains(obs)


def _derivatives(vx: float, vy: float, r: float, delta: float) -> np.ndarray:
    from agv_env import _kernels as K
    from agv_env.dynamics import pack_params

    p = pack_params([agv_env.VehicleParams.preset("thesis")], 0.005)[0]
    return np.array(K.body_derivatives(p, L.TYRE_ATAN, 0.3, vy, r, delta, vx))


def _models(vx: float, vy: float, r: float, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """(X', Y', psi', vy', r') of the dynamic bicycle (atan slips) and of the kinematic one with
    (vy, r) relaxing to their kinematic values in 50 ms, written out from docs/physics.md."""
    p = agv_env.VehicleParams.preset("thesis")
    m, iz, lf, lr = p.mass, p.yaw_inertia, p.lf, p.lr
    cf, cr = 2 * p.cornering_stiffness_front, 2 * p.cornering_stiffness_rear
    vxe = max(vx, 0.5)
    fyf = cf * (delta - math.atan((vy + lf * r) / vxe))
    fyr = -cr * math.atan((vy - lr * r) / vxe)
    psi = 0.3
    dyn = np.array([vx * math.cos(psi) - vy * math.sin(psi), vx * math.sin(psi) + vy * math.cos(psi), r,
                    (fyf + fyr) / m - vx * r, (lf * fyf - lr * fyr) / iz])
    vy_k, r_k = vx * lr * math.tan(delta) / (lf + lr), vx * math.tan(delta) / (lf + lr)
    kin = np.array([vx * math.cos(psi) - vy_k * math.sin(psi), vx * math.sin(psi) + vy_k * math.cos(psi), r_k,
                    (vy_k - vy) / 0.05, (r_k - r) / 0.05])
    return dyn, kin


@pytest.mark.parametrize("vx", [0.2, 0.5, 0.8, 1.0, 1.3, 1.5, 1.6, 5.0])
def test_the_body_blends_into_the_kinematic_bicycle_between_1_5_and_0_5_m_s(vx: float) -> None:
    vy, r, delta = 0.05, 0.2, 0.3
    got = _derivatives(vx, vy, r, delta)
    dyn, kin = _models(vx, vy, r, delta)
    w = min(max((vx - 0.5) / (1.5 - 0.5), 0.0), 1.0)  # the dynamic model's weight
    p = agv_env.VehicleParams.preset("thesis")
    vy_k, r_k = vx * p.lr * math.tan(delta) / p.wheelbase, vx * math.tan(delta) / p.wheelbase
    vy_b, r_b = w * vy + (1 - w) * vy_k, w * r + (1 - w) * r_k  # the pose takes the blended body velocity
    want = np.array([vx * math.cos(0.3) - vy_b * math.sin(0.3), vx * math.sin(0.3) + vy_b * math.cos(0.3), r_b,
                     *(w * dyn[3:] + (1 - w) * kin[3:])])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    if vx >= 1.5:
        np.testing.assert_allclose(got, dyn, rtol=1e-12, atol=1e-12)
    if vx <= 0.5:
        np.testing.assert_allclose(got, kin, rtol=1e-12, atol=1e-12)
