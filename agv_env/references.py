"""Reference paths and heading profiles, tabulated for the kernels (docs/physics.md#references).

Every reference becomes a :class:`Reference`: a table on a uniform time grid (nominal traversal)
with columns x, y, psi, psi', psi'', v, v', kappa. Two families:

- heading profiles (thesis test cases): psi_d(t), v_d(t) analytic; position is their integral.
  Looked up at the clock time (``timing="time"``), as the thesis compares theta_d(t) with psi(t).
- geometric paths: a curve plus a speed profile, looked up at the vehicle's projection onto the
  path (``timing="path"``).

The lateral error always comes from projecting the vehicle onto the tabulated polyline by a local
search (see :func:`agv_env._kernels.project`).
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agv_env import layout as L
from agv_env.validation import choice, positive

__all__ = ["NAMED_SCENARIOS", "SCENARIOS", "Reference", "build_reference", "load_waypoints", "scenario_options"]

DT_REF = 0.01  # time step of every fixed reference table [s]
_FINE = 10  # sub-samples per table step for integrating positions


def cumulative_trapezoid(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.integrate.cumulative_trapezoid(y, x, initial=0)``, the same operations in the same
    order (so bit for bit), without importing scipy at start-up."""
    return np.concatenate([[0.0], np.cumsum(np.diff(x) * (y[1:] + y[:-1]) / 2.0)])


def cumulative_simpson(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.integrate.cumulative_simpson(y, x=x, initial=0)`` (its unequal-interval formula,
    eq. 8 of its reference), the same operations in the same order, without scipy."""
    def sub(f: np.ndarray, dx: np.ndarray) -> np.ndarray:
        x21, x32 = dx[:-1], dx[1:]
        x31 = x21 + x32
        x21_x31 = x21 / x31
        x21_x32 = x21 / x32
        x21x21_x31x32 = x21_x31 * x21_x32
        return x21 / 6 * ((3 - x21_x31) * f[:-2] + (3 + x21x21_x31x32 + x21_x31) * f[1:-1]
                          + (-x21x21_x31x32) * f[2:])

    dx = np.diff(x)
    h1 = sub(y, dx)
    h2 = np.flip(sub(np.flip(y), np.flip(dx)))
    parts = np.empty(h1.shape[0] + 1)
    parts[:-1:2] = h1[::2]
    parts[1::2] = h2[::2]
    parts[-1] = h2[-1]
    res = np.cumsum(parts)
    res += 0.0
    return np.concatenate([[0.0], res])


@dataclass(frozen=True)
class Reference:
    """A tabulated reference.

    :param name: scenario name
    :param table: (K, 8) array; columns x [m], y [m], psi [rad, unwrapped], psi' [rad/s],
        psi'' [rad/s^2], v [m/s], v' [m/s^2], kappa [1/m], on the grid t_k = k * dt
    :param dt: grid step [s]
    :param timing: ``"time"`` (look up at the clock time) or ``"path"`` (at the projection)
    :param initial_heading: vehicle heading at reset [rad]
    :param corridor: default ``max_lateral_error`` of the scenario [m]
    """

    name: str
    table: np.ndarray
    dt: float
    timing: str
    initial_heading: float
    corridor: float = 4.0

    @property
    def initial_speed(self) -> float:
        """Reference speed at t = 0 [m/s]."""
        return float(self.table[0, L.R_V])


def _heading_profile(name: str, duration: float, speed: float, psi: Callable[[np.ndarray], np.ndarray],
                     psid: Callable[[np.ndarray], np.ndarray], psidd: Callable[[np.ndarray], np.ndarray],
                     initial_heading: float, corridor: float = 4.0) -> Reference:
    _check_speed(speed)
    n = int(np.ceil(duration / DT_REF)) + 1
    tf = np.arange((n - 1) * _FINE + 1) * (DT_REF / _FINE)
    heading = psi(tf)
    x = cumulative_simpson(speed * np.cos(heading), tf)  # x_d' = v_d cos(theta_d)
    y = cumulative_simpson(speed * np.sin(heading), tf)
    t = tf[::_FINE]
    table = np.zeros((n, L.N_REF))
    table[:, L.R_X], table[:, L.R_Y] = x[::_FINE], y[::_FINE]
    table[:, L.R_PSI] = heading[::_FINE]
    table[:, L.R_PSID] = psid(t)
    table[:, L.R_PSIDD] = psidd(t)
    table[:, L.R_V] = speed
    table[:, L.R_KAPPA] = table[:, L.R_PSID] / speed
    return Reference(name, table, DT_REF, "time", initial_heading, corridor)


def sine_heading(duration: float, amplitude: float | None = None, frequency: float = 1.0,
                 speed: float = 30.0, thesis_literal: bool = False) -> Reference:
    """Thesis Test Case 1: theta_d = A sin(w t), v_d constant.

    :param amplitude: A [rad]; default 5 degrees. The thesis writes "5 sin(t)" without units; five
        radians at 30 m/s is physically impossible, so it is only used with ``thesis_literal``.
    :param frequency: w [rad/s]
    :param speed: v_d [m/s]
    :param thesis_literal: use A = 5 rad, the thesis's literal number
    """
    if thesis_literal:
        if amplitude is not None:
            raise ValueError("sine_heading: give either amplitude or thesis_literal=True, not both")
        amp = 5.0
    else:
        amp = float(np.deg2rad(5.0)) if amplitude is None else float(amplitude)
    w = float(frequency)
    return _heading_profile("sine_heading", duration, speed,
                            lambda t: amp * np.sin(w * t),
                            lambda t: amp * w * np.cos(w * t),
                            lambda t: -amp * w * w * np.sin(w * t), 0.0)


def constant_heading(duration: float, heading: float = np.pi / 8, speed: float = 30.0,
                     initial_heading: float = 0.0) -> Reference:
    """Thesis Test Case 2: a heading step theta_d = ``heading`` from psi(0) = ``initial_heading``.

    Its corridor is 25 m: turning pi/8 at 30 m/s within 1 g drifts about 8 m off the line.

    :param heading: theta_d [rad] (thesis: pi/8)
    :param speed: v_d [m/s]
    :param initial_heading: vehicle heading at reset [rad] (thesis: 0)
    """
    return _heading_profile("constant_heading", duration, speed,
                            lambda t: np.full_like(t, heading), np.zeros_like, np.zeros_like,
                            float(initial_heading), corridor=25.0)


# --- geometric paths ---------------------------------------------------------------------------
def _check_speed(speed: float) -> None:
    positive("speed", speed, "m/s")


def _speed_profile(kappa: np.ndarray, speed: float, speed_profile: str,
                   max_lateral_accel: float) -> np.ndarray:
    _check_speed(speed)
    if choice("speed_profile", speed_profile, ("constant", "curvature")) == "constant":
        return np.full_like(kappa, speed)
    positive("max_lateral_accel", max_lateral_accel, "m/s^2")
    return np.minimum(speed, np.sqrt(max_lateral_accel / np.maximum(np.abs(kappa), 1e-9)))


def _path_reference(name: str, duration: float, s: np.ndarray, x: np.ndarray, y: np.ndarray,
                    psi: np.ndarray, kappa: np.ndarray, v: np.ndarray) -> Reference:
    """Resample a path given on an arc-length grid ``s`` (with speed ``v(s)``) onto the time grid.

    The path must already be at least as long as ``duration`` of travel.
    """
    table = np.zeros((int(np.ceil(duration / DT_REF)) + 1, L.N_REF))
    resample_path(s, x, y, psi, kappa, v, DT_REF, table)
    return Reference(name, table, DT_REF, "path", float(table[0, L.R_PSI]))


def resample_path(s: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray, kappa: np.ndarray,
                  v: np.ndarray, dt: float, out: np.ndarray) -> np.ndarray:
    """Fill the reference table ``out`` ((K, N_REF), time step ``dt`` [s]) with a path given on an
    arc-length grid ``s`` [m]: position [m], heading [rad], curvature [1/m], speed [m/s] > 0.
    Returns the arc length of every row [m].

    :raises ValueError: if the path is too short for K rows of travel, or not finite
    """
    t_of_s = cumulative_trapezoid(1.0 / v, s)
    duration = (out.shape[0] - 1) * dt
    if not (np.all(np.isfinite(t_of_s)) and np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("path samples must be finite, with speeds > 0")
    if t_of_s[-1] < duration - dt:  # the last row may lie up to dt past the end: held there
        raise ValueError(f"path lasts {t_of_s[-1]:.2f} s at its speed profile, shorter than the {duration:.2f} s "
                         "the table needs")
    t = np.arange(out.shape[0]) * dt
    sk = np.interp(t, t_of_s, s)
    out[:, L.R_X] = np.interp(sk, s, x)
    out[:, L.R_Y] = np.interp(sk, s, y)
    out[:, L.R_PSI] = np.interp(sk, s, np.unwrap(psi))
    out[:, L.R_KAPPA] = np.interp(sk, s, kappa)
    out[:, L.R_V] = np.interp(sk, s, v)
    out[:, L.R_VD] = np.gradient(out[:, L.R_V], dt)
    out[:, L.R_PSID] = out[:, L.R_KAPPA] * out[:, L.R_V]
    out[:, L.R_PSIDD] = np.gradient(out[:, L.R_PSID], dt)
    return sk


def _dense_curve(duration: float, speed: float, lap_length: float,
                 curve: Callable[[np.ndarray], tuple[np.ndarray, ...]], n_per_lap: int) -> tuple[np.ndarray, ...]:
    """Sample a closed curve u -> (x, y, x', y', x'', y'') over enough laps for ``duration``."""
    laps = int(np.ceil(speed * duration / lap_length)) + 1
    u = np.linspace(0.0, 2 * np.pi * laps, n_per_lap * laps + 1)
    x, y, dx, dy, ddx, ddy = curve(u)
    return _curve_geometry(u, x, y, dx, dy, ddx, ddy)


def _curve_geometry(u: np.ndarray, x: np.ndarray, y: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                    ddx: np.ndarray, ddy: np.ndarray) -> tuple[np.ndarray, ...]:
    speed_u = np.hypot(dx, dy)
    s = cumulative_trapezoid(speed_u, u)
    psi = np.arctan2(dy, dx)
    kappa = (dx * ddy - dy * ddx) / speed_u**3
    return s, x, y, psi, kappa


def circle(duration: float, radius: float = 50.0, speed: float = 15.0, direction: int = 1,
           speed_profile: str = "constant", max_lateral_accel: float = 4.0) -> Reference:
    """A circle from the origin, heading +x, centre (0, direction * radius).

    :param radius: R [m]
    :param speed: v_d [m/s]
    :param direction: +1 counter-clockwise (left turn), -1 clockwise
    """
    positive("radius", radius, "m")
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 or -1, got {direction!r}")
    r, d = float(radius), float(direction)

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        return (r * np.sin(u), d * r * (1 - np.cos(u)), r * np.cos(u), d * r * np.sin(u),
                -r * np.sin(u), d * r * np.cos(u))

    s, x, y, psi, kappa = _dense_curve(duration, speed, 2 * np.pi * r, curve, 2000)
    v = _speed_profile(kappa, speed, speed_profile, max_lateral_accel)
    return _path_reference("circle", duration, s, x, y, psi, kappa, v)


def figure_eight(duration: float, size: float = 40.0, speed: float = 10.0,
                 speed_profile: str = "constant", max_lateral_accel: float = 4.0) -> Reference:
    """A Gerono lemniscate x = a sin(u), y = a sin(u) cos(u), from the crossing point.

    :param size: a, half the length of the eight [m]
    :param speed: v_d (or its cap with ``speed_profile="curvature"``) [m/s]
    """
    positive("size", size, "m")
    a = float(size)

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        return (a * np.sin(u), 0.5 * a * np.sin(2 * u), a * np.cos(u), a * np.cos(2 * u),
                -a * np.sin(u), -2 * a * np.sin(2 * u))

    lap = float(np.sum(np.hypot(a * np.cos(np.linspace(0, 2 * np.pi, 4001)),
                                a * np.cos(2 * np.linspace(0, 2 * np.pi, 4001)))) * 2 * np.pi / 4001)
    s, x, y, psi, kappa = _dense_curve(duration, speed, lap, curve, 4000)
    v = _speed_profile(kappa, speed, speed_profile, max_lateral_accel)
    return _path_reference("figure_eight", duration, s, x, y, psi, kappa, v)


def _smoothstep5(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic 0->1 transition on [0, 1] and its first two derivatives (C2 at both ends)."""
    z = np.clip(z, 0.0, 1.0)
    return (10 * z**3 - 15 * z**4 + 6 * z**5, 30 * z**2 - 60 * z**3 + 30 * z**4,
            60 * z - 180 * z**2 + 120 * z**3)


def iso3888_2_centreline(x: np.ndarray, vehicle_width: float = 1.8) -> tuple[np.ndarray, ...]:
    """Centreline y(x), y'(x), y''(x) of the ISO 3888-2 obstacle-avoidance lane change.

    Sections: entry 12 m (lane width 1.1 w + 0.25), transition 13.5 m, offset lane 11 m (width
    w + 1), transition 12.5 m, exit 12 m; the offset lane's right edge is 1 m left of the entry
    lane's left edge. The centreline joins the lane centres by quintic (C2) transitions.
    """
    w = float(vehicle_width)
    offset = (1.1 * w + 0.25) / 2 + 1.0 + (w + 1.0) / 2
    x1, x2, x3, x4 = 12.0, 25.5, 36.5, 49.0
    up, dup, ddup = _smoothstep5((x - x1) / (x2 - x1))
    dn, ddn, dddn = _smoothstep5((x - x3) / (x4 - x3))
    y = offset * (up - dn)
    dy = offset * (dup / (x2 - x1) - ddn / (x4 - x3))
    ddy = offset * (ddup / (x2 - x1) ** 2 - dddn / (x4 - x3) ** 2)
    return y, dy, ddy


def double_lane_change(duration: float, speed: float = 60.0 / 3.6, vehicle_width: float = 1.8,
                       lead_in: float = 20.0, speed_profile: str = "constant",
                       max_lateral_accel: float = 4.0) -> Reference:
    """ISO 3888-2 double lane change, entered after a ``lead_in`` straight, then straight on.

    :param speed: v_d [m/s] (default 60 km/h)
    :param vehicle_width: w, sets the lane widths and the lateral offset [m]
    :param lead_in: straight before the entry gate [m]
    """
    _check_speed(speed)
    positive("vehicle_width", vehicle_width, "m")
    length = speed * duration + lead_in + 100.0
    xs = np.linspace(-lead_in, length, int(length / 0.05) + 1)
    y, dy, ddy = iso3888_2_centreline(xs, vehicle_width)
    s, x, yy, psi, kappa = _curve_geometry(xs, xs, y, np.ones_like(xs), dy, np.zeros_like(xs), ddy)
    v = _speed_profile(kappa, speed, speed_profile, max_lateral_accel)
    return _path_reference("double_lane_change", duration, s, x - x[0], yy, psi, kappa, v)


def load_waypoints(path: str | os.PathLike[str]) -> np.ndarray:
    """Read waypoints from a CSV file: rows ``x,y`` or ``x,y,speed`` [m, m, m/s]; one optional
    header line (the first with content); blank lines, ``#`` comments and a UTF-8 byte-order mark
    are skipped. Raises
    ValueError naming the file and line of the first bad row (not numbers, a wrong column count,
    NaN or inf)."""
    rows: list[list[float]] = []
    header = False
    try:
        with open(path, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise ValueError(f"cannot read waypoint file {os.fspath(path)!r}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"waypoint file {os.fspath(path)!r} is not UTF-8 text (byte {exc.start})") from exc
    for lineno, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        cells = [c.strip() for c in text.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and not header:
                header = True  # the first line with content may be a header
                continue
            raise ValueError(f"{os.fspath(path)}:{lineno}: not numbers: {text!r} "
                             "(expected 'x,y' or 'x,y,speed')") from None
        if len(values) not in (2, 3) or (rows and len(values) != len(rows[0])):
            raise ValueError(f"{os.fspath(path)}:{lineno}: expected 2 or 3 columns like the first "
                             f"row, got {len(values)}: {text!r}")
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{os.fspath(path)}:{lineno}: not finite (values must be finite numbers): {text!r}")
        rows.append(values)
    if not rows:
        raise ValueError(f"waypoint file {os.fspath(path)!r} has no rows")
    return np.array(rows)


def waypoints(duration: float, points: Any = None, speed: float = 10.0, smoothing: float = 0.0,
              speed_profile: str = "constant", max_lateral_accel: float = 4.0) -> Reference:
    """A path through user waypoints, smoothed by a cubic spline, straight on past the last one.

    :param points: (M, 2) array of x, y [m], or (M, 3) with a speed column [m/s], or the path of
        a CSV file with such rows; M >= 4
    :param speed: v_d, or its cap with ``speed_profile="curvature"`` (unused with a speed column) [m/s]
    :param smoothing: ``s`` of :func:`scipy.interpolate.splprep` (0 interpolates the points) [m^2]
    """
    if points is None:
        raise ValueError("scenario 'waypoints' needs points=: an (M, 2|3) array or a CSV file path")
    if isinstance(points, (str, os.PathLike)):
        pts = load_waypoints(points)
    else:
        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"waypoints points must be numbers, shape (M, 2) or (M, 3): {exc}") from None
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"waypoints points must have shape (M, 2) or (M, 3), got {pts.shape}")
    if pts.shape[0] < 4:
        raise ValueError(f"waypoints needs at least 4 points for a cubic spline, got {pts.shape[0]}")
    if not np.all(np.isfinite(pts)):
        bad = int(np.argwhere(~np.isfinite(pts))[0, 0])
        raise ValueError(f"waypoints point {bad} is not finite: {pts[bad].tolist()}")
    steps = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    if np.any(steps <= 1e-9):
        bad = int(np.argmax(steps <= 1e-9))
        raise ValueError(f"waypoints {bad} and {bad + 1} coincide: {pts[bad, :2].tolist()}")
    if not (np.isfinite(smoothing) and smoothing >= 0):
        raise ValueError(f"smoothing must be >= 0, got {smoothing!r}")
    from scipy.interpolate import splev, splprep  # only waypoints need it: not at start-up

    chord = np.concatenate([[0.0], np.cumsum(steps)])
    tck, _ = splprep([pts[:, 0], pts[:, 1]], u=chord / chord[-1], s=float(smoothing), k=3)
    u = np.linspace(0.0, 1.0, max(2000, int(chord[-1] / 0.05)))
    x, y = splev(u, tck)
    dx, dy = splev(u, tck, der=1)
    ddx, ddy = splev(u, tck, der=2)
    s, x, y, psi, kappa = _curve_geometry(u, np.asarray(x), np.asarray(y), np.asarray(dx),
                                          np.asarray(dy), np.asarray(ddx), np.asarray(ddy))
    if pts.shape[1] == 3:
        if np.any(pts[:, 2] <= 0):
            raise ValueError("waypoints speed column must be > 0 m/s everywhere")
        v = np.interp(u, chord / chord[-1], pts[:, 2])
    else:
        v = _speed_profile(kappa, speed, speed_profile, max_lateral_accel)
    # straight on along the final tangent, long enough for the whole duration
    extra = float(v[-1]) * duration + 100.0
    ext = np.linspace(0.0, extra, int(extra / 0.05) + 2)[1:]
    s = np.concatenate([s, s[-1] + ext])
    x = np.concatenate([x, x[-1] + ext * np.cos(psi[-1])])
    y = np.concatenate([y, y[-1] + ext * np.sin(psi[-1])])
    psi = np.concatenate([psi, np.full_like(ext, psi[-1])])
    kappa = np.concatenate([kappa, np.zeros_like(ext)])
    v = np.concatenate([v, np.full_like(ext, v[-1])])
    return _path_reference("waypoints", duration, s, x, y, psi, kappa, v)


SCENARIOS: dict[str, Callable[..., Reference]] = {
    "sine_heading": sine_heading,
    "constant_heading": constant_heading,
    "circle": circle,
    "double_lane_change": double_lane_change,
    "figure_eight": figure_eight,
    "waypoints": waypoints,
}
#: the fixed scenarios that need no user input (all but ``waypoints``): the thesis's two test
#: cases, then the geometric paths
NAMED_SCENARIOS: tuple[str, ...] = tuple(name for name in SCENARIOS if name != "waypoints")


def scenario_options(name: str) -> tuple[str, ...]:
    """The keyword options a scenario accepts."""
    return tuple(p for p in inspect.signature(SCENARIOS[name]).parameters if p != "duration")


def build_reference(name: str, duration: float, **options: Any) -> Reference:
    """Build scenario ``name`` covering ``duration`` seconds of nominal travel.

    Unknown scenarios and options raise ValueError naming the valid choices.
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    valid = scenario_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(map(repr, unknown))} for scenario {name!r}; "
                         f"valid options: {', '.join(valid)}")
    return SCENARIOS[name](duration, **options)
