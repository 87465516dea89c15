"""Compiled batched kernels: physics substeps, reference projection, observation and reward,
and the procedural road builder.

Every function here is written once as plain Python on scalars and arrays and compiled by numba:
serial (``step_serial``, the single env) and with ``prange`` over vehicles (``step_parallel``,
the vector envs) by the JIT, and the serial entry points once more ahead of time at install
(``agv_env._aot``, see :mod:`agv_env._backend`; importing this module imports numba, which a
single env with that module never does). With ``NUMBA_DISABLE_JIT=1`` the same source runs in
the interpreter; the tests use that as the plain reference implementation of the fast path.

No ``fastmath``: speed must not change results.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from agv_env import layout as L
from agv_env import roads as R
from agv_env.dynamics import TAU_KIN, V_KIN_HIGH, V_KIN_LOW
from agv_env.layout import (
    C_DTCTRL,
    C_DTSIM,
    C_HI,
    C_HSTEPS,
    C_LO,
    C_MAX_HEADING,
    C_MODE,
    C_NSUB,
    C_PREVIEW,
    C_SLIP_TAN,
    C_TYRE,
    C_W0,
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
    P_DL,
    P_DMAX,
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
    P_SL,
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
    REWARD_HEADING_SCALE,
    REWARD_LATERAL_SCALE,
    REWARD_SPEED_SCALE,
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
    SLIP_MIN_SPEED,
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

from .actuators import action_to_inputs, motor_step, resistance_force, steady_drive, zoh_stays_inside

TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI

_jit = njit(cache=True, nogil=True)


# ---------------------------------------------------------------------------------------------
# Vehicle body: dynamic bicycle with a kinematic blend at low speed (docs/physics.md#body, #low-speed)
# ---------------------------------------------------------------------------------------------
@_jit
def body_derivatives(p, tyre, psi, vy, r, delta, vx):  # type: ignore[no-untyped-def]
    """Time derivatives (X', Y', psi', vy', r') of the body-frame bicycle for one vehicle."""
    lf, lr = p[P_LF], p[P_LR]
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if vx >= V_KIN_HIGH:  # purely dynamic: the usual case, kept free of the blend
        w = 1.0
    else:
        w = max((vx - V_KIN_LOW) / (V_KIN_HIGH - V_KIN_LOW), 0.0)
    if w < 1.0:  # kinematic bicycle (eq. 3.4 with cos(beta) = Rbar/R, Rbar = L/tan(delta))
        tan_d = math.tan(delta)
        vy_k = vx * lr * tan_d * p[P_INV_L]
        r_k = vx * tan_d * p[P_INV_L]
    else:
        vy_k = vy
        r_k = r
    if w > 0.0:
        vxe = max(vx, V_KIN_LOW)
        inv = 1.0 / vxe
        if tyre == TYRE_LINEAR:  # thesis eqs. 3.21-3.22
            slip_f = (vy + lf * r) * inv
            slip_r = (vy - lr * r) * inv
        else:  # eqs. 3.19-3.20 (vxe > 0, so atan of the ratio is atan2)
            slip_f = math.atan((vy + lf * r) * inv)
            slip_r = math.atan((vy - lr * r) * inv)
        fyf = 2.0 * p[P_CF] * (delta - slip_f)  # eq. 3.15, two tyres per axle
        fyr = -2.0 * p[P_CR] * slip_r  # eq. 3.16
        if tyre == TYRE_SATURATED:
            fz = p[P_MU] * p[P_M] * GRAVITY * p[P_INV_L]
            fzf = fz * lr
            fzr = fz * lf
            fyf = min(max(fyf, -fzf), fzf)
            fyr = min(max(fyr, -fzr), fzr)
        dvy_d = (fyf + fyr) * p[P_INV_M] - vx * r  # eq. 3.13
        dr_d = (lf * fyf - lr * fyr) * p[P_INV_IZ]  # eq. 3.14
    else:
        dvy_d = 0.0
        dr_d = 0.0
    if w == 1.0:
        return vx * cpsi - vy * spsi, vx * spsi + vy * cpsi, r, dvy_d, dr_d
    # pose kinematics, blending the body velocity of the two models
    vy_b = w * vy + (1.0 - w) * vy_k
    r_b = w * r + (1.0 - w) * r_k
    dvy = w * dvy_d + (1.0 - w) * (vy_k - vy) / TAU_KIN
    dr = w * dr_d + (1.0 - w) * (r_k - r) / TAU_KIN
    return vx * cpsi - vy_b * spsi, vx * spsi + vy_b * cpsi, r_b, dvy, dr


@_jit
def body_rk4(p, tyre, dt, s, delta0, delta1, vx0, vx1):  # type: ignore[no-untyped-def]
    """One classical RK4 step of the body states in row ``s``.

    The actuator outputs delta and vx move linearly from (delta0, vx0) to (delta1, vx1) over the
    step (the motors were advanced exactly first), which keeps the coupling second-order
    accurate instead of the first order of holding them.
    """
    x, y, psi, vy, r = s[S_X], s[S_Y], s[S_PSI], s[S_VY], s[S_R]
    dm = 0.5 * (delta0 + delta1)
    vm = 0.5 * (vx0 + vx1)
    k1 = body_derivatives(p, tyre, psi, vy, r, delta0, vx0)
    h = 0.5 * dt
    k2 = body_derivatives(p, tyre, psi + h * k1[2], vy + h * k1[3], r + h * k1[4], dm, vm)
    k3 = body_derivatives(p, tyre, psi + h * k2[2], vy + h * k2[3], r + h * k2[4], dm, vm)
    k4 = body_derivatives(p, tyre, psi + dt * k3[2], vy + dt * k3[3], r + dt * k3[4], delta1, vx1)
    c = dt / 6.0
    s[S_X] = x + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    s[S_Y] = y + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    s[S_PSI] = psi + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    s[S_VY] = vy + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    s[S_R] = r + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])


# ---------------------------------------------------------------------------------------------
# DC motors (eqs. 3.41-3.44) with the driver's current limit inside the integration
# (docs/physics.md#motors, #current-limit)
# (agv_env.actuators.motor_step); the fast path is the exact zero-order hold of the linear parts,
# taken when the current provably stays inside the limit over the step.
# ---------------------------------------------------------------------------------------------
@_jit
def steering_motor_substep(p, s, u, dt):  # type: ignore[no-untyped-def]
    i, w, th = s[S_SI], s[S_SW], s[S_STH]
    imax = p[P_SI]
    r, kb = p[P_SR], p[P_SKB]
    fast = False
    if p[P_SREAL] == 1.0 and abs(i) < imax * (1.0 - 1e-12):
        a = P_SAD
        b = P_SBD
        i_n = p[a] * i + p[a + 1] * w + p[a + 2] * th + p[b] * u
        w_n = p[a + 3] * i + p[a + 4] * w + p[a + 5] * th + p[b + 1] * u
        th_n = p[a + 6] * i + p[a + 7] * w + p[a + 8] * th + p[b + 2] * u
        fast = zoh_stays_inside(i, w, i_n, w_n, u, 0.0, r, p[P_SL], kb, p[P_SJ], p[P_SB], imax, dt)
    if not fast:
        i_n, w_n, dth = motor_step(i, w, u, 0.0, r, p[P_SL], kb, p[P_SJ], p[P_SB], imax, dt)
        th_n = th + dth
    th_max = p[P_DMAX] * p[P_SN]
    if th_n > th_max:  # inelastic stop
        th_n = th_max
        w_n = min(w_n, 0.0)
    elif th_n < -th_max:
        th_n = -th_max
        w_n = max(w_n, 0.0)
    s[S_SI], s[S_SW], s[S_STH] = i_n, w_n, th_n


@_jit
def drive_load_torque(p, vx):  # type: ignore[no-untyped-def]
    """Rolling resistance plus aerodynamic drag, reflected to the drive rotor [N m]."""
    return resistance_force(p[P_M], p[P_CRR], p[P_KAERO], vx) * p[P_RW] / p[P_DN]


@_jit
def drive_motor_substep(p, s, u, dt):  # type: ignore[no-untyped-def]
    i, w = s[S_DI], s[S_DW]
    load = drive_load_torque(p, s[S_VX])  # held over the physics step
    imax = p[P_DI]
    r, kb = p[P_DR], p[P_DKB]
    if p[P_DREAL] == 1.0 and abs(i) < imax * (1.0 - 1e-12):
        a, b, e = P_DAD, P_DBD, P_DED
        i_n = p[a] * i + p[a + 1] * w + p[b] * u + p[e] * load
        w_n = p[a + 2] * i + p[a + 3] * w + p[b + 1] * u + p[e + 1] * load
        if zoh_stays_inside(i, w, i_n, w_n, u, load, r, p[P_DL], kb, p[P_DJ], p[P_DB], imax, dt):
            s[S_DI] = i_n
            s[S_DW] = w_n
            return
    i_n, w_n, _ = motor_step(i, w, u, load, r, p[P_DL], kb, p[P_DJ], p[P_DB], imax, dt)
    s[S_DI] = i_n
    s[S_DW] = w_n


# ---------------------------------------------------------------------------------------------
# Reference lookup and projection (docs/physics.md#references)
# ---------------------------------------------------------------------------------------------
@_jit
def ref_index(ref, f):  # type: ignore[no-untyped-def]
    """Row j and weight a with f = j + a, clamped to the table, for :func:`lerp`."""
    last = ref.shape[0] - 1
    if f <= 0.0:
        return 0, 0.0
    if f >= last:
        return last - 1, 1.0
    j = int(f)
    return j, f - j


@_jit
def lerp(ref, j, a, col):  # type: ignore[no-untyped-def]
    return ref[j, col] + a * (ref[j + 1, col] - ref[j, col])


@_jit
def ref_interp(ref, f, col):  # type: ignore[no-untyped-def]
    """Linear interpolation of column ``col`` at fractional index ``f`` (clamped to the table)."""
    j, a = ref_index(ref, f)
    return lerp(ref, j, a, col)


@_jit
def project(ref, x, y, start, window):  # type: ignore[no-untyped-def]
    """Fractional index of the point of the polyline nearest to (x, y), by a local search.

    Walks from ``start`` downhill in squared distance (at most ``window`` samples either way),
    then projects onto the two segments around the best sample. Local, so loops and crossings
    of the path keep their continuity.
    """
    last = ref.shape[0] - 1
    j = min(max(int(start), 0), last)
    d = (ref[j, R_X] - x) ** 2 + (ref[j, R_Y] - y) ** 2
    moved = 0
    while j < last and moved < window:
        dn = (ref[j + 1, R_X] - x) ** 2 + (ref[j + 1, R_Y] - y) ** 2
        if dn >= d:
            break
        j += 1
        d = dn
        moved += 1
    if moved == 0:
        while j > 0 and moved < window:
            dn = (ref[j - 1, R_X] - x) ** 2 + (ref[j - 1, R_Y] - y) ** 2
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
        ax, ay = ref[seg, R_X], ref[seg, R_Y]
        ex, ey = ref[seg + 1, R_X] - ax, ref[seg + 1, R_Y] - ay
        ll = ex * ex + ey * ey
        if ll <= 0.0:
            continue
        a = min(max(((x - ax) * ex + (y - ay) * ey) / ll, 0.0), 1.0)
        dd = (ax + a * ex - x) ** 2 + (ay + a * ey - y) ** 2
        if dd < best_d:
            best_d = dd
            best_f = seg + a
    return best_f


@_jit
def wrap_angle(a):  # type: ignore[no-untyped-def]
    """Wrap to [-pi, pi)."""
    return a - TWO_PI * math.floor((a + math.pi) * INV_TWO_PI)


@_jit
def observe_one(i, s, bank, meta, cfg, obs, out):  # type: ignore[no-untyped-def]
    """Project onto vehicle i's reference; fill obs[i] (clipped to its bounds) and the info part
    of out[i].

    Returns the signed lateral error (reference minus actual, left of the vehicle positive).
    """
    mi = meta[i]
    off = int(mi[M_OFF])
    ref = bank[off:off + int(mi[M_LEN])]
    dt_ref = mi[M_DT]
    x, y, psi, vy, r, vx = s[S_X], s[S_Y], s[S_PSI], s[S_VY], s[S_R], s[S_VX]
    f = project(ref, x, y, s[S_IDX], int(cfg[C_WINDOW]))
    s[S_IDX] = f
    jp, ap = ref_index(ref, f)
    xp = lerp(ref, jp, ap, R_X)
    yp = lerp(ref, jp, ap, R_Y)
    psip = lerp(ref, jp, ap, R_PSI)
    sp, cp = math.sin(psip), math.cos(psip)
    e_lat = -sp * (xp - x) + cp * (yp - y)
    if mi[M_TIMING] == TIMING_TIME:
        base = s[S_K] * cfg[C_DTCTRL] / dt_ref
    else:
        base = f
    jb, ab = ref_index(ref, base)
    psid = lerp(ref, jb, ab, R_PSI)
    vd = lerp(ref, jb, ab, R_V)
    psid_dot = lerp(ref, jb, ab, R_PSID)
    e_psi = wrap_angle(psid - psi)
    e_v = vd - vx
    rel = psi - psip
    o = obs[i]
    o[L.O_HEADING_ERROR] = e_psi
    o[L.O_HEADING_ERROR_RATE] = psid_dot - r
    o[L.O_SPEED_ERROR] = e_v
    o[L.O_LATERAL_ERROR] = e_lat
    o[L.O_LATERAL_ERROR_RATE] = -vx * math.sin(rel) - vy * math.cos(rel)
    o[L.O_YAW_RATE] = r
    o[L.O_LATERAL_VELOCITY] = vy
    o[L.O_SPEED] = vx
    o[L.O_STEER_ANGLE] = s[S_DELTA]
    o[L.O_STEER_RATE] = s[S_DRATE]
    o[L.O_REF_YAW_RATE] = psid_dot
    o[L.O_REF_YAW_ACCEL] = lerp(ref, jb, ab, R_PSIDD)
    o[L.O_REF_SPEED] = vd
    o[L.O_REF_ACCEL] = lerp(ref, jb, ab, R_VD)
    for j in range(N_PREVIEW):
        o[L.O_PREVIEW + j] = ref_interp(ref, base + cfg[C_PREVIEW + j] / dt_ref, R_KAPPA)
    for j in range(o.shape[0]):
        v = o[j]
        if v != v:  # NaN never leaves the env: the step is flagged terminated instead
            v = 0.0
        o[j] = min(max(v, cfg[C_LO + j]), cfg[C_HI + j])
    n = out[i]
    n[L.I_T] = s[S_K] * cfg[C_DTCTRL]
    n[L.I_X] = x
    n[L.I_Y] = y
    n[L.I_HEADING] = wrap_angle(psi)
    n[L.I_SPEED] = vx
    n[L.I_YAW_RATE] = r
    n[L.I_STEER_ANGLE] = s[S_DELTA]
    n[L.I_HEADING_ERROR] = e_psi
    n[L.I_SPEED_ERROR] = e_v
    n[L.I_LATERAL_ERROR] = e_lat
    n[L.I_X_REF] = lerp(ref, jb, ab, R_X)
    n[L.I_Y_REF] = lerp(ref, jb, ab, R_Y)
    n[L.I_HEADING_REF] = wrap_angle(psid)
    n[L.I_SPEED_REF] = vd
    n[L.I_U_STEER] = s[S_US]
    n[L.I_U_DRIVE] = s[S_UD]
    n[L.I_SCENARIO] = mi[M_SCEN]
    return e_lat


# ---------------------------------------------------------------------------------------------
# One control step for one vehicle
# ---------------------------------------------------------------------------------------------
@_jit
def advance_one(s, p, cfg, a0, a1):  # type: ignore[no-untyped-def]
    """Apply the normalized action (a0, a1) in [-1, 1] for one control period."""
    mode = int(cfg[C_MODE])
    tyre = int(cfg[C_TYRE])
    nsub = int(cfg[C_NSUB])
    dt = cfg[C_DTSIM]
    us, ud = action_to_inputs(mode, p, a0, a1, s[S_DELTA], s[S_DRATE], s[S_VX])
    s[S_US] = us
    s[S_UD] = ud
    if mode == MODE_IDEAL:  # us: road-wheel angle, ud: acceleration, applied at once
        s[S_DRATE] = (us - s[S_DELTA]) / cfg[C_DTCTRL]
        s[S_DELTA] = us
        # the ideal drive tops out where the drive motor does (its no-load speed, Vmax / kb)
        v_top = p[P_DV] / p[P_DKB] * p[P_RW] / p[P_DN]
        for _ in range(nsub):
            vx0 = s[S_VX]
            vx1 = min(max(vx0 + ud * dt, -v_top), v_top)
            body_rk4(p, tyre, dt, s, us, us, vx0, vx1)
            s[S_VX] = vx1
        s[S_DW] = s[S_VX] * p[P_DN] / p[P_RW]
        return
    inv_ns = 1.0 / p[P_SN]
    v_per_w = p[P_RW] / p[P_DN]
    for _ in range(nsub):
        delta0 = s[S_STH] * inv_ns
        vx0 = s[S_VX]
        steering_motor_substep(p, s, us, dt)
        drive_motor_substep(p, s, ud, dt)
        delta1 = s[S_STH] * inv_ns
        vx1 = s[S_DW] * v_per_w
        body_rk4(p, tyre, dt, s, delta0, delta1, vx0, vx1)
        s[S_VX] = vx1
    s[S_DELTA] = s[S_STH] * inv_ns
    s[S_DRATE] = s[S_SW] * inv_ns


def _step_impl(state, params, bank, meta, cfg, action, skip, obs, out, flags):  # type: ignore[no-untyped-def]
    """Step every vehicle i with ``skip[i] == False``; fill obs, out (info fields, reward terms,
    reward) and flags.

    Returns -1, or the first row whose action is not finite, in which case nothing is stepped.
    ``flags[i, 0]``: terminated (a non-finite state, beyond its corridor, or a loss of control:
    heading error or body slip angle beyond its limit), ``flags[i, 1]``: truncated (horizon
    reached). A terminated step earns no alive bonus. Finite actions are clipped to [-1, 1].
    """
    n = state.shape[0]
    for i in range(n):
        if not (math.isfinite(action[i, 0]) and math.isfinite(action[i, 1])):
            return i
    w0 = C_W0
    r0 = OUT_REWARD0
    for i in prange(n):
        if skip[i]:
            continue
        s = state[i]
        a0 = min(max(action[i, 0], -1.0), 1.0)
        a1 = min(max(action[i, 1], -1.0), 1.0)
        advance_one(s, params[i], cfg, a0, a1)
        s[S_K] += 1.0
        e_lat = observe_one(i, s, bank, meta, cfg, obs, out)
        finite = True
        for j in range(N_STATE):
            if not math.isfinite(s[j]):
                finite = False
        o = obs[i]
        da0 = a0 - s[S_A0]
        da1 = a1 - s[S_A1]
        s[S_A0] = a0
        s[S_A1] = a1
        rw = out[i]
        vx = s[S_VX]
        lost = abs(rw[L.I_HEADING_ERROR]) > cfg[C_MAX_HEADING] or (
            vx > SLIP_MIN_SPEED and abs(s[S_VY]) > cfg[C_SLIP_TAN] * vx)  # |atan(vy / vx)| > limit
        terminated = (not finite) or abs(e_lat) > meta[i, M_CORRIDOR] or lost
        if finite:
            # each term in [-w, 0] (see layout.REWARD_TERMS); float64 from the float32 observation
            q_lat = min(abs(e_lat) / REWARD_LATERAL_SCALE, 1.0)
            q_psi = float(o[L.O_HEADING_ERROR]) / REWARD_HEADING_SCALE
            q_v = min(abs(float(o[L.O_SPEED_ERROR])) / REWARD_SPEED_SCALE, 1.0)
            rw[r0 + W_LAT] = -cfg[w0 + W_LAT] * q_lat * q_lat
            rw[r0 + W_HEAD] = -cfg[w0 + W_HEAD] * min(q_psi * q_psi, 1.0)
            rw[r0 + W_SPEED] = -cfg[w0 + W_SPEED] * q_v * q_v
            rw[r0 + W_EFFORT] = -cfg[w0 + W_EFFORT] * 0.5 * (a0 * a0 + a1 * a1)
            rw[r0 + W_RATE] = -cfg[w0 + W_RATE] * 0.25 * (abs(da0) + abs(da1))  # total variation of a
            rw[r0 + W_ALIVE] = 0.0 if terminated else cfg[w0 + W_ALIVE]
        else:
            for j in range(r0, r0 + N_REWARD):
                rw[j] = 0.0
        total = 0.0
        for j in range(r0, r0 + N_REWARD):
            total += rw[j]
        rw[OUT_REWARD] = total
        flags[i, 0] = terminated
        flags[i, 1] = s[S_K] >= cfg[C_HSTEPS]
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
        s = state[i]
        p = params[i]
        mi = meta[i]
        off = int(mi[M_OFF])
        psi0 = bank[off, R_PSI]
        lat = noise[0] * (2.0 * unit[k, 0] - 1.0) if fixed[0] != fixed[0] else fixed[0]
        head = noise[1] * (2.0 * unit[k, 1] - 1.0) if fixed[1] != fixed[1] else fixed[1]
        v = bank[off, R_V] + noise[2] * (2.0 * unit[k, 2] - 1.0) if fixed[2] != fixed[2] else fixed[2]
        v = max(v, 0.0)
        for j in range(N_STATE):
            s[j] = 0.0
        s[S_X] = bank[off, R_X] - lat * math.sin(psi0)
        s[S_Y] = bank[off, R_Y] + lat * math.cos(psi0)
        s[S_PSI] = mi[M_PSI0] + head
        s[S_VX] = v
        w, i_d, u_d, a1 = steady_drive(p, mode, v)
        s[S_DW] = w
        s[S_DI] = i_d
        s[S_UD] = u_d
        s[S_A1] = a1  # the previous action is the steady one, so the first control-rate term is fair
        observe_one(i, s, bank, meta, cfg, obs, out)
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
    # pose by integrating the curvature (midpoint heading), time by integrating 1/v
    kk = out.shape[0]
    x = 0.0
    y = 0.0
    psi = 0.0
    t = 0.0
    row = 0
    for j in range(n - 1):
        dpsi = 0.5 * (kap[j] + kap[j + 1]) * R.DS_FINE
        pm = psi + 0.5 * dpsi
        x1 = x + R.DS_FINE * math.cos(pm)
        y1 = y + R.DS_FINE * math.sin(pm)
        psi1 = psi + dpsi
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


def _renamed(f, name):  # type: ignore[no-untyped-def]
    """A copy of function ``f`` under another name: numba caches by qualified name, and the
    serial and parallel compilations of one source must not share a cache entry."""
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__ = name
    return g


step_serial = njit(cache=True, nogil=True)(_step_impl)
step_parallel = njit(cache=True, nogil=True, parallel=True)(_renamed(_step_impl, "_step_impl_parallel"))
init_rows = njit(cache=True, nogil=True)(_init_impl)

__all__ = [
    "body_derivatives", "init_rows", "project",
    "step_parallel", "step_serial", "wrap_angle",
]
