"""Procedural roads (``scenario="random_road"``): a new road for each vehicle at every reset.

A road is a chain of straights, arcs and the clothoids between them: its curvature is piecewise
linear in arc length, alternating holds (constant curvature, a straight when zero) and ramps
(curvature changing at a bounded rate). All randomness is one ``np_random.random(N_DRAWS)`` call
per reset, so the same seed gives the same road; the table is then built by a compiled kernel
straight into the vehicle's slot of the core's reference bank (no per-reset Python work beyond
that call).

Bounds, checked on every road: |kappa| <= the curvature limit and |dkappa/ds| <= the curvature
rate. The curvature limit never exceeds what the vehicle can follow at the road's speed: a
steady-state road-wheel angle of at most half the steering stops (kappa (L + Kv v^2) <=
delta_max / 2) and, with a constant speed profile, a lateral acceleration of at most
``max_lateral_accel``. With ``speed_profile="curvature"`` the speed drops to
sqrt(max_lateral_accel / |kappa|) in bends, with at most ``max_longitudinal_accel`` on the way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from agv_env import layout as L
from agv_env.params import VehicleParams

__all__ = ["DT_ROAD", "N_DRAWS", "RoadOptions", "build_road", "road_options"]

DT_ROAD = 0.05  # time step of the road tables [s] (coarser than the fixed scenarios' 0.01 s: one table per vehicle)
DS_FINE = 0.5  # arc-length step of the construction [m]
MAX_SEGMENTS = 64  # hold + ramp pairs per road; more than any horizon needs at the minimum lengths
N_DRAWS = 1 + 3 * MAX_SEGMENTS  # uniform draws per road: the speed, then 3 per segment


@dataclass(frozen=True)
class RoadOptions:
    """The options of ``random_road``, each with its unit.

    :param speed: (low, high) range the road's speed (its cap with the curvature profile) is drawn
        from, uniformly [m/s]
    :param speed_profile: ``"constant"`` or ``"curvature"`` (lateral-acceleration limited)
    :param max_lateral_accel: lateral acceleration limit of the speed profile and, at constant
        speed, of the curvature [m/s^2]
    :param max_longitudinal_accel: acceleration limit between the speeds of the curvature
        profile [m/s^2]
    :param max_curvature: curvature limit [1/m] (further limited by the vehicle, see module doc)
    :param max_curvature_rate: limit of dkappa/ds in the clothoids [1/m^2]
    :param segment_length: (low, high) range of the constant-curvature holds [m]
    :param straight_probability: chance that a hold is a straight [-]
    :param lead_in: straight at the start of every road [m]
    """

    speed: tuple[float, float] = (8.0, 25.0)
    speed_profile: str = "constant"
    max_lateral_accel: float = 3.0
    max_longitudinal_accel: float = 1.5
    max_curvature: float = 1.0 / 25.0
    max_curvature_rate: float = 0.004
    segment_length: tuple[float, float] = (15.0, 80.0)
    straight_probability: float = 0.3
    lead_in: float = 20.0


def road_options(options: Mapping[str, Any]) -> RoadOptions:
    """Validate ``random_road`` options; a bad name or value raises ValueError naming it and the
    valid range."""
    valid = RoadOptions.__dataclass_fields__
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(map(repr, unknown))} for scenario 'random_road'; "
                         f"valid options: {', '.join(valid)}")
    o = RoadOptions(**options)
    for name in ("speed", "segment_length"):
        try:
            lo, hi = (float(v) for v in getattr(o, name))
        except (TypeError, ValueError):
            raise ValueError(f"random_road {name} must be a (low, high) pair, got {getattr(o, name)!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"random_road {name} must satisfy 0 < low <= high (finite), got {(lo, hi)}")
    for name in ("max_lateral_accel", "max_longitudinal_accel", "max_curvature", "max_curvature_rate"):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"random_road {name} must be a finite number > 0, got {v!r}")
    if not (isinstance(o.lead_in, (int, float)) and math.isfinite(o.lead_in) and o.lead_in >= 0):
        raise ValueError(f"random_road lead_in must be a finite number >= 0 m, got {o.lead_in!r}")
    if not (isinstance(o.straight_probability, (int, float)) and 0 <= o.straight_probability <= 1):
        raise ValueError(f"random_road straight_probability must be in [0, 1], got {o.straight_probability!r}")
    if o.speed_profile not in ("constant", "curvature"):
        raise ValueError(f"unknown random_road speed_profile {o.speed_profile!r}; valid: constant, curvature")
    return RoadOptions(speed=(float(o.speed[0]), float(o.speed[1])), speed_profile=o.speed_profile,
                       max_lateral_accel=float(o.max_lateral_accel),
                       max_longitudinal_accel=float(o.max_longitudinal_accel),
                       max_curvature=float(o.max_curvature), max_curvature_rate=float(o.max_curvature_rate),
                       segment_length=(float(o.segment_length[0]), float(o.segment_length[1])),
                       straight_probability=float(o.straight_probability), lead_in=float(o.lead_in))


# columns of the packed arguments of build_road
A_SPEED_LO, A_SPEED_HI, A_CURVATURE_PROFILE, A_LAT_ACCEL, A_LONG_ACCEL = 0, 1, 2, 3, 4
A_KAPPA_MAX, A_KAPPA_RATE, A_SEG_LO, A_SEG_HI, A_P_STRAIGHT, A_LEAD_IN = 5, 6, 7, 8, 9, 10
A_STEER, A_WHEELBASE, A_KV = 11, 12, 13
N_ARGS = 14


def road_arguments(o: RoadOptions, params: VehicleParams) -> np.ndarray:
    """The numbers :func:`build_road` needs, packed for the kernel (columns ``A_*``)."""
    a = np.zeros(N_ARGS)
    a[A_SPEED_LO], a[A_SPEED_HI] = o.speed
    a[A_CURVATURE_PROFILE] = 1.0 if o.speed_profile == "curvature" else 0.0
    a[A_LAT_ACCEL], a[A_LONG_ACCEL] = o.max_lateral_accel, o.max_longitudinal_accel
    a[A_KAPPA_MAX], a[A_KAPPA_RATE] = o.max_curvature, o.max_curvature_rate
    a[A_SEG_LO], a[A_SEG_HI] = o.segment_length
    a[A_P_STRAIGHT], a[A_LEAD_IN] = o.straight_probability, o.lead_in
    a[A_STEER] = 0.5 * params.max_steer_angle  # steady-state road-wheel angle kept for the driver
    a[A_WHEELBASE], a[A_KV] = params.wheelbase, params.understeer_gradient
    return a


@njit(cache=True, nogil=True)
def curvature_limit(args, v):  # type: ignore[no-untyped-def]
    """Largest |kappa| at speed v [1/m] (see the module doc)."""
    kmax = args[A_KAPPA_MAX]
    steer, wheelbase, kv = args[A_STEER], args[A_WHEELBASE], args[A_KV]
    if args[A_CURVATURE_PROFILE] == 0.0:  # constant speed: also the lateral-acceleration limit
        kmax = min(kmax, args[A_LAT_ACCEL] / (v * v))
        return min(kmax, steer / (wheelbase + max(kv, 0.0) * v * v))
    # curvature profile: in a bend the speed is at most sqrt(a_lat / kappa), so L kappa + Kv a_lat <= steer
    return min(kmax, (steer - max(kv, 0.0) * args[A_LAT_ACCEL]) / wheelbase)


@njit(cache=True, nogil=True)
def build_road(u, args, duration, out):  # type: ignore[no-untyped-def]
    """Fill ``out`` ((K, N_REF), K = duration / DT_ROAD + 1) with a road drawn from the uniform
    numbers ``u`` (N_DRAWS of them). Returns the road's speed cap [m/s]."""
    v_cap = args[A_SPEED_LO] + u[0] * (args[A_SPEED_HI] - args[A_SPEED_LO])
    kmax = curvature_limit(args, v_cap)
    rate = args[A_KAPPA_RATE]
    length = v_cap * duration * 1.05 + 50.0
    n = math.ceil(length / DS_FINE) + 2
    kap = np.empty(n)
    # curvature profile: lead-in straight, then (hold, ramp) pairs
    j = 0
    lead = int(args[A_LEAD_IN] / DS_FINE)
    k_now = 0.0
    while j < n and j < lead:
        kap[j] = 0.0
        j += 1
    seg = 0
    while j < n:
        if seg < MAX_SEGMENTS:
            a = u[1 + 3 * seg]
            b = u[2 + 3 * seg]
            c = u[3 + 3 * seg]
        else:
            a, b, c = 1.0, 0.5, 0.5
        seg += 1
        target = 0.0 if a < args[A_P_STRAIGHT] else (2.0 * b - 1.0) * kmax
        ramp = math.ceil(abs(target - k_now) / rate / DS_FINE)
        for r in range(1, ramp + 1):
            if j >= n:
                break
            kap[j] = k_now + (target - k_now) * r / ramp
            j += 1
        k_now = target
        hold = int((args[A_SEG_LO] + c * (args[A_SEG_HI] - args[A_SEG_LO])) / DS_FINE)
        for _ in range(hold):
            if j >= n:
                break
            kap[j] = k_now
            j += 1
    # speed along the road
    v = np.empty(n)
    for j in range(n):
        v[j] = v_cap
        if args[A_CURVATURE_PROFILE] != 0.0 and kap[j] != 0.0:
            v[j] = min(v_cap, math.sqrt(args[A_LAT_ACCEL] / abs(kap[j])))
    if args[A_CURVATURE_PROFILE] != 0.0:
        along = 2.0 * args[A_LONG_ACCEL] * DS_FINE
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
        dpsi = 0.5 * (kap[j] + kap[j + 1]) * DS_FINE
        pm = psi + 0.5 * dpsi
        x1 = x + DS_FINE * math.cos(pm)
        y1 = y + DS_FINE * math.sin(pm)
        psi1 = psi + dpsi
        t1 = t + 2.0 * DS_FINE / (v[j] + v[j + 1])
        while row < kk and row * DT_ROAD <= t1:  # resample onto the time grid
            w = (row * DT_ROAD - t) / (t1 - t)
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
        h = (hi - lo) * DT_ROAD
        out[r, L.R_VD] = (out[hi, L.R_V] - out[lo, L.R_V]) / h
        out[r, L.R_PSIDD] = (out[hi, L.R_PSID] - out[lo, L.R_PSID]) / h
    return v_cap
