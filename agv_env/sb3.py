"""A stable-baselines3 ``VecEnv`` over the batch core (needs the ``sb3`` extra).

SB3 resets a finished sub-env inside the same ``step_wait`` and reports the last observation as
``info["terminal_observation"]`` (with ``"TimeLimit.truncated"``), unlike Gymnasium's NEXT_STEP
autoreset; otherwise this is the vector env's contract. Sub-env i seeded with s follows the
single env seeded with s + i.

>>> from agv_env.sb3 import TrackingVecEnv
>>> venv = TrackingVecEnv(4, scenario="circle")
>>> venv.seed(0)
[0, 1, 2, 3]
>>> venv.reset().shape
(4, 19)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from agv_env.config import make_config
from agv_env.core import TrackingCore, info_dict
from agv_env.envs.tracking import batch_rngs


class TrackingVecEnv(VecEnv):
    """``num_envs`` vehicles for SB3 (PPO with ``VecNormalize``), stepped by one kernel.

    :param num_envs: number of vehicles
    :param full_info: give every step's info dict all the single env's fields (a Python dict per
        sub-env per step); otherwise only the terminal keys SB3 needs
    :param kwargs: the keyword arguments of :class:`agv_env.envs.TrackingEnv`
    """

    def __init__(self, num_envs: int, full_info: bool = True, **kwargs: Any) -> None:
        self.config = make_config(kwargs)
        self.core = TrackingCore(num_envs, self.config)
        self.render_mode = None
        self.params = self.config["params"]
        self.full_info = full_info
        obs_space = spaces.Box(self.core.obs_low, self.core.obs_high, dtype=np.float32)
        super().__init__(self.core.num_envs, obs_space, spaces.Box(-1.0, 1.0, (2,), np.float32))
        self._rngs: list[np.random.Generator] | None = None
        self._actions: np.ndarray | None = None

    @property
    def rngs(self) -> list[np.random.Generator]:
        """The sub-envs' generators (empty before the first reset); assign a list of ``num_envs``
        generators to restore a saved state (checkpoints of ``agv train``)."""
        return list(self._rngs or [])

    @rngs.setter
    def rngs(self, generators: list[np.random.Generator]) -> None:
        if len(generators) != self.num_envs:
            raise ValueError(f"rngs needs one generator per sub-env ({self.num_envs}), got {len(generators)}")
        self._rngs = list(generators)

    def reset(self) -> VecEnvObs:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        self._rngs = batch_rngs(seeds, self.num_envs, self._rngs)
        core = self.core
        if all(o == self._options[0] for o in self._options):
            core.reset_rows(np.arange(self.num_envs), self._rngs, self._options[0] or None)
        else:  # set_options gave sub-envs different options
            for i in range(self.num_envs):
                core.reset_rows([i], [self._rngs[i]], self._options[i] or None)
        self.reset_infos = self._info_dicts()
        self._reset_seeds()
        self._reset_options()
        return core.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self) -> VecEnvStepReturn:
        if self._rngs is None or self._actions is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        core = self.core
        core.step(self._actions)
        rewards = core.reward.astype(np.float32)
        terminated = core.flags[:, 0].copy()
        truncated = core.flags[:, 1].copy()
        dones = terminated | truncated
        infos = self._info_dicts() if self.full_info else [{} for _ in range(self.num_envs)]
        if dones.any():
            rows = np.flatnonzero(dones)
            reasons = core.terminations(rows)
            for i, reason in zip(rows, reasons):
                infos[i]["terminal_observation"] = core.obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["termination"] = reason
            core.reset_rows(rows, [self._rngs[i] for i in rows])
        return core.obs.copy(), rewards, dones, infos

    def _info_dicts(self) -> list[dict[str, Any]]:
        return [info_dict(values) for values in self.core.out.tolist()]

    def close(self) -> None:
        pass

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "params":
            return [self.core.env_params[i] for i in self._indices(indices)]
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"TrackingVecEnv attributes are shared by all sub-envs; cannot set {attr_name!r} "
                             "per sub-env (make a new TrackingVecEnv with the keyword instead)")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
