"""Batched evaluation: run any policy with the SB3 ``predict`` protocol (a scripted controller or
a trained agent) on one vector env, one episode per seed, and score every episode with
:func:`agv_env.metrics.episode_metrics`. Tuning reports, tests and benchmarks share it.

>>> from agv_env.evaluation import rollout
>>> class Hold:
...     def predict(self, obs, state=None, episode_start=None, deterministic=True):
...         return np.zeros((len(obs), 2), dtype=np.float32), state
>>> traces = rollout(Hold(), seeds=[0, 1], scenario="circle", action_mode="ideal", horizon=0.5)
>>> traces["lateral_error"].shape, traces["terminated"].tolist()  # the reset row, then 50 steps
((51, 2), [False, False])
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from agv_env.metrics import episode_metrics, step_info
from agv_env.registration import resolve_env

__all__ = ["STEP_KEYS", "Predictor", "episode_table", "heading_step", "make_env", "rollout"]

TRACE_FIELDS = ("t", "heading_error", "speed_error", "lateral_error", "heading", "heading_ref", "speed",
                "speed_ref", "u_steer", "u_drive", "x", "y", "x_ref", "y_ref")


class Predictor(Protocol):
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


def make_env(scenario: Any, render_mode: str | None = None, **env_kwargs: Any) -> Any:
    """A single env of ``scenario`` (:func:`agv_env.resolve_env`: a scenario name or list of
    ``agv_env/Tracking-v0``, or a highway-env id, whose ``env_kwargs`` are then its own)."""
    import gymnasium as gym

    choice = resolve_env(scenario)
    return gym.make(choice.env_id, render_mode=render_mode, **choice.kwargs, **env_kwargs)


def _vector_env(n: int, env_kwargs: dict[str, Any]) -> tuple[Any, np.ndarray, Any]:
    """The vector env of a rollout, its corridor half-widths and its config: the native batched
    env, or for a highway-env id Gymnasium's sync vector env of its single envs (one vehicle
    per sub-env when ``params`` is a list)."""
    scenario = env_kwargs.get("scenario", "sine_heading")
    if resolve_env(scenario).highway:
        import functools

        import gymnasium as gym

        kwargs = {k: v for k, v in env_kwargs.items() if k != "scenario"}
        params = kwargs.pop("params", None)
        per_env = list(params) if isinstance(params, (list, tuple)) else [params] * n
        if len(per_env) != n:
            raise ValueError(f"params lists {len(per_env)} vehicles for {n} episodes")
        fns = [functools.partial(gym.make, scenario, **kwargs, **({} if p is None else {"params": p}))
               for p in per_env]
        venv = gym.vector.SyncVectorEnv(fns)
        singles: list[Any] = [e.unwrapped for e in venv.envs]
        corridor = np.array([e.core.corridors()[0] for e in singles])
        return venv, corridor, singles[0].config
    from agv_env.envs import TrackingVectorEnv

    env = TrackingVectorEnv(n, **env_kwargs)
    return env, env.core.corridors(), env.config


def rollout(policy: Predictor, seeds: Sequence[int], fields: Sequence[str] = TRACE_FIELDS,
            **env_kwargs: Any) -> dict[str, Any]:
    """One episode per seed, all in one vector env (:class:`agv_env.envs.TrackingVectorEnv`, or
    for a highway-env id as ``scenario`` a sync vector env of its single envs).

    :param policy: anything with the SB3 ``predict`` protocol, batched
    :param seeds: reset seed of each episode (sub-env i is reset with ``seeds[i]``)
    :param fields: the info fields to record (default :data:`TRACE_FIELDS`; fewer is faster)
    :param env_kwargs: the env's keyword arguments (scenario, params, action_mode, horizon, ...)
    :return: the info ``fields`` as (T + 1, N) arrays, row 0 at the reset
        (rows after an episode ended repeat its last values), ``actions`` (T, N, 2), ``length``
        (N,) steps, ``terminated`` (N,), ``corridor`` (N,) half-width of each episode's corridor
        [m], ``compute_s`` (T,) seconds per batched ``predict`` call, and the env's ``config``
    """
    n = len(seeds)
    env, corridor, config = _vector_env(n, dict(env_kwargs))
    mode = getattr(policy, "action_mode", None)
    if mode is not None and mode != config["action_mode"]:
        env.close()
        raise ValueError(f"the policy acts in action_mode {mode!r} but the env's is {config['action_mode']!r}; "
                         "build it for the env's mode (e.g. Controller.for_env(env))")
    rate = getattr(policy, "env_frequency", None)
    if rate is not None and rate != config["control_frequency"]:
        env.close()
        raise ValueError(f"the policy is built to step an env at {rate:g} Hz but the env's control_frequency is "
                         f"{config['control_frequency']:g} Hz; build it for the env's rate (e.g. "
                         f"train.load_policy(path, env_frequency={config['control_frequency']:g}))")
    obs, info = env.reset(seed=[int(s) for s in seeds])
    steps = max(1, round(config["horizon"] * config["control_frequency"]))
    out = {k: np.zeros((steps + 1, n)) for k in fields}
    actions = np.zeros((steps, n, 2))
    compute = np.zeros(steps)
    alive = np.ones(n, dtype=np.bool_)
    length = np.full(n, steps)
    terminated_any = np.zeros(n, dtype=np.bool_)
    start = np.ones(n, dtype=np.bool_)
    last = {k: np.asarray(info[k], dtype=float).copy() for k in fields}
    for key in fields:
        out[key][0] = last[key]
    for k in range(steps):
        t0 = time.perf_counter()
        act, _ = policy.predict(obs, episode_start=start, deterministic=True)
        compute[k] = time.perf_counter() - t0
        start[:] = False
        act = np.asarray(act, dtype=np.float64).reshape(n, 2)
        obs, _, terminated, truncated, info = env.step(act)
        for key in fields:
            last[key] = np.where(alive, info[key], last[key])
            out[key][k + 1] = last[key]
        actions[k] = np.where(alive[:, None], act, actions[k - 1] if k else 0.0)
        ended = alive & (terminated | truncated)
        terminated_any |= alive & terminated
        length[ended] = k + 1
        alive &= ~ended
        if not alive.any():
            for key in fields:
                out[key] = out[key][:k + 2]
            actions, compute = actions[:k + 1], compute[:k + 1]
            break
    env.close()
    return {**out, "actions": actions, "length": length, "terminated": terminated_any, "corridor": corridor,
            "compute_s": compute,
            "config": config}


def episode_table(traces: dict[str, Any]) -> list[dict[str, Any]]:
    """:func:`agv_env.metrics.episode_metrics` of every episode of a :func:`rollout`, with the
    input limits of the env's action mode; compute times are per batched call divided by N."""
    cfg = traces["config"]
    p = cfg["params"]
    mode = cfg["action_mode"]
    limits = (p.steering.max_voltage, p.drive.max_voltage) if mode != "ideal" else (p.max_steer_angle, p.max_accel)
    n = traces["length"].shape[0]
    rows = []
    for i in range(n):
        m = int(traces["length"][i]) + 1  # rows: the reset, then one per step
        u = np.stack([traces["u_steer"][:m, i], traces["u_drive"][:m, i]], axis=1)
        rows.append(episode_metrics(traces["t"][:m, i], traces["heading_error"][:m, i], traces["speed_error"][:m, i],
                                    traces["lateral_error"][:m, i], u, limits, bool(traces["terminated"][i]),
                                    traces["compute_s"][:m - 1] / n))
    return rows


#: the step-response figures of :func:`heading_step` that the benchmark reports
STEP_KEYS = ("rise_time", "settling_time", "overshoot")


def heading_step(traces: dict[str, Any], i: int) -> dict[str, float]:
    """:func:`agv_env.metrics.step_info` of episode ``i``'s heading in a :func:`rollout`, from its
    initial heading to the reference heading of the step (raises ValueError if they coincide)."""
    n = int(traces["length"][i]) + 1
    return step_info(traces["t"][:n, i], traces["heading"][:n, i], y_final=float(traces["heading_ref"][0, i]),
                     y_initial=float(traces["heading"][0, i]))
