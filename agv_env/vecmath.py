"""Scalar math the compiler can vectorize across vehicles: arctangent, sine and cosine written out
in plain arithmetic (no library call, no data-dependent branch), and min/max/clip helpers that
inline.

The kernels' loops over vehicles call libm one value at a time; a call stops the loop vectorizer,
and libm's atan and sincos were a third of a physics step. These are the Cephes algorithms
(S. L. Moshier, *Methods and Programs for Mathematical Functions*, 1989): range reduction, then a
rational (atan) or polynomial (sin, cos) approximation, with every branch turned into a select so
that one loop body serves all lanes. Accuracy against glibc, measured over 2e6 arguments in
``tests/physics/test_vecmath.py``: within 1 ulp (atan) and 2 ulp (sin, cos, for |x| <= 1e4 rad;
the reduction's three-part pi/4 is exact to about 1e9 rad). Both the single env and the vector
envs compute with these, so a vector sub-env still follows the single env bit for bit.

``fmin``/``fmax`` return exactly what Python's and numba's ``min``/``max`` of two floats return,
NaNs and ties included (the first argument unless the second is strictly smaller / larger); the
builtins compile to out-of-line calls in numba, these to one compare and select.
"""

from __future__ import annotations

import math

from numba import njit

_inline = njit(inline="always", cache=True, nogil=True, error_model="numpy")

# atan (Cephes atan.c): argument reduction points and the rational approximation on [0, 0.66]
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - float(pi/2)
_AP0, _AP1, _AP2 = -8.750608600031904122785e-01, -1.615753718733365076637e1, -7.500855792314704667340e1
_AP3, _AP4 = -1.228866684490136173410e2, -6.485021904942025371773e1
_AQ0, _AQ1, _AQ2 = 2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2
_AQ3, _AQ4 = 4.853903996359136964868e2, 1.945506571482613964425e2
_PIO2 = 1.57079632679489661923
_PIO4 = 0.785398163397448309616

# sin, cos (Cephes sin.c): pi/4 in three parts for the reduction, and the two polynomials on [0, pi/4]
_FOPI = 1.27323954473516268615  # 4 / pi
_DP1, _DP2, _DP3 = 7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15
_S0, _S1, _S2 = 1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6
_S3, _S4, _S5 = -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1
_C0, _C1, _C2 = -1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7
_C3, _C4, _C5 = 2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2

__all__ = ["atan", "clip", "fmax", "fmin", "sincos"]


@_inline
def fmin(a, b):  # type: ignore[no-untyped-def]
    """min(a, b) of two floats, as the builtin: a unless b < a."""
    return b if b < a else a


@_inline
def fmax(a, b):  # type: ignore[no-untyped-def]
    """max(a, b) of two floats, as the builtin: a unless b > a."""
    return b if b > a else a


@_inline
def clip(x, lo, hi):  # type: ignore[no-untyped-def]
    """min(max(x, lo), hi), as the builtins (a NaN x stays NaN)."""
    return fmin(fmax(x, lo), hi)


@_inline
def atan(x):  # type: ignore[no-untyped-def]
    """Arctangent [rad], within 1 ulp of libm's."""
    ax = abs(x)
    big = ax > _T3P8
    mid = ax > 0.66
    # reduce: atan(x) = pi/2 + atan(-1/x) (big), pi/4 + atan((x-1)/(x+1)) (mid), one division either way
    num = -1.0 if big else (ax - 1.0 if mid else ax)
    den = ax if big else (ax + 1.0 if mid else 1.0)
    z = num / den
    y0 = _PIO2 if big else (_PIO4 if mid else 0.0)
    corr = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    zz = z * z
    p = (((_AP0 * zz + _AP1) * zz + _AP2) * zz + _AP3) * zz + _AP4
    q = ((((zz + _AQ0) * zz + _AQ1) * zz + _AQ2) * zz + _AQ3) * zz + _AQ4
    r = y0 + ((z * (zz * p / q) + z) + corr)
    return math.copysign(r, x)  # odd, -0 included


@_inline
def sincos(x):  # type: ignore[no-untyped-def]
    """(sin x, cos x), each within 2 ulp of libm's for |x| <= 1e4."""
    ax = abs(x)
    y = math.floor(ax * _FOPI)  # the octant
    j = int(y)
    odd = j & 1  # map odd octants to the next even one: z in [-pi/4, pi/4]
    j = (j + odd) & 7
    y = y + odd
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((_S0 * zz + _S1) * zz + _S2) * zz + _S3) * zz + _S4) * zz + _S5)
    pc = 1.0 - 0.5 * zz + zz * zz * (((((_C0 * zz + _C1) * zz + _C2) * zz + _C3) * zz + _C4) * zz + _C5)
    swap = (j == 2) | (j == 6)  # after the odd-octant shift j is 0, 2, 4 or 6
    sn = pc if swap else ps
    cs = ps if swap else pc
    sneg = (j > 3) != (x < 0.0)
    cneg = (j == 2) | (j == 4)
    return (-sn if sneg else sn), (-cs if cneg else cs)
