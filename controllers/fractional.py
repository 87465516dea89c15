"""Fractional-order operators s^alpha: Oustaloup and refined Oustaloup approximations (as in
FOMCON's ``oustapp``), their discretization into second-order sections, and Grünwald-Letnikov
weights.

Oustaloup (order N, band [wb, wh], 2N + 1 pole-zero pairs, FOMCON's formula):

    s^a ~ K prod_{k=-N..N} (s + w'_k) / (s + w_k),   K = wh^a,
    w'_k = wb (wh/wb)^((k + N + (1 - a)/2) / (2N + 1)),  w_k = wb (wh/wb)^((k + N + (1 + a)/2) / (2N + 1))

Refined Oustaloup (Xue, Chen, Atherton 2007; FOMCON ``'ref'``, b = 10, d = 9): the product above
with unit gain, times (d wh / b)^a (d s^2 + b wh s) / (d (1 - a) s^2 + b wh s + d a).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = [
    "FOMCON_BAND",
    "discrete_operator",
    "grunwald_weights",
    "oustaloup_zpk",
]

FOMCON_BAND = (1e-3, 1e3)  # FOMCON's default approximation band [rad/s]
REFINED_B, REFINED_D = 10.0, 9.0


def _check(alpha: float, band: tuple[float, float], order: int) -> None:
    wb, wh = band
    if not (np.isfinite(alpha) and -1.0 <= alpha <= 1.0):
        raise ValueError(f"fractional order must be in [-1, 1], got {alpha!r}")
    if not (0 < wb < wh and np.isfinite(wh)):
        raise ValueError(f"band must satisfy 0 < wb < wh, got {band!r}")
    if not (isinstance(order, (int, np.integer)) and order >= 1):
        raise ValueError(f"approximation order N must be an integer >= 1, got {order!r}")


def oustaloup_zpk(alpha: float, band: tuple[float, float] = FOMCON_BAND, order: int = 5,
                  refined: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Continuous zeros, poles and gain approximating s^alpha on ``band`` (see module doc).

    :param alpha: order in [-1, 1]
    :param band: (wb, wh) [rad/s]
    :param order: N (2N + 1 pole-zero pairs)
    :param refined: the refined filter (adds the quadratic factor), else Oustaloup's
    """
    _check(alpha, band, order)
    wb, wh = band
    k = np.arange(-order, order + 1)
    n2 = 2 * order + 1
    zeros = -wb * (wh / wb) ** ((k + order + 0.5 * (1 - alpha)) / n2)
    poles = -wb * (wh / wb) ** ((k + order + 0.5 * (1 + alpha)) / n2)
    if not refined:
        return zeros, poles, float(wh**alpha)
    b, d = REFINED_B, REFINED_D
    quad_zeros = np.array([0.0, -b * wh / d])
    quad_poles = np.roots([d * (1 - alpha), b * wh, d * alpha]) if alpha != 1 else np.array([-alpha * d / (b * wh)])
    gain = (d * wh / b) ** alpha * d / (d * (1 - alpha)) if alpha != 1 else (d * wh / b) * d / (b * wh)
    return np.concatenate([zeros, quad_zeros]), np.concatenate([poles, quad_poles]), float(gain)


def discrete_operator(alpha: float, dt: float, band: tuple[float, float] = FOMCON_BAND, order: int = 5,
                      refined: bool = True) -> np.ndarray:
    """Second-order sections (``scipy.signal`` ``sos`` layout, (n_sections, 6)) of s^alpha
    sampled every ``dt`` seconds.

    Integer orders are exact: alpha = 0 is the identity, alpha = 1 the backward difference
    (1 - z^-1)/dt. Otherwise the (refined) Oustaloup filter is mapped by Tustin's rule; keep
    ``wh`` below the Nyquist frequency pi/dt, where the approximation still means something.
    """
    _check(alpha, band, order)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    if alpha == 0.0:
        return np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    if alpha == 1.0:
        return np.array([[1.0 / dt, -1.0 / dt, 0.0, 1.0, 0.0, 0.0]])
    z, p, k = oustaloup_zpk(alpha, band, order, refined)
    zd, pd, kd = signal.bilinear_zpk(z, p, k, fs=1.0 / dt)
    return signal.zpk2sos(zd, pd, kd)


def grunwald_weights(alpha: float, memory: int) -> np.ndarray:
    """Grünwald-Letnikov weights w_j = (-1)^j binom(alpha, j), j = 0..memory-1, so that
    D^alpha e(t_k) ~ dt^-alpha sum_j w_j e(t_{k-j}) (short memory: truncated after ``memory``)."""
    if not (isinstance(memory, (int, np.integer)) and memory >= 1):
        raise ValueError(f"memory must be an integer >= 1 sample, got {memory!r}")
    w = np.empty(memory)
    w[0] = 1.0
    for j in range(1, memory):
        w[j] = w[j - 1] * (1.0 - (alpha + 1.0) / j)
    return w
