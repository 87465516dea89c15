"""Checkpoints of ``agv train``: the model with its optimizer, the VecNormalize statistics,
the timestep count, the training wall time so far and every RNG state (Python, numpy's legacy
global state, torch, each sub-env's generator). Each file is written atomically and a checkpoint
counts once its ``state.json`` is written; ``latest.json`` then names it, so a run killed at any
moment resumes from its last complete checkpoint.
"""

from __future__ import annotations

import base64
import json
import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.files import atomic_path, write_json_atomic

__all__ = ["KEEP_CHECKPOINTS", "latest_checkpoint", "restore_rng_state", "rng_state", "save_checkpoint",
           "save_model"]

KEEP_CHECKPOINTS = 2  # the newest ones; older checkpoints are deleted


def env_rngs(venv: Any) -> list[np.random.Generator]:
    """The generators of the sub-envs of a run's (normalized) VecEnv."""
    inner = venv.venv
    if hasattr(inner, "rngs"):
        return list(inner.rngs)
    return [e.unwrapped.np_random for e in inner.envs]


def rng_state(venv: Any) -> dict[str, Any]:
    import torch

    return {"python": base64.b64encode(pickle.dumps(random.getstate())).decode(),
            # the legacy global state is what SB3's set_random_seed seeds, so it is what to keep
            "numpy": base64.b64encode(pickle.dumps(np.random.get_state())).decode(),  # noqa: NPY002
            "torch": base64.b64encode(torch.get_rng_state().numpy().tobytes()).decode(),
            "envs": [g.bit_generator.state for g in env_rngs(venv)]}


def restore_rng_state(state: dict[str, Any], venv: Any) -> None:
    import torch

    random.setstate(pickle.loads(base64.b64decode(state["python"])))
    np.random.set_state(pickle.loads(base64.b64decode(state["numpy"])))  # noqa: NPY002
    torch.set_rng_state(torch.from_numpy(np.frombuffer(base64.b64decode(state["torch"]), dtype=np.uint8).copy()))
    if state["envs"]:
        rngs = [np.random.default_rng() for _ in state["envs"]]
        for g, s in zip(rngs, state["envs"]):
            g.bit_generator.state = s
        inner = venv.venv
        if hasattr(inner, "rngs"):
            inner.rngs = rngs
        else:
            for e, g in zip(inner.envs, rngs):
                e.unwrapped.np_random = g


def save_checkpoint(run_dir: Path, model: Any, wall_s: float = 0.0) -> Path:
    """Model (with its optimizer), VecNormalize statistics, timestep count, training wall time so
    far [s] and RNG states, each file written atomically; ``state.json`` last, then
    ``latest.json`` points at it."""
    steps = int(model.num_timesteps)
    folder = run_dir / "checkpoints" / f"{steps:012d}"
    folder.mkdir(parents=True, exist_ok=True)
    save_model(folder, model)
    venv = model.get_env()
    write_json_atomic(folder / "state.json", {"num_timesteps": steps, "wall_s": wall_s, "rng": rng_state(venv)})
    write_json_atomic(run_dir / "latest.json", {"checkpoint": folder.name, "num_timesteps": steps})
    for old in sorted((run_dir / "checkpoints").iterdir())[:-KEEP_CHECKPOINTS]:  # only after latest.json moved on
        shutil.rmtree(old, ignore_errors=True)
    return folder


def save_model(folder: Path, model: Any) -> None:
    """``model.zip`` (policy and optimizer) and ``vecnormalize.pkl``, each written atomically."""
    with atomic_path(folder / "model.zip") as tmp:  # the temporary keeps the .zip suffix SB3 wants
        model.save(tmp)
    with atomic_path(folder / "vecnormalize.pkl") as tmp:
        model.get_env().save(str(tmp))


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run (None if it has none)."""
    try:
        name = json.loads((run_dir / "latest.json").read_text())["checkpoint"]
    except (OSError, ValueError, KeyError):
        return None
    folder = run_dir / "checkpoints" / name
    return folder if (folder / "state.json").exists() else None
