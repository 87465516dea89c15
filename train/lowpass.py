"""Low-pass filtered observation fields: a slow memory for a policy without one.

A feed-forward policy acts on the current observation alone, so a steady offset (the lateral
error that a vehicle softer than the nominal one settles at on a curve) looks to it like any
small error, and removing it takes a gain high enough to chatter. A scripted tracker removes it
with integral action. ``obs_lowpass`` (an ``agv train`` field, ``{observation field: time
constant [s]}``) gives the policy the same information: each named field, low-pass filtered,
appended after the env's observation,

    m_0 = x_0,    m_k = a m_(k-1) + (1 - a) x_k,    a = exp(-dt / tau),

with ``dt`` the control period and the filter restarted at every episode's first observation (so
``m`` starts at the field's value, not at 0). The filtered fields are in the unit and bounds of
the field.

One :class:`LowPass` does the filtering for training (:class:`LowPassVecEnv`, an SB3
``VecEnvWrapper`` under ``VecNormalize``) and for inference (``train.TrainedPolicy.predict``
applies the run's filter on raw observations), so a trained policy sees in the benchmark what it
saw in training.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from agv_env import OBS_FIELDS, OBS_INDEX
from train.checkpoints import PicklableWrapper

__all__ = ["AppendedFieldsVecEnv", "LowPass", "LowPassVecEnv", "validate_field_spec", "validate_lowpass"]


def validate_lowpass(spec: Any) -> dict[str, float]:
    """``spec`` as ``{observation field: time constant [s]}``, checked: a field of
    ``agv_env.OBS_FIELDS`` at most once, a finite time constant > 0.

    :raises ValueError: naming the bad key or value and the valid choices
    """
    return validate_field_spec(spec, "obs_lowpass", "time constant [s]", "a finite time constant > 0 [s]")


def validate_field_spec(spec: Any, option: str, value: str, requirement: str) -> dict[str, float]:
    """``spec`` of the ``agv train`` option ``option`` as ``{observation field: value}``, checked:
    a field of ``agv_env.OBS_FIELDS`` at most once, each value a finite number > 0 (the fields
    appended by :class:`AppendedFieldsVecEnv`: ``obs_lowpass``, ``obs_fine``).

    :param value: what a value is, for the error (``"time constant [s]"``)
    :param requirement: what a value must be, for the error (``"a finite time constant > 0 [s]"``)
    :raises ValueError: naming the bad key or value and the valid choices
    """
    if not isinstance(spec, Mapping):
        raise ValueError(f"{option} must be a JSON object {{observation field: {value}}}, got {spec!r}")
    out: dict[str, float] = {}
    for name, x in spec.items():
        if name not in OBS_INDEX:
            raise ValueError(f"{option}: unknown observation field {name!r}; valid choices: {', '.join(OBS_FIELDS)}")
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0.0):
            raise ValueError(f"{option}[{name!r}] must be {requirement}, got {x!r}")
        out[name] = float(x)
    return out


class LowPass:
    """The filters of ``spec`` over a batch of observations, each row its own episode.

    :param spec: ``{observation field: time constant [s]}`` (:func:`validate_lowpass`)
    :param control_frequency: the env's policy rate [Hz]
    """

    def __init__(self, spec: Mapping[str, float], control_frequency: float) -> None:
        spec = validate_lowpass(spec)
        if not (math.isfinite(control_frequency) and control_frequency > 0.0):
            raise ValueError(f"control_frequency must be a finite rate > 0 [Hz], got {control_frequency!r}")
        self.fields = tuple(spec)
        self.index = np.array([OBS_INDEX[f] for f in self.fields], dtype=np.intp)
        self.decay = np.array([math.exp(-1.0 / (control_frequency * spec[f])) for f in self.fields])
        self.memory: np.ndarray | None = None  # (n, len(fields)) float64; None: no episode begun

    @property
    def size(self) -> int:
        """Number of fields appended."""
        return len(self.fields)

    def __call__(self, observation: np.ndarray, start: np.ndarray | None) -> np.ndarray:
        """Advance the filters by one step of ``observation`` ``(n, d)`` and return it with the
        filtered fields appended, ``(n, d + size)`` float32. Rows where ``start`` is true begin an
        episode; every row does on the first call and when the batch size changes (``start``
        None: no row does otherwise)."""
        obs = np.asarray(observation, dtype=np.float32)
        x = obs[:, self.index].astype(np.float64)
        n = obs.shape[0]
        if self.memory is None or self.memory.shape[0] != n:
            self.memory = x
        elif start is None:
            self.memory = self._advance(self.memory, x)
        else:
            restart = np.asarray(start, dtype=bool).reshape(n, 1)
            self.memory = np.where(restart, x, self._advance(self.memory, x))
        return np.concatenate([obs, self.memory.astype(np.float32)], axis=1)

    def bounds(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The filtered fields' bounds, given the observation's: each field's own."""
        return low[self.index], high[self.index]

    def _advance(self, memory: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self.decay * memory + (1.0 - self.decay) * x

    def peek(self, observation: np.ndarray, row: int) -> np.ndarray:
        """One observation ``(d,)`` of batch row ``row`` with that row's filters advanced by it
        appended, the state left as it was: an episode's last observation, which SB3 reports
        beside the next episode's first."""
        if self.memory is None:
            raise ValueError("peek needs a begun episode: call the filter on a first observation")
        x = np.asarray(observation, dtype=np.float32)
        m = self._advance(self.memory[row], x[self.index].astype(np.float64))
        return np.concatenate([x, m.astype(np.float32)])


def _control_frequency(venv: Any) -> float:
    config = getattr(venv, "config", None)
    if config is None:  # SB3's DummyVecEnv of single envs (the highway ids)
        config = venv.env_method("get_wrapper_attr", "config", indices=[0])[0]
    return float(config["control_frequency"])


class AppendedFieldsVecEnv(PicklableWrapper, VecEnvWrapper):  # type: ignore[misc]
    """An SB3 ``VecEnvWrapper`` that appends fields computed from each observation
    (``terminal_observation`` too) by the object :meth:`appender` returns: a :class:`LowPass` or
    a :class:`train.fine.Fine`, called on a batch with its episode starts, with ``peek`` for an
    ended episode's last observation and ``bounds`` for the appended fields' range.

    :param venv: the SB3 VecEnv (``agv_env.sb3.TrackingVecEnv`` or a DummyVecEnv of the ids)
    """

    def __init__(self, venv: Any) -> None:
        space = venv.observation_space
        low, high = self.appender().bounds(space.low, space.high)
        super().__init__(venv, observation_space=spaces.Box(np.concatenate([space.low, low]),
                                                            np.concatenate([space.high, high]), dtype=np.float32))

    def appender(self) -> Any:
        """The object that computes the appended fields (set before ``__init__`` runs)."""
        raise NotImplementedError

    def reset(self) -> VecEnvObs:
        return self.appender()(np.asarray(self.venv.reset()), np.ones(self.num_envs, dtype=bool))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        fields = self.appender()
        for i in np.flatnonzero(dones):  # SB3's autoreset: obs[i] begins the next episode
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = fields.peek(infos[i]["terminal_observation"], int(i))
        return fields(np.asarray(obs), dones), rewards, dones, infos


class LowPassVecEnv(AppendedFieldsVecEnv):
    """An SB3 ``VecEnvWrapper`` that appends the low-pass filtered fields of ``spec`` to every
    observation (``terminal_observation`` too), restarting a sub-env's filters at its reset.

    :param venv: the SB3 VecEnv (``agv_env.sb3.TrackingVecEnv`` or a DummyVecEnv of the ids)
    :param spec: ``{observation field: time constant [s]}``
    """

    def __init__(self, venv: Any, spec: Mapping[str, float]) -> None:
        self.lowpass = LowPass(spec, _control_frequency(venv))
        super().__init__(venv)

    def appender(self) -> LowPass:
        return self.lowpass
