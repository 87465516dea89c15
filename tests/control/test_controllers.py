"""Scripted controllers: they keep the vehicle on every path, follow the SB3 predictor protocol,
share the env's actuator loops, and their fractional operators match FOMCON's formulas."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal
from scipy.special import binom, gamma

import agv_env
from agv_env import OBS_INDEX as I
from agv_env import VehicleParams
from agv_env.actuators import drive_current_voltage, steer_servo_voltage
from controllers import CONTROLLERS, FOPID, PID, STSMC
from controllers import _kernels as CK
from controllers.fopid import ACCURACY_BAND, DEFAULT_BAND
from controllers.fractional import (
    discrete_operator,
    grunwald_weights,
    oustaloup_zpk,
    sos_steady_state,
)

SCENARIOS = list(agv_env.NAMED_SCENARIOS)
MODES = ["voltage", "setpoint", "ideal"]
PARAMS = ["thesis", "thesis_perturbed"]


def episode(ctrl_cls: type, preset: str, horizon: float = 20.0, **env_kwargs):  # type: ignore[no-untyped-def]
    env = gym.make("agv_env/Tracking-v0", horizon=horizon, **env_kwargs)
    ctrl = ctrl_cls.for_env(env, preset=preset)
    obs, _ = env.reset(seed=0)
    lat, steer = [], []
    for k in range(env.unwrapped.core.horizon_steps):
        action, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        lat.append(info["lateral_error"])
        steer.append(action[0])
        if terminated or truncated:
            break
    return terminated, np.array(lat), np.array(steer), obs, env


#: the largest lateral error a ``default`` preset may reach on each scenario [m]: the worst of
#: every law, mode and vehicle measured (sine 0.76, heading step 7.2, circle 0.61, lane change
#: 2.76, figure eight 1.1) with a margin; the heading step follows a heading, not a path, so its
#: lateral error grows while the vehicle turns (its corridor is 25 m)
MAX_LATERAL = {"sine_heading": 1.2, "constant_heading": 10.0, "circle": 1.0, "double_lane_change": 3.5,
               "figure_eight": 1.6}


@pytest.mark.parametrize(("name", "scenario"), list(itertools.product(CONTROLLERS, SCENARIOS)))
def test_each_controller_keeps_the_vehicle_on_every_path(name: str, scenario: str) -> None:
    for mode, params in itertools.product(MODES, PARAMS):
        terminated, lat, _, obs, env = episode(CONTROLLERS[name], "default", scenario=scenario, action_mode=mode,
                                               params=params)
        assert not terminated, (mode, params)
        assert np.all(np.isfinite(lat)) and np.all(np.isfinite(obs))
        assert np.abs(lat).max() < min(MAX_LATERAL[scenario], env.unwrapped.core.max_lateral_error), \
            (mode, params, np.abs(lat).max())


def test_waypoints_from_a_file_are_tracked(tmp_path) -> None:  # type: ignore[no-untyped-def]
    pts = np.array([[0, 0], [30, 0], [60, 10], [90, 30], [120, 35], [150, 30]], float)
    csv = tmp_path / "route.csv"
    csv.write_text("\n".join(f"{x},{y}" for x, y in pts))
    terminated, lat, *_ = episode(STSMC, "default", horizon=12.0, scenario="waypoints", points=str(csv), speed=12.0)
    assert not terminated and np.abs(lat).max() < 1.0


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_batched_predict_equals_a_loop_of_single_predicts(name: str) -> None:
    cls = CONTROLLERS[name]
    envs = gym.make_vec("agv_env/FigureEight-v0", num_envs=4, action_mode="voltage")
    obs, _ = envs.reset(seed=2)
    batched = cls.from_preset("default")
    singles = [cls.from_preset("default") for _ in range(4)]
    for k in range(150):
        a_batch, _ = batched.predict(obs, episode_start=np.full(4, k == 0))
        a_loop = np.stack([s.predict(obs[i], episode_start=np.array([k == 0]))[0] for i, s in enumerate(singles)])
        np.testing.assert_array_equal(a_batch, a_loop)
        obs, *_ = envs.step(a_batch)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_episode_start_resets_only_that_rows_memory(name: str) -> None:
    cls = CONTROLLERS[name]
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=3)
    obs, _ = envs.reset(seed=0)
    ctrl = cls.from_preset("default")
    for k in range(100):
        a, _ = ctrl.predict(obs, episode_start=np.full(3, k == 0))
        obs, *_ = envs.step(a)
    fresh = cls.from_preset("default")
    a_fresh, _ = fresh.predict(obs, episode_start=np.ones(3, bool))
    a_reset, _ = ctrl.predict(obs, episode_start=np.array([False, True, False]))
    np.testing.assert_array_equal(a_reset[1], a_fresh[1])  # row 1 forgot its history
    assert not np.array_equal(a_reset[[0, 2]], a_fresh[[0, 2]])  # the others kept theirs
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.predict(obs)[0], a_fresh)


def test_evaluate_policy_scores_a_controller_like_an_agent() -> None:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("agv_env/Circle-v0", horizon=3.0, max_episode_steps=300))
    ctrl = STSMC.for_env(env, preset="default")
    mean, std = evaluate_policy(ctrl, env, n_eval_episodes=2)
    assert np.isfinite(mean) and mean > 0.9 * 300  # the alive bonus, nearly all of it kept


def test_voltage_mode_uses_the_envs_servo_and_current_loops() -> None:
    env = gym.make("agv_env/SineHeading-v0", action_mode="voltage")
    ctrl = STSMC.for_env(env, preset="default")
    obs, _ = env.reset(seed=0)
    p = VehicleParams.preset("thesis")
    for k in range(20):
        action, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        delta_cmd, force = ctrl.last_demands[0]
        us = steer_servo_voltage(p.steer_servo_kp, p.steer_servo_kd, p.steering.max_voltage, delta_cmd,
                                 obs[I["steer_angle"]], obs[I["steer_rate"]])
        d = p.drive
        ud = drive_current_voltage(d.resistance, d.torque_constant, d.gear_ratio, p.wheel_radius, d.max_voltage,
                                   force * p.wheel_radius / d.gear_ratio, obs[I["speed"]])
        np.testing.assert_allclose(action, [us / p.steering.max_voltage, ud / d.max_voltage], rtol=1e-6)
        obs, *_ = env.step(action)


def test_same_demands_in_every_mode_map_to_each_modes_actuator() -> None:
    obs, _ = gym.make("agv_env/SineHeading-v0").reset(seed=0)
    p = VehicleParams.preset("thesis")
    out = {}
    for mode in MODES:
        ctrl = PID.from_preset("default", action_mode=mode)
        out[mode] = (ctrl.predict(obs)[0], ctrl.last_demands[0].copy())
    np.testing.assert_array_equal(out["ideal"][1], out["setpoint"][1])
    delta, force = out["ideal"][1]
    assert out["ideal"][0][0] == pytest.approx(delta / p.max_steer_angle, rel=1e-6)
    assert out["setpoint"][0][1] == pytest.approx(force * p.wheel_radius / p.drive.gear_ratio / p.drive.max_torque,
                                                  rel=1e-5)


def test_fopid_with_unit_orders_is_pid() -> None:
    env = gym.make("agv_env/DoubleLaneChange-v0")
    obs, _ = env.reset(seed=1)
    gains = {"Kp": 1.2, "Ki": 0.4, "Kd": 0.15}
    pid = PID(gains)
    fopid = FOPID({**gains, "lam": 1.0, "mu": 1.0})
    near = FOPID({**gains, "lam": 1.0 - 1e-9, "mu": 1.0})  # through the Oustaloup sections
    for k in range(400):
        start = np.array([k == 0])
        a_pid, _ = pid.predict(obs, episode_start=start)
        a_fo, _ = fopid.predict(obs, episode_start=start)
        a_near, _ = near.predict(obs, episode_start=start)
        np.testing.assert_allclose(a_fo, a_pid, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(fopid.last_demands, pid.last_demands, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(near.last_demands, pid.last_demands, rtol=1e-6, atol=1e-6)
        obs, *_ = env.step(a_pid)


@pytest.mark.parametrize("alpha", [0.2, 0.5, 0.8, -0.5])
@pytest.mark.parametrize("refined", [False, True])
def test_oustaloup_matches_s_to_the_alpha_across_the_band(alpha: float, refined: bool) -> None:
    """FOMCON's formulas give |G(jw)| = w^alpha and arg G = alpha pi/2 inside the band."""
    z, p, k = oustaloup_zpk(alpha, (1e-3, 1e3), 5, refined)
    assert len(z) == len(p) == 11 + (2 if refined else 0)
    w = np.logspace(-2, 2, 41)
    _, h = signal.freqs_zpk(z, p, k, w)
    mag_db = 20 * np.log10(np.abs(h))
    np.testing.assert_allclose(mag_db, 20 * alpha * np.log10(w), atol=1.0 if refined else 0.1)
    # the plain filter's phase ripples by a few degrees (more for larger |alpha|); the refined one
    # trades a sub-dB magnitude offset for a flat phase
    np.testing.assert_allclose(np.angle(h, deg=True), 90 * alpha, atol=0.6 if refined else 6.0 * abs(alpha))
    # the zeros and poles are FOMCON's: w'_k = wb (wh/wb)^((k + N + (1 - a)/2) / (2N + 1))
    kk = np.arange(-5, 6)
    np.testing.assert_allclose(np.sort(-z[:11]), 1e-3 * 1e6 ** ((kk + 5 + 0.5 * (1 - alpha)) / 11), rtol=1e-12)


@pytest.mark.parametrize("alpha", [0.3, 0.7, -0.4])
def test_discrete_operator_matches_the_continuous_one_inside_the_band(alpha: float) -> None:
    dt = 0.01
    sos = discrete_operator(alpha, dt, band=(1e-3, 1e2))
    w = np.logspace(-2, 1, 31)  # a decade inside the upper edge, below Nyquist (314 rad/s)
    _, hd = signal.sosfreqz(sos, worN=w, fs=2 * np.pi / dt)
    z, p, k = oustaloup_zpk(alpha, (1e-3, 1e2))
    _, hc = signal.freqs_zpk(z, p, k, w)
    np.testing.assert_allclose(np.abs(hd), np.abs(hc), rtol=0.05)
    ref = signal.zpk2sos(*signal.bilinear_zpk(z, p, k, fs=1 / dt))  # scipy's Tustin, for the closed form
    _, hs = signal.sosfreqz(ref, worN=w, fs=2 * np.pi / dt)
    np.testing.assert_allclose(hd, hs, rtol=1e-6)
    np.testing.assert_allclose(sos_steady_state(sos), signal.sosfilt_zi(sos), rtol=1e-5, atol=1e-9)


def test_integer_orders_are_exact() -> None:
    identity = [1, 0, 0, 1, 0, 0]
    zero = discrete_operator(0.0, 0.01)
    one = discrete_operator(1.0, 0.01)
    np.testing.assert_array_equal(zero, np.tile(identity, (len(zero), 1)))  # padded to the fractional size
    np.testing.assert_array_equal(one[0], [100, -100, 0, 1, 0, 0])  # (1 - z^-1) / dt
    np.testing.assert_array_equal(one[1:], np.tile(identity, (len(one) - 1, 1)))
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        discrete_operator(1.5, 0.01)
    with pytest.raises(ValueError, match="0 < wb < wh"):
        oustaloup_zpk(0.5, (10.0, 1.0))


def test_grunwald_letnikov_weights_and_derivative_of_a_ramp() -> None:
    alpha = 0.6
    w = grunwald_weights(alpha, 50)
    np.testing.assert_allclose(w, [(-1) ** j * binom(alpha, j) for j in range(50)], rtol=1e-12)
    dt, n = 0.001, 2000
    t = np.arange(n) * dt
    d = dt**-alpha * np.sum(grunwald_weights(alpha, n) * t[::-1])  # full memory at t = t[-1]
    assert d == pytest.approx(t[-1] ** (1 - alpha) / gamma(2 - alpha), rel=2e-3)


def test_fopid_grunwald_option_tracks() -> None:
    env = gym.make("agv_env/SineHeading-v0")
    ctrl = FOPID.for_env(env, gains={"Kp": 1.0, "Ki": 0.5, "Kd": 0.1, "lam": 0.8, "mu": 0.5}, derivative="grunwald",
                         memory=50)
    obs, _ = env.reset(seed=0)
    for k in range(1000):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, _, info = env.step(a)
        assert not terminated
    assert abs(info["lateral_error"]) < 1.0


def test_implicit_super_twisting_chatters_less_than_explicit() -> None:
    tv = {}
    for implicit in (True, False):
        env = gym.make("agv_env/SineHeading-v0", action_mode="ideal", initial_noise=0.0)
        ctrl = STSMC({"C1": 2.0, "C2": 1.0, "K1": -20.0, "K2": -60.0}, implicit=implicit, action_mode="ideal")
        obs, _ = env.reset(seed=0)
        demands = []
        for k in range(1000):
            a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
            demands.append(ctrl.last_demands[0, 0])
            obs, *_ = env.step(a)
        tv[implicit] = np.abs(np.diff(demands[200:])).sum()
    assert tv[True] < 0.5 * tv[False], tv


def test_super_twisting_step_laws() -> None:
    h = 0.01
    # implicit: from inside the O(h^2) band it lands exactly on s = 0
    v, z = CK.super_twisting(1e-5, 0.0, -1.0, -2.0, h, True)
    assert 1e-5 + h * v == pytest.approx(0.0, abs=1e-18) and abs(z) <= h * 2.0
    # explicit: the thesis's law literally
    v, z = CK.super_twisting(0.04, 0.1, -3.0, -5.0, h, False)
    assert v == pytest.approx(-3.0 * 0.2 + 0.1) and z == pytest.approx(0.1 - h * 5.0)
    # non-stabilizing gains fall back to the explicit law instead of an invalid implicit solve
    assert CK.super_twisting(0.04, 0.0, 3.0, 5.0, h, True) == CK.super_twisting(0.04, 0.0, 3.0, 5.0, h, False)


def test_anti_windup_holds_the_integral_under_saturation() -> None:
    env = gym.make("agv_env/ConstantHeading-v0", heading=1.2, action_mode="ideal")  # demands beyond the stops
    obs, _ = env.reset(seed=0)
    ctrl = PID({"Kp": 5.0, "Ki": 5.0, "Kd": 0.0})
    for k in range(50):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        assert abs(ctrl.last_demands[0, 0]) <= VehicleParams().max_steer_angle
        obs, *_ = env.step(a)
    assert abs(ctrl._mem[0, 0]) < 0.05  # the heading integral stayed put while the steering was at its stop


@pytest.mark.parametrize("lam", [0.5, 1.0])
def test_fopid_anti_windup_holds_the_integral_under_saturation(lam: float) -> None:
    """As PID's: while the steering demand sits at its stop in the direction the error pushes, the
    heading integral (FOPID's true integrator, before its s^(1-lam) remainder) stays put; once the
    demand comes off the stop it integrates again."""
    env = gym.make("agv_env/ConstantHeading-v0", heading=1.2, action_mode="ideal")  # demands beyond the stops
    obs, _ = env.reset(seed=0)
    gains = {"Kp": 5.0, "Ki": 5.0, "Kd": 0.0, "lam": lam, "mu": 0.5}
    ctrl = FOPID(gains)
    dmax = VehicleParams().max_steer_angle
    saturated = 0
    for k in range(50):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        assert abs(ctrl.last_demands[0, 0]) <= dmax
        saturated += abs(ctrl.last_demands[0, 0]) >= dmax * (1 - 1e-12)
        obs, *_ = env.step(a)
    assert saturated >= 45
    assert abs(ctrl._integ[0, 0]) < 0.05  # held while the steering was at its stop (windup: ~0.5)
    # off the stop it integrates again: a small error for a few steps moves the integral
    small = np.zeros(19, np.float32)
    small[agv_env.OBS_INDEX["heading_error"]] = 0.01
    small[agv_env.OBS_INDEX["speed"]] = 30.0
    small[agv_env.OBS_INDEX["ref_speed"]] = 30.0
    before = ctrl._integ[0, 0]
    for _ in range(5):
        ctrl.predict(small)
    assert ctrl._integ[0, 0] == pytest.approx(before + 5 * 0.01 * 0.01, rel=1e-6)


def test_presets_load_by_name_and_thesis_gains_are_shipped() -> None:
    assert set(STSMC.presets()) >= {"default", "ga", "pso", "thesis-ga", "thesis-pso"}
    assert set(FOPID.presets()) >= {"default", "ga", "pso", "thesis-ga", "thesis-pso"}
    assert set(PID.presets()) >= {"default", "ga", "pso"}
    thesis = STSMC.from_preset("thesis-pso")
    assert thesis.gain_dict() == {"C1": 1.0, "C2": 0.9998, "K1": -0.7643, "K2": -94.8393}
    assert thesis.lateral_gain == 0.0  # the thesis's heading-only loop
    assert FOPID.from_preset("thesis-ga").gain_dict()["Kp_speed"] == 220.85  # one set for both channels
    for cls in (STSMC, FOPID, PID):
        for name, record in cls.presets().items():
            assert "source" in record, name
            if record["source"] == "agv tune":
                assert record["command"].startswith("agv tune") and "seed" in record and record["cost"] > 0
    with pytest.raises(ValueError, match="valid presets: default"):
        STSMC.from_preset("best")


@pytest.mark.parametrize(("gains", "needle"), [
    ({"C1": 1.0}, "missing"),
    ([1.0, 2.0], "4 values per row"),
    ([1.0, np.nan, 1.0, 1.0], "finite"),
    (["a", "b", "c", "d"], "must be numbers"),
])
def test_bad_gains_are_rejected(gains, needle: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=needle):
        STSMC(gains)


def test_bad_controller_input_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"lam and mu must be in \[0, 1\]"):
        FOPID({"Kp": 1, "Ki": 1, "Kd": 1, "lam": 1.5, "mu": 0.5})
    with pytest.raises(ValueError, match="valid choices: voltage, setpoint, ideal"):
        PID({"Kp": 1, "Ki": 1, "Kd": 1}, action_mode="torque")
    with pytest.raises(ValueError, match="valid choices: oustaloup, grunwald"):
        FOPID({"Kp": 1, "Ki": 1, "Kd": 1, "lam": 0.5, "mu": 0.5}, derivative="caputo")
    ctrl = PID.from_preset("default")
    with pytest.raises(ValueError, match="shape"):
        ctrl.predict(np.zeros(5))
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.predict(np.full(19, np.nan))
    with pytest.raises(ValueError, match="2 gain rows but 3 observations"):
        PID(np.ones((2, 6))).predict(np.zeros((3, 19)))
    with pytest.raises(ValueError, match="exactly one of"):
        PID.for_env(gym.make("agv_env/Circle-v0"))


@pytest.mark.parametrize("lam", [0.1, 0.553, 0.684, 0.9])
def test_fopid_fractional_integral_of_a_step_is_t_to_the_lambda(lam: float) -> None:
    """D^-lam of a unit step, through the controller's own sections (the left Riemann sum of the
    step, then s^(1-lam)), is within 1 % of t^lam / Gamma(1 + lam) from 0.1 s to 1000 s. (For
    lam -> 0, s^(1-lam) nears a Tustin differentiator, which rings at Nyquist for the first few
    samples of a ramp: 1.7 % at 0.1 s and 1.0 % from 0.2 s at lam = 1e-4, measured.)"""
    ctrl = FOPID({"Kp": 0.0, "Ki": 1.0, "Kd": 0.0, "lam": lam, "mu": 0.5})
    dt = ctrl.dt
    t = np.arange(int(1000 / dt) + 1) * dt
    y = signal.sosfilt(ctrl._sos_int[0, 0], t)  # the integral of the step at t_k is k dt
    keep = (t >= 0.1) & (t <= 1000.0)
    rel = np.abs(y[keep] / (t[keep] ** lam / gamma(1 + lam)) - 1)
    assert rel.max() < 0.01  # measured: 0.8 % at worst


@pytest.mark.parametrize(("lam", "mu"), [(0.684, 0.745), (0.553, 0.989), (0.3, 0.2), (0.95, 0.05), (0.5, 1.0)])
def test_fopid_default_operators_within_1_db_and_5_deg(lam: float, mu: float) -> None:
    ctrl = FOPID({"Kp": 1.0, "Ki": 1.0, "Kd": 1.0, "lam": lam, "mu": mu})
    w = np.logspace(np.log10(ACCURACY_BAND[0]), np.log10(ACCURACY_BAND[1]), 200)
    resp = ctrl.frequency_response(w)
    for key, alpha in (("integral_fraction", 1 - lam), ("derivative", mu), ("integral", -lam)):
        ratio = resp[key][0] / (1j * w) ** alpha
        assert np.abs(20 * np.log10(np.abs(ratio))).max() <= 1.0, key
        assert np.abs(np.angle(ratio, deg=True)).max() <= 5.0, key
    # finite, non-zero DC gain of s^(1-lam): the integrator in front of it survives
    dc = ctrl.frequency_response(np.array([1e-9]))["integral_fraction"][0, 0]
    assert 0.0 < abs(dc) < np.inf and abs(dc) == pytest.approx(DEFAULT_BAND[0] ** (1 - lam), rel=1e-2)


def test_fopid_derivative_is_continuous_as_mu_goes_to_one() -> None:
    nyq = np.array([np.pi / 0.01])
    gains = [abs(FOPID({"Kp": 0, "Ki": 0, "Kd": 1, "lam": 0.5, "mu": mu}).frequency_response(nyq)["derivative"][0, 0])
             for mu in (0.989, 0.999, 1 - 1e-9, 1.0)]
    assert gains[-1] == pytest.approx(2 / 0.01)  # the backward difference at Nyquist
    assert np.all(np.diff(gains) > 0) and gains[0] > 0.8 * gains[-1]  # no K / (1 - mu) blow-up, no jump
    env = gym.make("agv_env/DoubleLaneChange-v0")
    obs, _ = env.reset(seed=2)
    near = FOPID({"Kp": 1.2, "Ki": 0.4, "Kd": 0.15, "lam": 0.7, "mu": 1 - 1e-7})
    one = FOPID({"Kp": 1.2, "Ki": 0.4, "Kd": 0.15, "lam": 0.7, "mu": 1.0})
    for k in range(300):
        a, _ = one.predict(obs, episode_start=np.array([k == 0]))
        near.predict(obs, episode_start=np.array([k == 0]))
        np.testing.assert_allclose(near.last_demands, one.last_demands, rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(a)


def test_integral_action_leaves_no_steady_speed_error_under_a_constant_load() -> None:
    """On a circle the drag and rolling load are constant. PID's integrator removes the speed
    error; FOPID's D^-lam (lam = 0.8 in the default preset) is a true integrator times s^(1-lam),
    so the error decays like t^-lam with no floor (the refined filter's zero at s = 0 used to leave
    0.005-0.01 m/s for good)."""
    env = gym.make("agv_env/Circle-v0", horizon=120.0, max_episode_steps=12000)
    marks = {}
    for name in ("fopid", "pid"):
        ctrl = CONTROLLERS[name].for_env(env, preset="default")
        obs, _ = env.reset(seed=0)
        for k in range(12000):
            a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
            obs, _, terminated, truncated, info = env.step(a)
            assert not terminated
            if (k + 1) % 3000 == 0:
                marks[name, (k + 1) // 100] = abs(info["speed_error"])
    assert marks["pid", 60] < 1e-6 and marks["pid", 120] < 1e-6
    lam = FOPID.presets()["default"]["gains"]["lam"]
    for t in (30, 60):  # measured: 0.0055, 0.0031, 0.0018 m/s at 30, 60, 120 s
        assert marks["fopid", 2 * t] / marks["fopid", t] == pytest.approx(2.0 ** -lam, abs=0.08)


def test_stsmc_model_matches_the_ideal_plant() -> None:
    """In ``ideal`` mode the plant has no rolling or aerodynamic resistance, so neither has the
    controller's equivalent force: the speed error is then nothing but the initial noise decaying."""
    env = gym.make("agv_env/SineHeading-v0", action_mode="ideal", initial_noise=0.0)
    ctrl = STSMC.for_env(env, preset="default")
    obs, _ = env.reset(seed=0)
    errs = []
    for k in range(2000):
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, _, _, _, info = env.step(a)
        errs.append(info["speed_error"])
    assert np.sqrt(np.mean(np.square(errs))) < 1e-6  # was 5.8e-4 m/s with the resistance modelled


# ITAE-tuned FOPID and PID gains are fitted to the sine heading (the cost of eq. 3.92 charges no
# effort and no lateral error) and some leave other paths with half-stiffness tyres: README lists them
HOLD_EVERYWHERE = [("stsmc", "default"), ("stsmc", "ga"), ("stsmc", "pso"), ("fopid", "default"),
                   ("pid", "default"), ("pid", "pso")]
TUNED = [(name, preset) for name in ("stsmc", "fopid", "pid", "pure-pursuit", "stanley", "lqr", "mpc")
         for preset in ("ga", "pso") if (name, preset) != ("lqr", "pso")]


@pytest.mark.parametrize(("name", "preset"), HOLD_EVERYWHERE)
def test_presets_hold_every_scenario_on_ten_seeds(name: str, preset: str) -> None:
    from agv_env.evaluation import rollout

    ctrl = CONTROLLERS[name].from_preset(preset)
    for scenario in SCENARIOS:
        for params in PARAMS:
            traces = rollout(ctrl, list(range(10)), scenario=scenario, params=params)
            assert not traces["terminated"].any(), (scenario, params, np.flatnonzero(traces["terminated"]))


@pytest.mark.slow
@pytest.mark.parametrize(("name", "preset"), TUNED)
def test_tuned_presets_hold_their_tuning_scenario_on_ten_seeds(name: str, preset: str) -> None:
    """Scored from four starts in tuning, checked on ten (nominal vehicle, as tuned): no seed
    falls into an oscillation (the single-start PID pso did on seed 3: 0.444 rad heading RMS)."""
    from agv_env.evaluation import rollout

    ctrl = CONTROLLERS[name].from_preset(preset)
    traces = rollout(ctrl, list(range(10)), scenario="sine_heading", params="thesis")  # as tuned
    assert not traces["terminated"].any()
    rms = np.sqrt(np.mean(traces["heading_error"][200:] ** 2, axis=0))
    assert rms.max() < 0.05, rms


@pytest.mark.slow
@pytest.mark.parametrize(("name", "preset", "terminated", "oscillating"), [("lqr", "pso", [8], [])])
def test_fragile_tuned_presets_fail_their_tuning_scenario_from_one_of_ten_starts(
        name: str, preset: str, terminated: list[int], oscillating: list[int]) -> None:
    """What tuning on the thesis's ITAE from four starts gives LQR: weights at their bounds that
    hold the tuning scenario from nine of ten starts, not ten (it leaves the corridor from seed 8).
    Shipped and benchmarked as tuned, no re-run picked; pinned here so a change is seen."""
    from agv_env.evaluation import rollout

    ctrl = CONTROLLERS[name].from_preset(preset)
    traces = rollout(ctrl, list(range(10)), scenario="sine_heading", params="thesis")
    assert np.flatnonzero(traces["terminated"]).tolist() == terminated
    rms = np.sqrt(np.mean(traces["heading_error"][200:] ** 2, axis=0))
    kept = [s for s in range(10) if s not in terminated]
    assert [s for s in kept if rms[s] >= 0.05] == oscillating
    assert CONTROLLERS[name].presets()[preset]["on_bound"]


def test_controllers_and_train_use_only_public_agv_env_names() -> None:
    """controllers/ and train/ import agv_env's public modules only: the actuator model, the
    layout, the envs, never the compiled kernels or the batch core."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    private = re.compile(r"agv_env(\.|\s+import\s+)(_\w+|core\b)|TrackingCore")
    offenders = [f"{path.relative_to(root)}:{n}: {line.strip()}"
                 for folder in ("controllers", "train") for path in sorted((root / folder).rglob("*.py"))
                 for n, line in enumerate(path.read_text().splitlines(), 1)
                 if line.lstrip().startswith(("import", "from")) and private.search(line)]
    assert not offenders, offenders


@pytest.mark.parametrize("name", ["stsmc", "fopid", "pid"])
@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_bad_observations_raise_or_saturate_and_never_poison_memory(name: str, mode: str) -> None:
    from controllers import CONTROLLERS

    cls = CONTROLLERS[name]
    ctrl = cls.from_preset("default", action_mode=mode)
    normal = np.zeros((2, 19), np.float32)
    normal[:, 3] = [0.5, -0.2]  # some lateral error
    ctrl.predict(normal)
    for bad in (np.nan, np.inf, -np.inf):
        obs = normal.copy()
        obs[1, 0] = bad
        with pytest.raises(ValueError, match="non-finite"):
            ctrl.predict(obs)
    twin = cls.from_preset("default", action_mode=mode)
    twin.predict(normal)
    np.testing.assert_array_equal(ctrl.predict(normal)[0], twin.predict(normal)[0])  # the raise changed nothing
    huge = np.full((2, 19), 3e38, np.float32)
    huge[1] *= -1
    for _ in range(100):
        action, _ = ctrl.predict(huge)
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    memory = [v for v in vars(ctrl).values() if isinstance(v, np.ndarray) and v.dtype.kind == "f"]
    assert all(np.all(np.isfinite(v)) for v in memory)
    # an episode boundary clears the rows: afterwards it acts like a fresh controller
    after, _ = ctrl.predict(normal, episode_start=np.array([True, True]))
    np.testing.assert_array_equal(after, cls.from_preset("default", action_mode=mode).predict(normal)[0])


def test_a_controller_of_another_action_mode_is_refused_by_rollout() -> None:
    from agv_env.evaluation import rollout
    from controllers import STSMC

    with pytest.raises(ValueError, match="action_mode 'setpoint' but the env's is 'voltage'"):
        rollout(STSMC.from_preset("default", action_mode="setpoint"), [0], scenario="circle", horizon=0.1)
