"""Physics against independent results: the error model, the body model, the motors."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

import agv_env
from agv_env import OBS_INDEX as I
from agv_env import VehicleParams
from agv_env import layout as L
from agv_env.dynamics import drive_inertia, error_model, motor_state_space, motor_transfer_function, zoh
from tests.physics.plant_reference import limited_motor_ivp, plant_rhs

THESIS = VehicleParams.preset("thesis")
STATE_COLS = [L.S_X, L.S_Y, L.S_PSI, L.S_VY, L.S_R, L.S_SI, L.S_SW, L.S_STH, L.S_DI, L.S_DW]


def straight_env(**kwargs):  # type: ignore[no-untyped-def]
    kwargs.setdefault("max_lateral_error", 1e4)
    return gym.make("agv_env/Tracking-v0", scenario="constant_heading", heading=0.0, initial_noise=0.0,
                    **kwargs)


def test_error_model_eigenvalues() -> None:
    a, b1, b2 = error_model(THESIS, 30.0)
    eig = np.sort_complex(np.linalg.eigvals(a))
    np.testing.assert_allclose(eig[[0, 1]], [-6.831 - 5.028j, -6.831 + 5.028j], atol=1e-3)
    np.testing.assert_allclose(eig[2:], [0, 0], atol=1e-9)
    assert b1[1] == pytest.approx(2 * 80000 / 1573)
    # batched form agrees with the single one
    ab, _, _ = error_model([THESIS, VehicleParams.preset("thesis_perturbed")], np.array([30.0, 20.0]))
    np.testing.assert_array_equal(ab[0], a)


@pytest.mark.parametrize(("tyre", "rel"), [("linear", 1e-6), ("atan", 1e-3)])
def test_steady_state_yaw_rate_gain_ideal_mode(tyre: str, rel: float) -> None:
    assert THESIS.yaw_rate_gain(30.0) == pytest.approx(7.034, abs=5e-4)
    env = straight_env(action_mode="ideal", tyre_model=tyre)
    env.reset(seed=0, options={"speed": 30.0})
    delta = 0.005  # rad
    for _ in range(300):
        obs, *_ = env.step(np.array([delta / THESIS.max_steer_angle, 0.0]))
    assert obs[I["speed"]] == pytest.approx(30.0)
    assert env.unwrapped.core.S[0, L.S_R] / delta == pytest.approx(7.034, rel=max(rel, 7e-5))


def test_steering_motor_step_matches_transfer_function_and_solve_ivp() -> None:
    p = THESIS
    st = p.steering
    volts = 1.0
    env = straight_env(action_mode="voltage", control_frequency=100.0)
    env.reset(seed=0)
    delta = []
    for _ in range(100):
        env.step(np.array([volts / st.max_voltage, env.unwrapped.core.S[0, L.S_A1]]))
        delta.append(env.unwrapped.core.S[0, L.S_DELTA])
    t = np.arange(1, 101) * 0.01
    num, den = motor_transfer_function(st, output="angle")  # thesis eq. 3.44a, rotor angle
    _, y = signal.step(signal.lti(num, den), T=np.concatenate([[0.0], t]))
    np.testing.assert_allclose(delta, volts * y[1:] / st.gear_ratio, rtol=1e-6, atol=1e-9)
    a, b, _ = motor_state_space(st, with_angle=True)
    sol = solve_ivp(lambda _t, x: a @ x + b * volts, (0, 1), np.zeros(3), t_eval=t, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(delta, sol.y[2] / st.gear_ratio, rtol=1e-6, atol=1e-9)
    assert max(delta) < p.max_steer_angle  # the stop was not reached, so the comparison is fair


def test_steering_motor_stops_hold() -> None:
    env = straight_env(action_mode="voltage")
    env.reset(seed=0)
    for _ in range(200):
        obs, *_ = env.step(np.array([1.0, env.unwrapped.core.S[0, L.S_A1]]))
    assert obs[I["steer_angle"]] == pytest.approx(THESIS.max_steer_angle, rel=1e-6)
    assert env.unwrapped.core.S[0, L.S_SW] == 0.0


def test_drive_motor_step_matches_transfer_function() -> None:
    # no rolling or aerodynamic load, so the vehicle is exactly the reflected inertia of G_v
    p = dataclasses.replace(THESIS, rolling_resistance=0.0, drag_area=0.0)
    d = p.drive
    env = straight_env(action_mode="voltage", params=p)
    env.reset(seed=0, options={"speed": 20.0})
    u0 = env.unwrapped.core.S[0, L.S_UD]
    du = 20.0
    speed = []
    for _ in range(100):
        obs, *_ = env.step(np.array([0.0, (u0 + du) / d.max_voltage]))
        speed.append(obs[I["speed"]])
    t = np.arange(1, 101) * 0.01
    num, den = motor_transfer_function(d, inertia=drive_inertia(p), output="speed")  # eq. 3.44b
    _, y = signal.step(signal.lti(num, den), T=np.concatenate([[0.0], t]))
    expected = 20.0 + du * y[1:] * p.wheel_radius / d.gear_ratio
    np.testing.assert_allclose(speed, expected, rtol=2e-6)
    a, b, _ = motor_state_space(d, inertia=drive_inertia(p))
    # superposition: the deviation from the steady state is the response to du from rest
    sol = solve_ivp(lambda _t, x: a @ x + b * du, (0, 1), np.zeros(2), t_eval=t, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(speed, 20.0 + sol.y[1] * p.wheel_radius / d.gear_ratio, rtol=2e-6)


def test_drive_current_limit_and_voltage_saturation() -> None:
    env = straight_env(action_mode="voltage")
    env.reset(seed=0, options={"speed": 20.0})
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.0, 5.0]))
    core = env.unwrapped.core
    assert info["u_drive"] == THESIS.drive.max_voltage
    assert core.S[0, L.S_DI] == pytest.approx(THESIS.drive.max_current)


@pytest.mark.slow
def test_steering_current_limit_matches_hybrid_solve_ivp() -> None:
    """Bang-bang steering voltages drive the current into the 80 A limit again and again; the
    kernel's piecewise-exact solution equals solve_ivp of the switching driver."""
    st = THESIS.steering
    env = straight_env(action_mode="voltage")
    env.reset(seed=0, options={"speed": 20.0})
    core = env.unwrapped.core
    volts = np.array([12, 12, -12, -12, 12, 12, 6, -12, 0, 0] * 4, dtype=float)
    hold = core.S[0, L.S_A1]
    got = []
    for v in volts:
        env.step(np.array([v / st.max_voltage, hold]))
        got.append(core.S[0, [L.S_SI, L.S_SW, L.S_STH]].copy())
    t = np.arange(1, len(volts) + 1) * 0.01
    _, ref = limited_motor_ivp(st, st.inertia, lambda tt: volts[min(int(tt / 0.01), len(volts) - 1)],
                               t[-1], [0.0, 0.0, 0.0], t_eval=t)
    got_arr = np.array(got).T
    assert np.abs(got_arr[0]).max() == pytest.approx(st.max_current)  # the limit was reached
    assert np.abs(ref[0]).max() == pytest.approx(st.max_current)
    scale = np.abs(ref).max(axis=1)
    assert np.all(np.abs(got_arr - ref).max(axis=1) <= 1e-8 * scale)  # measured: 2e-13 relative


def _loaded(p: VehicleParams):  # type: ignore[no-untyped-def]
    d = p.drive

    def load(w: float) -> float:
        vx = w * p.wheel_radius / d.gear_ratio
        return (p.rolling_resistance * p.mass * 9.81 * np.tanh(vx / 0.1)
                + 0.5 * p.air_density * p.drag_area * vx * abs(vx)) * p.wheel_radius / d.gear_ratio
    return load


@pytest.mark.parametrize(("params", "v0", "drive", "rel"), [
    (dataclasses.replace(THESIS, rolling_resistance=0.0, drag_area=0.0), 0.0, 1.0, 1e-9),  # no load: exact
    (THESIS, 30.0, 0.0, 2e-5),  # 0 V at speed: regenerative braking at -Imax, then unlimited
    (THESIS, 20.0, -1.0, 2e-5),  # full reverse voltage at speed
    (THESIS, 0.0, 1.0, 5e-4),  # the load is held per physics step: first order near standstill
])
def test_drive_current_limit_matches_hybrid_solve_ivp(params: VehicleParams, v0: float, drive: float,
                                                      rel: float) -> None:
    d = params.drive
    env = straight_env(action_mode="voltage", params=params)
    env.reset(seed=0, options={"speed": v0})
    core = env.unwrapped.core
    x0 = [core.S[0, L.S_DI], core.S[0, L.S_DW], 0.0]
    got = []
    for _ in range(100):
        env.step(np.array([0.0, drive]))
        got.append(core.S[0, [L.S_DI, L.S_DW]].copy())
    t = np.arange(1, 101) * 0.01
    load = _loaded(params) if params.rolling_resistance > 0 else (lambda w: 0.0)
    _, ref = limited_motor_ivp(d, drive_inertia(params), lambda tt: drive * d.max_voltage, 1.0, x0,
                               load=load, t_eval=t)
    got_arr = np.array(got).T
    assert np.abs(got_arr[0] - ref[0]).max() <= 1e-6 * d.max_current
    assert np.abs(got_arr[1] - ref[1]).max() <= rel * np.abs(ref[1]).max()


def _current_limited_accel_bound(p: VehicleParams, vx: float) -> tuple[float, float]:
    """(max drive, max braking) acceleration the current limit allows at speed vx [m/s^2]."""
    d = p.drive
    m_eff = drive_inertia(p) * d.gear_ratio**2 / p.wheel_radius**2  # reflected rotor + vehicle
    force = d.torque_constant * d.max_current * d.gear_ratio / p.wheel_radius
    resist = p.rolling_resistance * p.mass * 9.81 + 0.5 * p.air_density * p.drag_area * vx * vx
    return force / m_eff, (force + resist) / m_eff


@pytest.mark.parametrize("freq", [20.0, 100.0, 1000.0])
def test_full_voltage_from_rest_and_zero_volts_at_speed_respect_the_current_limit(freq: float) -> None:
    """The leak of clipping after an unconstrained step (13 m/s after 1 s) is gone at any step."""
    n = int(freq)
    env = straight_env(action_mode="voltage", control_frequency=freq, physics_frequency=freq)
    env.reset(seed=0, options={"speed": 0.0})
    for _ in range(n):
        obs, *_ = env.step(np.array([0.0, 1.0]))
    accel_max, _ = _current_limited_accel_bound(THESIS, 0.0)
    assert 0.85 * accel_max < obs[I["speed"]] <= accel_max * 1.0  # 1 s at no more than the limit
    assert obs[I["speed"]] == pytest.approx(1.7705, rel=2e-3)  # converged: the same at every rate
    env.reset(seed=0, options={"speed": 30.0})
    for _ in range(n):
        obs, *_ = env.step(np.array([0.0, 0.0]))
    _, brake_max = _current_limited_accel_bound(THESIS, 30.0)
    assert 30.0 - brake_max <= obs[I["speed"]] < 30.0 - 0.8 * brake_max
    assert obs[I["speed"]] == pytest.approx(27.780, rel=1e-4)


def test_zoh_is_exact_for_a_first_order_lag() -> None:
    a = np.array([[[-2.0]], [[-5.0]]])
    b = np.array([[[2.0]], [[5.0]]])
    ad, bd = zoh(a, b, 0.1)
    np.testing.assert_allclose(ad[:, 0, 0], np.exp([-0.2, -0.5]), rtol=1e-14)
    np.testing.assert_allclose(bd[:, 0, 0], 1 - np.exp([-0.2, -0.5]), rtol=1e-13)


@pytest.mark.parametrize("tyre", ["atan", "linear"])
def test_full_plant_matches_solve_ivp(tyre: str) -> None:
    env = straight_env(action_mode="voltage", tyre_model=tyre)
    env.reset(seed=0, options={"speed": 20.0})
    core = env.unwrapped.core
    z0 = core.S[0, STATE_COLS].copy()
    us, ud = 0.6, core.S[0, L.S_UD] + 10.0
    for _ in range(100):
        env.step(np.array([us / 12.0, ud / 360.0]))
    sol = solve_ivp(plant_rhs(THESIS, us, ud, tyre), (0, 1.0), z0, method="Radau", rtol=1e-11, atol=1e-12)
    ref = sol.y[:, -1]
    err = np.abs(core.S[0, STATE_COLS] - ref) / (np.abs(ref) + 1e-3)
    assert err.max() < 2e-4, err
    assert abs(ref[4]) > 0.05  # it really turned


def test_error_model_agrees_with_body_model_on_a_circle() -> None:
    """Same state feedback on the env (body model, projection errors) and on the linear error
    model (Rajamani 2.45, ZOH at the control rate): the lateral errors agree."""
    speed, radius = 20.0, 150.0
    p = THESIS
    env = gym.make("agv_env/Circle-v0", action_mode="ideal", tyre_model="linear", radius=radius, speed=speed,
                   initial_noise=0.0)
    obs, _ = env.reset(seed=0, options={"lateral_offset": 0.3})
    a, b1, b2 = error_model(p, speed)
    gains = signal.place_poles(a, b1[:, None], [-3.0, -3.5, -4.0, -4.5]).gain_matrix[0]
    yaw_des = speed / radius
    delta_ff = p.wheelbase / radius + p.understeer_gradient * speed**2 / radius
    ad, bd = zoh(a, np.stack([b1, b2], 1), 0.01)

    def rajamani_state(o: np.ndarray) -> np.ndarray:
        # env errors are reference minus actual; Rajamani's e1, e2 are actual minus desired
        return -np.array([o[I["lateral_error"]], o[I["lateral_error_rate"]], o[I["heading_error"]],
                          o[I["heading_error_rate"]]], dtype=float)

    x_model = rajamani_state(obs)
    e_env, e_model = [], []
    for _ in range(300):
        x_env = rajamani_state(obs)
        delta = delta_ff - gains @ x_env
        obs, _, terminated, _, _ = env.step(np.array([delta / p.max_steer_angle, 0.0]))
        assert not terminated
        x_model = ad @ x_model + bd @ np.array([delta_ff - gains @ x_model, yaw_des])
        e_env.append(-obs[I["lateral_error"]])
        e_model.append(x_model[0])
    e_env, e_model = np.array(e_env), np.array(e_model)
    assert np.abs(e_env - e_model).max() < 0.01 * 0.3 + 2e-3
    assert abs(e_env[-1]) < 0.02 and abs(e_env[:50]).max() > 0.1  # it converged from 0.3 m


def test_setpoint_servo_tracks_and_current_loop_gives_torque() -> None:
    env = straight_env(action_mode="setpoint")
    env.reset(seed=0, options={"speed": 15.0})
    cmd = 0.05
    for _ in range(50):
        obs, _, _, _, info = env.step(np.array([cmd / THESIS.max_steer_angle, 0.1]))
    assert obs[I["steer_angle"]] == pytest.approx(cmd, rel=1e-3)
    core = env.unwrapped.core
    # the inverse-model current loop settles on the commanded torque (tau_e = 4 ms << 10 ms)
    assert core.S[0, L.S_DI] == pytest.approx(0.1 * THESIS.drive.max_current, rel=1e-3)


def test_setpoint_mode_equals_voltage_mode_with_the_shared_loops() -> None:
    """The servo/current loops are one implementation: computing them outside and applying the
    voltages in voltage mode reproduces setpoint mode (to the rounding of normalizing by Vmax)."""
    from agv_env import actuators as K  # the shared servo and current loops

    p = THESIS
    sp = straight_env(action_mode="setpoint")
    vo = straight_env(action_mode="voltage")
    obs_sp, _ = sp.reset(seed=3)
    vo.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-0.3, 0.3, 2)
        s = vo.unwrapped.core.S[0]
        us = K.steer_servo_voltage(p.steer_servo_kp, p.steer_servo_kd, p.steering.max_voltage,
                                   a[0] * p.max_steer_angle, s[L.S_DELTA], s[L.S_DRATE])
        d = p.drive
        ud = K.drive_current_voltage(d.resistance, d.torque_constant, d.gear_ratio, p.wheel_radius,
                                     d.max_voltage, a[1] * d.max_torque, s[L.S_VX])
        obs_sp, *_ = sp.step(a)
        obs_vo, *_ = vo.step(np.array([us / p.steering.max_voltage, ud / d.max_voltage]))
        np.testing.assert_allclose(sp.unwrapped.core.S[0, :L.S_A0], vo.unwrapped.core.S[0, :L.S_A0],
                                   rtol=1e-11, atol=1e-12)


def test_low_speed_kinematic_blend_is_finite_and_turns() -> None:
    env = straight_env(action_mode="ideal")
    env.reset(seed=0, options={"speed": 0.2})
    for _ in range(300):
        obs, _, terminated, _, _ = env.step(np.array([0.5, 0.0]))
    assert np.all(np.isfinite(obs)) and not terminated
    core = env.unwrapped.core
    # purely kinematic below 0.5 m/s: psi' = v tan(delta) / L
    expected = 0.2 * np.tan(0.5 * THESIS.max_steer_angle) / THESIS.wheelbase
    assert core.S[0, L.S_R] == pytest.approx(expected, rel=1e-6)


def test_saturated_tyres_limit_lateral_force() -> None:
    from agv_env import _kernels as K
    from agv_env.dynamics import pack_params

    row = pack_params([THESIS], 0.005)[0]
    vx, r = 25.0, 0.2
    forces = {}
    for tyre in (L.TYRE_LINEAR, L.TYRE_SATURATED):
        _, _, _, dvy, _ = K.body_derivatives(row, tyre, 0.0, -3.0, r, 0.3, vx)  # both axles sliding
        forces[tyre] = (dvy + vx * r) * THESIS.mass  # Fyf + Fyr
    assert forces[L.TYRE_SATURATED] == pytest.approx(THESIS.friction * THESIS.mass * 9.81, rel=1e-9)
    assert forces[L.TYRE_LINEAR] > 2 * forces[L.TYRE_SATURATED]
    env = straight_env(action_mode="ideal", tyre_model="saturated")
    env.reset(seed=0, options={"speed": 25.0})
    for _ in range(200):
        obs, *_ = env.step(np.array([0.5, 0.0]))
    assert np.all(np.isfinite(obs))


def test_kernel_physics_frequency_rounding() -> None:
    env = gym.make("agv_env/SineHeading-v0", physics_frequency=250.0)
    core = env.unwrapped.core
    assert core.dt_sim == pytest.approx(1 / 300)  # 3 substeps of the 100 Hz control period
    assert agv_env.default_config()["physics_frequency"] == 200.0


def test_current_limit_with_underdamped_motor_modes_matches_hybrid_solve_ivp() -> None:
    """A light rotor and a stiff winding make the steering motor's (i, w) modes complex: the
    current rings, and the kernel leaves its zero-order-hold fast path for the general phase
    solution (the extrema every pi/q, the crossings located in between)."""
    st = dataclasses.replace(THESIS.steering, inertia=2e-6, resistance=0.01, max_voltage=48.0)
    p = dataclasses.replace(THESIS, steering=st)
    a, _, _ = motor_state_space(st)
    assert np.iscomplex(np.linalg.eigvals(a)).all()
    freq = 5000.0  # the ringing lasts about a millisecond: sample inside it
    env = straight_env(action_mode="voltage", params=p, control_frequency=freq, physics_frequency=freq)
    env.reset(seed=0, options={"speed": 20.0})
    core = env.unwrapped.core
    assert core.P[0, L.P_SREAL] == 0.0
    volts = np.array([48, 48, 48, -48, -48, 30, 0, -48, 48, 10] * 6, dtype=float)
    hold = core.S[0, L.S_A1]
    got = []
    for v in volts:
        env.step(np.array([v / st.max_voltage, hold]))
        got.append(core.S[0, [L.S_SI, L.S_SW, L.S_STH]].copy())
    dt = 1.0 / freq
    t = np.arange(1, len(volts) + 1) * dt
    _, ref = limited_motor_ivp(st, st.inertia, lambda tt: volts[min(int(tt / dt), len(volts) - 1)],
                               t[-1], [0.0, 0.0, 0.0], t_eval=t)
    got_arr = np.array(got).T
    assert np.abs(ref[0]).max() == pytest.approx(st.max_current)  # the limit was reached
    assert np.abs(got_arr[0]).max() <= st.max_current
    scale = np.abs(ref).max(axis=1)
    assert np.all(np.abs(got_arr - ref).max(axis=1) <= 1e-7 * scale)
