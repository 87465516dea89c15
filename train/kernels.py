"""``agv kernels``: which compiled kernels the envs run, and why.

A single env runs the kernels compiled ahead of time at install (``agv_env._aot``, no numba import
at start-up) when that module is there and was built from the kernel sources beside it; else
numba's JIT compiles the same source on first use. Vector envs run the JIT's parallel kernel,
those of up to 8 sub-envs the single env's. ``AGV_ENV_KERNELS=auto|jit|aot`` overrides the
choice (``aot`` fails when the module is unusable); ``NUMBA_DISABLE_JIT=1`` runs the plain-Python
kernels; ``make aot`` rebuilds the module after a kernel edit.

    agv kernels          # one line
    agv kernels --json   # the same as JSON
"""

from __future__ import annotations

import argparse
import json


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--json", action="store_true", help="print agv_env.kernel_status() as JSON")


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    from agv_env import SERIAL_MAX_ENVS, kernel_status

    status = kernel_status()
    if ns.json:
        print(json.dumps(status))
    else:
        names = {"aot": "ahead-of-time", "jit": "numba JIT", "python": "plain Python"}
        print(f"single env: {names[status['single_env']]} kernels ({status['why']}); "
              f"vector envs: {names[status['vector_envs']]} (parallel; those of up to {SERIAL_MAX_ENVS} sub-envs "
              "run the single env's)")
    return 0
