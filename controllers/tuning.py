"""GA and PSO gain tuning (thesis sec. 4.3) with the thesis's ITAE cost (eq. 3.92).

Each generation's whole population is simulated in one batched rollout: one vehicle per
candidate in a single :class:`agv_env.core.TrackingCore`, one gain row per vehicle. The
optimizers are pymoo's GA and PSO: maintained, seeded, and their ``Problem`` interface hands
over the whole population at once, which is what the batched rollout needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agv_env import _layout as L
from agv_env.core import TrackingCore, make_config
from agv_env.metrics import thesis_itae
from controllers import CONTROLLERS
from controllers.base import ScriptedController

__all__ = ["BOUNDS", "METHODS", "population_costs", "rollout_costs", "tune"]

# thesis Table 4.3, per channel for FOPID and PID (PID: the FOPID gain bounds)
_FOPID = ([1e-4, 1e-4, 1e-4, 1e-4, 1e-4], [500.0, 500.0, 500.0, 0.9, 0.9])
_PID = ([1e-4, 1e-4, 1e-4], [500.0, 500.0, 500.0])
BOUNDS: dict[str, tuple[list[float], list[float]]] = {
    "stsmc": ([1e-4, 1e-4, -100.0, -100.0], [1.0, 1.0, 100.0, 100.0]),
    "fopid": (_FOPID[0] * 2, _FOPID[1] * 2),
    "pid": (_PID[0] * 2, _PID[1] * 2),
}
SHARED_BOUNDS = {"fopid": _FOPID, "pid": _PID}
METHODS = ("ga", "pso")
ENV_DEFAULTS: dict[str, Any] = {"scenario": "sine_heading"}
START_SEED = 0  # every candidate starts from the same seeded, slightly perturbed state


def rollout_costs(controller: ScriptedController, **env_kwargs: Any) -> dict[str, np.ndarray]:
    """Simulate one vehicle per gain row of ``controller`` from the same deterministic start and
    return the thesis ITAE of each, with a large finite cost for runs that leave the corridor.

    :param controller: a controller with one gain row per candidate
    :param env_kwargs: env keywords (default: ``scenario="sine_heading"`` with the env's default
        initial noise, drawn alike for every candidate from seed ``START_SEED``, so that gains are
        not fitted to a start exactly on the path; the action mode and control rate are the
        controller's)
    :return: ``cost`` (n,), ``terminated_at`` (n,) [s] (inf if it finished), ``t`` (T,)
    """
    n = controller.gains.shape[0]
    kwargs = {**ENV_DEFAULTS, **env_kwargs, "action_mode": controller.action_mode,
              "control_frequency": 1.0 / controller.dt}
    core = TrackingCore(n, make_config(kwargs))
    core.reset_rows(np.arange(n), [np.random.default_rng(START_SEED) for _ in range(n)])
    steps = core.horizon_steps
    heading = np.zeros((steps + 1, n))
    speed = np.zeros((steps + 1, n))
    heading[0], speed[0] = core.info[:, L.I_HEADING_ERROR], core.info[:, L.I_SPEED_ERROR]
    alive = np.ones(n, dtype=np.bool_)
    ended = np.full(n, np.inf)
    start = np.ones(n, dtype=np.bool_)
    controller.reset()
    for k in range(steps):
        act, _ = controller.predict(core.obs, episode_start=start)
        start[:] = False
        core.step(act, ~alive)
        heading[k + 1] = np.where(alive, core.info[:, L.I_HEADING_ERROR], 0.0)
        speed[k + 1] = np.where(alive, core.info[:, L.I_SPEED_ERROR], 0.0)
        failed = alive & core.flags[:, 0]
        if failed.any():
            ended[failed] = (k + 1) * core.dt
            alive &= ~failed
            if not alive.any():  # the rest stays zero, as for any candidate that failed earlier
                break
    t = np.arange(heading.shape[0]) * core.dt
    horizon = steps * core.dt
    cost = np.asarray(thesis_itae(t, heading, speed, terminated_at=ended, horizon=horizon))
    worst = float(thesis_itae(np.array([0.0, horizon]), np.zeros(2), np.zeros(2), terminated_at=0.0, horizon=horizon))
    return {"cost": np.nan_to_num(cost, nan=worst, posinf=worst), "terminated_at": ended, "t": t}


def population_costs(controller: str, x: np.ndarray, controller_options: dict[str, Any] | None = None,
                     **env_kwargs: Any) -> np.ndarray:
    """ITAE of every candidate row of ``x`` for controller ``"stsmc"``, ``"fopid"`` or ``"pid"``."""
    cls = _controller_class(controller)
    ctrl = cls(np.asarray(x, dtype=float), **(controller_options or {}))
    return rollout_costs(ctrl, **env_kwargs)["cost"]


def _controller_class(name: str) -> type[ScriptedController]:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid choices: {', '.join(CONTROLLERS)}")
    return CONTROLLERS[name]


def tune(controller: str = "stsmc", method: str = "pso", pop: int = 20, gens: int = 20, seed: int = 0,
         controller_options: dict[str, Any] | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
         shared_gains: bool = False, **env_kwargs: Any) -> dict[str, Any]:
    """Tune ``controller`` by ``method`` (``"ga"`` or ``"pso"``) within the Table 4.3 bounds.

    :param pop: population size (thesis: 20)
    :param gens: generations, the initial one included (thesis: 20)
    :param seed: seed of the optimizer
    :param controller_options: keywords of the controller (e.g. ``action_mode``, ``lateral_gain``)
    :param progress: called after every generation with ``{gen, best, mean, best_so_far, elapsed_s}``
    :param shared_gains: FOPID/PID: tune the thesis's one gain set for both channels instead of
        one set per channel
    :param env_kwargs: the tuning scenario (default ``sine_heading`` with no initial noise)
    :return: ``gains`` (by name), ``best_cost``, ``history`` (one dict per generation),
        ``wall_time_s``, ``evaluations``, and the settings used
    """
    cls = _controller_class(controller)
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid choices: {', '.join(METHODS)}")
    for name, value in (("pop", pop), ("gens", gens)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {value!r}")
    try:
        from pymoo.algorithms.soo.nonconvex.ga import GA
        from pymoo.algorithms.soo.nonconvex.pso import PSO
        from pymoo.core.callback import Callback
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize
    except ImportError as exc:  # pragma: no cover - pymoo is in the tune extra
        raise ImportError("tuning needs pymoo: pip install 'agv-env[tune]'") from exc
    options = dict(controller_options or {})
    if shared_gains and controller not in SHARED_BOUNDS:
        raise ValueError(f"shared_gains applies to {', '.join(SHARED_BOUNDS)}, not {controller!r}")
    bounds = SHARED_BOUNDS[controller] if shared_gains else BOUNDS[controller]
    names = cls.SHARED_NAMES if shared_gains else cls.GAIN_NAMES
    lower, upper = (np.array(b, dtype=float) for b in bounds)
    # gains whose bounds span decades are searched on a log scale (same bounds): uniform draws in
    # [1e-4, 500] would almost never try the small gains a rad -> rad loop needs
    log = (lower > 0) & (upper / np.maximum(lower, 1e-300) >= 100.0)
    lo_s, hi_s = np.where(log, np.log10(np.maximum(lower, 1e-300)), lower), np.where(log, np.log10(upper), upper)

    def to_gains(z: np.ndarray) -> np.ndarray:
        return np.where(log, 10.0 ** np.clip(z, lo_s, hi_s), np.clip(z, lower, upper))

    history: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    class _Problem(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(n_var=len(lower), n_obj=1, xl=lo_s, xu=hi_s)

        def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            out["F"] = population_costs(controller, to_gains(x), options, **env_kwargs)

    class _Progress(Callback):  # type: ignore[misc]
        def notify(self, algorithm: Any) -> None:
            f = algorithm.pop.get("F")[:, 0]
            record = {"gen": len(history) + 1, "best": float(np.min(f)), "mean": float(np.mean(f)),
                      "best_so_far": float(algorithm.opt[0].F[0]), "elapsed_s": time.perf_counter() - t0}
            history.append(record)
            if progress is not None:
                progress(record)

    algorithm = GA(pop_size=pop, eliminate_duplicates=True) if method == "ga" else PSO(pop_size=pop)
    res = minimize(_Problem(), algorithm, ("n_gen", gens), seed=seed, callback=_Progress(), verbose=False)
    wall = time.perf_counter() - t0
    best = to_gains(np.asarray(res.X, dtype=float).reshape(-1))
    return {
        "controller": controller,
        "method": method,
        "gains": dict(zip(names, best.tolist())),
        "best_cost": float(np.asarray(res.F).reshape(-1)[0]),
        "history": history,
        "wall_time_s": wall,
        "evaluations": int(res.algorithm.evaluator.n_eval),
        "pop": pop,
        "gens": gens,
        "seed": seed,
        "controller_options": options,
        "env": {**ENV_DEFAULTS, **env_kwargs},
        "bounds": {"lower": lower.tolist(), "upper": upper.tolist(),
                   "log_scale": [n for n, flag in zip(names, log.tolist()) if flag]},
    }
