"""The vehicle and motor parameters, pinned to their documented source (the tables of
docs/physics.md#parameters, read here), and the dynamics they imply checked against closed forms
computed in this file from those documented numbers, never from the package's own values: the
electrical and mechanical response of each motor, the steering servo's small-step response, the
current-limited acceleration from rest and the top speed."""

from __future__ import annotations

import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import brentq

import agv_env
from agv_env import layout as L
from agv_env.params import DRIVE_MOTOR, STEERING_MOTOR

DOC = Path(__file__).resolve().parents[2] / "docs" / "physics.md"
G = 9.81  # [m/s^2], as documented


def _table(heading: str) -> dict[str, list[str]]:
    """The rows of the first markdown table after ``heading``: first cell -> the other cells."""
    text = DOC.read_text().split(heading, 1)[1]
    rows: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line.startswith("|---"):
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
        elif rows:
            break
    return rows


def _number(cell: str) -> float:
    return float(re.match(r"[-+]?[0-9.]+(?:e[-+]?[0-9]+)?", cell.replace(" ", "")).group(0))  # type: ignore[union-attr]


MOTORS = _table("The thesis gives no")


def _row(symbol: str) -> list[str]:
    """The motor table's row of ``symbol`` (its first cell is the symbol, then the unit)."""
    (cells,) = [v for k, v in MOTORS.items() if k.split(" [")[0] == symbol]
    return cells


DOCUMENTED = {  # field -> (documented steering, documented drive)
    name: (_number(_row(symbol)[0]), _number(_row(symbol)[1]))
    for name, symbol in (("resistance", "R"), ("inductance", "L"), ("torque_constant", "kb"), ("inertia", "J"),
                         ("viscous_friction", "b"), ("gear_ratio", "gear ratio N"), ("max_voltage", "Vmax"),
                         ("max_current", "Imax"))
}
RW = _number(_row("gear ratio N")[1].split("rw =")[1])
J_WHEELS = _number(_row("J")[1].split("rw² +")[1])
KP = _number(_row("servo gains")[0].split("kp =")[1])
KD = _number(_row("servo gains")[0].split("kd =")[1])
PRESETS = _table("| preset |")


def test_every_motor_value_is_the_documented_one() -> None:
    for field, (steer, drive) in DOCUMENTED.items():
        assert getattr(STEERING_MOTOR, field) == steer, field
        assert getattr(DRIVE_MOTOR, field) == drive, field
    p = agv_env.VehicleParams.preset("thesis")
    assert (p.steering, p.drive) == (STEERING_MOTOR, DRIVE_MOTOR)
    assert (p.wheel_radius, p.wheel_inertia, p.steer_servo_kp, p.steer_servo_kd) == (RW, J_WHEELS, KP, KD)
    assert (p.rolling_resistance, p.drag_area, p.air_density, p.max_accel) == (0.012, 0.7, 1.225, 4.0)
    assert p.max_steer_angle == pytest.approx(math.radians(35.0), abs=1e-15)


@pytest.mark.parametrize("preset", ["thesis", "thesis_perturbed"])
def test_every_vehicle_value_is_the_documented_one(preset: str) -> None:
    m, iz, lf, lr, c = (_number(v) for v in PRESETS[f"`{preset}`"][:5])
    p = agv_env.VehicleParams.preset(preset)
    assert (p.mass, p.yaw_inertia, p.lf, p.lr) == (m, iz, lf, lr)
    assert p.cornering_stiffness_front == p.cornering_stiffness_rear == c


def test_the_documented_derived_figures_follow_from_the_values() -> None:
    (rs, rd), (ls, ld) = DOCUMENTED["resistance"], DOCUMENTED["inductance"]
    (ks, kd), (ns, nd) = DOCUMENTED["torque_constant"], DOCUMENTED["gear_ratio"]
    (vs, vd), (i_s, i_d) = DOCUMENTED["max_voltage"], DOCUMENTED["max_current"]
    assert ls / rs == pytest.approx(1e-3) and ld / rd == pytest.approx(4e-3)  # L/R = 1 ms, 4 ms
    assert vs / ks / ns == pytest.approx(2.4)  # no-load road-wheel rate [rad/s]
    assert vd / kd * RW / nd == pytest.approx(46.5)  # no-load vehicle speed [m/s]
    assert ks * i_s * ns == pytest.approx(400.0)  # road-wheel torque at the current limit [N m]
    assert kd * i_d * nd / RW == pytest.approx(3097, rel=1e-3)  # road force at the limit [N]
    assert 30.0 / RW * nd == pytest.approx(774, rel=1e-3)  # rotor speed at 30 m/s [rad/s]
    p = agv_env.VehicleParams.preset("thesis")
    assert p.steering.no_load_speed / p.steering.gear_ratio == pytest.approx(2.4)
    assert p.drive.max_torque == pytest.approx(120.0)


def _motor_zoh(r: float, ind: float, kb: float, j: float, b: float, u: float, dt: float,
               x0: np.ndarray) -> np.ndarray:
    """Exact step of (i, w, theta) under a held voltage u and no load: expm of the augmented system."""
    a = np.array([[-r / ind, -kb / ind, 0.0, 1.0 / ind], [kb / j, -b / j, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0]])
    return (expm(a * dt) @ np.append(x0, u))[:3]


def _straight(**kwargs):  # type: ignore[no-untyped-def]
    points = [[0.0, 0.0], [2000.0, 0.0], [4000.0, 0.0], [6000.0, 0.0]]
    return gym.make("agv_env/Tracking-v0", scenario="waypoints", points=points, initial_noise=0.0, **kwargs)


def test_each_motor_current_and_speed_follow_the_documented_motor_model() -> None:
    """One 1 ms control step from rest under a held voltage: the current's rise sets L/R, the
    rotor speed J and kb. (Inductance /10 or inertia x5 moves these by far more than the tolerance.)"""
    env = _straight(control_frequency=1000.0, physics_frequency=1000.0)
    env.reset(seed=0, options={"speed": 0.0})
    core = env.unwrapped.core
    assert core.S[0, L.S_SI] == core.S[0, L.S_DI] == core.S[0, L.S_SW] == core.S[0, L.S_DW] == 0.0
    u_s, u_d = 1.0, 5.0  # [V]: far inside both current limits
    (rs, rd), (ls, ld) = DOCUMENTED["resistance"], DOCUMENTED["inductance"]
    (ks, kd), (js, jd) = DOCUMENTED["torque_constant"], DOCUMENTED["inertia"]
    (bs, bd), nd = DOCUMENTED["viscous_friction"], DOCUMENTED["gear_ratio"][1]
    p = env.unwrapped.params
    j_drive = jd + (p.mass * RW**2 + J_WHEELS) / nd**2  # the vehicle reflected to the rotor
    env.step(np.array([u_s / DOCUMENTED["max_voltage"][0], u_d / DOCUMENTED["max_voltage"][1]], np.float32))
    steer = _motor_zoh(rs, ls, ks, js, bs, u_s, 1e-3, np.zeros(3))
    drive = _motor_zoh(rd, ld, kd, j_drive, bd, u_d, 1e-3, np.zeros(3))
    np.testing.assert_allclose([core.S[0, L.S_SI], core.S[0, L.S_SW], core.S[0, L.S_STH]], steer, rtol=1e-6)
    np.testing.assert_allclose([core.S[0, L.S_DI], core.S[0, L.S_DW]], drive[:2], rtol=1e-6)
    # the electrical time constant shows directly: 63 % of u/R after one L/R (1 ms) with the rotor
    # nearly still, and 22 % of the drive's after a quarter of its 4 ms
    assert core.S[0, L.S_SI] / (u_s / rs) == pytest.approx(1 - math.exp(-1.0), rel=0.03)
    assert core.S[0, L.S_DI] / (u_d / rd) == pytest.approx(1 - math.exp(-0.25), rel=0.01)


def test_steering_servo_small_step_response_is_the_documented_sampled_pd_loop() -> None:
    """setpoint mode: the servo's PD law held over each 10 ms control period, on the documented
    motor; a small step reaches 90 % in the documented 70 ms, without overshoot."""
    env = _straight(action_mode="setpoint")
    env.reset(seed=0)
    dmax = env.unwrapped.params.max_steer_angle
    target = 0.01  # [rad]: small, so the voltage stays inside +-Vmax and the current inside Imax
    (rs,), (ls,), (ks,), (js,), (bs,), (ns,) = ((DOCUMENTED[k][0],) for k in (
        "resistance", "inductance", "torque_constant", "inertia", "viscous_friction", "gear_ratio"))
    x = np.zeros(3)
    delta_model, delta_env = [], []
    for _ in range(40):
        delta, rate = x[2] / ns, x[1] / ns
        u = KP * (target - delta) - KD * rate
        assert abs(u) < DOCUMENTED["max_voltage"][0]
        x = _motor_zoh(rs, ls, ks, js, bs, u, 0.01, x)
        delta_model.append(x[2] / ns)
        obs, *_ = env.step(np.array([target / dmax, 0.0], np.float32))
        delta_env.append(float(env.unwrapped.core.S[0, L.S_DELTA]))
    np.testing.assert_allclose(delta_env, delta_model, rtol=1e-6, atol=1e-12)
    t = 0.01 * np.arange(1, 41)
    z = np.array(delta_model) / target
    assert t[np.argmax(z >= 0.9)] == pytest.approx(0.070)  # 90 % of the step at the 7th sample: 70 ms
    assert z.max() <= 1.0 + 1e-6  # no overshoot, as documented


def _resistance(v: float, m: float) -> float:
    return 0.012 * m * G * math.tanh(v / 0.1) + 0.5 * 1.225 * 0.7 * v * abs(v)


def test_full_voltage_from_rest_accelerates_at_the_current_limit() -> None:
    """Full voltage from rest: the driver holds the current at Imax (the back-EMF stays far below
    Vmax - R Imax until 44 m/s), so m_eff v' = kb Imax N / rw - b N^2 v / rw^2 - resistance."""
    env = _straight(horizon=3.0)
    env.reset(seed=0, options={"speed": 0.0})
    p = env.unwrapped.params
    kd, nd, i_d, bd = (DOCUMENTED[k][1]
                       for k in ("torque_constant", "gear_ratio", "max_current", "viscous_friction"))
    m_eff = p.mass + (DOCUMENTED["inertia"][1] * nd**2 + J_WHEELS) / RW**2

    def dv(t: float, v: np.ndarray) -> list[float]:
        return [(kd * i_d * nd / RW - bd * nd**2 * v[0] / RW**2 - _resistance(v[0], p.mass)) / m_eff]

    speeds = []
    for _ in range(200):
        obs, *_ = env.step(np.array([0.0, 1.0], np.float32))
        speeds.append(float(obs[agv_env.OBS_INDEX["speed"]]))
    ref = solve_ivp(dv, (0.0, 2.0), [0.0], t_eval=[0.5, 1.0, 2.0], rtol=1e-10, atol=1e-12).y[0]
    # the first few ms the current rises (L/R = 4 ms) instead of jumping: 0.4 % at 1 s
    np.testing.assert_allclose([speeds[49], speeds[99], speeds[199]], ref, rtol=1e-2)
    assert abs(env.unwrapped.core.S[0, L.S_DI]) == pytest.approx(i_d, rel=1e-9)  # held at the limit


@pytest.mark.slow
def test_top_speed_is_where_the_motor_force_meets_the_resistance() -> None:
    """At full voltage the speed settles where kb (V - kb w) / R - b w, through the reduction,
    balances rolling resistance and drag."""
    env = _straight(horizon=80.0)
    env.reset(seed=0, options={"speed": 40.0})
    p = env.unwrapped.params
    rd, kd, nd, vd, bd = (DOCUMENTED[k][1] for k in ("resistance", "torque_constant", "gear_ratio", "max_voltage",
                                                     "viscous_friction"))

    def surplus(v: float) -> float:
        w = v * nd / RW
        return (kd * (vd - kd * w) / rd - bd * w) * nd / RW - _resistance(v, p.mass)

    v_top = brentq(surplus, 30.0, vd / kd * RW / nd)
    for _ in range(6000):
        obs, *_ = env.step(np.array([0.0, 1.0], np.float32))
    assert float(obs[agv_env.OBS_INDEX["speed"]]) == pytest.approx(v_top, rel=1e-4)
    assert 44.0 < v_top < 46.5  # just under the no-load speed
