"""``agv bench``: every controller on every scenario, nominal, perturbed and randomized, with
statistics as RL evaluation now expects (rliable, Agarwal et al. 2021).

    agv bench                          # the main job: shipped defaults, 10 seeds, into bench_out/
    agv bench --quick --out /tmp/b     # a smoke run in under a minute
    agv bench --controllers stsmc-pso ppo --scenarios circle --params thesis --seeds 20
    agv bench --scenarios agv_env/Highway-v0 agv_env/Racetrack-v0 agv_env/HighwayLaneKeeping-v0 --no-heatmap

Every episode runs through :func:`agv_env.evaluation.rollout` (one vector env per controller,
scenario and parameter set, its seeds batched) and is scored by :mod:`agv_env.metrics`. Per
scenario, each metric gets its interquartile mean (IQM) and a 95 % stratified-bootstrap
confidence interval (``rliable``; the strata are the parameter sets, the runs the seeds); PPO's
probability of improvement on each scripted controller is rliable's too. The aggregate normalizes
the lateral-error score per scenario and parameter set by STSMC-PSO's median there.

Scoring an episode that left the corridor: its ``lateral_score`` is the corridor half-width (the
worst a kept episode can reach), so a failure never looks better than a poor success; raw
``lateral_rms`` (over the part driven) stays in ``results.csv``.

A learned controller (``ppo``, ``sac``, ``td3``) is every shipped training seed of its recipe:
its runs in the statistics are the training seeds (``train.stats.score_matrix``), the report
gives each seed's spread per scenario and each seed against the goal (also in ``learned.md``),
and the aggregate is given over all scenarios and apart over those the recipes trained on
(seen) and not (unseen, with the held-aside roads ``held_out_road``).

Outputs under ``--out`` (a non-empty folder is refused unless ``--force``, which replaces it): the
whole folder is written beside it first and swapped in at the end, so a killed run leaves either
the old results or none, never a mix or a truncated file.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agv_env import DEFAULT_RANDOMIZE, NAMED_SCENARIOS, VehicleParams, resolve_env
from agv_env.evaluation import STEP_KEYS, episode_table, heading_step, rollout
from agv_env.files import atomic_folder
from train.outputs import check_out, finite_json
from train.plots import plot_aggregate, plot_heatmap, plot_step_response, plot_time_series
from train.registry import (
    DEFAULT_CONTROLLERS,
    ENTRY_POINT_GROUP,
    EXTRA_CONTROLLERS,
    LEARNED,
    REFERENCE,
    available,
    is_known,
    learned_policies,
    learned_seeds,
    make_controller,
    parse_spec,
)
from train.report import goal_table, learned_goals, report, seed_table, summary_table, write_csv
from train.stats import BOOTSTRAP_REPS, statistics
from train.trained import INFERENCE_THREADS, inference_threads

SCENARIOS = (*NAMED_SCENARIOS, "random_road", "held_out_road")
PARAM_SETS = ("thesis", "thesis_perturbed", "randomized")
METRICS = ("lateral_score", "lateral_rms", "lateral_max", "heading_rms", "speed_rms", "steer_tv", "drive_tv",
           "steer_saturation", "heading_itae")
HEATMAP_CONTROLLERS = ("stsmc-pso", "fopid-pso", "ppo")
HEATMAP_SCENARIO = "double_lane_change"
MASS_SCALES = (0.7, 0.85, 1.0, 1.2, 1.4)  # x nominal mass
STIFFNESS_SCALES = (0.5, 0.65, 0.8, 1.0, 1.2)  # x nominal cornering stiffness, front and rear


@dataclasses.dataclass
class BenchArgs:
    """What to run; the defaults are the main job."""

    controllers: Sequence[str] = DEFAULT_CONTROLLERS
    scenarios: Sequence[str] = SCENARIOS
    params: Sequence[str] = PARAM_SETS
    modes: Sequence[str] = ("voltage",)
    seeds: int = 10
    horizon: float = 20.0
    heatmap: bool = True
    plots: bool = True
    ppo: str | None = None  # a run folder to use instead of the shipped default policy
    policies: Mapping[str, str] = dataclasses.field(default_factory=dict)  # --policy NAME=PATH: saved SB3 models
    out: str = "bench_out"
    force: bool = False
    progress: bool = True
    reps: int = BOOTSTRAP_REPS  # bootstrap replicates of every confidence interval


def quick(args: BenchArgs) -> BenchArgs:
    """``--quick``: 3 seeds, 6 s episodes, 500 bootstrap replicates, a 2 x 2 heatmap; every
    controller and scenario still."""
    return dataclasses.replace(args, seeds=min(args.seeds, 3), horizon=min(args.horizon, 6.0),
                               reps=min(args.reps, 500))


# --- episodes ---------------------------------------------------------------------------------
#: procedural roads held aside from training: ``random_road`` with generator settings that no
#: shipped recipe trains on. Training's roads hold one speed each (8-32 m/s); on these the speed
#: follows the curvature (slowing into bends at 6 m/s^2 of lateral acceleration, 2 m/s^2 between
#: speeds) with 10-30 m/s on the straights, bends up to 1/12.5 m^-1 reached through clothoids of up
#: to 0.02 m^-2, 10-50 m holds, 20 % straights
HELD_OUT_ROAD: dict[str, Any] = {"speed": (10.0, 30.0), "speed_profile": "curvature", "max_lateral_accel": 6.0,
                                 "max_longitudinal_accel": 2.0, "max_curvature": 0.08, "max_curvature_rate": 0.02,
                                 "segment_length": (10.0, 50.0), "straight_probability": 0.2}
#: the benchmark's own scenario names beyond agv_env's: name -> env keyword arguments
BENCH_SCENARIOS: dict[str, dict[str, Any]] = {"held_out_road": {"scenario": "random_road", **HELD_OUT_ROAD}}


def scenario_env(scenario: str) -> dict[str, Any]:
    """The env keyword arguments of a benchmark scenario: an agv_env scenario name or highway-env
    id as it is, or one of :data:`BENCH_SCENARIOS`."""
    return dict(BENCH_SCENARIOS.get(scenario, {"scenario": scenario}))


def episode_env(scenario: str, param_set: str, mode: str, horizon: float, seed: int = 0) -> dict[str, Any]:
    """The env keyword arguments of one episode (plots, ``agv play``): the vehicle of :func:`vehicle`."""
    return {**scenario_env(scenario), "params": vehicle(param_set, seed), "action_mode": mode, "horizon": horizon}


RANDOMIZED_SEED = 20_221_010  # the randomized plants' stream, apart from the episodes' seeds


def vehicle(param_set: str, seed: int) -> Any:
    """The vehicle of one episode: a preset, or for ``randomized`` the thesis vehicle with each
    field of ``agv_env.DEFAULT_RANDOMIZE`` (``randomize=True``'s ranges: mass and yaw inertia
    x0.9-1.1, cornering stiffness x0.5-1.0) drawn uniformly, one plant per seed."""
    if param_set != "randomized":
        return VehicleParams.preset(param_set)
    base = VehicleParams.preset("thesis")
    rng = np.random.default_rng([RANDOMIZED_SEED, seed])
    return dataclasses.replace(base, **{k: getattr(base, k) * float(rng.uniform(lo, hi))
                                        for k, (lo, hi) in DEFAULT_RANDOMIZE.items()})


def episode_rows(policy: Any, seeds: Sequence[int], **kwargs: Any) -> list[dict[str, Any]]:
    """One tidy row per episode: the metrics of :data:`METRICS`, success, step metrics of the
    heading step, and compute time."""
    if hasattr(policy, "reset"):
        policy.reset()
    traces = rollout(policy, seeds, **kwargs)
    rows = []
    for i, m in enumerate(episode_table(traces)):
        half_width = float(traces["corridor"][i])
        row = {"seed": int(seeds[i]), "success": bool(m["success"]), "length": int(traces["length"][i]),
               "lateral_rms": m["lateral_rms"], "lateral_max": m["lateral_max"],
               "lateral_score": m["lateral_rms"] if m["success"] else half_width,
               "heading_rms": m["heading"]["rms"], "speed_rms": m["speed"]["rms"],
               "heading_itae": m["heading"]["itae"], "steer_tv": m["total_variation"][0],
               "drive_tv": m["total_variation"][1], "steer_saturation": m["saturation_fraction"][0],
               "compute_p50_us": 1e6 * m["compute_p50_s"], "compute_p99_us": 1e6 * m["compute_p99_s"]}
        if kwargs.get("scenario") == "constant_heading" and m["success"]:
            try:
                info = heading_step(traces, i)
                row.update({k: info[k] for k in STEP_KEYS})
            except ValueError:
                pass
        rows.append(row)
    return rows


def run_names(args: BenchArgs, user: Mapping[str, Any] | None = None) -> list[str]:
    """The controllers of a run: ``args.controllers``, then the names of ``--policy`` and of
    ``bench(controllers=...)`` not already among them."""
    names = list(args.controllers)
    return names + [n for n in (*args.policies, *(user or {})) if n not in names]


def label(name: str) -> str:
    """The name a controller has in the results: ``mine`` for ``mine=module:factory``."""
    return parse_spec(name)[0]


def run_episodes(args: BenchArgs, progress: Callable[[str], None] | None = None,
                 user: Mapping[str, Any] | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """Every controller x mode x scenario, one batched rollout each over all parameter sets and
    seeds: the tidy episode rows and notes on what was skipped."""
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    extra = {**args.policies, **(user or {})}
    for mode in args.modes:
        for name in run_names(args, user):
            why = None if name in extra else available(name, mode, args.ppo)
            if why:
                notes.append(f"{name} ({mode}) skipped: {why}")
                continue
            # a learned controller is every training seed of its recipe, each over the same episodes
            # (a user's controller of the same name replaces it)
            runs = learned_policies(name, mode, args.ppo) if name in LEARNED and name not in extra \
                else [(None, make_controller(name, mode, args.ppo, extra))]
            # the seeds of every parameter set in one vector env: sub-env k drives vehicle k
            cases = [(p, seed) for p in args.params for seed in range(args.seeds)]
            vehicles = [vehicle(p, seed) for p, seed in cases]
            for scenario in args.scenarios:
                if progress:
                    progress(f"{name} {mode} {scenario}")
                for train_seed, policy in runs:
                    for (param_set, _), row in zip(cases, episode_rows(policy, [seed for _, seed in cases],
                                                                        **scenario_env(scenario), params=vehicles,
                                                                        action_mode=mode, horizon=args.horizon)):
                        rows.append({"controller": label(name), "mode": mode, "scenario": scenario,
                                     "params": param_set, "train_seed": train_seed, **row})
    return rows, notes


TIME_SERIES_CONTROLLERS = ("stsmc-pso", "fopid-pso", "pid-pso", "mpc", "ppo")


def seen_scenarios(args: BenchArgs) -> set[str]:
    """The benchmark scenarios that a learned controller of the run trained on (the union over
    the shipped recipes' ``args.json``, or ``--ppo``'s): the report keeps them apart from the
    unseen ones. The held-aside roads are never seen."""
    from train.trained import policy_dir, training_scenarios

    seen: set[str] = set()
    for mode in args.modes:
        for name in args.controllers:
            if name not in LEARNED or name in args.policies or available(name, mode, args.ppo):
                continue
            if name == "ppo" and args.ppo:
                seen |= set(training_scenarios(args.ppo))
            else:
                seen |= {s for seed in learned_seeds(name, mode)
                         for s in training_scenarios(policy_dir(name, mode, seed))}
    return {s for s in args.scenarios if s in seen}


def time_series_cases(args: BenchArgs) -> list[str]:
    """The scenarios of the run that get a time-series plot: the thesis's two test cases (as the
    thesis plots them) and each highway-env id."""
    return [s for s in args.scenarios if s in ("sine_heading", "constant_heading")
            or (s not in BENCH_SCENARIOS and resolve_env(s).highway)]


def time_series_traces(args: BenchArgs, scenario: str, mode: str) -> dict[str, dict[str, Any]]:
    """Seed 0, thesis vehicle: the traces of the time-series controllers present in the run."""
    out = {}
    for name in TIME_SERIES_CONTROLLERS:
        if name in args.controllers and available(name, mode, args.ppo) is None:
            out[name] = rollout(make_controller(name, mode, args.ppo), [0],
                                **episode_env(scenario, "thesis", mode, args.horizon))
    return out


def robustness(args: BenchArgs, mode: str, masses: Sequence[float], stiffness: Sequence[float]) -> dict[str, Any]:
    """Success rate and median lateral RMS on :data:`HEATMAP_SCENARIO` over a grid of mass x
    cornering-stiffness scales of the thesis vehicle, for :data:`HEATMAP_CONTROLLERS`."""
    base = VehicleParams.preset("thesis")
    seeds = list(range(min(args.seeds, 3)))
    out: dict[str, Any] = {"scenario": HEATMAP_SCENARIO, "mass_scale": list(masses),
                           "stiffness_scale": list(stiffness), "seeds": len(seeds), "controllers": {}}
    for name in HEATMAP_CONTROLLERS:
        if name not in args.controllers or available(name, mode, args.ppo):
            continue
        policy = make_controller(name, mode, args.ppo)
        success = np.zeros((len(masses), len(stiffness)))
        lateral = np.full((len(masses), len(stiffness)), np.nan)
        for i, ms in enumerate(masses):
            for j, cs in enumerate(stiffness):
                p = dataclasses.replace(base, mass=base.mass * ms,
                                        cornering_stiffness_front=base.cornering_stiffness_front * cs,
                                        cornering_stiffness_rear=base.cornering_stiffness_rear * cs)
                rows = episode_rows(policy, seeds, scenario=HEATMAP_SCENARIO, params=p, action_mode=mode,
                                    horizon=args.horizon)
                success[i, j] = np.mean([r["success"] for r in rows])
                ok = [r["lateral_rms"] for r in rows if r["success"]]
                if ok:
                    lateral[i, j] = float(np.median(ok))
        out["controllers"][name] = {"success": success.tolist(), "lateral_rms": lateral.tolist()}
    return out


# --- the run ------------------------------------------------------------------------------------
def validate(args: BenchArgs, user: Mapping[str, Any] | None = None) -> None:
    from agv_env import ACTION_MODES

    for name in args.scenarios:
        if name not in BENCH_SCENARIOS:
            resolve_env(name)
    extra = {**args.policies, **(user or {})}
    for name in run_names(args, user):
        if not is_known(name, extra):
            make_controller(name, args.modes[0], args.ppo, extra)  # raises, naming the valid ones
    labels = [label(n) for n in run_names(args, user)]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controller names must be unique, got {labels}")
    for what, given, valid in (("parameter set", args.params, PARAM_SETS),
                               ("action mode", args.modes, ACTION_MODES)):
        for name in given:
            if name not in valid:
                raise ValueError(f"unknown {what} {name!r}; valid: {', '.join(valid)}")
    if args.seeds < 1 or not np.isfinite(args.horizon) or args.horizon <= 0 or args.reps < 100:
        raise ValueError(f"seeds must be >= 1, horizon > 0 s and reps >= 100, got {args.seeds}, {args.horizon} "
                         f"and {args.reps}")
    if not (args.controllers and args.scenarios and args.params and args.modes):
        raise ValueError("controllers, scenarios, params and modes must each name at least one")


def bench(args: BenchArgs, masses: Sequence[float] = MASS_SCALES, stiffness: Sequence[float] = STIFFNESS_SCALES,
          controllers: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run the benchmark and write its outputs into ``args.out`` (built in a temporary folder
    beside it, swapped in at the end). Returns the results.

    :param controllers: more controllers by name: a predictor (anything with SB3's ``predict``),
        a factory ``f(action_mode=...)`` returning one, or the path of a saved SB3 model; they run
        through the same rollouts, statistics, plots and report as the shipped ones
    """
    validate(args, controllers)
    out = Path(args.out)
    check_out(out, args.force)
    start = time.perf_counter()
    # the learned policies act on at most 30 observations a call (a run without one never imports torch)
    learned = any(n in LEARNED for n in run_names(args, controllers)) or bool(args.policies) \
        or any(isinstance(c, (str, Path)) for c in (controllers or {}).values())
    threads = INFERENCE_THREADS if learned else None
    with inference_threads(threads) if threads else contextlib.nullcontext():
        return _bench(args, out, start, masses, stiffness, controllers, threads)


def _bench(args: BenchArgs, out: Path, start: float, masses: Sequence[float], stiffness: Sequence[float],
           controllers: Mapping[str, Any] | None, torch_threads: int | None) -> dict[str, Any]:
    bar = _progress(args, controllers)
    rows, notes = run_episodes(args, bar, controllers)
    seen = seen_scenarios(args)
    groups = {"seen": [s for s in args.scenarios if s in seen], "unseen": [s for s in args.scenarios if s not in seen]}
    stats = statistics(rows, args.reps, groups={g: m for g, m in groups.items() if m} if seen else None)
    results: dict[str, Any] = {"args": dataclasses.asdict(args), "episodes": len(rows), "statistics": stats,
                               "notes": notes, "bootstrap_reps": args.reps, "reference": REFERENCE,
                               "seen_in_training": sorted(seen), "torch_threads": torch_threads}
    with atomic_folder(out) as tmp:
        if args.plots:
            mode = args.modes[0]
            for case in time_series_cases(args):
                if bar:
                    bar(f"time series {case}")
                traces = time_series_traces(args, case, mode)
                plot_time_series(traces, case, mode, tmp / f"timeseries_{case.split('/')[-1]}.png")
                if case == "constant_heading" and traces:
                    results["step_response"] = plot_step_response(traces, tmp / "step_response.png")
            if any(a["mode"] == mode for a in stats["aggregate"]):
                plot_aggregate(stats, mode, tmp / "aggregate.png")
            if args.heatmap:
                if bar:
                    bar("robustness heatmap")
                results["robustness"] = robustness(args, mode, masses, stiffness)
                plot_heatmap(results["robustness"], tmp / "robustness.png")
        wall = time.perf_counter() - start
        results["wall_s"] = round(wall, 1)
        results["learned_goals"] = learned_goals(rows, args.modes[0])
        text = report(args, stats, notes, wall, results["learned_goals"], rows, seen, torch_threads)
        table = "\n\n".join(summary_table(stats, m) for m in args.modes
                            if any(e["mode"] == m for e in stats["per_scenario"]))
        if results["learned_goals"]:
            table += "\n\nEach training seed against the goal:\n\n" + goal_table(results["learned_goals"])
        learned = [t for t in (seed_table(rows, m, seen) for m in args.modes) if t]
        if learned or results["learned_goals"]:
            parts = [*learned, goal_table(results["learned_goals"])]
            (tmp / "learned.md").write_text("\n\n".join(p for p in parts if p) + "\n")
        (tmp / "report.md").write_text(text)
        (tmp / "summary.md").write_text(table + "\n")
        (tmp / "results.csv").write_text(write_csv(rows))
        (tmp / "results.json").write_text(json.dumps(finite_json({**results, "rows": rows}), indent=1,
                                                     allow_nan=False))
    results["table"] = table
    return results


def _progress(args: BenchArgs, user: Mapping[str, Any] | None = None) -> Callable[[str], None] | None:
    if not args.progress:
        return None
    total = len(args.modes) * len(run_names(args, user)) * len(args.scenarios)
    total += (len(time_series_cases(args)) + int(args.heatmap)) if args.plots else 0
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm comes with the train extra
        def plain(label: str) -> None:
            print(label, file=sys.stderr, flush=True)
        return plain
    bar = tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True)

    def step(label: str) -> None:
        bar.set_description(label[:40])
        bar.update(1)
    return step


def add_arguments(ap: argparse.ArgumentParser) -> None:
    d = BenchArgs()
    ap.add_argument("--controllers", nargs="+", default=list(d.controllers), metavar="NAME",
                    help=f"controllers to run (default: {' '.join(d.controllers)}; also {' '.join(EXTRA_CONTROLLERS)}, "
                         "any <law>-<preset>, NAME=module:factory for your own (factory(action_mode=...) returns an "
                         f"object with predict), or an installed entry point of {ENTRY_POINT_GROUP})")
    ap.add_argument("--policy", action="append", default=[], metavar="NAME=PATH",
                    help="a saved stable-baselines3 model of any algorithm (a run folder or a .zip, with its "
                         "vecnormalize.pkl if beside it) to run as controller NAME; repeatable")
    ap.add_argument("--scenarios", nargs="+", default=list(d.scenarios), metavar="NAME",
                    help="scenario names (agv_env.SCENARIO_NAMES) or highway-env ids (agv_env.HIGHWAY_IDS)")
    ap.add_argument("--params", nargs="+", default=list(d.params), choices=PARAM_SETS, help="parameter sets")
    ap.add_argument("--modes", nargs="+", default=list(d.modes), metavar="MODE", help="action modes")
    ap.add_argument("--seeds", type=int, default=d.seeds, help="episodes (seeds 0..N-1) per case")
    ap.add_argument("--horizon", type=float, default=d.horizon, help="episode length [s]")
    ap.add_argument("--ppo", default=None, metavar="RUN_DIR", help="a PPO run folder instead of the shipped policy")
    ap.add_argument("--no-heatmap", action="store_true", help="skip the mass x cornering-stiffness grid")
    ap.add_argument("--no-plots", action="store_true", help="no PNG files")
    ap.add_argument("--quick", action="store_true",
                    help="3 seeds, 6 s episodes, 500 bootstrap replicates, a 2 x 2 heatmap (under a minute)")
    ap.add_argument("--out", default=d.out, help="output folder (refused if not empty, unless --force)")
    ap.add_argument("--force", action="store_true", help="replace a non-empty --out")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    try:
        policies = dict(parse_spec(p) for p in ns.policy)
        if any(not path for path in policies.values()):
            raise ValueError(f"--policy takes NAME=PATH, got {ns.policy}")
    except ValueError as exc:
        print(f"agv bench: error: {exc}", file=sys.stderr)
        return 2
    args = BenchArgs(controllers=ns.controllers, scenarios=ns.scenarios, params=ns.params, modes=ns.modes,
                     seeds=ns.seeds, horizon=ns.horizon, heatmap=not ns.no_heatmap, plots=not ns.no_plots, ppo=ns.ppo,
                     policies=policies, out=ns.out, force=ns.force, progress=not ns.no_progress)
    grid: tuple[Sequence[float], Sequence[float]] = (MASS_SCALES, STIFFNESS_SCALES)
    if ns.quick:
        args = quick(args)
        grid = ((0.8, 1.3), (0.6, 1.0))
    try:
        results = bench(args, *grid)
    except ValueError as exc:
        print(f"agv bench: error: {exc}", file=sys.stderr)
        return 2
    print(results["table"])
    print(f"\n{results['episodes']} episodes in {results['wall_s']:.0f} s -> {args.out}/report.md")
    return 0
