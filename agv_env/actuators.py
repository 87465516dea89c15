"""The actuator chain, once: DC motors with a current-limiting driver, the steering servo and the
drive current loop, and the map between normalized actions and physical inputs.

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

_jit = njit(cache=True, nogil=True)

_LIMIT_TOL = 1e-12  # relative: a current this close to the limit counts as at the limit
_MAX_PHASES = 64  # phase switches handled within one physics step (a handful in practice)

__all__ = [
    "drive_current_voltage",
    "motor_step",
    "steer_servo_voltage",
]


# ---------------------------------------------------------------------------------------------
# Motor with a current-limiting driver
# ---------------------------------------------------------------------------------------------
@_jit
def _free(a11, a12, a21, a22, y0, y1, tau):  # type: ignore[no-untyped-def]
    """e^{A tau} y for the 2x2 motor matrix A, by Cayley-Hamilton:
    e^{A t} = e^{s t} (c(t) I + g(t) (A - s I)), s = tr A / 2 (real or complex eigenvalues)."""
    s = 0.5 * (a11 + a22)
    m11 = 0.5 * (a11 - a22)
    d2 = m11 * m11 + a12 * a21
    if d2 > 0.0:
        q = math.sqrt(d2)
        c = math.cosh(q * tau)
        g = math.sinh(q * tau) / q
    elif d2 < 0.0:
        q = math.sqrt(-d2)
        c = math.cos(q * tau)
        g = math.sin(q * tau) / q
    else:
        c = 1.0
        g = tau
    es = math.exp(s * tau)
    my0 = m11 * y0 + a12 * y1
    my1 = a21 * y0 - m11 * y1
    return es * (c * y0 + g * my0), es * (c * y1 + g * my1)


@_jit
def _first_extremum(a11, a12, a21, a22, y0, y1, after):  # type: ignore[no-untyped-def]
    """Smallest tau > ``after`` where the current deviation e^{A tau} y has zero slope (inf if none).

    The slope is [A e^{A tau} y]_0 = e^{s tau} (c P + g Q) with P = (A y)_0, Q = ((A - sI) A y)_0,
    so its zeros come in closed form: one (tanh or linear in tau) for real modes, every pi/q for
    complex ones.
    """
    m11 = 0.5 * (a11 - a22)
    d2 = m11 * m11 + a12 * a21
    ay0 = a11 * y0 + a12 * y1
    ay1 = a21 * y0 + a22 * y1
    p = ay0
    qq = m11 * ay0 + a12 * ay1
    tiny = 1e-300
    if d2 > 0.0:
        q = math.sqrt(d2)
        if abs(qq) < tiny:
            return math.inf
        z = -p * q / qq
        if z <= 0.0 or z >= 1.0:
            return math.inf
        t = math.atanh(z) / q
    elif d2 < 0.0:
        q = math.sqrt(-d2)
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
def _phi(k, tau):  # type: ignore[no-untyped-def]
    """phi1 = (1 - e^{-k tau}) / k and phi2 = (k tau - 1 + e^{-k tau}) / k^2 (tau and tau^2/2 at k = 0)."""
    x = k * tau
    if abs(x) < 1e-4:  # series: no cancellation
        return tau * (1.0 - 0.5 * x + x * x / 6.0), 0.5 * tau * tau * (1.0 - x / 3.0 + x * x / 12.0)
    e = math.expm1(-x)
    return -e / k, (x + e) / (k * k)


@_jit
def motor_step(i, w, u, load, resistance, inductance, kb, inertia, friction, imax, h):  # type: ignore[no-untyped-def]
    """Exact solution of the current-limited DC motor over ``h`` seconds of constant voltage
    ``u`` [V] and load torque ``load`` [N m] (see the module doc).

    :return: current [A], rotor speed [rad/s] and rotor angle increment [rad] after ``h``
    """
    a11 = -resistance / inductance
    a12 = -kb / inductance
    a21 = kb / inertia
    a22 = -friction / inertia
    det = a11 * a22 - a12 * a21
    den = resistance * friction + kb * kb
    i_ss = (friction * u + kb * load) / den  # steady state of the voltage-driven motor
    w_ss = (kb * u - resistance * load) / den
    k = friction / inertia
    lim_in = imax * (1.0 - _LIMIT_TOL)
    i = min(max(i, -imax), imax)
    th = 0.0
    t = 0.0
    for _ in range(_MAX_PHASES):
        rem = h - t
        if rem <= 0.0:
            break
        margin = u - resistance * i - kb * w  # L i' if the driver applied u
        sat = 0.0
        if i >= lim_in and margin > 0.0:
            sat = 1.0
        elif i <= -lim_in and margin < 0.0:
            sat = -1.0
        if sat != 0.0:
            # current-driven: J w' = kb i - b w - T; leaves the limit when kb w reaches u - R i
            i = sat * imax
            accel = (kb * i - load - friction * w) / inertia  # w' now [rad/s^2]
            target = (u - resistance * i) / kb - w  # speed change that ends the phase
            tau = math.inf
            if accel != 0.0 and target / accel > 0.0:  # phi1(tau) = target / accel
                z = k * target / accel
                if z < 1.0:
                    tau = -math.log1p(-z) / k if k > 0.0 else target / accel
            step = min(tau, rem)
            p1, p2 = _phi(k, step)
            th += w * step + accel * p2
            w = (u - resistance * i) / kb if tau <= rem else w + accel * p1
            t += step
            continue
        # voltage-driven: deviation from the steady state decays by e^{A tau}
        y0 = i - i_ss
        y1 = w - w_ss
        # (an extremum closer than 1e-9 h is the one just reached: look past it)
        te = _first_extremum(a11, a12, a21, a22, y0, y1, 1e-9 * h)
        tb = min(te, rem)
        e0, e1 = _free(a11, a12, a21, a22, y0, y1, tb)
        if abs(i_ss + e0) <= imax:  # the current stays inside the limit up to tb
            tc = tb
        else:  # it crosses on (0, tb], where it is monotone: safeguarded Newton
            lim = imax if i_ss + e0 > 0.0 else -imax
            lo = 0.0
            hi = tb
            tc = 0.5 * tb
            for _ in range(80):
                f0, f1 = _free(a11, a12, a21, a22, y0, y1, tc)
                f = i_ss + f0 - lim
                if (f > 0.0) == (lim > 0.0):
                    hi = tc
                else:
                    lo = tc
                slope = a11 * f0 + a12 * f1  # di/dtau
                nxt = tc - f / slope if slope != 0.0 else 0.5 * (lo + hi)
                if not (lo < nxt < hi):
                    nxt = 0.5 * (lo + hi)
                if abs(nxt - tc) <= 1e-15 * h or hi - lo <= 1e-15 * h:
                    tc = nxt
                    break
                tc = nxt
            e0, e1 = _free(a11, a12, a21, a22, y0, y1, tc)
            e0 = lim - i_ss
        # angle: the integral of w = w_ss tau + [A^-1 (y(tau) - y0)]_1
        th += w_ss * tc + (-a21 * (e0 - y0) + a11 * (e1 - y1)) / det
        i = i_ss + e0
        w = w_ss + e1
        t += tc
    return i, w, th


# ---------------------------------------------------------------------------------------------
# Inner loops: action_mode="setpoint" and the scripted controllers' inner loop in voltage mode
# ---------------------------------------------------------------------------------------------
@_jit
def steer_servo_voltage(kp, kd, vmax, delta_cmd, delta, delta_rate):  # type: ignore[no-untyped-def]
    """PD position servo on the road-wheel angle -> steering motor voltage, clipped to +-Vmax."""
    u = kp * (delta_cmd - delta) - kd * delta_rate
    return min(max(u, -vmax), vmax)


@_jit
def drive_current_voltage(resistance, kb, gear, wheel_radius, vmax, torque_cmd, speed):  # type: ignore[no-untyped-def]
    """Current loop by inverse model: the voltage whose steady-state current gives the torque.

    u = R i* + kb w with i* = T*/kb and w = vx N / r_w (back-EMF feedforward); clipped to +-Vmax.
    """
    u = resistance * torque_cmd / kb + kb * speed * gear / wheel_radius
    return min(max(u, -vmax), vmax)
