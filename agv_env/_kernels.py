"""Compiled batched kernels: physics substeps, reference projection, observation and reward,
and the procedural road builder.

Every function here is written once as plain Python on scalars and arrays and compiled by numba:
serial (``step_serial``, the single env) and with ``prange`` over vehicles (``step_parallel``,
the vector envs) by the JIT, and the serial entry points once more ahead of time at install
(``agv_env._aot``, see :mod:`agv_env._backend`; importing this module imports numba, which a
single env with that module never does). With ``NUMBA_DISABLE_JIT=1`` the same source runs in
the interpreter; the tests use that as the plain reference implementation of the fast path.

No ``fastmath``: speed must not change results. The layout of the work (docs/performance.md#kernel):
vehicles go in blocks of BLOCK; per physics step the block's motors run first (their common cases,
inside the current limit or held at it, in one vectorized pass; the phase switches scalar, per
vehicle), then the body of the whole block runs as one loop that the compiler vectorizes (AVX) from
a structure-of-arrays scratch, with the arctangent, sine and cosine of
:mod:`agv_env.vecmath` (plain arithmetic, no library call); the motors' constants are computed
once per vehicle (:func:`agv_env.dynamics.motor_constants`); per-vehicle code indexes the 2-D
arrays instead of taking row views (a view costs two atomic reference counts). ``error_model=
"numpy"`` (a float division by zero gives inf instead of raising) lets the vectorizer through;
no division here divides by zero on a finite state.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from agv_env import layout as L
from agv_env import roads as R
from agv_env import vecmath as VM
from agv_env.actuators import (
    action_to_inputs,
    held_phase,
    motor_step,
    resistance_force,
    steady_drive,
    zoh_settled_inside,
    zoh_stays_inside,
)
from agv_env.dynamics import TAU_KIN, V_KIN_HIGH, V_KIN_LOW
from agv_env.layout import (
    BLOCK,
    C_DTCTRL,
    C_DTSIM,
    C_HI,
    C_HSTEPS,
    C_LANES,
    C_LO,
    C_MAX_HEADING,
    C_MIN_SPEED,
    C_MODE,
    C_NSUB,
    C_PREVIEW,
    C_SCALE0,
    C_SHAPE0,
    C_SLIP_TAN,
    C_TYRE,
    C_W0,
    C_WARM,
    C_WINDOW,
    M_CORRIDOR,
    M_DT,
    M_LEN,
    M_OFF,
    M_PSI0,
    M_SCEN,
    M_TIMING,
    MODE_IDEAL,
    N_OUT,
    N_PREVIEW,
    N_REWARD,
    N_STATE,
    OUT_REWARD,
    OUT_REWARD0,
    OUT_TERMINATION,
    P_CF,
    P_CR,
    P_CRR,
    P_DAD,
    P_DB,
    P_DBD,
    P_DED,
    P_DI,
    P_DJ,
    P_DKB,
    P_DMAX,
    P_DMC,
    P_DN,
    P_DR,
    P_DREAL,
    P_DV,
    P_INV_IZ,
    P_INV_L,
    P_INV_M,
    P_KAERO,
    P_LF,
    P_LR,
    P_M,
    P_MU,
    P_RW,
    P_SAD,
    P_SB,
    P_SBD,
    P_SI,
    P_SJ,
    P_SKB,
    P_SMC,
    P_SN,
    P_SR,
    P_SREAL,
    R_KAPPA,
    R_PSI,
    R_PSID,
    R_PSIDD,
    R_V,
    R_VD,
    R_X,
    R_Y,
    S_A0,
    S_A1,
    S_DELTA,
    S_DI,
    S_DRATE,
    S_DW,
    S_IDX,
    S_K,
    S_PSI,
    S_R,
    S_SI,
    S_STH,
    S_SW,
    S_UD,
    S_US,
    S_VX,
    S_VY,
    S_X,
    S_Y,
    SHAPE_ABSOLUTE,
    SHAPE_SQRT,
    SLIP_MIN_SPEED,
    T_CORRIDOR,
    T_LOSS_OF_CONTROL,
    T_NON_FINITE,
    T_STALL,
    TIMING_TIME,
    TYRE_LINEAR,
    TYRE_SATURATED,
    W_ALIVE,
    W_EFFORT,
    W_HEAD,
    W_LAT,
    W_RATE,
    W_SPEED,
)
from agv_env.params import GRAVITY

TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI

_jit = njit(cache=True, nogil=True, error_model="numpy")
_inline = njit(inline="always", cache=True, nogil=True, error_model="numpy")

# a block's scratch (at most BLOCK vehicles, agv_env.layout): rows of BLOCK lanes each, for the body
# states, the actuator outputs at both ends of a physics step and the body's constants
B_X, B_Y, B_PSI, B_VY, B_R = 0, 1, 2, 3, 4
B_D0, B_D1, B_V0, B_V1 = 5, 6, 7, 8
B_LF, B_LR, B_CF2, B_NCR2, B_FZF, B_FZR, B_INV_M, B_INV_IZ, B_INV_L = 9, 10, 11, 12, 13, 14, 15, 16, 17
BODY_ROWS = 18
# rows of the second scratch array beyond the new body states (B_X .. B_R): a stage's (psi', vy', r')
# and the running sum of the stages' derivatives
K_PSI, K_VY, K_R = 5, 6, 7
K_SUM = 8  # 5 rows
# the motors' scratch of a block (rows of BLOCK lanes, see motors_block): each motor's constants,
# gathered once per control step, then per physics step the motors' states, voltages and load
# (a motor's rows from its first: its zero-order hold, up to three rows of four coefficients, then
# C_IMAX .. C_PHI2)
(C_A0, C_IMAX, C_R, C_KB, C_FRIC, C_REAL, C_DEN, C_M11, C_A12, C_INVQ, C_DECAY, C_EP, C_EM, C_J, C_PHI1,
 C_PHI2) = 0, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26
MS, MD = 0, 27  # first row of the steering and of the drive motor's constants
X_SC, X_SW, X_STH, X_US, X_DC, X_DW, X_UD, X_LOAD = 54, 55, 56, 57, 58, 59, 60, 61
MOTOR_ROWS = 62
# rows of its results: whether the lane's fast path answered, and the new states
Y_SOK, Y_SC, Y_SW, Y_STH, Y_DOK, Y_DC, Y_DW = 0, 1, 2, 3, 4, 5, 6
MOTOR_OUT_ROWS = 7


# ---------------------------------------------------------------------------------------------
# Vehicle body: dynamic bicycle with a kinematic blend at low speed (docs/physics.md#body, #low-speed)
# ---------------------------------------------------------------------------------------------
@_inline
def _derivatives(tyre, blend, lf, lr, cf2, ncr2, fzf, fzr, inv_m, inv_iz, inv_l, psi, vy, r, delta, vx):  # type: ignore[no-untyped-def]
    """Time derivatives (X', Y', psi', vy', r') of the body-frame bicycle for one vehicle.

    ``cf2`` = 2 Cf, ``ncr2`` = -2 Cr (two tyres per axle), ``fzf``/``fzr`` the axle loads times mu
    (saturated tyres), ``inv_*`` reciprocals. ``blend=False`` promises vx >= V_KIN_HIGH (purely
    dynamic): the compiler then drops the low-speed branches and the loop over a block vectorizes.
    """
    spsi, cpsi = VM.sincos(psi)
    if not blend or vx >= V_KIN_HIGH:  # purely dynamic: the usual case, kept free of the blend
        w = 1.0
    else:
        w = VM.fmax((vx - V_KIN_LOW) / (V_KIN_HIGH - V_KIN_LOW), 0.0)
    vxe = VM.fmax(vx, V_KIN_LOW)
    inv = 1.0 / vxe
    if tyre == TYRE_LINEAR:  # thesis eqs. 3.21-3.22
        slip_f = (vy + lf * r) * inv
        slip_r = (vy - lr * r) * inv
    else:  # eqs. 3.19-3.20 (vxe > 0, so atan of the ratio is atan2)
        slip_f = VM.atan((vy + lf * r) * inv)
        slip_r = VM.atan((vy - lr * r) * inv)
    fyf = cf2 * (delta - slip_f)  # eq. 3.15
    fyr = ncr2 * slip_r  # eq. 3.16
    if tyre == TYRE_SATURATED:
        fyf = VM.clip(fyf, -fzf, fzf)
        fyr = VM.clip(fyr, -fzr, fzr)
    dvy_d = (fyf + fyr) * inv_m - vx * r  # eq. 3.13
    dr_d = (lf * fyf - lr * fyr) * inv_iz  # eq. 3.14
    if not blend or w == 1.0:
        return vx * cpsi - vy * spsi, vx * spsi + vy * cpsi, r, dvy_d, dr_d
    if w == 0.0:  # purely kinematic: no tyre forces
        dvy_d = 0.0
        dr_d = 0.0
    # kinematic bicycle (eq. 3.4 with cos(beta) = Rbar/R, Rbar = L/tan(delta)), and the pose
    # kinematics blending the body velocity of the two models
    tan_d = math.tan(delta)
    vy_k = vx * lr * tan_d * inv_l
    r_k = vx * tan_d * inv_l
    vy_b = w * vy + (1.0 - w) * vy_k
    r_b = w * r + (1.0 - w) * r_k
    dvy = w * dvy_d + (1.0 - w) * (vy_k - vy) / TAU_KIN
    dr = w * dr_d + (1.0 - w) * (r_k - r) / TAU_KIN
    return vx * cpsi - vy_b * spsi, vx * spsi + vy_b * cpsi, r_b, dvy, dr


@_inline
def body_constants(P, i):  # type: ignore[no-untyped-def]
    """Vehicle i's constants of :func:`_derivatives`, in its argument order (the products its
    per-call form computed on every call, in the same order: the same bits)."""
    fz = P[i, P_MU] * P[i, P_M] * GRAVITY * P[i, P_INV_L]
    return (P[i, P_LF], P[i, P_LR], 2.0 * P[i, P_CF], -2.0 * P[i, P_CR], fz * P[i, P_LR], fz * P[i, P_LF],
            P[i, P_INV_M], P[i, P_INV_IZ], P[i, P_INV_L])


@_inline
def put_body_constants(P, i, src, j):  # type: ignore[no-untyped-def]
    """:func:`body_constants` of vehicle i into lane j of a block's scratch."""
    lf, lr, cf2, ncr2, fzf, fzr, inv_m, inv_iz, inv_l = body_constants(P, i)
    src[B_LF * BLOCK + j], src[B_LR * BLOCK + j] = lf, lr
    src[B_CF2 * BLOCK + j], src[B_NCR2 * BLOCK + j] = cf2, ncr2
    src[B_FZF * BLOCK + j], src[B_FZR * BLOCK + j] = fzf, fzr
    src[B_INV_M * BLOCK + j], src[B_INV_IZ * BLOCK + j], src[B_INV_L * BLOCK + j] = inv_m, inv_iz, inv_l


@_jit
def body_derivatives(p, tyre, psi, vy, r, delta, vx):  # type: ignore[no-untyped-def]
    """:func:`_derivatives` of the vehicle whose parameter row (agv_env.layout ``P_*``) is ``p``,
    at any speed."""
    lf, lr, cf2, ncr2, fzf, fzr, inv_m, inv_iz, inv_l = body_constants(p.reshape(1, -1), 0)
    return _derivatives(tyre, True, lf, lr, cf2, ncr2, fzf, fzr, inv_m, inv_iz, inv_l, psi, vy, r, delta, vx)


@_inline
def _rk4_lanes(tyre, blend, src, dst, lo, hi, dt):  # type: ignore[no-untyped-def]
    """One classical RK4 step of the body states of lanes lo .. hi - 1 of a block: from its
    scratch ``src`` (rows ``B_*`` of BLOCK lanes each) into rows B_X .. B_R of ``dst`` (its rows
    K_* hold a stage's derivatives and their weighted sum).

    The actuator outputs delta and vx move linearly from (D0, V0) to (D1, V1) over the step (the
    motors were advanced exactly first), which keeps the coupling second-order accurate instead
    of the first order of holding them. The stages are the outer loop and the lanes the inner
    one: that loop is what the compiler vectorizes, and :func:`_derivatives` is compiled once.
    """
    h = 0.5 * dt
    for st in range(4):
        # the stage's step from the start along the previous slope, and its weight in the sum; the
        # stage picks its inputs by selects, not branches, so the lane loop stays straight-line
        a = dt if st == 3 else h
        wgt = 2.0 if st == 1 or st == 2 else 1.0
        first = st == 0
        for j in range(lo, hi):
            delta0, delta1 = src[B_D0 * BLOCK + j], src[B_D1 * BLOCK + j]
            vx0, vx1 = src[B_V0 * BLOCK + j], src[B_V1 * BLOCK + j]
            dm, vm = 0.5 * (delta0 + delta1), 0.5 * (vx0 + vx1)
            delta = delta0 if first else (delta1 if st == 3 else dm)
            vx = vx0 if first else (vx1 if st == 3 else vm)
            psi, vy, r = src[B_PSI * BLOCK + j], src[B_VY * BLOCK + j], src[B_R * BLOCK + j]
            psi = psi if first else psi + a * dst[K_PSI * BLOCK + j]
            vy = vy if first else vy + a * dst[K_VY * BLOCK + j]
            r = r if first else r + a * dst[K_R * BLOCK + j]
            k0, k1, k2, k3, k4 = _derivatives(
                tyre, blend, src[B_LF * BLOCK + j], src[B_LR * BLOCK + j], src[B_CF2 * BLOCK + j],
                src[B_NCR2 * BLOCK + j], src[B_FZF * BLOCK + j], src[B_FZR * BLOCK + j], src[B_INV_M * BLOCK + j],
                src[B_INV_IZ * BLOCK + j], src[B_INV_L * BLOCK + j], psi, vy, r, delta, vx)
            dst[K_PSI * BLOCK + j], dst[K_VY * BLOCK + j], dst[K_R * BLOCK + j] = k2, k3, k4
            # k1 + 2 k2 + 2 k3 + k4, left to right
            dst[K_SUM * BLOCK + j] = k0 if first else dst[K_SUM * BLOCK + j] + wgt * k0
            dst[(K_SUM + 1) * BLOCK + j] = k1 if first else dst[(K_SUM + 1) * BLOCK + j] + wgt * k1
            dst[(K_SUM + 2) * BLOCK + j] = k2 if first else dst[(K_SUM + 2) * BLOCK + j] + wgt * k2
            dst[(K_SUM + 3) * BLOCK + j] = k3 if first else dst[(K_SUM + 3) * BLOCK + j] + wgt * k3
            dst[(K_SUM + 4) * BLOCK + j] = k4 if first else dst[(K_SUM + 4) * BLOCK + j] + wgt * k4
    c = dt / 6.0
    for j in range(lo, hi):
        for k in range(5):  # rows B_X .. B_R and their sums K_SUM .. K_SUM + 4
            dst[k * BLOCK + j] = src[k * BLOCK + j] + c * dst[(K_SUM + k) * BLOCK + j]


@_jit
def body_block(tyre, src, dst, m, dt):  # type: ignore[no-untyped-def]
    """:func:`_rk4_lanes` over the m lanes of a block: the purely dynamic model over all of them
    in loops that the compiler vectorizes (a full block's with a constant trip count), then the
    lanes whose speed is below V_KIN_HIGH at either end of the step once more with the low-speed
    blend (a library tan among it). Two arrays, not one updated in place: with one, the vectorized
    loop's runtime overlap test would fail and the scalar loop run instead."""
    if m == BLOCK:
        _rk4_lanes(tyre, False, src, dst, 0, BLOCK, dt)
    else:  # the last block of a vector env, and the single env's one vehicle
        _rk4_lanes(tyre, False, src, dst, 0, m, dt)
    for j in range(m):
        if VM.fmin(src[B_V0 * BLOCK + j], src[B_V1 * BLOCK + j]) < V_KIN_HIGH:
            _rk4_lanes(tyre, True, src, dst, j, j + 1, dt)
    for k in range(B_X, B_R + 1):  # the new body states are the next step's start
        for j in range(m):
            src[k * BLOCK + j] = dst[k * BLOCK + j]


# ---------------------------------------------------------------------------------------------
# DC motors (eqs. 3.41-3.44) with the driver's current limit inside the integration
# (docs/physics.md#motors, #current-limit)
# (agv_env.actuators.motor_step); the fast path is the exact zero-order hold of the linear parts,
# taken when the current provably stays inside the limit over the step.
# ---------------------------------------------------------------------------------------------
@_inline
def steering_stop(P, S, i, c_n, w_n, th_n):  # type: ignore[no-untyped-def]
    """Write the steering motor's new state, the rack's inelastic stop applied."""
    th_max = P[i, P_DMAX] * P[i, P_SN]
    if th_n > th_max:
        th_n = th_max
        w_n = VM.fmin(w_n, 0.0)
    elif th_n < -th_max:
        th_n = -th_max
        w_n = VM.fmax(w_n, 0.0)
    S[i, S_SI], S[i, S_SW], S[i, S_STH] = c_n, w_n, th_n


@_inline
def steering_motor_substep(P, S, i, u, dt):  # type: ignore[no-untyped-def]
    c, w, th = S[i, S_SI], S[i, S_SW], S[i, S_STH]
    imax = P[i, P_SI]
    r, kb = P[i, P_SR], P[i, P_SKB]
    fast = False
    if P[i, P_SREAL] == 1.0 and abs(c) < imax * (1.0 - 1e-12):
        a = P_SAD
        b = P_SBD
        c_n = P[i, a] * c + P[i, a + 1] * w + P[i, a + 2] * th + P[i, b] * u
        w_n = P[i, a + 3] * c + P[i, a + 4] * w + P[i, a + 5] * th + P[i, b + 1] * u
        th_n = P[i, a + 6] * c + P[i, a + 7] * w + P[i, a + 8] * th + P[i, b + 2] * u
        fast = zoh_stays_inside(P, i, P_SMC, c, w, c_n, w_n, u, 0.0, r, kb, P[i, P_SB], imax, dt)
    if not fast:
        c_n, w_n, dth = motor_step(P, i, P_SMC, c, w, u, 0.0, r, kb, P[i, P_SJ], P[i, P_SB], imax, dt)
        th_n = th + dth
    steering_stop(P, S, i, c_n, w_n, th_n)


@_inline
def drive_load_torque(P, i, vx):  # type: ignore[no-untyped-def]
    """Rolling resistance plus aerodynamic drag, reflected to the drive rotor [N m]."""
    return resistance_force(P[i, P_M], P[i, P_CRR], P[i, P_KAERO], vx) * P[i, P_RW] / P[i, P_DN]


@_inline
def drive_motor_substep(P, S, i, u, load, dt):  # type: ignore[no-untyped-def]
    """The drive motor over a physics step, ``load`` (:func:`drive_load_torque` at the step's
    start) held over it."""
    c, w = S[i, S_DI], S[i, S_DW]
    imax = P[i, P_DI]
    r, kb = P[i, P_DR], P[i, P_DKB]
    if P[i, P_DREAL] == 1.0 and abs(c) < imax * (1.0 - 1e-12):
        a, b, e = P_DAD, P_DBD, P_DED
        c_n = P[i, a] * c + P[i, a + 1] * w + P[i, b] * u + P[i, e] * load
        w_n = P[i, a + 2] * c + P[i, a + 3] * w + P[i, b + 1] * u + P[i, e + 1] * load
        if zoh_stays_inside(P, i, P_DMC, c, w, c_n, w_n, u, load, r, kb, P[i, P_DB], imax, dt):
            S[i, S_DI] = c_n
            S[i, S_DW] = w_n
            return
    c_n, w_n, _ = motor_step(P, i, P_DMC, c, w, u, load, r, kb, P[i, P_DJ], P[i, P_DB], imax, dt)
    S[i, S_DI] = c_n
    S[i, S_DW] = w_n


@_inline
def _put_motor(P, i, x, j, base, mc, imax, r, kb, fric, real, inertia):  # type: ignore[no-untyped-def]
    """One motor's constants C_IMAX .. C_PHI2 of vehicle i into lane j of the motors' scratch,
    from row ``base`` (its hold's coefficients are put by :func:`put_motor_constants`)."""
    x[(base + C_IMAX) * BLOCK + j], x[(base + C_R) * BLOCK + j] = P[i, imax], P[i, r]
    x[(base + C_KB) * BLOCK + j], x[(base + C_FRIC) * BLOCK + j] = P[i, kb], P[i, fric]
    x[(base + C_REAL) * BLOCK + j], x[(base + C_J) * BLOCK + j] = P[i, real], P[i, inertia]
    x[(base + C_DEN) * BLOCK + j], x[(base + C_M11) * BLOCK + j] = P[i, mc + L.MC_DEN], P[i, mc + L.MC_M11]
    x[(base + C_A12) * BLOCK + j], x[(base + C_INVQ) * BLOCK + j] = P[i, mc + L.MC_A12], P[i, mc + L.MC_INVQ]
    x[(base + C_DECAY) * BLOCK + j] = P[i, mc + L.MC_DECAY]
    x[(base + C_EP) * BLOCK + j], x[(base + C_EM) * BLOCK + j] = P[i, mc + L.MC_EP], P[i, mc + L.MC_EM]
    x[(base + C_PHI1) * BLOCK + j], x[(base + C_PHI2) * BLOCK + j] = P[i, mc + L.MC_PHI1], P[i, mc + L.MC_PHI2]


@_jit
def put_motor_constants(P, lo, m, x):  # type: ignore[no-untyped-def]
    """Both motors' constants of vehicles lo .. lo + m - 1 into the motors' scratch ``x``: each
    row of a hold as four coefficients (steering: Ad's row over (i, w, theta), then Bd; drive:
    Ad's row over (i, w), Bd, Ed), then the C_* constants."""
    for j in range(m):
        i = lo + j
        for k in range(3):
            for c in range(3):
                x[(MS + 4 * k + c) * BLOCK + j] = P[i, P_SAD + 3 * k + c]
            x[(MS + 4 * k + 3) * BLOCK + j] = P[i, P_SBD + k]
        for k in range(2):
            x[(MD + 4 * k) * BLOCK + j], x[(MD + 4 * k + 1) * BLOCK + j] = P[i, P_DAD + 2 * k], P[i, P_DAD + 2 * k + 1]
            x[(MD + 4 * k + 2) * BLOCK + j], x[(MD + 4 * k + 3) * BLOCK + j] = P[i, P_DBD + k], P[i, P_DED + k]
        _put_motor(P, i, x, j, MS, P_SMC, P_SI, P_SR, P_SKB, P_SB, P_SREAL, P_SJ)
        _put_motor(P, i, x, j, MD, P_DMC, P_DI, P_DR, P_DKB, P_DB, P_DREAL, P_DJ)


@_inline
def _fast_motor(x, j, base, c, w, c_n, w_n, u, load, h):  # type: ignore[no-untyped-def]
    """The two common cases of one motor's physics step, without a branch: whether the
    unconstrained step provably stays inside the limit (the cheap tests of
    :func:`agv_env.actuators.zoh_stays_inside`; its extremum test is left to the scalar path), and
    whether the driver holds the current at its limit over the whole step (the first phase of
    :func:`agv_env.actuators.motor_step` when it spans the step); the latter's current, speed and
    angle increment, as motor_step computes them (the same bits)."""
    imax, r, kb = x[(base + C_IMAX) * BLOCK + j], x[(base + C_R) * BLOCK + j], x[(base + C_KB) * BLOCK + j]
    fric = x[(base + C_FRIC) * BLOCK + j]
    lim_in = imax * (1.0 - 1e-12)  # a current this close to the limit counts as at it
    inside = (x[(base + C_REAL) * BLOCK + j] == 1.0) & (abs(c) < lim_in)
    zoh = inside & zoh_settled_inside(
        c, w, c_n, w_n, u, load, r, kb, fric, imax, x[(base + C_DEN) * BLOCK + j], x[(base + C_M11) * BLOCK + j],
        x[(base + C_A12) * BLOCK + j], x[(base + C_INVQ) * BLOCK + j], x[(base + C_DECAY) * BLOCK + j],
        x[(base + C_EP) * BLOCK + j], x[(base + C_EM) * BLOCK + j])
    sat, accel, _, ends = held_phase(VM.clip(c, -imax, imax), w, u, load, r, kb, x[(base + C_J) * BLOCK + j], fric,
                                     imax, lim_in, h)
    held = (sat != 0.0) & (not ends)
    # motor_step's phase over the whole step: th += w h + accel phi2 from th = 0, w += accel phi1
    dth = 0.0 + (w * h + accel * x[(base + C_PHI2) * BLOCK + j])
    return zoh, held, sat * imax, w + accel * x[(base + C_PHI1) * BLOCK + j], dth


@_inline
def _hold_row(x, j, row, v0, v1, v2, v3):  # type: ignore[no-untyped-def]
    """One row of a motor's zero-order hold from its four coefficients at rows row .. row + 3."""
    return (x[row * BLOCK + j] * v0 + x[(row + 1) * BLOCK + j] * v1 + x[(row + 2) * BLOCK + j] * v2
            + x[(row + 3) * BLOCK + j] * v3)


@_inline
def _put_result(y, j, row, zoh, held, c_n, w_n, i_s, w_s):  # type: ignore[no-untyped-def]
    """Whether a motor's fast path answered (row), and its current and speed (the next two)."""
    y[row * BLOCK + j] = 1.0 if zoh | held else 0.0
    y[(row + 1) * BLOCK + j] = c_n if zoh else i_s
    y[(row + 2) * BLOCK + j] = w_n if zoh else w_s


@_inline
def _motor_lanes(x, y, n, h):  # type: ignore[no-untyped-def]
    """:func:`_fast_motor` of both motors over lanes 0 .. n - 1, into the results ``y``: the loop
    that the compiler vectorizes (no call, no branch). The holds' rows in the scalar code's order:
    steering Ad (i, w, theta) then Bd u, drive Ad (i, w), Bd u, then Ed T_load."""
    for j in range(n):
        c, w, th, u = x[X_SC * BLOCK + j], x[X_SW * BLOCK + j], x[X_STH * BLOCK + j], x[X_US * BLOCK + j]
        c_n, w_n = _hold_row(x, j, MS, c, w, th, u), _hold_row(x, j, MS + 4, c, w, th, u)
        zoh, held, i_s, w_s, dth = _fast_motor(x, j, MS, c, w, c_n, w_n, u, 0.0, h)
        _put_result(y, j, Y_SOK, zoh, held, c_n, w_n, i_s, w_s)
        y[Y_STH * BLOCK + j] = _hold_row(x, j, MS + 8, c, w, th, u) if zoh else th + dth
        c, w, u, load = x[X_DC * BLOCK + j], x[X_DW * BLOCK + j], x[X_UD * BLOCK + j], x[X_LOAD * BLOCK + j]
        c_n, w_n = _hold_row(x, j, MD, c, w, u, load), _hold_row(x, j, MD + 4, c, w, u, load)
        zoh, held, i_s, w_s, _ = _fast_motor(x, j, MD, c, w, c_n, w_n, u, load, h)
        _put_result(y, j, Y_DOK, zoh, held, c_n, w_n, i_s, w_s)


@_jit
def motors_block(P, S, skip, lo, m, x, y, dt):  # type: ignore[no-untyped-def]
    """Both motors of vehicles lo .. lo + m - 1 (those not in ``skip``) over one physics step at
    their voltages S_US, S_UD; ``x`` holds their constants (:func:`put_motor_constants`).

    The common cases (the current inside the limit over the step, or at it over the whole step)
    of every lane in one vectorized pass (:func:`_motor_lanes`); the lanes that pass did not
    settle (a phase switch inside the step, the extremum test) take the scalar
    :func:`steering_motor_substep` / :func:`drive_motor_substep` from the same start."""
    for j in range(m):
        i = lo + j
        x[X_SC * BLOCK + j], x[X_SW * BLOCK + j], x[X_STH * BLOCK + j] = S[i, S_SI], S[i, S_SW], S[i, S_STH]
        x[X_DC * BLOCK + j], x[X_DW * BLOCK + j] = S[i, S_DI], S[i, S_DW]
        x[X_US * BLOCK + j], x[X_UD * BLOCK + j] = S[i, S_US], S[i, S_UD]
        x[X_LOAD * BLOCK + j] = drive_load_torque(P, i, S[i, S_VX])  # held over the physics step
    if m == BLOCK:
        _motor_lanes(x, y, BLOCK, dt)
    else:
        _motor_lanes(x, y, m, dt)
    for j in range(m):
        i = lo + j
        if skip[i]:
            continue
        if y[Y_SOK * BLOCK + j] == 1.0:
            steering_stop(P, S, i, y[Y_SC * BLOCK + j], y[Y_SW * BLOCK + j], y[Y_STH * BLOCK + j])
        else:
            steering_motor_substep(P, S, i, S[i, S_US], dt)
        if y[Y_DOK * BLOCK + j] == 1.0:
            S[i, S_DI], S[i, S_DW] = y[Y_DC * BLOCK + j], y[Y_DW * BLOCK + j]
        else:
            drive_motor_substep(P, S, i, S[i, S_UD], x[X_LOAD * BLOCK + j], dt)


# ---------------------------------------------------------------------------------------------
# Reference lookup and projection (docs/physics.md#references). A vehicle's table is rows
# off .. off + last of the bank.
# ---------------------------------------------------------------------------------------------
@_inline
def ref_index(last, f):  # type: ignore[no-untyped-def]
    """Row j and weight a with f = j + a, clamped to a table of last + 1 rows, for :func:`lerp`."""
    if f <= 0.0:
        return 0, 0.0
    if f >= last:
        return last - 1, 1.0
    j = int(f)
    return j, f - j


@_inline
def lerp(bank, off, j, a, col):  # type: ignore[no-untyped-def]
    return bank[off + j, col] + a * (bank[off + j + 1, col] - bank[off + j, col])


@_inline
def ref_interp(bank, off, last, f, col):  # type: ignore[no-untyped-def]
    """Linear interpolation of column ``col`` at fractional index ``f`` (clamped to the table)."""
    j, a = ref_index(last, f)
    return lerp(bank, off, j, a, col)


@_inline
def project(bank, off, last, x, y, start, window):  # type: ignore[no-untyped-def]
    """Fractional index of the point of the polyline nearest to (x, y), by a local search.

    Walks from ``start`` downhill in squared distance (at most ``window`` samples either way),
    then projects onto the two segments around the best sample. Local, so loops and crossings
    of the path keep their continuity.
    """
    j = min(max(int(start), 0), last)
    d = (bank[off + j, R_X] - x) ** 2 + (bank[off + j, R_Y] - y) ** 2
    moved = 0
    while j < last and moved < window:
        dn = (bank[off + j + 1, R_X] - x) ** 2 + (bank[off + j + 1, R_Y] - y) ** 2
        if dn >= d:
            break
        j += 1
        d = dn
        moved += 1
    if moved == 0:
        while j > 0 and moved < window:
            dn = (bank[off + j - 1, R_X] - x) ** 2 + (bank[off + j - 1, R_Y] - y) ** 2
            if dn >= d:
                break
            j -= 1
            d = dn
            moved += 1
    best_f = float(j)
    best_d = d
    for seg in (j - 1, j):
        if seg < 0 or seg >= last:
            continue
        ax, ay = bank[off + seg, R_X], bank[off + seg, R_Y]
        ex, ey = bank[off + seg + 1, R_X] - ax, bank[off + seg + 1, R_Y] - ay
        ll = ex * ex + ey * ey
        if ll <= 0.0:
            continue
        a = VM.clip(((x - ax) * ex + (y - ay) * ey) / ll, 0.0, 1.0)
        dd = (ax + a * ex - x) ** 2 + (ay + a * ey - y) ** 2
        if dd < best_d:
            best_d = dd
            best_f = seg + a
    return best_f


@_inline
def ref_base(meta, cfg, i, steps, f):  # type: ignore[no-untyped-def]
    """Fractional table index of vehicle i's reference point ``steps`` control steps after its
    reset: from its clock for time-timed references, else its projection ``f``."""
    if meta[i, M_TIMING] == TIMING_TIME:
        return steps * cfg[C_DTCTRL] / meta[i, M_DT]
    return f


@_inline
def wrap_angle(a):  # type: ignore[no-untyped-def]
    """Wrap to [-pi, pi)."""
    return a - TWO_PI * math.floor((a + math.pi) * INV_TWO_PI)


@_inline
def observe_one(i, S, bank, meta, cfg, obs, out):  # type: ignore[no-untyped-def]
    """Project onto vehicle i's reference; fill obs[i] (clipped to its bounds) and the info part
    of out[i].

    Returns the signed lateral error (reference minus actual, left of the vehicle positive).
    """
    off = int(meta[i, M_OFF])
    last = int(meta[i, M_LEN]) - 1
    dt_ref = meta[i, M_DT]
    x, y, psi, vy, r, vx = S[i, S_X], S[i, S_Y], S[i, S_PSI], S[i, S_VY], S[i, S_R], S[i, S_VX]
    f = project(bank, off, last, x, y, S[i, S_IDX], int(cfg[C_WINDOW]))
    S[i, S_IDX] = f
    jp, ap = ref_index(last, f)
    xp = lerp(bank, off, jp, ap, R_X)
    yp = lerp(bank, off, jp, ap, R_Y)
    psip = lerp(bank, off, jp, ap, R_PSI)
    sp, cp = VM.sincos(psip)
    e_lat = -sp * (xp - x) + cp * (yp - y)
    base = ref_base(meta, cfg, i, S[i, S_K], f)
    jb, ab = ref_index(last, base)
    psid = lerp(bank, off, jb, ab, R_PSI)
    vd = lerp(bank, off, jb, ab, R_V)
    psid_dot = lerp(bank, off, jb, ab, R_PSID)
    e_psi = wrap_angle(psid - psi)
    e_v = vd - vx
    rel = psi - psip
    srel, crel = VM.sincos(rel)
    obs[i, L.O_HEADING_ERROR] = e_psi
    obs[i, L.O_HEADING_ERROR_RATE] = psid_dot - r
    obs[i, L.O_SPEED_ERROR] = e_v
    obs[i, L.O_LATERAL_ERROR] = e_lat
    obs[i, L.O_LATERAL_ERROR_RATE] = -vx * srel - vy * crel
    obs[i, L.O_YAW_RATE] = r
    obs[i, L.O_LATERAL_VELOCITY] = vy
    obs[i, L.O_SPEED] = vx
    obs[i, L.O_STEER_ANGLE] = S[i, S_DELTA]
    obs[i, L.O_STEER_RATE] = S[i, S_DRATE]
    obs[i, L.O_REF_YAW_RATE] = psid_dot
    obs[i, L.O_REF_YAW_ACCEL] = lerp(bank, off, jb, ab, R_PSIDD)
    obs[i, L.O_REF_SPEED] = vd
    obs[i, L.O_REF_ACCEL] = lerp(bank, off, jb, ab, R_VD)
    for j in range(N_PREVIEW):
        obs[i, L.O_PREVIEW + j] = ref_interp(bank, off, last, base + cfg[C_PREVIEW + j] / dt_ref, R_KAPPA)
    for j in range(obs.shape[1]):
        v = obs[i, j]
        if v != v:  # NaN never leaves the env: the step is flagged terminated instead
            v = 0.0
        obs[i, j] = VM.clip(v, cfg[C_LO + j], cfg[C_HI + j])
    out[i, L.I_T] = S[i, S_K] * cfg[C_DTCTRL]
    out[i, L.I_X] = x
    out[i, L.I_Y] = y
    out[i, L.I_HEADING] = wrap_angle(psi)
    out[i, L.I_SPEED] = vx
    out[i, L.I_YAW_RATE] = r
    out[i, L.I_STEER_ANGLE] = S[i, S_DELTA]
    out[i, L.I_HEADING_ERROR] = e_psi
    out[i, L.I_SPEED_ERROR] = e_v
    out[i, L.I_LATERAL_ERROR] = e_lat
    out[i, L.I_X_REF] = lerp(bank, off, jb, ab, R_X)
    out[i, L.I_Y_REF] = lerp(bank, off, jb, ab, R_Y)
    out[i, L.I_HEADING_REF] = wrap_angle(psid)
    out[i, L.I_SPEED_REF] = vd
    out[i, L.I_U_STEER] = S[i, S_US]
    out[i, L.I_U_DRIVE] = S[i, S_UD]
    out[i, L.I_SCENARIO] = meta[i, M_SCEN]
    return e_lat


@_jit
def warm_tables(S, bank, meta, cfg, lo, m, scratch):  # type: ignore[no-untyped-def]
    """Load the table rows that :func:`observe_one` will read for vehicles lo .. lo + m - 1
    (around the last projection, and the preview rows from the next step's base), before their
    physics. With a table per vehicle (roads) those rows are cache misses; loaded here, all of a
    block's misses overlap, where the projection would wait for them one after another. Changes
    nothing: the sum goes into ``scratch[0]``, which the motors overwrite before reading it."""
    acc = 0.0
    for i in range(lo, lo + m):
        off = int(meta[i, M_OFF])
        last = int(meta[i, M_LEN]) - 1
        k, _ = ref_index(last, S[i, S_IDX])
        acc += bank[off + k, R_X] + bank[off + k + 1, R_X]
        base = ref_base(meta, cfg, i, S[i, S_K] + 1.0, S[i, S_IDX])  # the step counts itself first
        for j in range(N_PREVIEW):
            q, _ = ref_index(last, base + cfg[C_PREVIEW + j] / meta[i, M_DT])
            acc += bank[off + q, R_KAPPA] + bank[off + q + 1, R_KAPPA]
    scratch[0] = acc


# ---------------------------------------------------------------------------------------------
# One control step for a block of vehicles
# ---------------------------------------------------------------------------------------------
@_jit
def advance_block(S, P, cfg, action, skip, lo, m, src, dst, mx, my):  # type: ignore[no-untyped-def]
    """Apply the normalized actions (clipped to [-1, 1]) to vehicles lo .. lo + m - 1 (those not
    in ``skip``) for one control period: per physics step the motors of all (:func:`motors_block`,
    their constants gathered into the scratch ``mx`` once; results in ``my``), then the body of
    all (:func:`body_block`, vectorized). The body states live in the block's scratch ``src`` over
    the physics steps (the motors do not read them) and go back to S at the end."""
    mode = int(cfg[C_MODE])
    tyre = int(cfg[C_TYRE])
    nsub = int(cfg[C_NSUB])
    dt = cfg[C_DTSIM]
    for j in range(m):
        i = lo + j
        put_body_constants(P, i, src, j)
        src[B_X * BLOCK + j], src[B_Y * BLOCK + j], src[B_PSI * BLOCK + j] = S[i, S_X], S[i, S_Y], S[i, S_PSI]
        src[B_VY * BLOCK + j], src[B_R * BLOCK + j] = S[i, S_VY], S[i, S_R]
        if skip[i]:
            continue
        a0 = VM.clip(action[i, 0], -1.0, 1.0)
        a1 = VM.clip(action[i, 1], -1.0, 1.0)
        us, ud = action_to_inputs(mode, P, i, a0, a1, S[i, S_DELTA], S[i, S_DRATE], S[i, S_VX])
        S[i, S_US] = us
        S[i, S_UD] = ud
        if mode == MODE_IDEAL:  # us: road-wheel angle, ud: acceleration, applied at once
            S[i, S_DRATE] = (us - S[i, S_DELTA]) / cfg[C_DTCTRL]
            S[i, S_DELTA] = us
    if mode != MODE_IDEAL:
        put_motor_constants(P, lo, m, mx)
    for _ in range(nsub):
        if mode != MODE_IDEAL:
            for j in range(m):  # the actuator outputs at the step's start
                i = lo + j
                src[B_D0 * BLOCK + j] = S[i, S_STH] * (1.0 / P[i, P_SN])
                src[B_V0 * BLOCK + j] = S[i, S_VX]
            motors_block(P, S, skip, lo, m, mx, my, dt)
        for j in range(m):
            i = lo + j
            if skip[i]:  # a lane that moves nothing: its results are not written back
                src[B_D0 * BLOCK + j] = src[B_D1 * BLOCK + j] = 0.0
                src[B_V0 * BLOCK + j] = src[B_V1 * BLOCK + j] = V_KIN_HIGH
                continue
            if mode == MODE_IDEAL:
                # the ideal drive tops out where the drive motor does (its no-load speed, Vmax / kb)
                v_top = P[i, P_DV] / P[i, P_DKB] * P[i, P_RW] / P[i, P_DN]
                vx0 = S[i, S_VX]
                vx1 = VM.clip(vx0 + S[i, S_UD] * dt, -v_top, v_top)
                src[B_D0 * BLOCK + j] = src[B_D1 * BLOCK + j] = S[i, S_US]
                src[B_V0 * BLOCK + j] = vx0
            else:
                src[B_D1 * BLOCK + j] = S[i, S_STH] * (1.0 / P[i, P_SN])
                vx1 = S[i, S_DW] * (P[i, P_RW] / P[i, P_DN])
            S[i, S_VX] = vx1
            src[B_V1 * BLOCK + j] = vx1
        body_block(tyre, src, dst, m, dt)
    for j in range(m):
        i = lo + j
        if skip[i]:
            continue
        S[i, S_X], S[i, S_Y], S[i, S_PSI] = src[B_X * BLOCK + j], src[B_Y * BLOCK + j], src[B_PSI * BLOCK + j]
        S[i, S_VY], S[i, S_R] = src[B_VY * BLOCK + j], src[B_R * BLOCK + j]
        if mode == MODE_IDEAL:
            S[i, S_DW] = S[i, S_VX] * P[i, P_DN] / P[i, P_RW]
        else:
            inv_ns = 1.0 / P[i, P_SN]
            S[i, S_DELTA] = S[i, S_STH] * inv_ns
            S[i, S_DRATE] = S[i, S_SW] * inv_ns


@_inline
def _tracking_term(cfg, k, error):  # type: ignore[no-untyped-def]
    """Tracking term k's penalty in [0, 1]: its |error| over its scale, capped at 1, squared,
    (shape SHAPE_ABSOLUTE) as it is or (SHAPE_SQRT) its square root."""
    q = VM.fmin(abs(error) / cfg[C_SCALE0 + k], 1.0)
    shape = cfg[C_SHAPE0 + k]
    if shape == SHAPE_ABSOLUTE:
        return q
    return math.sqrt(q) if shape == SHAPE_SQRT else q * q


@_jit
def finish_one(i, S, bank, meta, cfg, action, obs, out, flags):  # type: ignore[no-untyped-def]
    """Vehicle i after its control step: the step count, observation, reward terms and flags."""
    w0 = C_W0
    r0 = OUT_REWARD0
    a0 = VM.clip(action[i, 0], -1.0, 1.0)
    a1 = VM.clip(action[i, 1], -1.0, 1.0)
    S[i, S_K] += 1.0
    e_lat = observe_one(i, S, bank, meta, cfg, obs, out)
    finite = True
    for j in range(N_STATE):
        if not math.isfinite(S[i, j]):
            finite = False
    da0 = a0 - S[i, S_A0]
    da1 = a1 - S[i, S_A1]
    S[i, S_A0] = a0
    S[i, S_A1] = a1
    vx = S[i, S_VX]
    why = 0  # the first test that ends the episode (layout.TERMINATIONS)
    if not finite:
        why = T_NON_FINITE
    elif abs(e_lat) > meta[i, M_CORRIDOR]:
        why = T_CORRIDOR
    elif abs(out[i, L.I_HEADING_ERROR]) > cfg[C_MAX_HEADING] or (
            vx > SLIP_MIN_SPEED and abs(S[i, S_VY]) > cfg[C_SLIP_TAN] * vx):  # |atan(vy / vx)| > limit
        why = T_LOSS_OF_CONTROL
    elif out[i, L.I_SPEED] < cfg[C_MIN_SPEED] * out[i, L.I_SPEED_REF]:  # never with -inf
        why = T_STALL
    terminated = why != 0
    if finite:
        # each term in [-w, 0] (see layout.REWARD_TERMS); float64 from the float32 observation
        out[i, r0 + W_LAT] = -cfg[w0 + W_LAT] * _tracking_term(cfg, W_LAT, e_lat)
        out[i, r0 + W_HEAD] = -cfg[w0 + W_HEAD] * _tracking_term(cfg, W_HEAD, float(obs[i, L.O_HEADING_ERROR]))
        out[i, r0 + W_SPEED] = -cfg[w0 + W_SPEED] * _tracking_term(cfg, W_SPEED, float(obs[i, L.O_SPEED_ERROR]))
        out[i, r0 + W_EFFORT] = -cfg[w0 + W_EFFORT] * 0.5 * (a0 * a0 + a1 * a1)
        out[i, r0 + W_RATE] = -cfg[w0 + W_RATE] * 0.25 * (abs(da0) + abs(da1))  # total variation of a
        out[i, r0 + W_ALIVE] = 0.0 if terminated else cfg[w0 + W_ALIVE]
    else:
        for j in range(r0, r0 + N_REWARD):
            out[i, j] = 0.0
    total = 0.0
    for j in range(r0, r0 + N_REWARD):
        total += out[i, j]
    out[i, OUT_REWARD] = total
    out[i, OUT_TERMINATION] = why
    flags[i, 0] = terminated
    flags[i, 1] = S[i, S_K] >= cfg[C_HSTEPS]


def _step_impl(state, params, bank, meta, cfg, action, skip, obs, out, flags):  # type: ignore[no-untyped-def]
    """Step every vehicle i with ``skip[i] == False``; fill obs, out (info fields, reward terms,
    reward) and flags.

    Returns -1, or the first row whose action is not finite, in which case nothing is stepped.
    ``flags[i, 0]``: terminated (a non-finite state, beyond its corridor, a loss of control:
    heading error or body slip angle beyond its limit, or a stall: speed below its fraction of the
    reference speed; the reason in ``out[i, OUT_TERMINATION]``), ``flags[i, 1]``: truncated
    (horizon reached). A terminated step earns no alive bonus. Finite actions are clipped to [-1, 1].
    Vehicles go in blocks of ``cfg[C_LANES]`` (at most BLOCK; each block's physics in
    :func:`advance_block`); with prange the blocks are shared among the threads.
    """
    n = state.shape[0]
    for i in range(n):
        if not (math.isfinite(action[i, 0]) and math.isfinite(action[i, 1])):
            return i
    lanes = min(max(int(cfg[C_LANES]), 1), BLOCK)
    nblocks = (n + lanes - 1) // lanes
    for b in prange(nblocks):
        lo = b * lanes
        m = min(lanes, n - lo)
        # one allocation: a step of one vehicle feels it
        scratch = np.empty((2 * BODY_ROWS + MOTOR_ROWS + MOTOR_OUT_ROWS) * BLOCK)
        src = scratch[:BODY_ROWS * BLOCK]
        dst = scratch[BODY_ROWS * BLOCK:2 * BODY_ROWS * BLOCK]
        mx = scratch[2 * BODY_ROWS * BLOCK:(2 * BODY_ROWS + MOTOR_ROWS) * BLOCK]
        my = scratch[(2 * BODY_ROWS + MOTOR_ROWS) * BLOCK:]
        if cfg[C_WARM] == 1.0:
            warm_tables(state, bank, meta, cfg, lo, m, my)
        advance_block(state, params, cfg, action, skip, lo, m, src, dst, mx, my)
        for i in range(lo, lo + m):
            if not skip[i]:
                finish_one(i, state, bank, meta, cfg, action, obs, out, flags)
    return -1


def _init_impl(state, params, bank, meta, cfg, rows, unit, noise, fixed, obs, out, flags):  # type: ignore[no-untyped-def]
    """Put vehicles ``rows`` at the start of their references and observe them.

    The offsets are lateral, heading and speed ``noise * (2 unit - 1)`` [m, rad, m/s] (``unit``:
    (n, 3) uniform draws; 2 r - 1 is what ``rng.uniform(-1, 1)`` computes, bit for bit), or the
    values of ``fixed`` that are not NaN (lateral offset, heading offset, absolute speed). The
    drive motor starts in the steady state that holds the speed (clipped at 0). Clears the reward
    part of their output rows, their steps and their flags.
    """
    mode = int(cfg[C_MODE])
    for k in range(rows.shape[0]):
        i = rows[k]
        off = int(meta[i, M_OFF])
        psi0 = bank[off, R_PSI]
        lat = noise[0] * (2.0 * unit[k, 0] - 1.0) if fixed[0] != fixed[0] else fixed[0]
        head = noise[1] * (2.0 * unit[k, 1] - 1.0) if fixed[1] != fixed[1] else fixed[1]
        v = bank[off, R_V] + noise[2] * (2.0 * unit[k, 2] - 1.0) if fixed[2] != fixed[2] else fixed[2]
        v = max(v, 0.0)
        for j in range(N_STATE):
            state[i, j] = 0.0
        state[i, S_X] = bank[off, R_X] - lat * math.sin(psi0)
        state[i, S_Y] = bank[off, R_Y] + lat * math.cos(psi0)
        state[i, S_PSI] = meta[i, M_PSI0] + head
        state[i, S_VX] = v
        w, i_d, u_d, a1 = steady_drive(params[i], mode, v)
        state[i, S_DW] = w
        state[i, S_DI] = i_d
        state[i, S_UD] = u_d
        state[i, S_A1] = a1  # the previous action is the steady one, so the first control-rate term is fair
        observe_one(i, state, bank, meta, cfg, obs, out)
        for j in range(OUT_REWARD0, N_OUT):
            out[i, j] = 0.0
        flags[i, 0] = False
        flags[i, 1] = False


# ---------------------------------------------------------------------------------------------
# Procedural roads (agv_env.roads): the table of one road from its uniform draws
# ---------------------------------------------------------------------------------------------
@_jit
def curvature_limit(args, v):  # type: ignore[no-untyped-def]
    """Largest |kappa| at speed v [1/m] (see the module doc)."""
    kmax = args[R.A_KAPPA_MAX]
    steer, wheelbase, kv = args[R.A_STEER], args[R.A_WHEELBASE], args[R.A_KV]
    if args[R.A_CURVATURE_PROFILE] == 0.0:  # constant speed: also the lateral-acceleration limit
        kmax = min(kmax, args[R.A_LAT_ACCEL] / (v * v))
        return min(kmax, steer / (wheelbase + max(kv, 0.0) * v * v))
    # curvature profile: in a bend the speed is at most sqrt(a_lat / kappa), so L kappa + Kv a_lat <= steer
    return min(kmax, (steer - max(kv, 0.0) * args[R.A_LAT_ACCEL]) / wheelbase)


@_jit
def build_road(u, args, duration, out):  # type: ignore[no-untyped-def]
    """Fill ``out`` ((K, N_REF), K = duration / R.DT_ROAD + 1) with a road drawn from the uniform
    numbers ``u`` (N_DRAWS of them). Returns the road's speed cap [m/s]."""
    v_cap = args[R.A_SPEED_LO] + u[0] * (args[R.A_SPEED_HI] - args[R.A_SPEED_LO])
    kmax = curvature_limit(args, v_cap)
    rate = args[R.A_KAPPA_RATE]
    length = v_cap * duration * 1.05 + 50.0
    n = math.ceil(length / R.DS_FINE) + 2
    kap = np.empty(n)
    # curvature profile: lead-in straight, then (hold, ramp) pairs
    j = 0
    lead = int(args[R.A_LEAD_IN] / R.DS_FINE)
    k_now = 0.0
    while j < n and j < lead:
        kap[j] = 0.0
        j += 1
    seg = 0
    while j < n:
        if seg < R.MAX_SEGMENTS:
            a = u[1 + 3 * seg]
            b = u[2 + 3 * seg]
            c = u[3 + 3 * seg]
        else:
            a, b, c = 1.0, 0.5, 0.5
        seg += 1
        target = 0.0 if a < args[R.A_P_STRAIGHT] else (2.0 * b - 1.0) * kmax
        ramp = math.ceil(abs(target - k_now) / rate / R.DS_FINE)
        for r in range(1, ramp + 1):
            if j >= n:
                break
            kap[j] = k_now + (target - k_now) * r / ramp
            j += 1
        k_now = target
        hold = int((args[R.A_SEG_LO] + c * (args[R.A_SEG_HI] - args[R.A_SEG_LO])) / R.DS_FINE)
        for _ in range(hold):
            if j >= n:
                break
            kap[j] = k_now
            j += 1
    # speed along the road
    v = np.empty(n)
    for j in range(n):
        v[j] = v_cap
        if args[R.A_CURVATURE_PROFILE] != 0.0 and kap[j] != 0.0:
            v[j] = min(v_cap, math.sqrt(args[R.A_LAT_ACCEL] / abs(kap[j])))
    if args[R.A_CURVATURE_PROFILE] != 0.0:
        along = 2.0 * args[R.A_LONG_ACCEL] * R.DS_FINE
        for j in range(1, n):  # accelerate at most a_long
            v[j] = min(v[j], math.sqrt(v[j - 1] * v[j - 1] + along))
        for j in range(n - 2, -1, -1):  # brake at most a_long
            v[j] = min(v[j], math.sqrt(v[j + 1] * v[j + 1] + along))
    # pose by integrating the curvature (midpoint heading), time by integrating 1/v: the headings
    # first (a running sum), then the sines and cosines of the midpoints in one vectorized loop
    # (the library's, one point at a time, were most of a road's cost), then the positions
    heading = np.empty(n)
    mid = np.empty(n)
    heading[0] = 0.0
    for j in range(n - 1):
        dpsi = 0.5 * (kap[j] + kap[j + 1]) * R.DS_FINE
        mid[j] = heading[j] + 0.5 * dpsi
        heading[j + 1] = heading[j] + dpsi
    smid = np.empty(n)
    cmid = np.empty(n)
    for j in range(n - 1):
        smid[j], cmid[j] = VM.sincos(mid[j])
    kk = out.shape[0]
    x = 0.0
    y = 0.0
    psi = 0.0
    t = 0.0
    row = 0
    for j in range(n - 1):
        x1 = x + R.DS_FINE * cmid[j]
        y1 = y + R.DS_FINE * smid[j]
        psi1 = heading[j + 1]
        t1 = t + 2.0 * R.DS_FINE / (v[j] + v[j + 1])
        while row < kk and row * R.DT_ROAD <= t1:  # resample onto the time grid
            w = (row * R.DT_ROAD - t) / (t1 - t)
            o = out[row]
            o[L.R_X] = x + w * (x1 - x)
            o[L.R_Y] = y + w * (y1 - y)
            o[L.R_PSI] = psi + w * (psi1 - psi)
            o[L.R_KAPPA] = kap[j] + w * (kap[j + 1] - kap[j])
            o[L.R_V] = v[j] + w * (v[j + 1] - v[j])
            row += 1
        x, y, psi, t = x1, y1, psi1, t1
        if row >= kk:
            break
    while row < kk:  # never reached with the length above; keep the table finite regardless
        out[row] = out[row - 1]
        row += 1
    # rates like np.gradient: central differences inside, one-sided at the ends
    for r in range(kk):
        out[r, L.R_PSID] = out[r, L.R_KAPPA] * out[r, L.R_V]
    for r in range(kk):
        lo = max(r - 1, 0)
        hi = min(r + 1, kk - 1)
        h = (hi - lo) * R.DT_ROAD
        out[r, L.R_VD] = (out[hi, L.R_V] - out[lo, L.R_V]) / h
        out[r, L.R_PSIDD] = (out[hi, L.R_PSID] - out[lo, L.R_PSID]) / h
    return v_cap


def _build_roads_impl(u, args, duration, bank, offsets, rows):  # type: ignore[no-untyped-def]
    """:func:`build_road` for several vehicles at once: road k from the draws ``u[k]`` into rows
    ``offsets[k]`` .. ``offsets[k] + rows - 1`` of the bank (the vehicles' slots). With prange the
    roads are shared among the threads: a vector env's autoreset builds its new roads together."""
    for k in prange(offsets.shape[0]):
        off = offsets[k]
        build_road(u[k], args, duration, bank[off:off + rows])


def _renamed(f, name):  # type: ignore[no-untyped-def]
    """A copy of function ``f`` under another name: numba caches by qualified name, and the
    serial and parallel compilations of one source must not share a cache entry."""
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__ = name
    return g


step_serial = njit(cache=True, nogil=True, error_model="numpy")(_step_impl)
step_parallel = njit(cache=True, nogil=True, error_model="numpy", parallel=True)(
    _renamed(_step_impl, "_step_impl_parallel"))
init_rows = njit(cache=True, nogil=True, error_model="numpy")(_init_impl)
build_roads_serial = njit(cache=True, nogil=True, error_model="numpy")(_build_roads_impl)
build_roads_parallel = njit(cache=True, nogil=True, error_model="numpy", parallel=True)(
    _renamed(_build_roads_impl, "_build_roads_impl_parallel"))

__all__ = [
    "body_derivatives", "build_roads_parallel", "build_roads_serial", "init_rows",
    "step_parallel", "step_serial",
]
