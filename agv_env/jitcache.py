"""numba's on-disk cache, kept honest about the modules a kernel reads.

numba keys a cached kernel on its own source file only: a constant that a kernel reads from
another module (``agv_env.layout``'s column indices, the reward scales) or a jitted function it
calls from one (``agv_env.actuators``) can change while the cached machine code stays. So each
package that compiles kernels stamps the sources they are built from (:func:`sources_stamp`) and,
before its first kernel runs, :func:`clear_stale` drops the package's cached kernels when that
stamp changed since they were cached. An installed package's sources change only with a new
install; in a development checkout any edit of a stamped file recompiles on the next run.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

__all__ = ["KERNEL_SOURCES", "clear_stale", "sources_stamp"]

#: the files of agv_env the compiled kernels are built from (the ahead-of-time module's stamp and
#: the JIT cache's cover exactly these)
KERNEL_SOURCES = ("_kernels.py", "actuators.py", "dynamics.py", "layout.py", "params.py", "roads.py", "validation.py",
                  "vecmath.py")
STAMP_FILE = "kernel-sources.stamp"


def sources_stamp(paths: Sequence[Path]) -> str:
    """sha256 of the files' names and bytes, in the order given."""
    h = hashlib.sha256()
    for path in paths:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def clear_stale(package_dir: Path, sources: Sequence[Path]) -> bool:
    """Remove the numba cache files (``*.nbi``, ``*.nbc``) of ``package_dir/__pycache__`` if the
    ``sources`` changed since the stamp there was written, then write the current stamp. Returns
    whether anything was removed. A cache folder that cannot be written is left alone (numba
    then does not cache there either)."""
    cache = package_dir / "__pycache__"
    stamp = sources_stamp(sources)
    marker = cache / STAMP_FILE
    try:
        if marker.is_file() and marker.read_text() == stamp:
            return False
        removed = False
        for path in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
            path.unlink(missing_ok=True)
            removed = True
        cache.mkdir(exist_ok=True)
        tmp = cache / f".{STAMP_FILE}.{id(stamp)}"
        tmp.write_text(stamp)
        tmp.replace(marker)
        return removed
    except OSError:
        return False
