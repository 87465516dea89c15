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

__all__ = [
    "FOMCON_BAND",
    "discrete_operator",
    "discrete_operators",
    "grunwald_weights",
    "oustaloup_zpk",
    "sos_steady_state",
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
    sampled every ``dt`` seconds; see :func:`discrete_operators`."""
    return discrete_operators(np.array([alpha]), dt, band, order, refined)[0]


def discrete_operators(alphas: np.ndarray, dt: float, band: tuple[float, float] = FOMCON_BAND, order: int = 5,
                       refined: bool = True) -> np.ndarray:
    """Second-order sections of s^alpha for every order in ``alphas`` at once: (..., n_sections, 6).

    Integer orders are exact: alpha = 0 is the identity, alpha = 1 the backward difference
    (1 - z^-1)/dt (padded with identity sections). Otherwise each factor of the (refined)
    Oustaloup filter is mapped by Tustin's rule s = (2/dt)(1 - z^-1)/(1 + z^-1) in closed form,
    first-order factors paired into biquads. Keep ``wh`` below the Nyquist frequency pi/dt.
    """
    a = np.asarray(alphas, dtype=float)
    for alpha in a.ravel():
        _check(float(alpha), band, order)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    wb, wh = band
    c = 2.0 / dt
    k = np.arange(-order, order + 1)
    n2 = 2 * order + 1
    ai = a[..., None]
    zeros = wb * (wh / wb) ** ((k + order + 0.5 * (1 - ai)) / n2)  # factors (s + zeros) / (s + poles)
    poles = wb * (wh / wb) ** ((k + order + 0.5 * (1 + ai)) / n2)
    # Tustin of (s + w): (c + w) + (w - c) z^-1
    num1 = np.stack([c + zeros, zeros - c], -1)
    den1 = np.stack([c + poles, poles - c], -1)
    gain = np.where(refined, (REFINED_D * wh / REFINED_B) ** a, wh**a)
    sections = []
    for j in range(0, n2, 2):  # pair first-order factors into biquads
        if j + 1 < n2:
            num = _polymul1(num1[..., j, :], num1[..., j + 1, :])
            den = _polymul1(den1[..., j, :], den1[..., j + 1, :])
        else:
            num = np.concatenate([num1[..., j, :], np.zeros((*a.shape, 1))], -1)
            den = np.concatenate([den1[..., j, :], np.zeros((*a.shape, 1))], -1)
        sections.append((num, den))
    if refined:  # (d s^2 + b wh s) / (d (1 - a) s^2 + b wh s + d a)
        b_, d_ = REFINED_B, REFINED_D
        one = np.ones_like(a)
        sections.append((_tustin2(d_ * one, b_ * wh * one, 0.0 * one, c),
                         _tustin2(d_ * (1 - a), b_ * wh * one, d_ * a, c)))
    nums = np.stack([s[0] for s in sections], -2)
    dens = np.stack([s[1] for s in sections], -2)
    nums = nums / dens[..., :1]
    dens = dens / dens[..., :1]
    nums[..., 0, :] *= gain[..., None]
    sos = np.concatenate([nums, dens], -1)
    identity = np.zeros(sos.shape[-2:])
    identity[:, 0] = identity[:, 3] = 1.0
    diff = identity.copy()
    diff[0, :3] = [1.0 / dt, -1.0 / dt, 0.0]
    sos = np.where((a == 0.0)[..., None, None], identity, sos)
    return np.where((a == 1.0)[..., None, None], diff, sos)


def _polymul1(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(p0 + p1 x)(q0 + q1 x) -> three coefficients, batched."""
    return np.stack([p[..., 0] * q[..., 0], p[..., 0] * q[..., 1] + p[..., 1] * q[..., 0], p[..., 1] * q[..., 1]], -1)


def _tustin2(n2: np.ndarray, n1: np.ndarray, n0: np.ndarray, c: float) -> np.ndarray:
    """n2 s^2 + n1 s + n0 with s = c (1 - z^-1)/(1 + z^-1), times (1 + z^-1)^2, in powers of z^-1."""
    return np.stack([n2 * c * c + n1 * c + n0, 2 * (n0 - n2 * c * c), n2 * c * c - n1 * c + n0], -1)


def sos_steady_state(sos: np.ndarray) -> np.ndarray:
    """Transposed-direct-form-II states of a cascade at rest under a unit constant input:
    (..., n_sections, 2), like ``scipy.signal.sosfilt_zi`` but batched."""
    b0, b1, b2, a1, a2 = (sos[..., j] for j in (0, 1, 2, 4, 5))
    g = (b0 + b1 + b2) / (1.0 + a1 + a2)  # DC gain of each section
    x = np.cumprod(np.concatenate([np.ones((*g.shape[:-1], 1)), g[..., :-1]], -1), -1)  # input of each section
    y = g * x
    return np.stack([(b1 + b2) * x - (a1 + a2) * y, b2 * x - a2 * y], -1)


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
