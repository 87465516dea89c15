"""The actuator chain, once: DC motors with a current-limiting driver, the steering servo and the
drive current loop, and the map between normalized actions and physical inputs (forward:
:func:`action_to_inputs`; inverse: :func:`demands_to_action`; the steady drive state behind the
initial state: :func:`steady_drive`).

The env kernel, the core's initial state and the scripted controllers all call these functions
(compiled by numba; with ``NUMBA_DISABLE_JIT=1`` they run as plain Python).

Motor model (thesis eqs. 3.41-3.44): ``L i' = u - R i - kb w``, ``J w' = kb i - b w - T_load``,
the rotor angle ``theta' = w``. The driver limits the current to +-Imax *inside* the integration:
while the unconstrained current would leave the limit, the motor is current-driven
(``i = +-Imax``, ``J w' = +-kb Imax - b w - T_load``, the driver applying ``R i + kb w`` volts),
until the back-EMF takes away the voltage margin (``u - R i - kb w`` changes sign). Each phase is
solved in closed form and the switches are located exactly (the first extremum of the current in
closed form, the crossing by safeguarded Newton), so the limit holds at any step size.
"""

from __future__ import annotations

import math

from numba import njit

from agv_env import layout as L
from agv_env import vecmath as VM
from agv_env.params import GRAVITY

_jit = njit(cache=True, nogil=True, error_model="numpy")
_inline = njit(inline="always", cache=True, nogil=True, error_model="numpy")

_LIMIT_TOL = 1e-12  # relative: a current this close to the limit counts as at the limit
_MAX_PHASES = 64  # phase switches handled within one physics step (a handful in practice)

V_ROLL = 0.1  # speed scale that smooths the sign of rolling resistance near standstill [m/s]

__all__ = [
    "action_to_inputs",
    "demands_to_action",
    "drive_current_voltage",
    "force_limit",
    "held_phase",
    "motor_step",
    "resistance_force",
    "steady_drive",
    "steer_servo_voltage",
    "zoh_settled_inside",
    "zoh_stays_inside",
]


# ---------------------------------------------------------------------------------------------
# Motor with a current-limiting driver
# ---------------------------------------------------------------------------------------------
@_jit
def _angle(a11, a21, det, w_ss, y0, y1, e0, e1, tau):  # type: ignore[no-untyped-def]
    """Rotor angle increment over tau of the voltage-driven motor whose deviation went from
    (y0, y1) to (e0, e1): int w = w_ss tau + [A^-1 (y(tau) - y0)]_1."""
    return w_ss * tau + (-a21 * (e0 - y0) + a11 * (e1 - y1)) / det


@_jit
def _cg(s, d2, q, tau):  # type: ignore[no-untyped-def]
    """c and g of e^{A tau} = e^{s tau} (c(tau) I + g(tau) (A - s I)) (Cayley-Hamilton), folded
    with e^{s tau}, for real or complex modes."""
    if d2 > 0.0:  # e^{s t} cosh(q t) and e^{s t} sinh(q t) / q from the two modal exps
        ep = math.exp((s + q) * tau)
        em = math.exp((s - q) * tau)
        return 0.5 * (ep + em), 0.5 * (ep - em) / q
    if d2 < 0.0:
        es = math.exp(s * tau)
        return es * math.cos(q * tau), es * math.sin(q * tau) / q
    c = math.exp(s * tau)
    return c, c * tau


@_jit
def _apply(c, g, m11, a12, a21, y0, y1):  # type: ignore[no-untyped-def]
    """e^{A tau} y from c and g of :func:`_cg`."""
    return c * y0 + g * (m11 * y0 + a12 * y1), c * y1 + g * (a21 * y0 - m11 * y1)


@_jit
def _free(s, m11, d2, q, a12, a21, y0, y1, tau):  # type: ignore[no-untyped-def]
    """e^{A tau} y for the 2x2 motor matrix A."""
    c, g = _cg(s, d2, q, tau)
    return _apply(c, g, m11, a12, a21, y0, y1)


@_jit
def _first_extremum(m11, d2, q, a11, a12, a21, a22, y0, y1, after):  # type: ignore[no-untyped-def]
    """Smallest tau > ``after`` where the current deviation e^{A tau} y has zero slope (inf if none).

    The slope is [A e^{A tau} y]_0 = e^{s tau} (c P + g Q) with P = (A y)_0, Q = ((A - sI) A y)_0,
    so its zeros come in closed form: one (tanh or linear in tau) for real modes, every pi/q for
    complex ones.
    """
    ay0 = a11 * y0 + a12 * y1
    ay1 = a21 * y0 + a22 * y1
    p = ay0
    qq = m11 * ay0 + a12 * ay1
    tiny = 1e-300
    if d2 > 0.0:
        if abs(qq) < tiny:
            return math.inf
        z = -p * q / qq
        if z <= 0.0 or z >= 1.0:
            return math.inf
        t = math.atanh(z) / q
    elif d2 < 0.0:
        t = 0.5 * math.pi / q if abs(qq) < tiny else math.atan(-p * q / qq) / q
        period = math.pi / q
        while t <= after:
            t += period
    else:
        if abs(qq) < tiny:
            return math.inf
        t = -p / qq
    return t if t > after else math.inf


@_jit
def _crossing(s, m11, d2, q, a11, a12, a21, a22, y0, y1, i_ss, lim, hi, i_hi, tol):  # type: ignore[no-untyped-def]
    """The tau in (0, hi] where i_ss + [e^{A tau} y]_0 = lim, given one sign change on [0, hi]
    and the current ``i_hi`` at ``hi``: Halley's method (exact slope and curvature) inside a
    shrinking bracket. Returns tau and e^{A tau} y there."""
    lo = 0.0
    up = lim > 0.0
    # the first Halley step from tau = 0, where e^{A tau} y = y costs no exponential
    f = i_ss + y0 - lim
    d1 = a11 * y0 + a12 * y1
    d2f = a11 * d1 + a12 * (a21 * y0 + a22 * y1)
    den = 2.0 * d1 * d1 - f * d2f
    t = -2.0 * f * d1 / den if den != 0.0 else 0.0
    if not (0.0 < t < hi):
        t = hi * (lim - i_ss - y0) / (i_hi - i_ss - y0)  # the chord
    if not (0.0 < t < hi):
        t = 0.5 * hi
    for _ in range(60):
        f0, f1 = _free(s, m11, d2, q, a12, a21, y0, y1, t)
        f = i_ss + f0 - lim
        if (f > 0.0) == up:
            hi = t
        else:
            lo = t
        d1 = a11 * f0 + a12 * f1  # di/dtau
        d2f = a11 * d1 + a12 * (a21 * f0 + a22 * f1)  # d2i/dtau2
        den = 2.0 * d1 * d1 - f * d2f
        nxt = t - 2.0 * f * d1 / den if den != 0.0 else 0.5 * (lo + hi)
        if abs(nxt - t) <= tol or hi - lo <= tol:  # converged: the state at t is as good
            return t, f0, f1
        if not (lo < nxt < hi):
            nxt = 0.5 * (lo + hi)
        t = nxt
    return t, f0, f1


@_jit
def _phi(k, tau):  # type: ignore[no-untyped-def]
    """phi1 = (1 - e^{-k tau}) / k and phi2 = (k tau - 1 + e^{-k tau}) / k^2 (tau and tau^2/2 at k = 0)."""
    x = k * tau
    if abs(x) < 1e-4:  # series: no cancellation
        return tau * (1.0 - 0.5 * x + x * x / 6.0), 0.5 * tau * tau * (1.0 - x / 3.0 + x * x / 12.0)
    e = math.expm1(-x)
    return -e / k, (x + e) / (k * k)


@_inline
def held_phase(i, w, u, load, resistance, kb, inertia, friction, imax, lim_in, rem):  # type: ignore[no-untyped-def]
    """Whether the driver holds the current at its limit from current i and speed w: ``sat``
    (+1 or -1 at the limit, 0 if not), the speed's slope w' there ``accel`` [rad/s^2] (|w'| only
    decays), the speed change that ends the phase ``target`` [rad/s] (when kb w reaches u - R i),
    and whether that end may come within ``rem`` seconds. Without a branch: the vectorized motor
    pass of the kernels calls it too."""
    margin = u - resistance * i - kb * w  # L i' if the driver applied u
    up = (i >= lim_in) & (margin > 0.0)
    down = (i <= -lim_in) & (margin < 0.0)
    sat = 1.0 if up else (-1.0 if down else 0.0)
    i_s = sat * imax
    accel = (kb * i_s - load - friction * w) / inertia
    target = (u - resistance * i_s) / kb - w
    ratio = target / accel if accel != 0.0 else 0.0  # a select when compiled; no division by zero interpreted
    ends = (accel != 0.0) & (ratio > 0.0) & (abs(target) <= abs(accel) * rem)
    return sat, accel, target, ends


@_jit
def motor_step(P, row, m, i, w, u, load, resistance, kb, inertia, friction, imax, h):  # type: ignore[no-untyped-def]
    """Exact solution of the current-limited DC motor over ``h`` seconds of constant voltage
    ``u`` [V] and load torque ``load`` [N m] (see the module doc).

    ``P[row, m:m + N_MC]`` are the motor's constants (agv_env.layout ``MC_*``, from
    :func:`agv_env.dynamics.motor_constants` for a step of ``h``): what depends on the step length
    alone (the modal exponentials, the current-driven phase's integrals) is read from there when a
    phase spans the whole step, the common case.

    :return: current [A], rotor speed [rad/s] and rotor angle increment [rad] after ``h``
    """
    a11, a12, a21, a22 = P[row, m + L.MC_A11], P[row, m + L.MC_A12], P[row, m + L.MC_A21], P[row, m + L.MC_A22]
    den = P[row, m + L.MC_DEN]
    i_ss = (friction * u + kb * load) / den
    w_ss = (kb * u - resistance * load) / den
    s, m11, d2, q = P[row, m + L.MC_S], P[row, m + L.MC_M11], P[row, m + L.MC_D2], P[row, m + L.MC_Q]
    det = P[row, m + L.MC_DET]
    k = P[row, m + L.MC_K]
    lim_in = imax * (1.0 - _LIMIT_TOL)
    tol = 1e-12 * h
    i = VM.clip(i, -imax, imax)
    th = 0.0
    t = 0.0
    for _ in range(_MAX_PHASES):
        rem = h - t
        if rem <= 0.0:
            break
        sat, accel, target, ends = held_phase(i, w, u, load, resistance, kb, inertia, friction, imax, lim_in, rem)
        if sat != 0.0:
            # current-driven: J w' = kb i - b w - T; leaves the limit when kb w reaches u - R i
            i = sat * imax
            tau = math.inf
            if ends:
                z = k * target / accel  # phi1(tau) = target / accel
                if z < 1.0:
                    tau = -math.log1p(-z) / k if k > 0.0 else target / accel
            step = VM.fmin(tau, rem)
            if step == h:
                p1, p2 = P[row, m + L.MC_PHI1], P[row, m + L.MC_PHI2]
            else:
                p1, p2 = _phi(k, step)
            th += w * step + accel * p2
            w = (u - resistance * i) / kb if tau <= rem else w + accel * p1
            t += step
            continue
        # voltage-driven: the deviation from the steady state evolves by e^{A tau}
        y0 = i - i_ss
        y1 = w - w_ss
        if rem == h:
            e0, e1 = _apply(P[row, m + L.MC_CH], P[row, m + L.MC_GH], m11, a12, a21, y0, y1)
        else:
            e0, e1 = _free(s, m11, d2, q, a12, a21, y0, y1, rem)
        tc = rem
        lim = 0.0
        slope0 = a11 * y0 + a12 * y1
        i_end = i_ss + e0
        if d2 > 0.0 and slope0 * (a11 * e0 + a12 * e1) >= 0.0:
            # real modes, i' of one sign at both ends: i is monotone over the step
            if abs(i_end) > imax:
                lim = imax if i_end > 0.0 else -imax
                tc, e0, e1 = _crossing(s, m11, d2, q, a11, a12, a21, a22, y0, y1, i_ss, lim, rem, i_end, tol)
        else:
            # an extremum first (one closer than 1e-9 h is the one just reached: look past it)
            te = _first_extremum(m11, d2, q, a11, a12, a21, a22, y0, y1, 1e-9 * h)
            if te < rem:
                p0, p1 = _free(s, m11, d2, q, a12, a21, y0, y1, te)
                if abs(i_ss + p0) > imax:
                    lim = imax if i_ss + p0 > 0.0 else -imax
                    tc, e0, e1 = _crossing(s, m11, d2, q, a11, a12, a21, a22, y0, y1, i_ss, lim, te, i_ss + p0,
                                           tol)
                elif d2 <= 0.0 or abs(i_end) > imax:
                    tc, e0, e1 = te, p0, p1  # go on from the extremum (complex modes: to the next one)
            elif abs(i_end) > imax:
                lim = imax if i_end > 0.0 else -imax
                tc, e0, e1 = _crossing(s, m11, d2, q, a11, a12, a21, a22, y0, y1, i_ss, lim, rem, i_end, tol)
        if lim != 0.0:
            e0 = lim - i_ss
        th += _angle(a11, a21, det, w_ss, y0, y1, e0, e1, tc)
        i = i_ss + e0
        w = w_ss + e1
        t += tc
    rem = h - t
    if rem > 0.0:  # out of phases (only a current ringing faster than pi / (64 h) gets here):
        y0 = i - i_ss  # finish the step voltage-driven and clip, rather than stop the clock
        y1 = w - w_ss
        e0, e1 = _free(s, m11, d2, q, a12, a21, y0, y1, rem)
        th += _angle(a11, a21, det, w_ss, y0, y1, e0, e1, rem)
        i = VM.clip(i_ss + e0, -imax, imax)
        w = w_ss + e1
    return i, w, th


@_inline
def zoh_settled_inside(i, w, i_n, w_n, u, load, resistance, kb, friction, imax, den, m11, a12, invq, decay, ep,
                       em):  # type: ignore[no-untyped-def]
    """The cheap tests of :func:`zoh_stays_inside` (both motor modes real): True if they prove the
    step stayed inside the limit (inside at its end, and monotone or inside the bound), False if
    they do not (then the step left the limit or the extremum test decides). Without a branch:
    the vectorized motor pass of the kernels calls it too."""
    monotone = (u - resistance * i - kb * w) * (u - resistance * i_n - kb * w_n) >= 0.0
    i_ss = (friction * u + kb * load) / den
    y0 = i - i_ss
    y1 = w - (kb * u - resistance * load) / den
    mix = (m11 * y0 + a12 * y1) * invq
    alpha = 0.5 * (y0 + mix)
    beta = 0.5 * (y0 - mix)
    ae = alpha * ep
    be = beta * em
    inner = imax * (1.0 - 1e-9)
    bound = ((decay == 1.0) & (i_ss + VM.fmax(alpha, ae) + VM.fmax(beta, be) <= inner)
             & (i_ss + VM.fmin(alpha, ae) + VM.fmin(beta, be) >= -inner))
    return (abs(i_n) <= imax) & (monotone | bound)


@_jit
def zoh_stays_inside(P, row, m, i, w, i_n, w_n, u, load, resistance, kb, friction, imax, h):  # type: ignore[no-untyped-def]
    """Whether the unconstrained step from current i to i_n (speed w to w_n), starting inside the
    limit, stayed inside it throughout, so the kernels may keep their exact zero-order hold
    (the motor's constants in ``P[row, m:]`` as for :func:`motor_step`).

    For real modes the current's slope has at most one zero: inside at both ends with the slope
    of one sign at both means monotone, hence inside. Otherwise a bound decides most steps without
    a transcendental: i(t) - i_ss = alpha e^{(s+q) t} + beta e^{(s-q) t}, and over the step each
    mode lies between its value at the start and its value at the end (alpha and alpha e^{(s+q) h},
    the factors precomputed), so the current lies in the sum of the two intervals; that interval
    kept 1e-9 inside the limit means the answer is the one the exact test would give. Failing that,
    the one extremum is checked in closed form. (Complex modes do not come here: they always take
    :func:`motor_step`.)
    """
    if abs(i_n) > imax:
        return False
    den = P[row, m + L.MC_DEN]
    m11, a12 = P[row, m + L.MC_M11], P[row, m + L.MC_A12]
    if zoh_settled_inside(i, w, i_n, w_n, u, load, resistance, kb, friction, imax, den, m11, a12,
                          P[row, m + L.MC_INVQ], P[row, m + L.MC_DECAY], P[row, m + L.MC_EP], P[row, m + L.MC_EM]):
        return True
    i_ss = (friction * u + kb * load) / den
    y0 = i - i_ss
    y1 = w - (kb * u - resistance * load) / den
    s, d2, q = P[row, m + L.MC_S], P[row, m + L.MC_D2], P[row, m + L.MC_Q]
    a11, a21, a22 = P[row, m + L.MC_A11], P[row, m + L.MC_A21], P[row, m + L.MC_A22]
    te = _first_extremum(m11, d2, q, a11, a12, a21, a22, y0, y1, 0.0)
    if te >= h:
        return True
    p0, _ = _free(s, m11, d2, q, a12, a21, y0, y1, te)
    return abs(i_ss + p0) <= imax


# ---------------------------------------------------------------------------------------------
# Inner loops: action_mode="setpoint" and the scripted controllers' inner loop in voltage mode
# ---------------------------------------------------------------------------------------------
@_jit
def steer_servo_voltage(kp, kd, vmax, delta_cmd, delta, delta_rate):  # type: ignore[no-untyped-def]
    """PD position servo on the road-wheel angle -> steering motor voltage, clipped to +-Vmax."""
    u = kp * (delta_cmd - delta) - kd * delta_rate
    return VM.clip(u, -vmax, vmax)


@_jit
def drive_current_voltage(resistance, kb, gear, wheel_radius, vmax, torque_cmd, speed):  # type: ignore[no-untyped-def]
    """Current loop by inverse model: the voltage whose steady-state current gives the torque.

    u = R i* + kb w with i* = T*/kb and w = vx N / r_w (back-EMF feedforward); clipped to +-Vmax.
    """
    u = resistance * torque_cmd / kb + kb * speed * gear / wheel_radius
    return VM.clip(u, -vmax, vmax)


# ---------------------------------------------------------------------------------------------
# Loads and the map between normalized actions and physical inputs (p: a row of the params
# array, agv_env.layout P_* columns)
# ---------------------------------------------------------------------------------------------
@_jit
def resistance_force(mass, rolling, k_aero, vx):  # type: ignore[no-untyped-def]
    """Rolling resistance plus aerodynamic drag opposing speed vx [N] (math.tanh, not np.tanh:
    the same libm call compiled and interpreted, so the two agree to the last bit)."""
    return rolling * mass * GRAVITY * math.tanh(vx / V_ROLL) + k_aero * vx * abs(vx)


@_jit
def action_to_inputs(mode, P, i, a0, a1, delta, delta_rate, vx):  # type: ignore[no-untyped-def]
    """Normalized action (a0, a1) in [-1, 1] of vehicle i (row i of the params array P) -> the
    physical inputs its plant receives: motor voltages [V] (``voltage``; ``setpoint`` through the
    servo and current loops), or road-wheel angle [rad] and acceleration [m/s^2] (``ideal``)."""
    if mode == L.MODE_IDEAL:
        return a0 * P[i, L.P_DMAX], a1 * P[i, L.P_AMAX]
    if mode == L.MODE_SETPOINT:
        us = steer_servo_voltage(P[i, L.P_KP], P[i, L.P_KD], P[i, L.P_SV], a0 * P[i, L.P_DMAX], delta, delta_rate)
        ud = drive_current_voltage(P[i, L.P_DR], P[i, L.P_DKB], P[i, L.P_DN], P[i, L.P_RW], P[i, L.P_DV],
                                   a1 * P[i, L.P_DKB] * P[i, L.P_DI], vx)
        return us, ud
    return a0 * P[i, L.P_SV], a1 * P[i, L.P_DV]


@_jit
def force_limit(p, mode):  # type: ignore[no-untyped-def]
    """Largest drive force the actuator chain of ``mode`` can give [N]."""
    if mode == L.MODE_IDEAL:
        return p[L.P_M] * p[L.P_AMAX]
    return p[L.P_DKB] * p[L.P_DI] * p[L.P_DN] / p[L.P_RW]


@_jit
def demands_to_action(mode, p, delta_cmd, force_cmd, delta, delta_rate, vx, out):  # type: ignore[no-untyped-def]
    """The inverse map: the normalized action that asks for road-wheel angle ``delta_cmd`` [rad]
    and drive force ``force_cmd`` [N], written into ``out`` (in ``voltage`` mode through the same
    servo and current loops as ``setpoint`` mode)."""
    dmax = p[L.P_DMAX]
    if mode == L.MODE_IDEAL:
        out[0] = delta_cmd / dmax
        out[1] = force_cmd / (p[L.P_M] * p[L.P_AMAX])
        return
    torque = force_cmd * p[L.P_RW] / p[L.P_DN]  # drive rotor torque [N m]
    if mode == L.MODE_SETPOINT:
        out[0] = delta_cmd / dmax
        out[1] = torque / (p[L.P_DKB] * p[L.P_DI])
        return
    us = steer_servo_voltage(p[L.P_KP], p[L.P_KD], p[L.P_SV], delta_cmd, delta, delta_rate)
    ud = drive_current_voltage(p[L.P_DR], p[L.P_DKB], p[L.P_DN], p[L.P_RW], p[L.P_DV], torque, vx)
    out[0] = us / p[L.P_SV]
    out[1] = ud / p[L.P_DV]


@_jit
def steady_drive(p, mode, vx):  # type: ignore[no-untyped-def]
    """Drive motor steady state that holds speed ``vx``: rotor speed [rad/s], current [A], the
    voltage [V] and the normalized drive action of ``mode`` that keep it (0 in ``ideal``)."""
    w = vx * p[L.P_DN] / p[L.P_RW]
    load = resistance_force(p[L.P_M], p[L.P_CRR], p[L.P_KAERO], vx) * p[L.P_RW] / p[L.P_DN]
    i = (load + p[L.P_DB] * w) / p[L.P_DKB]
    if mode == L.MODE_IDEAL:
        return w, i, 0.0, 0.0
    u = p[L.P_DR] * i + p[L.P_DKB] * w
    return w, i, u, (u / p[L.P_DV] if mode == L.MODE_VOLTAGE else i / p[L.P_DI])
