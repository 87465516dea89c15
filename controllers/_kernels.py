"""Compiled, batched control laws (one row per env; one gain row per env or one for all).

Each law produces a steering-angle demand [rad] and a drive-force demand [N] from the
observation only; :func:`demands_to_action` maps them to the env's action for its mode, using the
env's own servo and current-loop implementation in voltage mode.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from agv_env import actuators as _actuators
from agv_env import layout as L
from agv_env.actuators import demands_to_action as _to_action
from agv_env.actuators import force_limit, resistance_force
from agv_env.jitcache import KERNEL_SOURCES, clear_stale

_jit = njit(cache=True, nogil=True)

# the laws call agv_env's actuator kernels and read its layout: numba's cache would not see them change
_AGV = Path(_actuators.__file__).parent
clear_stale(Path(__file__).parent, [Path(__file__), *(_AGV / name for name in KERNEL_SOURCES)])

# observation columns used here
O_HE, O_HER, O_SE = L.O_HEADING_ERROR, L.O_HEADING_ERROR_RATE, L.O_SPEED_ERROR
O_LAT, O_LATR, O_R, O_VY = L.O_LATERAL_ERROR, L.O_LATERAL_ERROR_RATE, L.O_YAW_RATE, L.O_LATERAL_VELOCITY
O_V, O_DELTA, O_DRATE = L.O_SPEED, L.O_STEER_ANGLE, L.O_STEER_RATE
O_PSIDD, O_AREF = L.O_REF_YAW_ACCEL, L.O_REF_ACCEL
V_MIN_MODEL = 1.0  # speed floor in the model terms of the equivalent control [m/s]

# gain columns, named once: the controllers' GAIN_NAMES are built from these lists
STSMC_GAINS = ("C1", "C2", "K1", "K2")
PID_GAINS = ("Kp", "Ki", "Kd")  # per channel; heading channel first, then speed
FOPID_GAINS = ("Kp", "Ki", "Kd", "lam", "mu")  # per channel; heading channel first, then speed
G_C1, G_C2, G_K1, G_K2 = (STSMC_GAINS.index(n) for n in STSMC_GAINS)
G_KP, G_KI, G_KD, G_LAM, G_MU = (FOPID_GAINS.index(n) for n in FOPID_GAINS)  # PID shares Kp, Ki, Kd
N_PID, N_FOPID = len(PID_GAINS), len(FOPID_GAINS)  # columns per channel


@_jit
def demands_to_action(mode, m, o, delta_cmd, force_cmd, out):  # type: ignore[no-untyped-def]
    """Write the normalized action for (steering angle, drive force) demands into ``out``,
    through agv_env's actuator model (the env's own servo and current loops in voltage mode)."""
    _to_action(mode, m, delta_cmd, force_cmd, o[O_DELTA], o[O_DRATE], o[O_V], out)


@_jit
def guided_heading_error(o, k_lat):  # type: ignore[no-untyped-def]
    """Heading error and its rate with lateral guidance: e = e_psi + atan(k_lat e_lat / v).

    Steering the heading error to zero then also brings the lateral error down at about
    ``k_lat`` [1/s]; k_lat = 0 is the thesis's heading-only loop.
    """
    if k_lat == 0.0:
        return o[O_HE], o[O_HER]
    v = max(o[O_V], V_MIN_MODEL)
    q = k_lat * o[O_LAT] / v
    return o[O_HE] + math.atan(q), o[O_HER] + k_lat * o[O_LATR] / v / (1.0 + q * q)


@_jit
def super_twisting(s, z, k1, k2, h, implicit):  # type: ignore[no-untyped-def]
    """One step of the super-twisting law in the thesis's sign convention (eq. 3.82).

    Returns (v, z_next): the wanted ds/dt, v = K1 sqrt|s| sgn(s) + z with z' = K2 sgn(s), and
    the integral's next value. Stabilizing gains are negative. ``implicit``: the implicit
    (backward Euler) discretization of Brogliato, Polyakov and Efimov (2020), which settles
    exactly on s = 0 inside the band |s + h z| <= h^2 |K2| instead of chattering around it;
    it needs K1 <= 0 < -K2 and falls back to the explicit one otherwise.
    """
    if implicit and k1 <= 0.0 and k2 < 0.0:
        a1, a2 = -k1, -k2
        w = s + h * z
        if abs(w) <= h * h * a2:
            sig = w / (h * h * a2)
            root = 0.0
        else:
            sig = 1.0 if w > 0.0 else -1.0
            root = 0.5 * (-h * a1 + math.sqrt(h * h * a1 * a1 + 4.0 * (abs(w) - h * h * a2)))
        z_next = z - h * a2 * sig
        return -a1 * root * sig + z_next, z_next
    sig = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    return k1 * math.sqrt(abs(s)) * sig + z, z + h * k2 * sig


@_jit
def stsmc_step(obs, gains, m, mode, dt, k_lat, implicit, mem, reset, act, dem):  # type: ignore[no-untyped-def]
    """STSMC (thesis 3.48-3.86) per env; ``mem[i]`` = (z_heading, z_speed, integral of e_v).

    Heading: s1 = C1 e + e' (eq. 3.48); s1' = f1 - b1 delta with the body model
    (b1 = 2 C_af lf / Iz), delta = delta_eq - v1 / b1.
    Speed: the same PD surface on the integral of the speed error, s2 = C2 int(e_v) + e_v, so that
    the force demand has relative degree one; s2' = f2 - F/m, F = F_eq - m v2.
    Anti-windup: an integral is held while its demand is saturated in the direction it pushes.
    """
    iz, lf, lr = m[L.P_IZ], m[L.P_LF], m[L.P_LR]
    cf2, cr2, mass = 2.0 * m[L.P_CF], 2.0 * m[L.P_CR], m[L.P_M]
    b1 = cf2 * lf / iz
    dmax = m[L.P_DMAX]
    fmax = force_limit(m, mode)
    multi = gains.shape[0] > 1
    for i in range(obs.shape[0]):
        g = gains[i] if multi else gains[0]
        c1, c2, k1, k2 = g[G_C1], g[G_C2], g[G_K1], g[G_K2]
        mi = mem[i]
        if reset[i]:
            mi[0] = 0.0
            mi[1] = 0.0
            mi[2] = 0.0
        o = obs[i]
        e, e_dot = guided_heading_error(o, k_lat)
        vy, r, vx = o[O_VY], o[O_R], o[O_V]
        vxe = max(vx, V_MIN_MODEL)
        # heading channel
        s1 = c1 * e + e_dot
        yaw_acc_free = (-cf2 * lf * (vy + lf * r) + cr2 * lr * (vy - lr * r)) / (iz * vxe)  # r' at delta = 0
        delta_eq = (c1 * e_dot + o[O_PSIDD] - yaw_acc_free) / b1
        v1, z1 = super_twisting(s1, mi[0], k1, k2, dt, implicit)
        delta = delta_eq - v1 / b1
        # speed channel
        ev = o[O_SE]
        s2 = c2 * mi[2] + ev
        force_eq = mass * (c2 * ev + o[O_AREF])
        if mode != L.MODE_IDEAL:  # the ideal plant applies the acceleration with no resistance
            force_eq += resistance_force(m[L.P_M], m[L.P_CRR], m[L.P_KAERO], vx)
        v2, z2 = super_twisting(s2, mi[1], k1, k2, dt, implicit)
        force = force_eq - mass * v2
        # saturation and anti-windup (a larger z lowers the demand: b > 0)
        delta_c = min(max(delta, -dmax), dmax)
        force_c = min(max(force, -fmax), fmax)
        if not ((delta > dmax and z1 < mi[0]) or (delta < -dmax and z1 > mi[0])):
            mi[0] = z1
        if not ((force > fmax and z2 < mi[1]) or (force < -fmax and z2 > mi[1])):
            mi[1] = z2
        if not ((force > fmax and ev > 0.0) or (force < -fmax and ev < 0.0)):
            mi[2] += ev * dt
        dem[i, 0] = delta_c
        dem[i, 1] = force_c
        demands_to_action(mode, m, o, delta_c, force_c, act[i])


@_jit
def sos_step(sos, state, x):  # type: ignore[no-untyped-def]
    """Advance a cascade of second-order sections (transposed direct form II) by one sample."""
    y = x
    for k in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[k, 0], sos[k, 1], sos[k, 2], sos[k, 4], sos[k, 5]
        out = b0 * y + state[k, 0]
        state[k, 0] = b1 * y - a1 * out + state[k, 1]
        state[k, 1] = b2 * y - a2 * out
        y = out
    return y


@_jit
def fopid_step(obs, gains, sos_int, sos_der, gl_w, m, mode, dt, k_lat, use_gl,  # type: ignore[no-untyped-def]
               integ, prev, st_int, st_der, hist, hpos, reset, act, dem):
    """FOPID (thesis 3.90-3.91) per env and channel, gains (Kp, Ki, Kd, lam, mu) per channel
    (row layout: heading channel then speed channel): u = Kp e + Ki s^(1-lam) [int e] +
    Kd s^(mu-1) [(e_k - e_k-1) / dt]. The integral is a true integrator (no steady error); the
    fractional remainders are the discretized Oustaloup sections of the row and channel (or
    Grünwald-Letnikov weights for D^mu with ``use_gl``). Channel 0 maps the heading error to the
    steering angle [rad], channel 1 the speed error to an acceleration [m/s^2].
    """
    multi = gains.shape[0] > 1
    dmax = m[L.P_DMAX]
    amax = force_limit(m, mode) / m[L.P_M]
    n_hist = hist.shape[2]
    for i in range(obs.shape[0]):
        row = i if multi else 0
        o = obs[i]
        pos = 0 if reset[i] else (hpos[i] + 1) % n_hist
        e_head = guided_heading_error(o, k_lat)[0]
        for c in range(2):
            g = N_FOPID * c
            e = e_head if c == 0 else o[O_SE]
            if reset[i]:  # the derivative starts at rest on the first error: no kick
                integ[i, c] = 0.0
                prev[i, c] = e
                st_int[i, c, :, :] = 0.0
                st_der[i, c, :, :] = 0.0
                hist[i, c, :] = e
            i_frac = sos_step(sos_int[row, c], st_int[i, c], integ[i, c])
            if use_gl:
                hist[i, c, pos] = e
                acc = 0.0
                for j in range(n_hist):
                    acc += gl_w[row, c, j] * hist[i, c, (pos - j) % n_hist]
                d_frac = acc / dt ** gains[row, g + G_MU]
            else:
                d_frac = sos_step(sos_der[row, c], st_der[i, c], (e - prev[i, c]) / dt)
            prev[i, c] = e
            u = gains[row, g + G_KP] * e + gains[row, g + G_KI] * i_frac + gains[row, g + G_KD] * d_frac
            lim = dmax if c == 0 else amax
            uc = min(max(u, -lim), lim)
            if not ((u > lim and e > 0.0) or (u < -lim and e < 0.0)):
                integ[i, c] += e * dt
            dem[i, c] = uc
        hpos[i] = pos
        dem[i, 1] *= m[L.P_M]
        demands_to_action(mode, m, o, dem[i, 0], dem[i, 1], act[i])


@_jit
def pid_step(obs, gains, m, mode, dt, k_lat, mem, reset, act, dem):  # type: ignore[no-untyped-def]
    """Integer-order PID per env and channel, gains (Kp, Ki, Kd) per channel (heading, then
    speed): u = Kp e + Ki int e + Kd (e_k - e_{k-1}) / dt; ``mem[i]`` = (int e_heading,
    int e_speed, previous e_heading, previous e_speed). Same channels and anti-windup as FOPID."""
    multi = gains.shape[0] > 1
    dmax = m[L.P_DMAX]
    amax = force_limit(m, mode) / m[L.P_M]
    for i in range(obs.shape[0]):
        g = gains[i] if multi else gains[0]
        o = obs[i]
        e_head = guided_heading_error(o, k_lat)[0]
        for c in range(2):
            e = e_head if c == 0 else o[O_SE]
            if reset[i]:
                mem[i, c] = 0.0
                mem[i, 2 + c] = e
            j = N_PID * c
            u = g[j + G_KP] * e + g[j + G_KI] * mem[i, c] + g[j + G_KD] * (e - mem[i, 2 + c]) / dt
            mem[i, 2 + c] = e
            lim = dmax if c == 0 else amax
            uc = min(max(u, -lim), lim)
            if not ((u > lim and e > 0.0) or (u < -lim and e < 0.0)):
                mem[i, c] += e * dt
            dem[i, c] = uc
        dem[i, 1] *= m[L.P_M]
        demands_to_action(mode, m, o, dem[i, 0], dem[i, 1], act[i])


# ---------------------------------------------------------------------------------------------
# Path-tracking baselines: pure pursuit, Stanley, LQR (docs/controllers.md#baselines). Their
# steering laws read the path ahead from the observation's curvature preview; the drive channel
# of all three is the shared speed PI.
# ---------------------------------------------------------------------------------------------
O_KAPPA0, O_REFV, O_REFR = L.O_PREVIEW, L.O_REF_SPEED, L.O_REF_YAW_RATE
PATH_DS = 0.1  # arc-length step of the path reconstruction [m]
SPEED_GAINS = ("Kp_speed", "Ki_speed")  # the shared speed PI: acceleration [m/s^2] per m/s, per m
PURE_PURSUIT_GAINS = ("k_ld", "l_min", *SPEED_GAINS)  # look-ahead l_d = k_ld v + l_min [s, m]
STANLEY_GAINS = ("k", "k_soft", "k_yaw", *SPEED_GAINS)  # cross-track gain [1/s], softening [m/s], yaw damping [s]
LQR_GAINS = ("q_e1", "q_e1_rate", "q_e2", "q_e2_rate", "r_delta", *SPEED_GAINS)


@_jit
def speed_pi(o, kp, ki, integ, dt, reset, amax):  # type: ignore[no-untyped-def]
    """The shared speed loop: acceleration demand a = a_ref + Kp e_v + Ki int e_v, clipped to
    +-amax, the integral held while the demand is saturated in the direction it pushes. Returns
    (a, the integral's next value)."""
    e = o[O_SE]
    if reset:
        integ = 0.0
    a = o[O_AREF] + kp * e + ki * integ
    ac = min(max(a, -amax), amax)
    if not ((a > amax and e > 0.0) or (a < -amax and e < 0.0)):
        integ += e * dt
    return ac, integ


@_jit
def preview_kappa(o, times, s, v_ref):  # type: ignore[no-untyped-def]
    """Path curvature at arc length ``s`` ahead of the projection point, from the observation's
    curvature preview at ``times`` [s] (arc length v_ref * t), linear between them and held
    beyond the last one."""
    n = times.shape[0]
    sv = max(v_ref, 0.1)
    t = s / sv
    if t <= times[0]:
        return o[O_KAPPA0]
    for j in range(1, n):
        if t <= times[j]:
            w = (t - times[j - 1]) / (times[j] - times[j - 1])
            return (1.0 - w) * o[O_KAPPA0 + j - 1] + w * o[O_KAPPA0 + j]
    return o[O_KAPPA0 + n - 1]


@_jit
def to_vehicle(o, px, py):  # type: ignore[no-untyped-def]
    """A point of the path frame (origin: the vehicle's projection on the path, x along the path)
    in the vehicle frame (origin: the centre of gravity, x forward). The vehicle sits at
    (0, -e_lat) of the path frame with heading -e_psi."""
    c, s = math.cos(o[O_HE]), math.sin(o[O_HE])
    dx, dy = px, py + o[O_LAT]
    return c * dx - s * dy, s * dx + c * dy


@_jit
def pure_pursuit_angle(o, times, wheelbase, lr, k_ld, l_min, max_s):  # type: ignore[no-untyped-def]
    """Pure pursuit (Coulter 1992) from the rear axle: the path point at distance
    l_d = k_ld v + l_min from it, at angle alpha to the vehicle's axis, asks for the arc of
    curvature 2 sin(alpha) / l_d, i.e. delta = atan(2 L sin(alpha) / l_d). Returns (delta, l_d)."""
    v = max(o[O_V], 0.0)
    ld = k_ld * v + l_min
    v_ref = o[O_REFV]
    theta, px, py, s = 0.0, 0.0, 0.0, 0.0
    xv, yv = to_vehicle(o, px, py)
    while s < max_s:  # walk the path until the point is l_d from the rear axle
        if (xv + lr) ** 2 + yv * yv >= ld * ld and xv + lr > 0.0:
            break
        kappa = preview_kappa(o, times, s + 0.5 * PATH_DS, v_ref)
        mid = theta + 0.5 * PATH_DS * kappa
        px += PATH_DS * math.cos(mid)
        py += PATH_DS * math.sin(mid)
        theta += PATH_DS * kappa
        s += PATH_DS
        xv, yv = to_vehicle(o, px, py)
    alpha = math.atan2(yv, xv + lr)
    dist = math.sqrt((xv + lr) ** 2 + yv * yv)
    return math.atan(2.0 * wheelbase * math.sin(alpha) / max(dist, 1e-6)), ld


@_jit
def stanley_angle(o, lf, k, k_soft, k_yaw):  # type: ignore[no-untyped-def]
    """Stanley (Hoffmann, Tomlin, Montemerlo and Thrun 2007): delta = e_psi +
    atan(k e_fa / (k_soft + v)) + k_yaw (psi_d' - r), e_fa the cross-track error of the front
    axle, e_lat + lf sin(e_psi) (exact on a straight path), and the last term their yaw-rate
    damping."""
    e_fa = o[O_LAT] + lf * math.sin(o[O_HE])
    v = max(o[O_V], 0.0)
    return o[O_HE] + math.atan(k * e_fa / (k_soft + v)) + k_yaw * o[O_HER]


@_jit
def schedule_at(grid, v):  # type: ignore[no-untyped-def]
    """(j, w) with v between ``grid[j]`` and ``grid[j + 1]`` at weight w (held beyond the ends):
    the interpolation of :func:`schedule`, found once for every table on the same grid."""
    n = grid.shape[0]
    if v <= grid[0]:
        return 0, 0.0
    if v >= grid[n - 1]:
        return n - 2, 1.0
    j = 0
    while grid[j + 1] < v:
        j += 1
    return j, (v - grid[j]) / (grid[j + 1] - grid[j])


@_jit
def schedule(grid, table, row, v):  # type: ignore[no-untyped-def]
    """Linear interpolation of ``table[row]`` (nodes x values) at speed v over ``grid`` (held
    beyond its ends); exact at the nodes."""
    j, w = schedule_at(grid, v)
    return (1.0 - w) * table[row, j] + w * table[row, j + 1]


@_jit
def tracking_step(kind, obs, gains, m, mode, dt, times, grid, k_table, ff_table,  # type: ignore[no-untyped-def]
                  integ, reset, act, dem):
    """One step of pure pursuit (``kind`` 0), Stanley (1) or LQR (2) per env: the steering angle
    of the law, then :func:`apply_steering` (the speed PI's force and the action of the env's
    mode). ``integ[i]`` is env i's speed integral; LQR's gains and feedforward per unit
    curvature are ``k_table`` (rows, 4, nodes) and ``ff_table`` (rows, nodes) on the speed ``grid``."""
    multi = gains.shape[0] > 1
    lf, lr = m[L.P_LF], m[L.P_LR]
    delta = np.empty(obs.shape[0])
    for i in range(obs.shape[0]):
        row = i if multi else 0
        g = gains[row]
        o = obs[i]
        if kind == 0:
            delta[i] = pure_pursuit_angle(o, times, lf + lr, lr, g[0], g[1], 200.0)[0]
        elif kind == 1:
            delta[i] = stanley_angle(o, lf, g[0], g[1], g[2])
        else:
            v = max(o[O_V], 1.0)
            x0, x1, x2, x3 = -o[O_LAT], -o[O_LATR], -o[O_HE], -o[O_HER]  # Rajamani's e1, e1', e2, e2'
            j, a = schedule_at(grid, v)
            k = (1.0 - a) * k_table[row, :, j] + a * k_table[row, :, j + 1]
            ff = (1.0 - a) * ff_table[row, j] + a * ff_table[row, j + 1]
            delta[i] = -(k[0] * x0 + k[1] * x1 + k[2] * x2 + k[3] * x3) + ff * o[O_KAPPA0]
    apply_steering(obs, delta, gains, m, mode, dt, integ, reset, act, dem)


MPC_GAINS = ("q_e1", "q_e1_rate", "q_e2", "q_e2_rate", "r_delta", "r_rate", *SPEED_GAINS)


@_jit
def apply_steering(obs, delta, gains, m, mode, dt, integ, reset, act, dem):  # type: ignore[no-untyped-def]
    """Steering angles ``delta`` decided elsewhere (the MPC's QP), the shared speed PI's force
    (its gains the last two columns of ``gains``), and the action of the env's mode."""
    multi = gains.shape[0] > 1
    dmax = m[L.P_DMAX]
    amax = force_limit(m, mode) / m[L.P_M]
    for i in range(obs.shape[0]):
        g = gains[i] if multi else gains[0]
        o = obs[i]
        s_gain = g.shape[0] - 2
        a, integ[i] = speed_pi(o, g[s_gain], g[s_gain + 1], integ[i], dt, reset[i], amax)
        dem[i, 0] = min(max(delta[i], -dmax), dmax)
        dem[i, 1] = a * m[L.P_M]
        demands_to_action(mode, m, o, dem[i, 0], dem[i, 1], act[i])


@_jit
def condense_ltv(ad, bd, ed, q, p_end, r, r_rate, block, x0, w, d_last):  # type: ignore[no-untyped-def]
    """The condensed QP of a time-varying horizon (MPC along a changing reference speed):
    x_{k+1} = ad[k] x_k + bd[k] u_k + ed[k] w_k, u held over blocks of ``block`` steps, cost
    sum_{k<N} x_k' diag(q) x_k + x_N' p_end x_N + r sum u_k^2 + r_rate sum (U_j - U_{j-1})^2 with
    U_{-1} = ``d_last``. Returns (H, f) of 0.5 U'HU + f'U."""
    steps = ad.shape[0]
    nb = (steps + block - 1) // block
    h = np.zeros((nb, nb))
    f = np.zeros(nb)
    g = np.zeros((4, nb))  # x_k = c + g U
    c = x0.copy()
    wq = np.zeros((4, 4))
    for k in range(steps):
        j = k // block
        c_new = ad[k] @ c + ed[k] * w[k]
        g_new = ad[k] @ g
        for a in range(4):
            g_new[a, j] += bd[k, a]
        c, g = c_new, g_new
        if k == steps - 1:
            wq[:, :] = p_end
        else:
            wq[:, :] = 0.0
            for a in range(4):
                wq[a, a] = q[a]
        gw = g.T @ wq
        h += 2.0 * (gw @ g)
        f += 2.0 * (gw @ c)
        h[j, j] += 2.0 * r
    for j in range(nb):  # the rate term: (U_0 - d_last)^2 + sum (U_j - U_{j-1})^2
        h[j, j] += 2.0 * r_rate * (2.0 if j < nb - 1 else 1.0)
        if j > 0:
            h[j, j - 1] -= 2.0 * r_rate
            h[j - 1, j] -= 2.0 * r_rate
    f[0] -= 2.0 * r_rate * d_last
    return 0.5 * (h + h.T), f
