"""Tracking and step-response metrics, shared by tuning, tests and benchmarks (docs/benchmark.md#method).

Every function takes sampled signals (time first) and returns plain floats or a documented dict,
in the style of python-control. Integrals use the trapezoid rule on the given samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "ITAE_FAIL_ERROR",
    "channel_metrics",
    "episode_metrics",
    "itae",
    "step_info",
    "thesis_itae",
]

ITAE_FAIL_ERROR = np.pi + 10.0  # error assumed after a failed (terminated) run: pi rad + 10 m/s


def _check(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    if t.ndim != 1 or e.shape[0] != t.shape[0]:
        raise ValueError(f"time must be 1-D and the signal's first axis must match it: {t.shape} vs {e.shape}")
    if t.shape[0] < 2:
        raise ValueError("metrics need at least two samples")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise ValueError("metrics got non-finite samples")
    return t, e


def itae(t: np.ndarray, e: np.ndarray) -> np.ndarray | float:
    """Integral of time-weighted absolute error, int t |e| dt (along the first axis)."""
    t, e = _check(t, e)
    w = np.abs(e) * t.reshape((-1,) + (1,) * (e.ndim - 1))
    return np.trapezoid(w, t, axis=0)


def thesis_itae(t: np.ndarray, heading_error: np.ndarray, speed_error: np.ndarray,
                terminated_at: np.ndarray | float | None = None, horizon: float | None = None) -> np.ndarray | float:
    """The thesis's tuning cost (eq. 3.92): J = int t (|e_heading| + |e_speed|) dt.

    A run that ended early at ``terminated_at`` is charged as if the error had stayed at
    ``ITAE_FAIL_ERROR`` until ``horizon``: a large, finite cost that still ranks later failures
    better than earlier ones.
    """
    j = itae(t, np.abs(np.asarray(heading_error)) + np.abs(np.asarray(speed_error)))
    if terminated_at is not None:
        if horizon is None:
            raise ValueError("thesis_itae: terminated_at needs horizon")
        tf = np.asarray(terminated_at, dtype=float)
        j = j + np.where(np.isfinite(tf), ITAE_FAIL_ERROR * 0.5 * (horizon**2 - np.minimum(tf, horizon) ** 2), 0.0)
    return j


def rms(t: np.ndarray, e: np.ndarray) -> float:
    """Root mean square over time, sqrt(int e^2 dt / (t_end - t_0)): the one RMS of every metric
    and report of the project (trapezoidal, so uneven sampling is weighted by time)."""
    t, e = _check(t, e)
    return float(np.sqrt(np.trapezoid(np.square(e), t) / (t[-1] - t[0])))


def channel_metrics(t: np.ndarray, e: np.ndarray) -> dict[str, float]:
    """Error metrics of one channel.

    :return: ``iae`` int |e|, ``ise`` int e^2, ``itae`` int t|e|, ``itse`` int t e^2, ``rms``,
        ``max_abs``, ``final_abs`` (|e| at the last sample)
    """
    t, e = _check(t, e)
    return {
        "iae": float(np.trapezoid(np.abs(e), t)),
        "ise": float(np.trapezoid(e**2, t)),
        "itae": float(np.trapezoid(t * np.abs(e), t)),
        "itse": float(np.trapezoid(t * e**2, t)),
        "rms": rms(t, e),
        "max_abs": float(np.max(np.abs(e))),
        "final_abs": float(abs(e[-1])),
    }


def episode_metrics(t: np.ndarray, heading_error: np.ndarray, speed_error: np.ndarray, lateral_error: np.ndarray,
                    u: np.ndarray, u_limits: Sequence[float], terminated: bool,
                    compute_times: np.ndarray | None = None) -> dict[str, Any]:
    """Every tracking metric of one episode.

    :param t: sample times [s], (T,)
    :param u: the physical inputs applied, (T, 2) [steering, drive]
    :param u_limits: the saturation limit of each input (same units as ``u``)
    :param terminated: the episode left the corridor or went non-finite
    :param compute_times: policy compute time per step [s], optional
    :return: ``heading`` and ``speed`` (dicts of :func:`channel_metrics`), ``lateral_rms``,
        ``lateral_max``, ``effort`` int u^2 dt per input, ``total_variation`` sum |du| per input
        (chattering), ``saturation_fraction`` per input (share of steps within 0.1 % of the limit),
        ``success``, and ``compute_p50_s``/``compute_p99_s`` when compute times are given
    """
    t, u = _check(t, u)
    lat = np.asarray(lateral_error, dtype=float)
    lim = np.asarray(u_limits, dtype=float)
    out: dict[str, Any] = {
        "heading": channel_metrics(t, heading_error),
        "speed": channel_metrics(t, speed_error),
        "lateral_rms": rms(t, lat),
        "lateral_max": float(np.max(np.abs(lat))),
        "effort": np.trapezoid(u**2, t, axis=0).tolist(),
        "total_variation": np.sum(np.abs(np.diff(u, axis=0)), axis=0).tolist(),
        "saturation_fraction": np.mean(np.abs(u) >= 0.999 * lim, axis=0).tolist(),
        "success": not terminated,
    }
    if compute_times is not None and len(compute_times):
        ct = np.asarray(compute_times, dtype=float)
        out["compute_p50_s"] = float(np.percentile(ct, 50))
        out["compute_p99_s"] = float(np.percentile(ct, 99))
    return out


def step_info(t: np.ndarray, y: np.ndarray, y_final: float | None = None, y_initial: float | None = None,
              settling_threshold: float = 0.02, rise_limits: tuple[float, float] = (0.1, 0.9)) -> dict[str, float]:
    """Step-response characteristics, defined as ``control.step_info`` / MATLAB ``stepinfo``.

    The response is normalized by its step ``y_final - y_initial`` (defaults: last and first
    sample), so steps down and heading steps of any size are handled alike.

    :return: ``rise_time`` (10 %->90 % of the step, interpolated), ``settling_time`` (first time
        after which |y - y_final| stays within ``settling_threshold`` of the step), ``overshoot``
        [%], ``undershoot`` [%], ``peak``, ``peak_time``, ``steady_state_value``
    """
    t, y = _check(t, y)
    y0 = float(y[0]) if y_initial is None else float(y_initial)
    yf = float(y[-1]) if y_final is None else float(y_final)
    step = yf - y0
    if step == 0:
        raise ValueError("step_info: the response has no step (y_final == y_initial)")
    z = (y - y0) / step  # normalized: 0 -> 1
    lo, hi = rise_limits

    def crossing(level: float) -> float:
        k = int(np.argmax(z >= level))
        if z[k] < level:
            return float("nan")
        if k == 0:
            return float(t[0])
        return float(t[k - 1] + (level - z[k - 1]) * (t[k] - t[k - 1]) / (z[k] - z[k - 1]))

    rise = crossing(hi) - crossing(lo)
    outside = np.flatnonzero(np.abs(z - 1.0) > settling_threshold)
    if outside.size == 0:
        settling = float(t[0])
    elif outside[-1] == len(t) - 1:
        settling = float("nan")
    else:
        settling = float(t[outside[-1] + 1])
    k_peak = int(np.argmax(z))
    return {
        "rise_time": rise,
        "settling_time": settling - float(t[0]) if np.isfinite(settling) else settling,
        "overshoot": float(max(0.0, (z.max() - 1.0) * 100.0)),
        "undershoot": float(max(0.0, -z.min() * 100.0)),
        "peak": float(y[k_peak]),
        "peak_time": float(t[k_peak]),
        "steady_state_value": yf,
    }
