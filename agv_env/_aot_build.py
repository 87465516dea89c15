"""Ahead-of-time compilation of the serial kernels into the extension ``agv_env._aot``.

``setup.py`` runs :func:`compile_module` at install; ``python -m agv_env._aot_build`` (``make
aot``) rebuilds the module in place in a checkout after a kernel edit. The package never imports
this at run time: it needs numba's ``pycc``, setuptools and a C compiler. See
:mod:`agv_env._backend` for how the module is chosen and checked.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from agv_env import _backend

# Layout "A" (any strides) throughout: the module checks types but must not reject a view.
SIGNATURES = {
    # _step_impl(state, params, bank, meta, cfg, action, skip, obs, out, flags) -> first bad row or -1
    "step": "i8(f8[:, :], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:, :], b1[:], f4[:, :], f8[:, :], b1[:, :])",
    # _init_impl(state, params, bank, meta, cfg, rows, unit, noise, fixed, obs, out, flags)
    "init": "void(f8[:, :], f8[:, :], f8[:, :], f8[:, :], f8[:], i8[:], f8[:, :], f8[:], f8[:], f4[:, :], "
            "f8[:, :], b1[:, :])",
    # build_road(u, args, duration, out) -> speed cap
    "build_road": "f8(f8[:], f8[:], f8, f8[:, :])",
    # _build_roads_impl(u, args, duration, bank, offsets, rows)
    "build_roads": "void(f8[:, :], f8[:], f8, f8[:, :], i8[:], i8)",
}


def compile_module(output_dir: Path, output_file: str | None = None) -> Path:
    """Compile ``step``, ``init``, ``build_road``, ``build_roads`` and ``stamp`` (the kernel sources' digest,
    :func:`agv_env._backend.source_stamp`) into ``output_dir``; returns the file written.

    :param output_file: the file name, by default the platform's extension name of ``_aot``
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending-deprecation notice
        from numba.pycc import CC

    from agv_env import _kernels as K

    cc = CC(_backend.AOT_MODULE, source_module=K)
    cc.output_dir = str(output_dir)
    if output_file is not None:
        cc.output_file = output_file
    cc.export("step", SIGNATURES["step"])(K._step_impl)
    cc.export("init", SIGNATURES["init"])(K._init_impl)
    cc.export("build_road", SIGNATURES["build_road"])(K.build_road.py_func)
    cc.export("build_roads", SIGNATURES["build_roads"])(K._build_roads_impl)
    namespace = {"STAMP": _backend.source_stamp(Path(K.__file__).parent)}
    exec("def stamp():\n    return STAMP\n", namespace)  # a compile-time constant of the module
    cc.export("stamp", "i8()")(namespace["stamp"])
    cc.compile()
    return Path(cc.output_dir) / cc.output_file


def main(argv: list[str] | None = None) -> int:
    """Rebuild ``agv_env/_aot*`` in place (``--if-stale``: only when missing or stale). The new
    file replaces the old one by a rename, so a process that has the old one loaded is safe."""
    import argparse
    import os
    import tempfile

    parser = argparse.ArgumentParser(prog="python -m agv_env._aot_build", description=main.__doc__)
    parser.add_argument("--if-stale", action="store_true", help="do nothing when the module is current")
    args = parser.parse_args(argv)
    here = Path(__file__).parent
    if args.if_stale:
        module, why = _backend._aot()
        if module is not None:
            print(f"agv_env._aot is current: {why}", file=sys.stderr)
            return 0
        print(f"agv_env._aot: {why}; rebuilding", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix=".aot-build-", dir=here) as scratch:
        built = compile_module(Path(scratch))
        os.replace(built, here / built.name)
    print(f"wrote {here / built.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
