"""The restructured kernel against the kernel of agv-env 0.2.0 (``kernels_v020``, kept verbatim).

The step was rebuilt for speed (blocks of vehicles, a vectorized body loop, the motors' constants
computed once, no per-vehicle array views) with the physics unchanged. The one arithmetic change is
the body's arctangent, sine and cosine, now :mod:`agv_env.vecmath`'s (within 2 ulp of libm's
instead of libm's own), so the two kernels are held to 1e-12 relative, not to the bit, over
10,000 steps of every scenario, action mode and tyre model, with random, saturating and
full-scale switching actions (the current limit's every phase). A vehicle whose episode ends is
put back at the start of its reference by each kernel's own reset, as the envs do: a vehicle left
to spin on for minutes (in ideal mode one reaches 36,000 rad of heading in 100 s) turns a 1-ulp
difference of its heading into a 1e-11 one of its position, which says nothing of the kernels.
"""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401
from agv_env import _kernels as K
from agv_env.config import SCENARIO_NAMES

REFERENCE = importlib.import_module("kernels_v020._kernels")
STEPS = 10_000
TOL = 1e-12
POINTS = np.array([[0.0, 0.0], [40.0, 0.0], [80.0, 15.0], [120.0, 15.0], [160.0, -10.0], [220.0, 0.0]])


def _actions(rng: np.random.Generator, k: int, n: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (n, 2))
    a[n // 2:] = np.sign(a[n // 2:])  # half the vehicles saturate
    if k % 500 < 50:  # bursts of full-scale switching: the drivers go limit to limit
        a[:] = 1.0 if k % 2 else -1.0
    return a


@pytest.mark.parametrize("tyre", ["atan", "linear", "saturated"])
@pytest.mark.parametrize("mode", ["voltage", "setpoint", "ideal"])
def test_kernel_agrees_with_the_v020_kernel_over_10000_steps(mode: str, tyre: str) -> None:
    scenarios = list(SCENARIO_NAMES)
    n = 3 * len(scenarios)  # a mix of scenarios, each about three times
    envs = gym.make_vec("agv_env/Tracking-v0", num_envs=n, scenario=scenarios, action_mode=mode, tyre_model=tyre,
                        randomize=True, scenario_options={"waypoints": {"points": POINTS}},
                        initial_noise={"lateral": 1.0, "heading": 0.5, "speed": 3.0})
    envs.reset(seed=3)
    core = envs.unwrapped.core
    run = {name: [core.S.copy(), core.obs.copy(), core.out.copy(), core.flags.copy()] for name in ("new", "ref")}
    skip = np.zeros(n, dtype=np.bool_)
    rng = np.random.default_rng(0)
    fixed = np.full(3, np.nan)
    worst = 0.0
    resets = 0
    for k in range(STEPS):
        a = _actions(rng, k, n)
        for name, kernel in (("new", K.step_parallel), ("ref", REFERENCE.step_parallel)):
            s, obs, out, flags = run[name]
            assert kernel(s, core.P, core.bank, core.meta, core.kernel_config, a, skip, obs, out, flags) == -1
        np.testing.assert_array_equal(run["new"][3], run["ref"][3])  # the same episodes end
        rows = np.flatnonzero(run["ref"][3].any(axis=1))
        if len(rows):
            resets += len(rows)
            unit = rng.random((len(rows), 3))
            for name, init in (("new", K.init_rows), ("ref", REFERENCE.init_rows)):
                s, obs, out, flags = run[name]
                init(s, core.P, core.bank, core.meta, core.kernel_config, rows, unit, core.initial_noise, fixed,
                     obs, out, flags)
        if k % 1000 == 999 or k == STEPS - 1:
            (s1, o1, u1, f1), (s0, o0, u0, f0) = run["new"], run["ref"]
            assert np.isfinite(s0).all() and np.isfinite(s1).all()
            for new, ref in ((s1, s0), (u1, u0)):  # each column against its own magnitude
                scale = np.maximum(np.abs(ref).max(axis=0), 1.0)
                rel = float((np.abs(new - ref) / scale).max())
                worst = max(worst, rel)
                assert rel <= TOL, f"step {k + 1}: {rel:.2e} relative"
            # the float32 observation: at most one float32 rounding apart
            assert (np.abs(o1 - o0) <= np.spacing(np.abs(o0))).all(), f"step {k + 1}: observation"
            np.testing.assert_array_equal(f1, f0)
    assert resets > n  # episodes ended and began again throughout
    print(f"{mode}/{tyre}: worst {worst:.1e} relative over {STEPS} steps, {resets} resets")


def test_results_do_not_depend_on_the_block_size() -> None:
    """The step's blocks (``C_LANES`` vehicles, a full one vectorized, a partial one with a
    runtime trip count, one vehicle alone as in the single env) only share out the work: every
    vehicle ends bit for bit where it does in any other split."""
    from agv_env import layout as L

    n = 70  # a full block of 64 and a partial one, or 70 blocks of one
    envs = gym.make_vec("agv_env/Tracking-v0", num_envs=n, scenario=["sine_heading", "constant_heading"],
                        randomize=True, initial_noise={"lateral": 1.0, "heading": 0.5, "speed": 20.0})
    core = envs.unwrapped.core
    rng = np.random.default_rng(5)
    actions = [_actions(rng, k, n) for k in range(300)]
    ends = []
    slow = 0
    for lanes in (L.BLOCK, 7, 1):
        envs.reset(seed=9, options={"speed": 1.0})  # from 1 m/s: the low-speed blend's lanes too
        core.kernel_config[L.C_LANES] = lanes
        for a in actions:
            core.step(a)
            slow += int((core.S[:, L.S_VX] < 1.5).sum())
        ends.append((core.S.copy(), core.obs.copy(), core.out.copy()))
    for other in ends[1:]:
        for got, want in zip(other, ends[0]):
            np.testing.assert_array_equal(got, want)
    assert slow > 0  # the low-speed lanes were in it too


def test_the_branch_free_motor_helpers_run_interpreted_on_plain_floats() -> None:
    """The helpers that the vectorized motor pass shares with the scalar motor solution evaluate
    every operand (no short-circuit), so a zero acceleration (a motor at rest, no load) must not
    divide by zero where they run as plain Python (NUMBA_DISABLE_JIT=1, plain floats); and they
    answer as the scalar code did: at rest not held, at the limit with a margin held."""
    from agv_env import actuators as A

    held = A.held_phase.py_func
    assert held(0.0, 0.0, 5.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.99, 0.005) == (0.0, 0.0, 5.0, False)
    sat, accel, target, ends = held(1.0, 0.0, 5.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.99, 0.005)
    assert (sat, accel, target) == (1.0, 1.0, 4.0) and not ends  # the speed change takes 4 s, not 5 ms
    assert held(1.0, 0.0, 5.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.99, 10.0)[3]
    assert A.zoh_settled_inside.py_func(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, -0.5, -1.0, 1.0,
                                        1.0, 0.5, 0.2)


def test_motor_constants_are_what_the_kernel_computed_on_every_step() -> None:
    """dynamics.motor_constants (plain Python: a single env never imports numba) against the
    compiled functions of the motor solution that used to compute them in every call: the same
    bits, for real and complex modes, with and without friction."""
    from agv_env import actuators as A
    from agv_env import layout as L
    from agv_env.dynamics import motor_constants

    cases = [(0.1, 1e-4, 0.05, 2e-4, 1e-4), (0.05, 2e-4, 0.3, 2.47, 1e-3),  # the thesis's two motors
             (2.0, 0.5, 0.8, 1e-3, 1e-4), (1.0, 1.0, 1.0, 1.0, 0.0)]  # complex modes; no friction
    for h in (0.005, 0.001, 1 / 300):
        for r, ind, kb, j, b in cases:
            c = motor_constants(r, ind, kb, j, b, h)
            s, d2, q = c[L.MC_S], c[L.MC_D2], c[L.MC_Q]
            assert (c[L.MC_CH], c[L.MC_GH]) == A._cg(s, d2, q, h)
            assert (c[L.MC_PHI1], c[L.MC_PHI2]) == A._phi(c[L.MC_K], h)
            assert c[L.MC_A11] == -r / ind and c[L.MC_DEN] == r * b + kb * kb
            assert c[L.MC_DECAY] == (1.0 if d2 > 0 and s + q <= 0 else 0.0)


def test_the_zero_order_hold_check_answers_as_the_exact_test() -> None:
    """actuators.zoh_stays_inside (its interval bound settles most steps without a transcendental)
    gives 0.2.0's exact answer (the current's one extremum in closed form) on 20,000 random steps
    of each motor of the thesis vehicle, perturbed ones and a larger step, from currents anywhere
    inside the limit and up to it, voltages to full scale and beyond, with and without load; and
    of the steps whose current's slope changes sign, the bound settles more than 1.5x as many as
    the |i_ss| + |alpha| + |beta| bound it replaced (about 2.3x on these draws)."""
    from agv_env import actuators as A
    from agv_env import layout as L
    from agv_env.dynamics import pack_params
    from agv_env.params import VehicleParams

    reference = importlib.import_module("kernels_v020.actuators")
    rng = np.random.default_rng(11)
    vehicles = [VehicleParams.preset("thesis"), VehicleParams.preset("thesis_perturbed")]
    settled = settled_before = undecided = 0
    for dt in (0.005, 0.01):
        P = pack_params(vehicles, dt)
        for row, v in enumerate(vehicles):
            motors = ((v.steering, L.P_SMC, L.P_SAD, L.P_SBD), (v.drive, L.P_DMC, L.P_DAD, L.P_DBD))
            for motor, m, col_a, col_b in motors:
                steer = m == L.P_SMC
                imax, kb, res = motor.max_current, motor.torque_constant, motor.resistance
                inertia = motor.inertia if steer else P[row, L.P_DJ]
                fric = motor.viscous_friction
                n = 20_000
                i0 = imax * rng.uniform(-1.0, 1.0, n) ** 3 * (1.0 - 1e-12)
                i0[: n // 10] = np.sign(i0[: n // 10]) * imax * (1.0 - 1e-12) * (1.0 - rng.uniform(0, 1e-6, n // 10))
                w_top = motor.max_voltage / kb
                w0 = w_top * rng.uniform(-1.2, 1.2, n)
                u = motor.max_voltage * rng.uniform(-1.5, 1.5, n)
                load = 0.0 if steer else 1.0
                loads = load * kb * imax * rng.uniform(-0.5, 0.5, n)
                for k in range(n):
                    a = P[row, col_a:col_a + (9 if steer else 4)]
                    b = P[row, col_b:col_b + (3 if steer else 2)]
                    if steer:
                        i_n = a[0] * i0[k] + a[1] * w0[k] + b[0] * u[k]
                        w_n = a[3] * i0[k] + a[4] * w0[k] + b[1] * u[k]
                    else:
                        e = P[row, L.P_DED:L.P_DED + 2]
                        i_n = a[0] * i0[k] + a[1] * w0[k] + b[0] * u[k] + e[0] * loads[k]
                        w_n = a[2] * i0[k] + a[3] * w0[k] + b[1] * u[k] + e[1] * loads[k]
                    args = (i0[k], w0[k], i_n, w_n, u[k], loads[k])
                    got = A.zoh_stays_inside(P, row, m, *args, res, kb, fric, imax, dt)
                    want = reference.zoh_stays_inside(*args, res, motor.inductance, kb, inertia, fric, imax, dt)
                    assert got == want, (motor, dt, args)
                    if abs(i_n) <= imax and (u[k] - res * i0[k] - kb * w0[k]) * (u[k] - res * i_n - kb * w_n) < 0.0:
                        undecided += 1
                        new, old = _bounds_settle(P, row, m, args, res, kb, fric, imax)
                        assert new or not old  # the interval is inside the old bound's
                        settled += int(new)
                        settled_before += int(old)
    assert undecided > 10_000 and settled > 1.5 * settled_before


def _bounds_settle(P: np.ndarray, row: int, m: int, args: tuple[float, ...], res: float, kb: float, fric: float,
                   imax: float) -> tuple[bool, bool]:
    """Whether zoh_stays_inside's interval bound (not its extremum test) answers this step, and
    whether the bound it replaced (|i_ss| + |alpha| + |beta|) did."""
    from agv_env import layout as L

    i, w, _, _, u, load = args
    den = P[row, m + L.MC_DEN]
    y0 = i - (fric * u + kb * load) / den
    y1 = w - (kb * u - res * load) / den
    i_ss = i - y0
    mix = (P[row, m + L.MC_M11] * y0 + P[row, m + L.MC_A12] * y1) * P[row, m + L.MC_INVQ]
    alpha, beta = 0.5 * (y0 + mix), 0.5 * (y0 - mix)
    ae, be = alpha * P[row, m + L.MC_EP], beta * P[row, m + L.MC_EM]
    inner = imax * (1.0 - 1e-9)
    new = i_ss + max(alpha, ae) + max(beta, be) <= inner and i_ss + min(alpha, ae) + min(beta, be) >= -inner
    return bool(new), bool(abs(i_ss) + abs(alpha) + abs(beta) <= inner)


def test_the_vectorized_motor_pass_is_the_scalar_motors_bit_for_bit() -> None:
    """_kernels.motors_block (both motors of a block in one vectorized pass for the lanes inside
    the limit or held at it over the whole step, the scalar substeps for the rest) against the
    scalar substeps alone, from the states of 300 steps of random and saturating voltages, thesis
    and randomized vehicles, both at the step's own voltage and right after a new one (when most
    lanes switch phase): the same bits, and both of the pass's cases and the fallback occur."""
    from numba import njit

    from agv_env import layout as L

    @njit(error_model="numpy")
    def scalar(P, S, dt):  # type: ignore[no-untyped-def]
        for i in range(S.shape[0]):
            K.steering_motor_substep(P, S, i, S[i, L.S_US], dt)
            K.drive_motor_substep(P, S, i, S[i, L.S_UD], K.drive_load_torque(P, i, S[i, L.S_VX]), dt)

    @njit(error_model="numpy")
    def blocks(P, S, dt, x, y, settled):  # type: ignore[no-untyped-def]
        skip = np.zeros(S.shape[0], dtype=np.bool_)
        for lo in range(0, S.shape[0], K.BLOCK):
            m = min(K.BLOCK, S.shape[0] - lo)
            K.put_motor_constants(P, lo, m, x)
            K.motors_block(P, S, skip, lo, m, x, y, dt)
            for j in range(m):
                settled[0] += y[K.Y_SOK * K.BLOCK + j]
                settled[1] += y[K.Y_DOK * K.BLOCK + j]

    n = 200  # three full blocks and a partial one
    envs = gym.make_vec("agv_env/SineHeading-v0", num_envs=n, randomize=True)
    envs.reset(seed=4)
    core = envs.unwrapped.core
    dt = float(core.kernel_config[L.C_DTSIM])
    x = np.zeros(K.MOTOR_ROWS * K.BLOCK)
    y = np.zeros(K.MOTOR_OUT_ROWS * K.BLOCK)
    settled = np.zeros(2)
    rng = np.random.default_rng(2)
    for k in range(300):
        a = _actions(rng, k, n)
        for fresh in (False, True):
            start = core.S.copy()
            if fresh:  # the next voltages already applied: the step where the phases switch
                nxt = _actions(rng, k + 1, n)
                start[:, L.S_US] = nxt[:, 0] * core.P[:, L.P_SV]
                start[:, L.S_UD] = nxt[:, 1] * core.P[:, L.P_DV]
            want, got = start.copy(), start.copy()
            scalar(core.P, want, dt)
            blocks(core.P, got, dt, x, y, settled)
            np.testing.assert_array_equal(got, want)
        envs.step(a)
    total = 2 * 300 * n
    assert 0.3 * total < settled[0] < total and 0.3 * total < settled[1] < total


def test_road_builder_agrees_with_the_v020_one() -> None:
    """The procedural road builder (its midpoint headings' sines and cosines now vectorized with
    agv_env.vecmath) against 0.2.0's, over 300 roads of the default generator and of the bench's
    held-aside one (speed following the curvature)."""
    from agv_env.roads import N_DRAWS

    rng = np.random.default_rng(0)
    from train.bench import HELD_OUT_ROAD

    for options in ({}, HELD_OUT_ROAD):
        envs = gym.make_vec("agv_env/RandomRoad-v0", num_envs=2, **options)
        envs.reset(seed=0)
        core = envs.unwrapped.core
        new, ref = core.table(0).copy(), core.table(0).copy()
        for _ in range(150):
            u = rng.random(N_DRAWS)
            assert K.build_road(u, core.road_args, core.duration, new) == REFERENCE.build_road(
                u, core.road_args, core.duration, ref)
            scale = np.maximum(np.abs(ref).max(axis=0), 1.0)
            assert float((np.abs(new - ref) / scale).max()) <= TOL
