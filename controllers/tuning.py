"""GA and PSO gain tuning (thesis sec. 4.3) with the thesis's ITAE cost (eq. 3.92).

Each generation's whole population is simulated in one batched rollout: one vehicle per
(candidate, start) pair in a single :class:`agv_env.envs.TrackingVectorEnv`, one gain row per
vehicle. Each candidate is scored from several seeded initial states (and optionally on several
parameter sets): its cost is the mean of the thesis's ITAE over those runs, so gains that only
work from one start do not win. The optimizers are pymoo's, configured explicitly so that every
setting is the documented one and is recorded in the result:

- ``"pso"``: the standard constriction PSO (Clerc and Kennedy 2002): w = 0.7298,
  c1 = c2 = 1.49618, global-best topology, no adaptation, no perturbation of the best;
- ``"pso-adaptive"``: pymoo's default adaptive PSO (w from 0.9, c1 = c2 = 2 adapted, velocity
  clamped to 20 % of the range, mutated global best);
- ``"ga"``: a real-coded elitist GA: binary tournament, SBX crossover, polynomial mutation,
  (mu + lambda) survival.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agv_env.evaluation import rollout
from agv_env.metrics import thesis_itae
from controllers import CONTROLLERS
from controllers.base import ScriptedController

__all__ = ["BOUNDS", "METHODS", "START_SEEDS", "optimizer", "population_costs", "rollout_costs", "tune"]

# thesis Table 4.3, per channel for FOPID and PID (PID: the FOPID gain bounds)
_FOPID = ([1e-4, 1e-4, 1e-4, 1e-4, 1e-4], [500.0, 500.0, 500.0, 0.9, 0.9])
_PID = ([1e-4, 1e-4, 1e-4], [500.0, 500.0, 500.0])
# the path-tracking baselines (no thesis bounds): a decade or more around their textbook values,
# and the shared speed PI's gains (Kp_speed [1/s], Ki_speed [1/s^2])
_SPEED = ([1e-3, 1e-4], [10.0, 5.0])
BOUNDS: dict[str, tuple[list[float], list[float]]] = {
    "stsmc": ([1e-4, 1e-4, -100.0, -100.0], [1.0, 1.0, 100.0, 100.0]),
    "fopid": (_FOPID[0] * 2, _FOPID[1] * 2),
    "pid": (_PID[0] * 2, _PID[1] * 2),
    "pure-pursuit": ([0.05, 0.5, *_SPEED[0]], [2.0, 20.0, *_SPEED[1]]),  # k_ld [s], l_min [m]
    "stanley": ([0.05, 0.1, 1e-4, *_SPEED[0]], [20.0, 20.0, 2.0, *_SPEED[1]]),  # k [1/s], k_soft [m/s], k_yaw [s]
    "lqr": ([1e-4, 1e-4, 1e-4, 1e-4, 1e-2, *_SPEED[0]], [1e3, 1e3, 1e3, 1e3, 1e4, *_SPEED[1]]),  # Q, R weights
    "mpc": ([1e-4, 1e-4, 1e-4, 1e-4, 1e-2, 1e-4, *_SPEED[0]], [1e3, 1e3, 1e3, 1e3, 1e4, 1e4, *_SPEED[1]]),  # + r_rate
}
SHARED_BOUNDS = {"fopid": _FOPID, "pid": _PID}
METHODS = ("ga", "pso", "pso-adaptive")
ENV_DEFAULTS: dict[str, Any] = {"scenario": "sine_heading"}
START_SEEDS: tuple[int, ...] = (0, 1, 2, 3)  # every candidate is scored from these seeded starts
LINEAR_GAINS = ("lam", "mu")  # fractional orders: searched linearly whatever their bounds' ratio


def rollout_costs(controller: ScriptedController, seeds: Sequence[int] | None = None,
                  **env_kwargs: Any) -> dict[str, np.ndarray]:
    """Simulate one vehicle per gain row of ``controller`` and return the thesis ITAE of each,
    with a large finite cost for runs that leave the corridor.

    :param controller: a controller with one gain row per vehicle
    :param seeds: the reset seed of each vehicle (default: 0 for all); the env's default initial
        noise is drawn from it, so gains are not fitted to a start exactly on the path
    :param env_kwargs: env keywords (default: ``scenario="sine_heading"``; the action mode and
        control rate are the controller's)
    :return: ``cost`` (n,), ``terminated_at`` (n,) [s] (inf if it finished), ``t`` (T,)
    """
    n = controller.gains.shape[0]
    seeds = [0] * n if seeds is None else [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f"need one seed per gain row ({n}), got {len(seeds)}")
    kwargs = {**ENV_DEFAULTS, **env_kwargs, "action_mode": controller.action_mode,
              "control_frequency": 1.0 / controller.dt}
    controller.reset()
    traces = rollout(controller, seeds, fields=("heading_error", "speed_error"), **kwargs)
    cfg = traces["config"]
    dt = 1.0 / cfg["control_frequency"]
    steps = max(1, round(cfg["horizon"] * cfg["control_frequency"]))
    rows = np.arange(steps + 1)[:, None]  # the whole horizon, also when every run ended early
    failed = traces["terminated"]
    after = rows > traces["length"][None, :]  # a failed run's errors count until it left the corridor
    kept = traces["heading_error"].shape[0]
    heading = np.zeros((steps + 1, n))
    speed = np.zeros((steps + 1, n))
    heading[:kept] = np.where(after[:kept], 0.0, traces["heading_error"])
    speed[:kept] = np.where(after[:kept], 0.0, traces["speed_error"])
    ended = np.where(failed, traces["length"] * dt, np.inf)
    t = rows[:, 0] * dt
    horizon = steps * dt
    cost = np.asarray(thesis_itae(t, heading, speed, terminated_at=ended, horizon=horizon))
    worst = float(thesis_itae(np.array([0.0, horizon]), np.zeros(2), np.zeros(2), terminated_at=0.0, horizon=horizon))
    return {"cost": np.nan_to_num(cost, nan=worst, posinf=worst), "terminated_at": ended, "t": t}


def population_costs(controller: str, x: np.ndarray, controller_options: dict[str, Any] | None = None,
                     seeds: Sequence[int] = START_SEEDS, param_sets: Sequence[str] = ("thesis",),
                     **env_kwargs: Any) -> np.ndarray:
    """Cost of every candidate row of ``x`` for controller ``"stsmc"``, ``"fopid"`` or ``"pid"``:
    the mean thesis ITAE over the starts ``seeds``, the vehicles ``param_sets`` and the
    scenarios (``scenario=`` a name or a list of names), all candidates and starts of a case in
    one batched rollout."""
    cls = _controller_class(controller)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n, m = x.shape[0], len(seeds)
    scenario = env_kwargs.pop("scenario", ENV_DEFAULTS["scenario"])
    scenarios = [scenario] if isinstance(scenario, str) else list(scenario)
    if m < 1 or not param_sets or not scenarios:
        raise ValueError("need at least one start seed, one parameter set and one scenario")
    total = np.zeros(n)
    for scen in scenarios:
        for params in param_sets:
            ctrl = cls(np.repeat(x, m, axis=0), **(controller_options or {}))
            runs = rollout_costs(ctrl, seeds=list(seeds) * n, params=params, scenario=scen, **env_kwargs)["cost"]
            total += runs.reshape(n, m).mean(axis=1)
    return total / (len(param_sets) * len(scenarios))


def _controller_class(name: str) -> type[ScriptedController]:
    if name not in BOUNDS:
        raise ValueError(f"unknown controller {name!r}; valid choices: {', '.join(BOUNDS)}")
    return CONTROLLERS[name]


def optimizer(method: str, pop: int) -> tuple[Any, dict[str, Any]]:
    """The pymoo algorithm for ``method`` and the record of every setting it runs with."""
    try:
        from pymoo.algorithms.soo.nonconvex.ga import GA
        from pymoo.algorithms.soo.nonconvex.pso import PSO
        from pymoo.operators.crossover.sbx import SBX
        from pymoo.operators.mutation.pm import PM
        from pymoo.operators.sampling.lhs import LHS
        from pymoo.operators.sampling.rnd import FloatRandomSampling
        from pymoo.operators.selection.tournament import TournamentSelection
    except ImportError as exc:  # pragma: no cover - pymoo is in the tune extra
        raise ImportError("tuning needs pymoo: pip install 'agv-env[tune]'") from exc
    import pymoo

    if method == "ga":
        from pymoo.algorithms.soo.nonconvex.ga import comp_by_cv_and_fitness

        settings = {"algorithm": "GA (pymoo)", "sampling": "uniform random", "selection": "binary tournament",
                    "crossover": "SBX", "crossover_prob": 0.9, "crossover_eta": 15.0,
                    "mutation": "polynomial", "mutation_prob": "1 / n_var per variable", "mutation_eta": 20.0,
                    "offspring_per_generation": pop, "survival": "elitist (mu + lambda), best pop kept",
                    "eliminate_duplicates": True}
        algo = GA(pop_size=pop, sampling=FloatRandomSampling(),
                  selection=TournamentSelection(func_comp=comp_by_cv_and_fitness, pressure=2),
                  crossover=SBX(prob=0.9, eta=15), mutation=PM(eta=20), n_offsprings=pop,
                  eliminate_duplicates=True)
    elif method == "pso":
        settings = {"algorithm": "constriction PSO (Clerc and Kennedy 2002), pymoo PSO", "w": 0.7298,
                    "c1": 1.49618, "c2": 1.49618, "adaptive": False, "topology": "global best",
                    "initial_velocity": "zero", "max_velocity": "the search range (inactive in practice)",
                    "perturb_best": False, "sampling": "Latin hypercube",
                    "out_of_bounds": "velocity update redrawn up to 20 times, then a random position "
                                     "between the old one and the bound (pymoo)"}
        algo = PSO(pop_size=pop, sampling=LHS(), w=0.7298, c1=1.49618, c2=1.49618, adaptive=False,
                   initial_velocity="zero", max_velocity_rate=1.0, pertube_best=False)
    elif method == "pso-adaptive":
        settings = {"algorithm": "adaptive PSO (pymoo default, Zhan et al. 2009)", "w": "0.9, adapted",
                    "c1": "2.0, adapted in [1.5, 2.5]", "c2": "2.0, adapted in [1.5, 2.5]", "adaptive": True,
                    "initial_velocity": "random", "max_velocity": "20 % of the search range",
                    "perturb_best": True, "sampling": "Latin hypercube"}
        algo = PSO(pop_size=pop)
    else:
        raise ValueError(f"unknown method {method!r}; valid choices: {', '.join(METHODS)}")
    settings["pop_size"] = pop
    settings["pymoo_version"] = pymoo.__version__
    return algo, settings


def tune(controller: str = "stsmc", method: str = "pso", pop: int = 20, gens: int = 20, seed: int = 0,
         controller_options: dict[str, Any] | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
         shared_gains: bool = False, seeds: Sequence[int] = START_SEEDS, param_sets: Sequence[str] = ("thesis",),
         **env_kwargs: Any) -> dict[str, Any]:
    """Tune ``controller`` by ``method`` (``"ga"``, ``"pso"`` or ``"pso-adaptive"``) within the
    Table 4.3 bounds.

    :param pop: population size (thesis: 20)
    :param gens: generations, the initial one included (thesis: 20)
    :param seed: seed of the optimizer
    :param controller_options: keywords of the controller (e.g. ``action_mode``, ``lateral_gain``)
    :param progress: called after every generation with ``{gen, best, mean, best_so_far, elapsed_s}``
    :param shared_gains: FOPID/PID: tune the thesis's one gain set for both channels instead of
        one set per channel
    :param seeds: reset seeds of the starts each candidate is scored from; every start draws the
        env's default initial noise (+-0.1 m, +-0.02 rad, +-0.5 m/s) from its seed
    :param param_sets: vehicle parameter sets each candidate is scored on (e.g. ``("thesis",
        "thesis_perturbed")``); the cost is the mean ITAE over all starts and sets
    :param env_kwargs: the tuning scenario (default ``sine_heading``; a list of names averages the
        cost over them) and other env keywords
    :return: ``gains`` (by name), ``best_cost``, ``history`` (one dict per generation),
        ``wall_time_s``, ``evaluations``, ``optimizer`` (every setting), the bounds and search
        scales, and the other settings used
    """
    cls = _controller_class(controller)
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid choices: {', '.join(METHODS)}")
    for name, value in (("pop", pop), ("gens", gens)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {value!r}")
    algorithm, settings = optimizer(method, pop)
    from pymoo.core.callback import Callback
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    options = dict(controller_options or {})
    if shared_gains and controller not in SHARED_BOUNDS:
        raise ValueError(f"shared_gains applies to {', '.join(SHARED_BOUNDS)}, not {controller!r}")
    bounds = SHARED_BOUNDS[controller] if shared_gains else BOUNDS[controller]
    names = cls.SHARED_NAMES if shared_gains else cls.GAIN_NAMES
    lower, upper = (np.array(b, dtype=float) for b in bounds)
    # gains whose bounds span decades are searched on a log scale (same bounds): uniform draws in
    # [1e-4, 500] would almost never try the small gains a rad -> rad loop needs. The fractional
    # orders are searched linearly: a log scale would put 3/4 of the draws below 0.1
    linear = np.array([n.split("_")[0] in LINEAR_GAINS for n in names])
    log = (lower > 0) & (upper / np.maximum(lower, 1e-300) >= 100.0) & ~linear
    lo_s, hi_s = np.where(log, np.log10(np.maximum(lower, 1e-300)), lower), np.where(log, np.log10(upper), upper)

    def to_gains(z: np.ndarray) -> np.ndarray:
        return np.where(log, 10.0 ** np.clip(z, lo_s, hi_s), np.clip(z, lower, upper))

    history: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    class _Problem(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(n_var=len(lower), n_obj=1, xl=lo_s, xu=hi_s)

        def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            out["F"] = population_costs(controller, to_gains(x), options, seeds, param_sets, **env_kwargs)

    class _Progress(Callback):  # type: ignore[misc]
        def notify(self, algorithm: Any) -> None:
            f = algorithm.pop.get("F")[:, 0]
            record = {"gen": len(history) + 1, "best": float(np.min(f)), "mean": float(np.mean(f)),
                      "best_so_far": float(algorithm.opt[0].F[0]), "elapsed_s": time.perf_counter() - t0}
            history.append(record)
            if progress is not None:
                progress(record)

    res = minimize(_Problem(), algorithm, ("n_gen", gens), seed=seed, callback=_Progress(), verbose=False)
    wall = time.perf_counter() - t0
    best_z = np.clip(np.asarray(res.X, dtype=float).reshape(-1), lo_s, hi_s)
    best = to_gains(best_z)
    near = (np.minimum(best_z - lo_s, hi_s - best_z) <= 0.01 * (hi_s - lo_s)).tolist()  # 1 % of the searched range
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
        "optimizer": settings,
        "cost": {"per_run": "thesis ITAE, eq. 3.92: int t (|e_heading| + |e_speed|) dt; a run that leaves "
                            "the corridor is charged agv_env.metrics.ITAE_FAIL_ERROR from then to the horizon",
                 "aggregate": "mean over starts, parameter sets and scenarios",
                 "start_seeds": list(seeds), "param_sets": list(param_sets)},
        "controller_options": options,
        "env": {**ENV_DEFAULTS, **env_kwargs},
        "bounds": {"lower": lower.tolist(), "upper": upper.tolist(),
                   "log_scale": [n for n, flag in zip(names, log.tolist()) if flag],
                   "on_bound": [n for n, flag in zip(names, near) if flag]},
    }
