"""Procedural roads (``scenario="random_road"``): a new road for each vehicle at every reset.

A road is a chain of straights, arcs and the clothoids between them: its curvature is piecewise
linear in arc length, alternating holds (constant curvature, a straight when zero) and ramps
(curvature changing at a bounded rate). All randomness is one ``np_random.random(N_DRAWS)`` call
per reset, so the same seed gives the same road; the table is then built by a compiled kernel
(:func:`agv_env._kernels.build_road`) straight into the vehicle's slot of the core's reference
bank (no per-reset Python work beyond that call).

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

from agv_env.params import VehicleParams
from agv_env.validation import choice, nonnegative, positive

__all__ = ["DT_ROAD", "N_DRAWS", "RoadOptions", "road_arguments", "road_options"]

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
        positive(f"random_road {name}", getattr(o, name))
    nonnegative("random_road lead_in", o.lead_in, "m")
    if not (isinstance(o.straight_probability, (int, float)) and 0 <= o.straight_probability <= 1):
        raise ValueError(f"random_road straight_probability must be in [0, 1], got {o.straight_probability!r}")
    choice("random_road speed_profile", o.speed_profile, ("constant", "curvature"))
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
    """The numbers :func:`agv_env._kernels.build_road` needs, packed for the kernel (columns ``A_*``)."""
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
