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
