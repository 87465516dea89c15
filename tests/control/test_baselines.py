"""The path-tracking baselines against independent references: LQR's gains against scipy's
discrete Riccati solution of the same model, its feedforward zeroing the lateral error on a
constant-curvature road, the speed schedule exact at its nodes, and pure pursuit's and Stanley's
steering against their formulas on hand-computed cases; then each default preset on procedural
roads in every mode, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

import agv_env
from agv_env import OBS_INDEX as I
from agv_env.evaluation import rollout
from controllers import MPC
from controllers import _kernels as K
from controllers.tracking import LQR, SPEED_GRID, PurePursuit, Stanley, lqr_schedule

P = agv_env.VehicleParams.preset("thesis")
DT = 0.01
Q, R = np.array([1.0, 0.1, 1.0, 0.1]), 50.0


def _model(v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The error model at speed v discretized by scipy's own zero-order hold."""
    a, b1, b2 = agv_env.error_model(P, v)
    ad, bd, *_ = cont2discrete((a, np.column_stack([b1, b2]), np.eye(4), np.zeros((4, 2))), DT, method="zoh")
    return ad, bd[:, :1], bd[:, 1]


@pytest.mark.parametrize("v", [1.0, 7.0, 23.0, 50.0])
def test_lqr_gains_are_scipys_discrete_riccati_solution(v: float) -> None:
    ad, bd, _ = _model(v)
    p = solve_discrete_are(ad, bd, np.diag(Q), np.array([[R]]))
    k = np.linalg.solve(R + bd.T @ p @ bd, bd.T @ p @ ad)[0]
    ctrl = LQR({"q_e1": Q[0], "q_e1_rate": Q[1], "q_e2": Q[2], "q_e2_rate": Q[3], "r_delta": R,
                "Kp_speed": 1.0, "Ki_speed": 0.1})
    j = int(np.flatnonzero(SPEED_GRID == v)[0])
    np.testing.assert_allclose(ctrl._k[0, :, j], k, rtol=1e-8)
    # the closed loop is stable at every node
    assert np.max(np.abs(np.linalg.eigvals(ad - bd @ k[None, :]))) < 1.0


def test_lqr_feedforward_zeroes_the_lateral_error_on_a_constant_curvature_road() -> None:
    v, kappa = 15.0, 1.0 / 60.0
    gains, ff = lqr_schedule(P, DT, Q, R, np.array([v]))
    ad, bd, ed = _model(v)
    x = np.array([0.5, 0.0, 0.05, 0.0])
    for _ in range(4000):
        delta = -gains[:, 0] @ x + ff[0] * kappa
        x = ad @ x + bd[:, 0] * delta + ed * v * kappa
    assert abs(x[0]) < 1e-9  # e1 -> 0; the heading error settles at its nonzero steady value
    without = np.array([0.5, 0.0, 0.05, 0.0])
    for _ in range(4000):
        without = ad @ without + bd[:, 0] * (-gains[:, 0] @ without) + ed * v * kappa
    assert abs(without[0]) > 1e-2  # without the feedforward it would not
    # Rajamani's continuous-time feedforward (sec. 3.2, eq. 3.12) is the same law for small dt
    k3 = gains[2, 0]
    cf, cr, m, lf, lr = 2 * P.cornering_stiffness_front, 2 * P.cornering_stiffness_rear, P.mass, P.lf, P.lr
    L = lf + lr
    rajamani = L + (m * v**2 / L) * (lr / cf - lf / cr + lf / cr * k3) - lr * k3
    assert ff[0] == pytest.approx(rajamani, rel=0.05)


def test_the_speed_schedule_is_exact_at_its_nodes_and_linear_between() -> None:
    grid = np.array([1.0, 2.0, 4.0])
    table = np.array([[10.0, 20.0, 60.0]])
    for v, want in ((1.0, 10.0), (2.0, 20.0), (4.0, 60.0), (1.5, 15.0), (3.0, 40.0), (0.2, 10.0), (9.0, 60.0)):
        assert K.schedule(grid, table, 0, v) == pytest.approx(want, abs=1e-15)


def _obs(**fields: float) -> np.ndarray:
    o = np.zeros(19)
    o[I["speed"]] = o[I["ref_speed"]] = fields.pop("v", 10.0)
    for name, value in fields.items():
        o[I[name]] = value
    return o


def test_stanley_equals_its_formula() -> None:
    o = _obs(heading_error=0.1, lateral_error=0.5, heading_error_rate=0.02, v=10.0)
    k, k_soft, k_yaw = 1.5, 1.0, 0.1
    e_fa = 0.5 + P.lf * math.sin(0.1)
    want = 0.1 + math.atan(k * e_fa / (k_soft + 10.0)) + k_yaw * 0.02
    assert K.stanley_angle(o, P.lf, k, k_soft, k_yaw) == pytest.approx(want, rel=1e-15)
    ctrl = Stanley({"k": k, "k_soft": k_soft, "k_yaw": k_yaw, "Kp_speed": 1.0, "Ki_speed": 0.0}, action_mode="ideal")
    ctrl.predict(o.astype(np.float32))
    assert ctrl.last_demands[0, 0] == pytest.approx(want, rel=1e-6)
    # the front axle's error is exact on a straight path: its distance to the path y = 0
    psi, y_cg = -0.1, -0.5  # the vehicle in the path frame
    assert e_fa == pytest.approx(-(y_cg + P.lf * math.sin(psi)), rel=1e-15)


@pytest.mark.parametrize(("e_lat", "e_psi"), [(1.0, 0.0), (0.0, 0.1), (-0.6, -0.05)])
def test_pure_pursuit_steers_onto_the_look_ahead_point_of_a_straight_path(e_lat: float, e_psi: float) -> None:
    v, k_ld, l_min = 10.0, 0.5, 4.0
    ld = k_ld * v + l_min
    o = _obs(lateral_error=e_lat, heading_error=e_psi, v=v)
    # by hand: the path y = 0 of the path frame; the rear axle at (-lr cos psi, -e_lat - lr sin psi)
    # with psi = -e_psi; the point (s, 0) at distance l_d from it; alpha its angle to the axis
    psi = -e_psi
    rx, ry = -P.lr * math.cos(psi), -e_lat - P.lr * math.sin(psi)
    s = rx + math.sqrt(ld**2 - ry**2)
    alpha = math.atan2(-ry, s - rx) - psi
    want = math.atan(2.0 * P.wheelbase * math.sin(alpha) / ld)
    got, ld_used = K.pure_pursuit_angle(o, np.array([0.0, 0.25, 0.5, 0.75, 1.0]), P.wheelbase, P.lr, k_ld, l_min,
                                        200.0)
    assert ld_used == pytest.approx(ld)
    assert got == pytest.approx(want, abs=2e-3)  # the path is walked in 0.1 m steps


def test_pure_pursuit_on_a_circle_aims_at_the_look_ahead_point_on_it() -> None:
    """The CG on a left circle of radius R, aligned with it: the look-ahead point is where the
    circle is l_d from the rear axle (found here by bisection on the circle's angle)."""
    radius, v, k_ld, l_min = 40.0, 10.0, 0.5, 4.0
    ld = k_ld * v + l_min
    o = _obs(v=v)
    o[I["curvature_preview_0"]:I["curvature_preview_0"] + 5] = 1.0 / radius

    def point(phi: float) -> tuple[float, float]:  # centre (0, R), from the CG at the origin
        return radius * math.sin(phi), radius * (1.0 - math.cos(phi))

    lo, hi = 0.0, math.pi / 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        x, y = point(mid)
        lo, hi = (mid, hi) if math.hypot(x + P.lr, y) < ld else (lo, mid)
    x, y = point(lo)
    want = math.atan(2.0 * P.wheelbase * math.sin(math.atan2(y, x + P.lr)) / ld)
    got, _ = K.pure_pursuit_angle(o, np.array([0.0, 0.25, 0.5, 0.75, 1.0]), P.wheelbase, P.lr, k_ld, l_min, 200.0)
    assert got == pytest.approx(want, rel=2e-2)
    assert 0.0 < got < math.atan(P.wheelbase / radius)  # the rear axle is behind, outside the circle


@pytest.mark.slow
@pytest.mark.parametrize(("cls", "roads"), [(PurePursuit, 200), (Stanley, 200), (LQR, 200), (MPC, 25)])
@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_default_presets_stay_on_random_roads(cls: type, roads: int, mode: str) -> None:
    """200 roads each; MPC 25 (its QP at every step makes 200 roads about a minute per mode; the
    named scenarios and the presets' ten seeds test it further in test_controllers.py)."""
    ctrl = cls.from_preset("default", action_mode=mode)
    traces = rollout(ctrl, list(range(roads)), scenario="random_road", action_mode=mode)
    assert not traces["terminated"].any(), np.flatnonzero(traces["terminated"])


def test_preview_times_come_from_the_env_and_are_checked() -> None:
    import gymnasium as gym

    env = gym.make("agv_env/Circle-v0", preview_times=(0.0, 0.5, 1.0, 1.5, 2.0))
    ctrl = PurePursuit.for_env(env, preset="default")
    assert ctrl.preview_times.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    with pytest.raises(ValueError, match="preview_times must be 5 increasing times"):
        PurePursuit.from_preset("default", preview_times=(0.0, 0.0, 1.0, 2.0, 3.0))


@pytest.mark.parametrize(("cls", "gains", "needle"), [
    (LQR, {"q_e1": 1.0, "q_e1_rate": 0.1, "q_e2": 1.0, "q_e2_rate": 0.1, "r_delta": 0.0, "Kp_speed": 1.0,
           "Ki_speed": 0.1}, "r_delta must be > 0"),
    (Stanley, {"k": -1.0, "k_soft": 1.0, "k_yaw": 0.1, "Kp_speed": 1.0, "Ki_speed": 0.1}, "k must be >= 0"),
    (PurePursuit, {"k_ld": 0.5, "l_min": 4.0, "Kp_speed": 1.0}, "missing: \\['Ki_speed'\\]"),
    (PurePursuit, {"k_ld": math.nan, "l_min": 4.0, "Kp_speed": 1.0, "Ki_speed": 0.1}, "must be finite"),
])
def test_bad_gains_are_refused_naming_them(cls: type, gains: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        cls(gains)


def test_a_preset_file_with_a_missing_or_non_finite_field_is_refused(tmp_path: Path) -> None:
    (tmp_path / "lqr.json").write_text(json.dumps({"mine": {"gains": {"q_e1": 1.0}}}))
    with pytest.raises(ValueError, match="missing"):
        LQR.from_preset("mine", presets_dir=tmp_path)
    (tmp_path / "stanley.json").write_text('{"mine": {"gains": {"k": NaN, "k_soft": 1, "k_yaw": 0, '
                                           '"Kp_speed": 1, "Ki_speed": 0}}}')
    with pytest.raises(ValueError, match="must be finite"):
        Stanley.from_preset("mine", presets_dir=tmp_path)


@pytest.mark.parametrize("cls", [PurePursuit, Stanley, LQR, MPC])
def test_non_finite_observations_raise_and_huge_ones_saturate(cls: type) -> None:
    ctrl = cls.from_preset("default")
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.predict(np.full(19, np.nan, np.float32))
    act, _ = ctrl.predict(np.full((3, 19), 3e38, np.float32))
    assert np.all(np.isfinite(act)) and np.all(np.abs(act) <= 1.0)
