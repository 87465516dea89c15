"""Pure, batched dynamics helpers: motor models and their exact discretization, parameter
packing for the compiled kernels, and the tracking-error model for controller design.

The time-stepping itself lives in :mod:`agv_env._kernels` (compiled); everything here is
arrays-in, arrays-out and knows nothing of rewards or environments.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agv_env import layout as L
from agv_env.params import GRAVITY, MotorParams, VehicleParams

# The body model's low-speed blend (docs/physics.md#low-speed): the kernel integrates it, the core sizes the
# physics step on it.
V_KIN_LOW = 0.5  # below this speed the bicycle is purely kinematic [m/s]
V_KIN_HIGH = 1.5  # above this speed it is purely dynamic [m/s]
TAU_KIN = 0.05  # relaxation of (vy, r) to their kinematic values at low speed [s]

__all__ = [
    "GRAVITY",
    "TAU_KIN",
    "V_KIN_HIGH",
    "V_KIN_LOW",
    "drive_inertia",
    "error_model",
    "expm",
    "lateral_stiffness_bound",
    "motor_constants",
    "motor_state_space",
    "motor_transfer_function",
    "pack_params",
    "zoh",
]


def drive_inertia(params: VehicleParams) -> float:
    """Drive rotor inertia with the vehicle mass and the wheels reflected through the reduction:
    J + (m r_w^2 + J_wheels) / N^2 [kg m^2]."""
    d = params.drive
    return d.inertia + (params.mass * params.wheel_radius**2 + params.wheel_inertia) / d.gear_ratio**2


def motor_state_space(motor: MotorParams, inertia: float | None = None,
                      with_angle: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state space of a DC motor (eqs. 3.41-3.44): x' = A x + B u + E T_load.

    :param motor: the motor
    :param inertia: rotor inertia to use instead of ``motor.inertia`` [kg m^2]
    :param with_angle: add the rotor angle as a third state
    :return: A, B, E over x = [i, w] or [i, w, theta] (SI units)
    """
    r, ind, kb, b = motor.resistance, motor.inductance, motor.torque_constant, motor.viscous_friction
    j = motor.inertia if inertia is None else inertia
    n = 3 if with_angle else 2
    a = np.zeros((n, n))
    a[0, 0], a[0, 1] = -r / ind, -kb / ind
    a[1, 0], a[1, 1] = kb / j, -b / j
    if with_angle:
        a[2, 1] = 1.0
    bu = np.zeros(n)
    bu[0] = 1.0 / ind
    e = np.zeros(n)
    e[1] = -1.0 / j
    return a, bu, e


def motor_transfer_function(motor: MotorParams, inertia: float | None = None,
                            output: str = "speed") -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (descending powers of s) of the thesis's G(s) of eq. 3.44.

    ``output="angle"``: G_delta(s) = kb / (s [(R + L s)(J s + b) + kb^2]) (eq. 3.44a);
    ``output="speed"``: G_v(s) = kb / ((R + L s)(J s + b) + kb^2) (eq. 3.44b). Rotor side, no
    gearbox.
    """
    j = motor.inertia if inertia is None else inertia
    den = np.polymul([motor.inductance, motor.resistance], [j, motor.viscous_friction])
    den = np.polyadd(den, [motor.torque_constant**2])
    if output == "angle":
        den = np.polymul(den, [1.0, 0.0])
    elif output != "speed":
        raise ValueError(f"output must be 'angle' or 'speed', got {output!r}")
    return np.array([motor.torque_constant]), den


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization, batched: a (..., n, n), b (..., n, m) -> Ad, Bd.

    Uses the block exponential expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].
    """
    n, m = a.shape[-1], b.shape[-1]
    blk = np.zeros((*a.shape[:-2], n + m, n + m))
    blk[..., :n, :n] = a * dt
    blk[..., :n, n:] = b * dt
    ex = expm(blk)
    return ex[..., :n, :n], ex[..., :n, n:]


def expm(m: np.ndarray, terms: int = 20) -> np.ndarray:
    """Matrix exponential of a batch of small matrices (..., k, k) by scaling and squaring:
    e^M = (e^(M / 2^j))^(2^j) with 2^j >= 2 ||M||_1, the inner exponential by its Taylor series
    (``terms`` terms: below 1e-25 relative at ||M|| <= 1/2). Agrees with ``scipy.linalg.expm`` to
    rounding (tested); numpy only, so importing the package does not load scipy."""
    m = np.asarray(m, dtype=float)
    norm = np.abs(m).sum(axis=-2).max(axis=-1)  # 1-norm per matrix
    j = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    scaled = m / (2.0 ** j)[..., None, None]
    eye = np.broadcast_to(np.eye(m.shape[-1]), m.shape)
    term = eye.copy()
    out = eye.copy()
    for k in range(1, terms + 1):
        term = term @ scaled / k
        out = out + term
    for step in range(int(j.max(initial=0))):
        sq = out @ out
        out = np.where((step < j)[..., None, None], sq, out)
    return out


def pack_params(params: Sequence[VehicleParams], dt_sim: float) -> np.ndarray:
    """Flatten vehicles into the kernel's (N, N_PARAMS) array, with the motors' ZOH matrices
    for a physics step of ``dt_sim`` seconds."""
    n = len(params)
    out = np.zeros((n, L.N_PARAMS))
    steer_a, steer_b, drive_a, drive_b = [], [], [], []
    for k, p in enumerate(params):
        st, dr = p.steering, p.drive
        out[k, L.P_M], out[k, L.P_IZ], out[k, L.P_LF], out[k, L.P_LR] = p.mass, p.yaw_inertia, p.lf, p.lr
        out[k, L.P_CF], out[k, L.P_CR] = p.cornering_stiffness_front, p.cornering_stiffness_rear
        out[k, L.P_MU], out[k, L.P_DMAX], out[k, L.P_AMAX] = p.friction, p.max_steer_angle, p.max_accel
        out[k, L.P_RW], out[k, L.P_CRR] = p.wheel_radius, p.rolling_resistance
        out[k, L.P_KAERO] = 0.5 * p.air_density * p.drag_area
        out[k, L.P_KP], out[k, L.P_KD] = p.steer_servo_kp, p.steer_servo_kd
        out[k, L.P_SR], out[k, L.P_SKB], out[k, L.P_SN] = st.resistance, st.torque_constant, st.gear_ratio
        out[k, L.P_SV], out[k, L.P_SI] = st.max_voltage, st.max_current
        out[k, L.P_DR], out[k, L.P_DKB], out[k, L.P_DN] = dr.resistance, dr.torque_constant, dr.gear_ratio
        out[k, L.P_DV], out[k, L.P_DI], out[k, L.P_DB] = dr.max_voltage, dr.max_current, dr.viscous_friction
        out[k, L.P_INV_M], out[k, L.P_INV_IZ], out[k, L.P_INV_L] = 1.0 / p.mass, 1.0 / p.yaw_inertia, 1.0 / p.wheelbase
        out[k, L.P_SL], out[k, L.P_SJ], out[k, L.P_SB] = st.inductance, st.inertia, st.viscous_friction
        out[k, L.P_DL], out[k, L.P_DJ] = dr.inductance, drive_inertia(p)
        out[k, L.P_SREAL] = _real_modes(st, st.inertia)
        out[k, L.P_DREAL] = _real_modes(dr, drive_inertia(p))
        out[k, L.P_SMC:L.P_SMC + L.N_MC] = motor_constants(st.resistance, st.inductance, st.torque_constant,
                                                           st.inertia, st.viscous_friction, dt_sim)
        out[k, L.P_DMC:L.P_DMC + L.N_MC] = motor_constants(dr.resistance, dr.inductance, dr.torque_constant,
                                                           drive_inertia(p), dr.viscous_friction, dt_sim)
        a, b, _ = motor_state_space(st, with_angle=True)
        steer_a.append(a)
        steer_b.append(b[:, None])
        a, b, e = motor_state_space(dr, inertia=drive_inertia(p))
        drive_a.append(a)
        drive_b.append(np.stack([b, e], axis=1))
    ad, bd = zoh(np.array(steer_a), np.array(steer_b), dt_sim)
    out[:, L.P_SAD:L.P_SAD + 9] = ad.reshape(n, 9)
    out[:, L.P_SBD:L.P_SBD + 3] = bd[:, :, 0]
    ad, bd = zoh(np.array(drive_a), np.array(drive_b), dt_sim)
    out[:, L.P_DAD:L.P_DAD + 4] = ad.reshape(n, 4)
    out[:, L.P_DBD:L.P_DBD + 2] = bd[:, :, 0]
    out[:, L.P_DED:L.P_DED + 2] = bd[:, :, 1]
    return out


def motor_constants(resistance: float, inductance: float, kb: float, inertia: float, friction: float,
                    h: float) -> list[float]:
    """A motor's constants for the kernels (agv_env.layout ``MC_*``), for a physics step of ``h``
    seconds.

    Plain Python floats on purpose: each is the very IEEE operation the kernel's motor solution
    (agv_env.actuators) used to repeat on every step, in the same order, so reading it from the
    parameter row changes no bit of the result (tested against the compiled functions).
    """
    a11 = -resistance / inductance
    a12 = -kb / inductance
    a21 = kb / inertia
    a22 = -friction / inertia
    den = resistance * friction + kb * kb
    s = 0.5 * (a11 + a22)
    m11 = 0.5 * (a11 - a22)
    d2 = m11 * m11 + a12 * a21
    q = math.sqrt(abs(d2))
    det = a11 * a22 - a12 * a21
    k = friction / inertia
    ep = em = 0.0
    if d2 > 0.0:  # as actuators._free at tau = h
        ep = math.exp((s + q) * h)
        em = math.exp((s - q) * h)
        c = 0.5 * (ep + em)
        g = 0.5 * (ep - em) / q
    elif d2 < 0.0:
        es = math.exp(s * h)
        c = es * math.cos(q * h)
        g = es * math.sin(q * h) / q
    else:
        c = math.exp(s * h)
        g = c * h
    x = k * h  # as actuators._phi(k, h)
    if abs(x) < 1e-4:
        phi1, phi2 = h * (1.0 - 0.5 * x + x * x / 6.0), 0.5 * h * h * (1.0 - x / 3.0 + x * x / 12.0)
    else:
        e = math.expm1(-x)
        phi1, phi2 = -e / k, (x + e) / (k * k)
    real = d2 > 0.0
    decay = 1.0 if real and s + q <= 0.0 else 0.0
    out = [0.0] * L.N_MC
    out[L.MC_A11], out[L.MC_A12], out[L.MC_A21], out[L.MC_A22], out[L.MC_DEN] = a11, a12, a21, a22, den
    out[L.MC_S], out[L.MC_M11], out[L.MC_D2], out[L.MC_Q], out[L.MC_DET], out[L.MC_K] = s, m11, d2, q, det, k
    out[L.MC_CH], out[L.MC_GH], out[L.MC_PHI1], out[L.MC_PHI2] = c, g, phi1, phi2
    out[L.MC_INVQ], out[L.MC_DECAY] = (1.0 / q if real else 0.0), decay
    out[L.MC_EP], out[L.MC_EM] = ep, em
    return out


def _real_modes(motor: MotorParams, inertia: float) -> float:
    """1.0 if the motor's (i, w) dynamics have real, distinct eigenvalues (then the current has at
    most one extremum per step, which the kernel's fast path relies on), else 0.0."""
    a, _, _ = motor_state_space(motor, inertia=inertia)
    half = 0.5 * (a[0, 0] - a[1, 1])
    return 1.0 if half * half + a[0, 1] * a[1, 0] > 0.0 else 0.0


def lateral_stiffness_bound(params: VehicleParams, speed: float) -> float:
    """Largest |eigenvalue| of the linear (vy, r) dynamics at ``speed`` [1/s]; sets the
    physics step that RK4 needs at the low-speed end of the dynamic model."""
    cf, cr = 2 * params.cornering_stiffness_front, 2 * params.cornering_stiffness_rear
    m, iz, lf, lr = params.mass, params.yaw_inertia, params.lf, params.lr
    a = np.array([[-(cf + cr) / (m * speed), -(cf * lf - cr * lr) / (m * speed) - speed],
                  [-(cf * lf - cr * lr) / (iz * speed), -(cf * lf**2 + cr * lr**2) / (iz * speed)]])
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def error_model(params: VehicleParams | Sequence[VehicleParams],
                speed: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracking-error model (Rajamani eq. 2.45) for x = [e1, e1', e2, e2'], batched.

    x' = A x + B1 delta + B2 psi'_des, with the thesis's eq. 3.31/3.40 typos corrected
    (docs/physics.md#error-model). Here e1 is the lateral offset and e2 = psi - psi_des (Rajamani's
    actual-minus-desired sign; the env's observation uses reference minus actual).

    :param params: one vehicle or a sequence of N
    :param speed: longitudinal speed Vx [m/s], scalar or (N,)
    :return: A (..., 4, 4), B1 (..., 4), B2 (..., 4)
    """
    plist = [params] if isinstance(params, VehicleParams) else list(params)
    m = np.array([p.mass for p in plist])
    iz = np.array([p.yaw_inertia for p in plist])
    lf = np.array([p.lf for p in plist])
    lr = np.array([p.lr for p in plist])
    cf = 2.0 * np.array([p.cornering_stiffness_front for p in plist])
    cr = 2.0 * np.array([p.cornering_stiffness_rear for p in plist])
    vx = np.broadcast_to(np.asarray(speed, dtype=float), m.shape)
    n = m.shape[0]
    a = np.zeros((n, 4, 4))
    a[:, 0, 1] = 1.0
    a[:, 1, 1] = -(cf + cr) / (m * vx)
    a[:, 1, 2] = (cf + cr) / m
    a[:, 1, 3] = -(cf * lf - cr * lr) / (m * vx)
    a[:, 2, 3] = 1.0
    a[:, 3, 1] = -(cf * lf - cr * lr) / (iz * vx)
    a[:, 3, 2] = (cf * lf - cr * lr) / iz
    a[:, 3, 3] = -(cf * lf**2 + cr * lr**2) / (iz * vx)
    b1 = np.zeros((n, 4))
    b1[:, 1] = cf / m
    b1[:, 3] = cf * lf / iz
    b2 = np.zeros((n, 4))
    b2[:, 1] = -(cf * lf - cr * lr) / (m * vx) - vx
    b2[:, 3] = -(cf * lf**2 + cr * lr**2) / (iz * vx)
    if isinstance(params, VehicleParams):
        return a[0], b1[0], b2[0]
    return a, b1, b2
