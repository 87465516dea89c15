"""Fine-scale copies of observation fields: the resolution near zero that normalization hides.

VecNormalize scales each observation field by its running standard deviation over training. A
field with a heavy tail then reaches the policy coarse where precision matters: the lateral
error's standard deviation in the shipped SAC runs is 3.2 m (the heading step's wide swings, 30 %
of their episodes), so the 0.02 m that separate a close tracker from a loose one are 0.006 of a
normalized unit. ``obs_fine`` (an ``agv train`` field, ``{observation field: scale}`` in the
field's unit) appends each named field once more as

    f = tanh(x / scale),

dimensionless in (-1, 1): slope 1 / scale within about one scale of zero, saturated beyond, so
its running standard deviation is of order one and a hundredth of the scale near zero is about a
hundredth of a normalized unit. tanh is odd, so a copy reflects left for right with its field
(train/mirror.py). The fine copies come after the env's observation and after any low-pass
filtered fields (train/lowpass.py).

One :class:`Fine` computes them for training (:class:`FineVecEnv`, an SB3 ``VecEnvWrapper``
under ``VecNormalize``) and for inference (``train.TrainedPolicy.predict`` on raw
observations), so a trained policy sees in the benchmark what it saw in training.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agv_env import OBS_INDEX
from train.lowpass import AppendedFieldsVecEnv, validate_field_spec

__all__ = ["Fine", "FineVecEnv", "validate_fine"]


def validate_fine(spec: Any) -> dict[str, float]:
    """``spec`` as ``{observation field: scale}``, checked: a field of ``agv_env.OBS_FIELDS`` at
    most once, a finite scale > 0 in the field's unit.

    :raises ValueError: naming the bad key or value and the valid choices
    """
    return validate_field_spec(spec, "obs_fine", "scale in its unit", "a finite scale > 0 in the field's unit")


class Fine:
    """The fine copies of ``spec`` over a batch of observations (no state: each row on its own).

    :param spec: ``{observation field: scale}`` (:func:`validate_fine`)
    """

    def __init__(self, spec: Mapping[str, float]) -> None:
        spec = validate_fine(spec)
        self.fields = tuple(spec)
        self.index = np.array([OBS_INDEX[f] for f in self.fields], dtype=np.intp)
        self.scale = np.array([spec[f] for f in self.fields])

    @property
    def size(self) -> int:
        """Number of fields appended."""
        return len(self.fields)

    def __call__(self, observation: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """``observation`` ``(n, d)`` with the fine copies appended, ``(n, d + size)`` float32
        (``start``, the episode starts, is not needed: a copy depends on its row alone)."""
        obs = np.asarray(observation, dtype=np.float32)
        return np.concatenate([obs, self._copies(obs[:, self.index])], axis=1)

    def _copies(self, x: np.ndarray) -> np.ndarray:
        return np.tanh(x.astype(np.float64) / self.scale).astype(np.float32)

    def peek(self, observation: np.ndarray, row: int) -> np.ndarray:
        """One observation ``(d,)`` with its fine copies appended (``row`` unused: no state)."""
        x = np.asarray(observation, dtype=np.float32)
        return np.concatenate([x, self._copies(x[self.index])])

    def bounds(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fine copies' bounds: (-1, 1) each."""
        return -np.ones(self.size, dtype=np.float32), np.ones(self.size, dtype=np.float32)


class FineVecEnv(AppendedFieldsVecEnv):
    """An SB3 ``VecEnvWrapper`` that appends the fine copies of ``spec`` to every observation
    (``terminal_observation`` too).

    :param venv: the SB3 VecEnv (``agv_env.sb3.TrackingVecEnv``, a DummyVecEnv of the ids, or
        either under :class:`train.lowpass.LowPassVecEnv`)
    :param spec: ``{observation field: scale}``
    """

    def __init__(self, venv: Any, spec: Mapping[str, float]) -> None:
        self.fine = Fine(spec)
        super().__init__(venv)

    def appender(self) -> Fine:
        return self.fine
