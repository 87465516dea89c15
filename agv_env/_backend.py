"""Which compiled kernels the core runs, and where they come from.

The kernels of :mod:`agv_env._kernels` are compiled from one source in two ways:

- **ahead of time** (``aot``): at install, ``setup.py`` compiles the serial kernels (a step, the
  initial state, a road) with numba's ``pycc`` into the extension module ``agv_env._aot``. It
  loads like any C extension, without numba: a fresh process that makes a single env and steps
  it never imports numba nor loads a JIT cache (see ``benchmarks/bench_env.py``, cold start).
- **just in time** (``jit``): numba's ``njit``, cached on disk. The vector envs of more than
  :data:`SERIAL_MAX_ENVS` sub-envs always run this way (the parallel kernel: ``pycc`` compiles no
  ``prange``), and so does everything when no usable ahead-of-time module is there.

A vector env of up to :data:`SERIAL_MAX_ENVS` sub-envs runs the serial kernels, as a single env
does: that few vehicles give numba's thread pool too little work per step to share, so one
thread steps them as fast on an idle machine, and several times faster while other processes
keep the cores busy (its threads then wait on each other: docs/performance.md).

A single env (one vehicle) takes the ahead-of-time module when it was built from the very kernel
sources beside it: the module carries a stamp of those files' bytes and is ignored when they
changed since (an edit in a development checkout: ``make aot`` rebuilds it). Both ways run the
same LLVM code on IEEE doubles without fast-math, so they agree bit for bit (tested).

``AGV_ENV_KERNELS`` (environment variable) overrides the choice: ``auto`` (default), ``jit``
(never the ahead-of-time module) or ``aot`` (raise when it cannot be used). With
``NUMBA_DISABLE_JIT=1``, ``auto`` runs the plain-Python kernels, as numba does.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

# Every file the compiled kernels are built from (the modules agv_env._kernels imports, itself
# included; a test checks the list is complete). Their bytes make the stamp.
from agv_env.jitcache import KERNEL_SOURCES

ENV_VAR = "AGV_ENV_KERNELS"
CHOICES = ("auto", "aot", "jit")
AOT_MODULE = "_aot"  # agv_env._aot: the extension setup.py builds
#: vector envs of up to this many sub-envs run the serial kernels (see above). Measured here (two
#: cores): one thread steps 2-8 vehicles 1.0-1.2x as fast as numba's pool alone, 4x as fast beside
#: a second process doing the same; from 16 vehicles the pool is faster alone
SERIAL_MAX_ENVS = 8
__all__ = ["AOT_MODULE", "CHOICES", "ENV_VAR", "KERNEL_SOURCES", "SERIAL_MAX_ENVS", "Kernels", "aot_status",
           "kernel_status", "kernels", "source_stamp"]


class Kernels(NamedTuple):
    """The entry points of :mod:`agv_env._kernels` and how they were compiled."""

    step: Callable[..., int]  #: _kernels.step_serial / step_parallel
    init: Callable[..., None]  #: _kernels.init_rows
    build_road: Callable[..., float]  #: _kernels.build_road
    build_roads: Callable[..., None]  #: _kernels.build_roads_serial / build_roads_parallel
    origin: str  #: "aot" or "jit"


def source_stamp(folder: Path | None = None) -> int:
    """A 60-bit digest of the kernel sources' bytes (``KERNEL_SOURCES`` in ``folder``, by default
    this package's): what the ahead-of-time module is checked against."""
    folder = Path(__file__).parent if folder is None else folder
    h = hashlib.sha256()
    for name in KERNEL_SOURCES:
        h.update(name.encode())
        h.update((folder / name).read_bytes())
    return int(h.hexdigest()[:15], 16)


def _choice() -> str:
    choice = os.environ.get(ENV_VAR, "auto").strip().lower() or "auto"
    if choice not in CHOICES:
        raise ValueError(f"{ENV_VAR}={os.environ[ENV_VAR]!r} is not valid; choose one of {', '.join(CHOICES)}")
    return choice


@functools.lru_cache(maxsize=1)
def _aot() -> tuple[Any, str]:
    """(the ahead-of-time module or None, why)."""
    try:
        module = importlib.import_module(f"agv_env.{AOT_MODULE}")
        built = int(module.stamp())
    except Exception as e:  # not there, or not ours (no stamp): either way the JIT runs
        return None, (f"not built ({type(e).__name__}: {e}); it is compiled at install when numba's pycc "
                      "and a C compiler are there (make aot rebuilds it)")
    try:
        current = source_stamp()
    except OSError as e:
        return None, f"cannot be checked against the kernel sources ({e})"
    if built != current:
        return None, "stale: the kernel sources changed after it was built (make aot rebuilds it)"
    return module, "built from these kernel sources"


def aot_status() -> tuple[bool, str]:
    """Whether a single env runs the ahead-of-time kernels, and why (or why not)."""
    choice = _choice()
    if choice == "jit":
        return False, f"{ENV_VAR}=jit"
    if choice == "auto" and os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return False, "NUMBA_DISABLE_JIT is set: the plain-Python kernels run"
    module, why = _aot()
    return module is not None, why


def kernel_status() -> dict[str, str]:
    """Which kernels the envs run, and why: ``single_env`` (``"aot"``: compiled ahead of time at
    install; ``"jit"``: numba's JIT; ``"python"``: plain Python under ``NUMBA_DISABLE_JIT``),
    ``vector_envs`` (those of more than :data:`SERIAL_MAX_ENVS` sub-envs: always numba's parallel
    JIT, or plain Python; smaller ones run the single env's kernels) and ``why``."""
    use, why = aot_status()
    plain = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")
    return {"single_env": "aot" if use else "python" if plain else "jit",
            "vector_envs": "python" if plain else "jit", "why": why}


def kernels(parallel: bool) -> Kernels:
    """The serial kernels (``parallel=False``: one vehicle, or a few) or the parallel ones.

    :raises RuntimeError: ``AGV_ENV_KERNELS=aot`` and the ahead-of-time module is not usable
    """
    if not parallel:
        use, why = aot_status()
        if use:
            m = _aot()[0]
            return Kernels(m.step, m.init, m.build_road, m.build_roads, "aot")
        if _choice() == "aot":
            raise RuntimeError(f"{ENV_VAR}=aot, but the ahead-of-time kernels cannot be used: {why}")
    from agv_env.jitcache import clear_stale

    folder = Path(__file__).parent
    clear_stale(folder, [folder / name for name in KERNEL_SOURCES])  # before numba loads any cached kernel
    from agv_env import _kernels as K  # imports numba

    return Kernels(K.step_parallel if parallel else K.step_serial, K.init_rows, K.build_road,
                   K.build_roads_parallel if parallel else K.build_roads_serial, "jit")

