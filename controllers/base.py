"""The scripted-controller base: the stable-baselines3 predictor protocol over a compiled law."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agv_env import ACTION_MODES
from agv_env import layout as L
from agv_env.dynamics import pack_params
from agv_env.params import VehicleParams, resolve_params


def user_presets_dir() -> Path:
    """The folder of user presets: ``$AGV_PRESETS_DIR``, else ``~/.config/agv-env/presets``
    (``agv tune --save-preset`` writes there; the installed package is never written)."""
    env = os.environ.get("AGV_PRESETS_DIR")
    return Path(env) if env else Path.home() / ".config" / "agv-env" / "presets"


class ScriptedController:
    """A batched control law usable wherever an SB3 policy is (``predict``, ``evaluate_policy``).

    It reads only the observation. Its model of the vehicle (for equivalent controls and the
    actuator chain) is ``params``, the nominal ``"thesis"`` vehicle by default, whatever the env
    simulates, so robustness runs are honest.

    :param gains: one gain set (a dict by name, or a sequence in :attr:`GAIN_NAMES` order) for all
        envs, or an (n_envs, n_gains) array with one row per env (a population in tuning)
    :param action_mode: the env's action mode: ``voltage``, ``setpoint`` or ``ideal``
    :param params: the controller's vehicle model: preset name or :class:`VehicleParams`
    :param control_frequency: the env's control rate [Hz]
    :param lateral_gain: k_lat of the lateral guidance shared by all laws [1/s]: the heading
        error they regulate is e_psi + atan(k_lat e_lat / v), which also closes the lateral error
        on geometric paths; 0 gives the thesis's heading-only loop
    """

    GAIN_NAMES: ClassVar[tuple[str, ...]] = ()
    #: a gain set shared by both channels, expanded to GAIN_NAMES (heading values, then speed)
    SHARED_NAMES: ClassVar[tuple[str, ...]] = ()
    PRESET_FILE: ClassVar[str] = ""

    def __init__(self, gains: Any, *, action_mode: str = "voltage", params: str | VehicleParams = "thesis",
                 control_frequency: float = 100.0, lateral_gain: float = 1.0) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {action_mode!r}; valid choices: {', '.join(ACTION_MODES)}")
        if not (np.isfinite(control_frequency) and control_frequency > 0):
            raise ValueError(f"control_frequency must be > 0 Hz, got {control_frequency!r}")
        if not (np.isfinite(lateral_gain) and lateral_gain >= 0):
            raise ValueError(f"lateral_gain must be >= 0 1/s, got {lateral_gain!r}")
        self.lateral_gain = float(lateral_gain)
        self.action_mode = action_mode
        self._mode = ACTION_MODES[action_mode]
        self.params = resolve_params(params)
        self.dt = 1.0 / float(control_frequency)
        self._model = pack_params([self.params], self.dt)[0]
        self.gains = self._gain_array(gains)
        self._n = 0
        self.last_demands: np.ndarray | None = None  # (n, 2): steering angle [rad], drive force [N]

    # -- construction helpers -------------------------------------------------------------------
    def _gain_array(self, gains: Any) -> np.ndarray:
        names, shared = self.GAIN_NAMES, self.SHARED_NAMES
        accepted = f"{', '.join(names)}" + (f" (or shared: {', '.join(shared)})" if shared else "")
        if isinstance(gains, Mapping):
            use = shared if shared and set(gains) == set(shared) else names
            unknown = sorted(set(gains) - set(use))
            missing = [n for n in use if n not in gains]
            if unknown or missing:
                raise ValueError(f"{type(self).__name__} gains need exactly {accepted}; "
                                 f"unknown: {unknown or 'none'}, missing: {missing or 'none'}")
            gains = [gains[n] for n in use]
        try:
            arr = np.array(gains, dtype=np.float64, ndmin=2)
        except (TypeError, ValueError):
            raise ValueError(f"{type(self).__name__} gains must be numbers: {accepted}") from None
        if shared and arr.ndim == 2 and arr.shape[1] == len(shared):
            arr = np.concatenate([arr, arr], axis=1)  # the thesis's one set for both channels
        if arr.ndim != 2 or arr.shape[1] != len(names):
            raise ValueError(f"{type(self).__name__} gains must have {len(names)} values per row: {accepted}; "
                             f"got shape {np.shape(gains)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{type(self).__name__} gains must be finite, got {arr.tolist()}")
        self._check_gains(arr)
        return arr

    def _check_gains(self, gains: np.ndarray) -> None:
        """Subclasses reject values their law cannot use."""

    @classmethod
    def for_env(cls, env: Any, gains: Any = None, preset: str | None = None, **kwargs: Any) -> ScriptedController:
        """A controller matching ``env``'s action mode and control rate (its model stays the
        nominal vehicle unless ``params=`` is given). Give ``gains`` or a ``preset`` name."""
        cfg = env.unwrapped.config if hasattr(env, "unwrapped") else env.config
        kwargs.setdefault("action_mode", cfg["action_mode"])
        kwargs.setdefault("control_frequency", cfg["control_frequency"])
        if (gains is None) == (preset is None):
            raise ValueError("give exactly one of gains= or preset=")
        if preset is not None:
            return cls.from_preset(preset, **kwargs)
        return cls(gains, **kwargs)

    @classmethod
    def presets(cls, presets_dir: str | os.PathLike[str] | None = None) -> dict[str, dict[str, Any]]:
        """The presets of this controller: name -> record (gains, cost, command, seed...): the
        shipped ones, then those of ``presets_dir`` (default: :func:`user_presets_dir`, if it has
        a file for this controller), which may add names but never replace a shipped one."""
        shipped = Path(str(resources.files("controllers").joinpath("presets").joinpath(cls.PRESET_FILE)))
        table: dict[str, dict[str, Any]] = json.loads(shipped.read_text())
        user = (Path(presets_dir) if presets_dir is not None else user_presets_dir()) / cls.PRESET_FILE
        if user.is_file():
            try:
                extra = json.loads(user.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"cannot read user presets {str(user)!r}: {exc}") from exc
            if user.resolve() != shipped.resolve():
                clash = sorted(set(extra) & set(table))
                if clash:
                    raise ValueError(f"user presets in {str(user)!r} reuse shipped names {clash}; rename them")
            table.update(extra)
        return table

    @classmethod
    def from_preset(cls, name: str, presets_dir: str | os.PathLike[str] | None = None,
                    **kwargs: Any) -> ScriptedController:
        """Load gains by name: a shipped preset (e.g. ``"pso"``, ``"ga"``, ``"thesis-pso"``) or one
        saved by ``agv tune --save-preset`` in ``presets_dir`` (default: the user folder)."""
        table = cls.presets(presets_dir)
        if name not in table:
            raise ValueError(f"unknown {cls.__name__} preset {name!r}; valid presets: {', '.join(table)}")
        record = table[name]
        options = dict(record.get("options", {}))
        options.update(kwargs)
        return cls(record["gains"], **options)

    # -- the predictor protocol -----------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for a single ``(19,)`` or batched ``(n_envs, 19)`` observation.

        Fields after the 19 of ``agv_env.OBS_FIELDS`` (the highway ids' ``gap`` and
        ``closing_speed``) are ignored: the laws track the reference and never read traffic.

        Bad observations: NaN or inf raises ``ValueError`` before any memory changes; huge
        finite values give saturated actions in [-1, 1] and leave the memory finite (tested). The
        controller cannot see the env's action mode: :func:`agv_env.evaluation.rollout` and
        ``agv bench`` refuse a controller built for another mode (``self.action_mode``);
        :meth:`for_env` builds one for an env's mode.

        Memory (integrals, filter states) is kept per env and cleared for row i when
        ``episode_start[i]`` is true, and for all rows when the batch size changes or after
        :meth:`reset`. ``state`` is passed through (SB3's recurrent slot); ``deterministic`` is
        ignored: the laws are deterministic.
        """
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2 or obs.shape[1] < L.N_OBS:
            raise ValueError(f"observation must have shape ({L.N_OBS},) or (n_envs, {L.N_OBS}) (extra trailing "
                             f"fields are ignored), got {np.shape(observation)}")
        if obs.shape[1] > L.N_OBS:
            obs = np.ascontiguousarray(obs[:, :L.N_OBS])
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains non-finite values")
        n = obs.shape[0]
        if self.gains.shape[0] > 1 and self.gains.shape[0] != n:
            raise ValueError(f"{self.gains.shape[0]} gain rows but {n} observations")
        if n != self._n:
            self._allocate(n)
            self._n = n
            reset = np.ones(n, dtype=np.bool_)
        elif episode_start is None:
            reset = np.zeros(n, dtype=np.bool_)
        else:
            reset = np.asarray(episode_start, dtype=np.bool_).reshape(n)
        act = np.empty((n, 2), dtype=np.float32)
        dem = np.empty((n, 2))
        self._step(obs, reset, act, dem)
        np.clip(act, -1.0, 1.0, out=act)
        bad = ~np.isfinite(act).all(axis=1)
        if bad.any():  # never seen (the laws saturate), but a NaN must not reach the env: hold, forget
            act[bad] = 0.0
            self._n = 0  # every row starts afresh at the next call
        self.last_demands = dem
        return (act[0] if single else act), state

    def reset(self) -> None:
        """Forget all memory; the next ``predict`` starts every env afresh."""
        self._n = 0

    def _allocate(self, n: int) -> None:
        raise NotImplementedError

    def _step(self, obs: np.ndarray, reset: np.ndarray, act: np.ndarray, dem: np.ndarray) -> None:
        raise NotImplementedError

    def gain_dict(self, row: int = 0) -> dict[str, float]:
        """Gain row ``row`` by name."""
        return dict(zip(self.GAIN_NAMES, self.gains[row].tolist()))

    def __repr__(self) -> str:
        gains = self.gain_dict() if self.gains.shape[0] == 1 else f"<{self.gains.shape[0]} rows>"
        return f"{type(self).__name__}({gains}, action_mode={self.action_mode!r})"


