"""agv_env.vecmath against libm: the accuracy its docstring states, the builtins' min/max
semantics, and that the body loop that uses them is the one the compiler vectorizes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from agv_env import vecmath as VM


@njit
def _atan(x, out):  # type: ignore[no-untyped-def]
    for k in range(x.shape[0]):
        out[k] = VM.atan(x[k])


@njit
def _sincos(x, s, c):  # type: ignore[no-untyped-def]
    for k in range(x.shape[0]):
        s[k], c[k] = VM.sincos(x[k])


def _ulp(got: np.ndarray, want: np.ndarray) -> float:
    return float((np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))).max())


def test_atan_within_one_ulp_of_libm() -> None:
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-50.0, 50.0, 1_000_001), rng.standard_normal(200_000) * 3,
                        np.geomspace(1e-300, 1e300, 20_000), -np.geomspace(1e-300, 1e300, 20_000),
                        [0.0, -0.0, 0.66, -0.66, 2.414213562373095, 1e-8, np.inf, -np.inf]])
    got = np.empty_like(x)
    _atan(x, got)
    assert _ulp(got, np.arctan(x)) <= 1.0
    assert np.signbit(got[x == 0.0]).tolist() == np.signbit(x[x == 0.0]).tolist()  # atan(-0) = -0
    nan = np.empty(1)
    _atan(np.array([np.nan]), nan)
    assert np.isnan(nan[0])


def test_sincos_within_two_ulp_of_libm_to_1e4_rad() -> None:
    rng = np.random.default_rng(1)
    x = np.concatenate([np.linspace(-1e4, 1e4, 2_000_001), rng.uniform(-7.0, 7.0, 200_000),
                        [0.0, -0.0, math.pi / 4, math.pi / 2, math.pi, -math.pi, 1e-9]])
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos(x, s, c)
    # relative to the magnitude 1 of the functions: near their zeros a 2-ulp-of-1 error is the scale
    assert float(np.abs(s - np.sin(x)).max()) <= 2 * np.spacing(1.0)
    assert float(np.abs(c - np.cos(x)).max()) <= 2 * np.spacing(1.0)
    big = np.abs(np.sin(x)) > 1e-3  # and relative where they are not small
    assert _ulp(s[big], np.sin(x[big])) <= 2.0
    big = np.abs(np.cos(x)) > 1e-3
    assert _ulp(c[big], np.cos(x[big])) <= 2.0


@njit
def _minmax(a, b):  # type: ignore[no-untyped-def]
    return VM.fmin(a, b), min(a, b), VM.fmax(a, b), max(a, b), VM.clip(a, -1.0, b), min(max(a, -1.0), b)


def test_fmin_fmax_clip_return_what_the_builtins_return() -> None:
    values = [-2.0, -1.0, -0.0, 0.0, 0.5, 1.0, 3.0, math.inf, -math.inf, math.nan]
    for a in values:
        for b in values:
            fmin, bmin, fmax, bmax, clip, bclip = _minmax(a, b)
            for mine, builtin in ((fmin, bmin), (fmax, bmax), (clip, bclip)):
                assert (math.isnan(mine) and math.isnan(builtin)) or (
                    mine == builtin and math.copysign(1, mine) == math.copysign(1, builtin)), (a, b)


@pytest.mark.slow  # 3-6 s in a cold-cache run of the suite (pytest --durations)
def test_body_loop_is_vectorized() -> None:
    """The speed of the vector envs rests on this loop running packed (AVX) arithmetic; a change
    that stops the compiler vectorizing it (a call, a branch it cannot turn into a select, one
    array read and written in place) shows here as no packed double operations."""
    import re

    from agv_env import _kernels as K

    @njit(error_model="numpy")  # uncached, so the assembly is inspectable: the full block's loop only
    def body(src, dst):  # type: ignore[no-untyped-def]
        K._rk4_lanes(0, False, src, dst, 0, K.BLOCK, 0.005)

    src = np.zeros(K.BODY_ROWS * K.BLOCK)
    body(src, np.zeros_like(src))
    asm = "\n".join(body.inspect_asm().values())
    packed = re.findall(r"\b(?:v?(?:mul|add|sub|div|fmadd\w*))pd\s+%[xyz]mm", asm)
    assert len(packed) > 100, f"{len(packed)} packed double operations"
