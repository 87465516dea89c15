"""Checkpoints of ``agv train``: everything a run is at the start of a rollout, so a resumed run
continues exactly where the uninterrupted one would have been (bit for bit on the CPU).

A checkpoint holds the model with its optimizers and its last observation (``model.zip``), the
VecNormalize statistics (``vecnormalize.pkl``), the training env itself mid-episode with each
sub-env's generator and VecNormalize's running returns (``env_state.pkl``), an off-policy
algorithm's replay buffer (``replay_buffer.pkl``: a resumed SAC or TD3 run samples from the same
transitions as the uninterrupted one), and the timestep
count, the training wall time so far and the Python, numpy (legacy global) and torch RNG states
(``state.json``). Each file is written atomically and a checkpoint counts once its
``state.json`` is written; ``latest.json`` then names it. A Ctrl-C saves the snapshot taken at
the start of the interrupted rollout (its steps were not learned from), so that too resumes
exactly.
"""

from __future__ import annotations

import base64
import copy
import dataclasses
import json
import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.files import atomic_path, write_json_atomic

__all__ = ["KEEP_CHECKPOINTS", "REPLAY_BUFFER_FILE", "PicklableWrapper", "Snapshot", "latest_checkpoint",
           "load_env_state", "restore_rng_state", "restore_snapshot", "rng_state", "save_checkpoint", "save_model",
           "take_snapshot"]


KEEP_CHECKPOINTS = 2  # the newest ones; older checkpoints are deleted
REPLAY_BUFFER_FILE = "replay_buffer.pkl"  # SAC's and TD3's, in each checkpoint


class PicklableWrapper:
    """Mixed into an SB3 ``VecEnvWrapper`` of the training env that a checkpoint pickles with its
    state (train/lowpass.py, train/mirror.py): drops the wrapper's dict of class members, which
    does not pickle, and rebuilds it on loading."""

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["class_attributes"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        import inspect

        self.__dict__.update(state)
        self.class_attributes = dict(inspect.getmembers(self.__class__))


def env_rngs(venv: Any) -> list[np.random.Generator]:
    """The generators of the sub-envs of a run's (normalized) VecEnv."""
    inner = venv.unwrapped  # below VecNormalize and any wrapper (train.lowpass)
    if hasattr(inner, "rngs"):
        return list(inner.rngs)
    return [e.unwrapped.np_random for e in inner.envs]


def rng_state(venv: Any) -> dict[str, Any]:
    """The Python, numpy (legacy global: what SB3's ``set_random_seed`` seeds) and torch RNG
    states, and each sub-env's generator state (for the record; the env state file carries
    the generators themselves)."""
    import torch

    return {"python": base64.b64encode(pickle.dumps(random.getstate())).decode(),
            "numpy": base64.b64encode(pickle.dumps(np.random.get_state())).decode(),  # noqa: NPY002
            "torch": base64.b64encode(torch.get_rng_state().numpy().tobytes()).decode(),
            "envs": [g.bit_generator.state for g in env_rngs(venv)]}


def restore_rng_state(state: dict[str, Any], venv: Any, envs: bool = True) -> None:
    """Set the Python, numpy and torch RNG states of :func:`rng_state`, and with ``envs`` the
    sub-envs' generators (for a checkpoint without an env state file)."""
    import torch

    random.setstate(pickle.loads(base64.b64decode(state["python"])))
    np.random.set_state(pickle.loads(base64.b64decode(state["numpy"])))  # noqa: NPY002
    torch.set_rng_state(torch.from_numpy(np.frombuffer(base64.b64decode(state["torch"]), dtype=np.uint8).copy()))
    if envs and state["envs"]:
        rngs = [np.random.default_rng() for _ in state["envs"]]
        for g, s in zip(rngs, state["envs"]):
            g.bit_generator.state = s
        inner = venv.unwrapped
        if hasattr(inner, "rngs"):
            inner.rngs = rngs
        else:
            for e, g in zip(inner.envs, rngs):
                e.unwrapped.np_random = g


#: the model's attributes a rollout continues from (besides its weights and optimizer)
MODEL_ATTRIBUTES = ("num_timesteps", "_n_updates", "_last_obs", "_last_episode_starts", "_last_original_obs")
#: VecNormalize's running state (``returns`` is not in its own pickle)
NORMALIZE_ATTRIBUTES = ("obs_rms", "ret_rms", "returns", "old_obs", "old_reward")


def _env_state(vecnormalize: Any) -> bytes:
    """The training env mid-episode (the VecEnv inside VecNormalize, generators included) and
    VecNormalize's running state, pickled."""
    return pickle.dumps({"venv": vecnormalize.venv,
                         "normalize": {k: getattr(vecnormalize, k) for k in NORMALIZE_ATTRIBUTES}})


@dataclasses.dataclass
class Snapshot:
    """A run at the start of a rollout, in memory (:func:`take_snapshot`)."""

    policy: dict[str, Any]  #: the policy's state dict
    optimizer: dict[str, Any]  #: its optimizer's state dict
    attributes: dict[str, Any]  #: :data:`MODEL_ATTRIBUTES`
    env: bytes  #: :func:`_env_state`
    rng: dict[str, Any]  #: :func:`rng_state`


def take_snapshot(model: Any) -> Snapshot:
    """Copy everything of ``model`` and its env that the next rollout changes."""
    return Snapshot(policy=copy.deepcopy(model.policy.state_dict()),
                    optimizer=copy.deepcopy(model.policy.optimizer.state_dict()),
                    attributes={k: copy.deepcopy(getattr(model, k)) for k in MODEL_ATTRIBUTES},
                    env=_env_state(model.get_env()), rng=rng_state(model.get_env()))


def restore_snapshot(model: Any, snap: Snapshot) -> None:
    """Put ``model``, its env and the RNGs back where :func:`take_snapshot` found them."""
    model.policy.load_state_dict(snap.policy)
    model.policy.optimizer.load_state_dict(snap.optimizer)
    for k, v in snap.attributes.items():
        setattr(model, k, copy.deepcopy(v))
    state = pickle.loads(snap.env)
    vecnormalize = model.get_env()
    vecnormalize.venv = state["venv"]
    for k, v in state["normalize"].items():
        setattr(vecnormalize, k, v)
    restore_rng_state(snap.rng, vecnormalize, envs=False)


def load_env_state(checkpoint: Path) -> tuple[Any, dict[str, Any]] | None:
    """The training VecEnv of a checkpoint, mid-episode, and VecNormalize's running state; None
    for a checkpoint without ``env_state.pkl`` (written before it existed). Unpickles: load only
    run folders you trust."""
    path = checkpoint / "env_state.pkl"
    if not path.is_file():
        return None
    state = pickle.loads(path.read_bytes())
    return state["venv"], state["normalize"]


def save_checkpoint(run_dir: Path, model: Any, wall_s: float = 0.0) -> Path:
    """Write a checkpoint of ``model`` as it is now (at the start of a rollout): model (with its
    optimizers), VecNormalize statistics, the env state, the replay buffer of an off-policy
    algorithm, timestep count, training wall time so
    far [s] and RNG states, each file atomically; ``state.json`` last, then ``latest.json``
    points at it."""
    steps = int(model.num_timesteps)
    folder = run_dir / "checkpoints" / f"{steps:012d}"
    folder.mkdir(parents=True, exist_ok=True)
    save_model(folder, model)
    venv = model.get_env()
    with atomic_path(folder / "env_state.pkl") as tmp:
        tmp.write_bytes(_env_state(venv))
    if getattr(model, "replay_buffer", None) is not None:
        with atomic_path(folder / REPLAY_BUFFER_FILE) as tmp:
            model.save_replay_buffer(tmp)
    write_json_atomic(folder / "state.json", {"num_timesteps": steps, "wall_s": wall_s, "rng": rng_state(venv)})
    write_json_atomic(run_dir / "latest.json", {"checkpoint": folder.name, "num_timesteps": steps})
    for old in sorted((run_dir / "checkpoints").iterdir())[:-KEEP_CHECKPOINTS]:  # only after latest.json moved on
        shutil.rmtree(old, ignore_errors=True)
    return folder


def save_model(folder: Path, model: Any) -> None:
    """``model.zip`` (policy, optimizer, last observation) and ``vecnormalize.pkl``, each written
    atomically."""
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
