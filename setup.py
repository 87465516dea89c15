"""Builds the ahead-of-time kernels ``agv_env._aot`` at install; all else is in pyproject.toml.

An install without numba's pycc or a C compiler still succeeds with a warning: the envs then
compile their kernels with numba's JIT on first use (a slower first start; see
``agv_env/_backend.py``).
"""

from __future__ import annotations

import importlib
import shutil
import sys
import tempfile
import types
from pathlib import Path
from typing import Any

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
AOT = "agv_env._aot"


def _builder() -> Any:
    """``agv_env._aot_build``, imported under a bare ``agv_env`` package: the package's own
    ``__init__`` needs gymnasium, which the build environment does not have."""
    for name in [m for m in sys.modules if m == "agv_env" or m.startswith("agv_env.")]:
        del sys.modules[name]
    package = types.ModuleType("agv_env")
    package.__path__ = [str(HERE / "agv_env")]
    sys.modules["agv_env"] = package
    return importlib.import_module("agv_env._aot_build")


class BuildKernels(build_ext):
    """build_ext that compiles ``agv_env._aot`` with numba's pycc (no C sources of ours). When
    that fails, the extension is dropped from the build (setuptools would otherwise look for its
    file) and the install goes on."""

    def run(self) -> None:
        self._built: Path | None = None
        extensions: list[Extension] = self.extensions  # type: ignore[has-type]
        if any(ext.name == AOT for ext in extensions):
            self._scratch = tempfile.TemporaryDirectory()
            try:
                self._built = _builder().compile_module(Path(self._scratch.name))
            except Exception as e:  # any failure leaves the JIT path, never a broken install
                self.warn(f"agv_env: the ahead-of-time kernels were not built ({type(e).__name__}: {e}); "
                          "the envs will compile them with numba's JIT on first use")
                self.extensions = [ext for ext in extensions if ext.name != AOT]
                self.distribution.ext_modules = [ext for ext in self.distribution.ext_modules or [] if ext.name != AOT]
        super().run()

    def build_extension(self, ext: Extension) -> None:
        if ext.name != AOT:
            super().build_extension(ext)
            return
        assert self._built is not None
        target = Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(self._built, target)
        target.chmod(0o755)


setup(ext_modules=[Extension(AOT, sources=[])], cmdclass={"build_ext": BuildKernels})
