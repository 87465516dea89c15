"""The output-folder policy of the verbs that write results (``agv bench``, ``agv reproduce``):
a non-empty folder is refused unless ``--force``, results are built in a temporary folder beside
it and swapped in whole (:func:`agv_env.files.atomic_folder`), and JSON is strict.

>>> finite_json({"settling_time": float("nan"), "rise": [1.0, float("inf")]})
{'settling_time': None, 'rise': [1.0, None]}
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["check_out", "finite_json"]


def finite_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (a settling time never reached) as None, so the JSON
    is strict (no NaN tokens)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.generic):
        return finite_json(obj.item())
    return obj


def check_out(out: Path, force: bool) -> None:
    """Refuse a non-empty output folder unless ``force`` (then it is replaced whole)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise ValueError(f"--out {str(out)!r} is not empty; choose another folder or pass --force to replace it")
