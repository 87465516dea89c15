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

Outputs under ``--out`` (a non-empty folder is refused unless ``--force``, which replaces it): the
whole folder is written beside it first and swapped in at the end, so a killed run leaves either
the old results or none, never a mix or a truncated file.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.files import atomic_folder

SCENARIOS = ("sine_heading", "constant_heading", "circle", "double_lane_change", "figure_eight", "random_road")
PARAM_SETS = ("thesis", "thesis_perturbed", "randomized")
SCRIPTED = ("stsmc-ga", "stsmc-pso", "fopid-ga", "fopid-pso", "pid-ga", "pid-pso",
            "stsmc-default", "fopid-default", "pid-default")
CONTROLLER_NAMES = (*SCRIPTED, "ppo", "stsmc-thesis-ga", "stsmc-thesis-pso", "fopid-thesis-ga", "fopid-thesis-pso")
DEFAULT_CONTROLLERS = (*SCRIPTED, "ppo")
REFERENCE = "stsmc-pso"  # the aggregate's normalization
METRICS = ("lateral_score", "lateral_rms", "lateral_max", "heading_rms", "speed_rms", "steer_tv", "drive_tv",
           "steer_saturation", "heading_itae")
LOWER_IS_BETTER = True  # for every metric of METRICS
BOOTSTRAP_REPS = 2000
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
    out: str = "bench_out"
    force: bool = False
    progress: bool = True
    reps: int = BOOTSTRAP_REPS  # bootstrap replicates of every confidence interval


def quick(args: BenchArgs) -> BenchArgs:
    """``--quick``: 3 seeds, 6 s episodes, 500 bootstrap replicates, a 2 x 2 heatmap; every
    controller and scenario still."""
    return dataclasses.replace(args, seeds=min(args.seeds, 3), horizon=min(args.horizon, 6.0),
                               reps=min(args.reps, 500))


# --- controllers --------------------------------------------------------------------------------
def make_controller(name: str, mode: str, ppo: str | None = None) -> Any:
    """A predictor for ``name`` (see :data:`CONTROLLER_NAMES`) in action mode ``mode``."""
    if name == "ppo":
        from train.ppo import load_default_policy, load_policy

        policy = load_policy(ppo) if ppo else load_default_policy(mode)
        if policy.action_mode != mode:
            raise ValueError(f"the PPO policy was trained for action_mode {policy.action_mode!r}, not {mode!r}")
        return policy
    from controllers import CONTROLLERS

    kind, _, preset = name.partition("-")
    if kind not in CONTROLLERS or not preset:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}")
    return CONTROLLERS[kind].from_preset(preset, action_mode=mode)


def available(name: str, mode: str, ppo: str | None) -> str | None:
    """None if ``name`` runs in ``mode``, else why not."""
    if name == "ppo" and ppo is None:
        from train.ppo import default_policy_modes

        if mode not in default_policy_modes():
            return f"no shipped PPO policy for action_mode {mode!r} (shipped: {', '.join(default_policy_modes())})"
    return None


# --- episodes -----------------------------------------------------------------------------------
def env_kwargs(scenario: str, param_set: str, mode: str, horizon: float, seed: int = 0) -> dict[str, Any]:
    """The env of one episode (plots, ``agv play``): the vehicle of :func:`vehicle`."""
    return {"scenario": scenario, "params": vehicle(param_set, seed), "action_mode": mode, "horizon": horizon}


RANDOMIZED_SEED = 20_221_010  # the randomized plants' stream, apart from the episodes' seeds


def vehicle(param_set: str, seed: int) -> Any:
    """The vehicle of one episode: a preset, or for ``randomized`` the thesis vehicle with each
    field of ``agv_env.DEFAULT_RANDOMIZE`` (``randomize=True``'s ranges: mass and yaw inertia
    x0.9-1.1, cornering stiffness x0.5-1.0) drawn uniformly, one plant per seed."""
    from agv_env import DEFAULT_RANDOMIZE, VehicleParams

    if param_set != "randomized":
        return VehicleParams.preset(param_set)
    base = VehicleParams.preset("thesis")
    rng = np.random.default_rng([RANDOMIZED_SEED, seed])
    return dataclasses.replace(base, **{k: getattr(base, k) * float(rng.uniform(lo, hi))
                                        for k, (lo, hi) in DEFAULT_RANDOMIZE.items()})


STEP_KEYS = ("rise_time", "settling_time", "overshoot")


def heading_step(traces: dict[str, Any], i: int) -> dict[str, float]:
    """``agv_env.metrics.step_info`` of episode ``i``'s heading, from its initial heading to the
    reference heading of the step (raises ValueError if they coincide)."""
    from agv_env.metrics import step_info

    n = int(traces["length"][i]) + 1
    return step_info(traces["t"][:n, i], traces["heading"][:n, i], y_final=float(traces["heading_ref"][0, i]),
                     y_initial=float(traces["heading"][0, i]))


def episode_rows(policy: Any, seeds: Sequence[int], **kwargs: Any) -> list[dict[str, Any]]:
    """One tidy row per episode: the metrics of :data:`METRICS`, success, step metrics of the
    heading step, and compute time."""
    from agv_env.evaluation import episode_table, rollout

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


def run_episodes(args: BenchArgs, progress: Callable[[str], None] | None = None) -> tuple[list[dict[str, Any]],
                                                                                           list[str]]:
    """Every controller x mode x scenario, one batched rollout each over all parameter sets and
    seeds: the tidy episode rows and notes on what was skipped."""
    rows: list[dict[str, Any]] = []
    notes: list[str] = []
    for mode in args.modes:
        for name in args.controllers:
            why = available(name, mode, args.ppo)
            if why:
                notes.append(f"{name} ({mode}) skipped: {why}")
                continue
            policy = make_controller(name, mode, args.ppo)
            # the seeds of every parameter set in one vector env: sub-env k drives vehicle k
            cases = [(p, seed) for p in args.params for seed in range(args.seeds)]
            vehicles = [vehicle(p, seed) for p, seed in cases]
            for scenario in args.scenarios:
                if progress:
                    progress(f"{name} {mode} {scenario}")
                for (param_set, _), row in zip(cases, episode_rows(policy, [seed for _, seed in cases],
                                                                    scenario=scenario, params=vehicles,
                                                                    action_mode=mode, horizon=args.horizon)):
                    rows.append({"controller": name, "mode": mode, "scenario": scenario, "params": param_set,
                                 **row})
    return rows, notes


# --- statistics ---------------------------------------------------------------------------------
STAT_METRICS = ("lateral_score", "heading_rms", "speed_rms", "steer_tv")


def _matrix(rows: list[dict[str, Any]], key: str, params: Sequence[str]) -> np.ndarray:
    """(runs, tasks) scores: runs the seeds, tasks the parameter sets (rliable's layout)."""
    cols = [[r[key] for r in sorted((r for r in rows if r["params"] == p), key=lambda r: r["seed"])] for p in params]
    return np.asarray(cols, dtype=float).T


def _bootstrap(scores: Any, func: Callable[..., np.ndarray], reps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """rliable's stratified bootstrap (runs resampled within each task): point estimates and the
    95 % percentile CI, (2, k)."""
    import warnings

    from rliable import library as rly

    with warnings.catch_warnings():  # arch deprecates the RandomState rliable passes; it is still honoured
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates({"x": scores}, func, reps=reps,
                                               random_state=np.random.RandomState(seed))
    return np.asarray(point["x"], dtype=float), np.asarray(ci["x"], dtype=float).reshape(2, -1)


def _iqms(scores: np.ndarray) -> np.ndarray:
    """IQM over runs and tasks of each metric of a (runs, tasks, metrics) array: rliable's
    ``aggregate_iqm``, i.e. scipy's ``trim_mean(x, 0.25)``, by the same arithmetic (cut
    int(n / 4) values at each end, average the rest) without scipy's per-call overhead, which
    would dominate the bootstrap."""
    flat = np.sort(scores.reshape(-1, scores.shape[-1]), axis=0)
    cut = int(0.25 * flat.shape[0])
    return flat[cut:flat.shape[0] - cut].mean(axis=0)


def iqm_ci(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float, float]:
    """IQM of a (runs, tasks) score matrix and its 95 % stratified-bootstrap CI (rliable)."""
    point, ci = _bootstrap(scores[..., None], _iqms, reps, seed)
    return float(point[0]), float(ci[0, 0]), float(ci[1, 0])


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X < Y) + P(X = Y) / 2 per task, averaged over tasks, for lower-is-better (runs, tasks)
    scores: rliable's ``probability_of_improvement`` (the Mann-Whitney U statistic over the number
    of pairs) on negated scores, in closed form over all pairs so a bootstrap replicate is cheap."""
    less = (x[:, None, :] < y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([float(np.mean(less + 0.5 * ties))])


def improvement(x: np.ndarray, y: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float, float]:
    """P(X better than Y) for lower-is-better (runs, tasks) scores, averaged over tasks, with its
    95 % stratified-bootstrap CI (rliable, X's and Y's runs resampled independently)."""
    point, ci = _bootstrap([x, y], probability_of_improvement, reps, seed)
    return float(point[0]), float(ci[0, 0]), float(ci[1, 0])


def _mean_metrics(scores: np.ndarray) -> np.ndarray:
    """IQM of every metric but the last; the last (success, 0/1) is a plain mean, the rate."""
    return np.append(_iqms(scores[..., :-1]), np.mean(scores[..., -1]))


def statistics(rows: list[dict[str, Any]], reps: int = BOOTSTRAP_REPS) -> dict[str, Any]:
    """Per mode and scenario: for every controller the IQM and 95 % CI of :data:`STAT_METRICS`
    and the success rate with its CI (one stratified bootstrap for all); PPO's probability of
    improvement on each scripted controller (lateral score); and the aggregate over scenarios of
    the lateral score normalized per (scenario, parameter set) by :data:`REFERENCE`'s median."""
    out: dict[str, Any] = {"per_scenario": [], "improvement": [], "aggregate": []}
    for mode in sorted({r["mode"] for r in rows}):
        mrows = [r for r in rows if r["mode"] == mode]
        controllers = list(dict.fromkeys(r["controller"] for r in mrows))
        scenarios = list(dict.fromkeys(r["scenario"] for r in mrows))
        params = list(dict.fromkeys(r["params"] for r in mrows))
        normalized: dict[str, list[np.ndarray]] = {c: [] for c in controllers}
        for scenario in scenarios:
            srows = [r for r in mrows if r["scenario"] == scenario]
            mats = {c: np.stack([_matrix([r for r in srows if r["controller"] == c], k, params)
                                 for k in (*STAT_METRICS, "success")], axis=-1) for c in controllers}
            for c in controllers:
                point, ci = _bootstrap(mats[c], _mean_metrics, reps, 0)
                entry: dict[str, Any] = {"mode": mode, "scenario": scenario, "controller": c,
                                         "episodes": int(mats[c][..., 0].size)}
                for k, key in enumerate(STAT_METRICS):
                    entry[key] = {"iqm": point[k], "ci_low": ci[0, k], "ci_high": ci[1, k]}
                entry["success"] = {"rate": point[-1], "ci_low": ci[0, -1], "ci_high": ci[1, -1]}
                out["per_scenario"].append(entry)
            lateral = {c: mats[c][..., 0] for c in controllers}
            if REFERENCE in lateral:
                ref = np.median(lateral[REFERENCE], axis=0)  # per task
                for c in controllers:
                    normalized[c].append(lateral[c] / np.maximum(ref, 1e-9))
            if "ppo" in lateral:
                for c in controllers:
                    if c != "ppo":
                        pt, lo, hi = improvement(lateral["ppo"], lateral[c], reps)
                        out["improvement"].append({"mode": mode, "scenario": scenario, "versus": c,
                                                   "probability": pt, "ci_low": lo, "ci_high": hi})
        for c in controllers:
            if normalized[c]:
                pt, lo, hi = iqm_ci(np.concatenate(normalized[c], axis=1), reps)
                out["aggregate"].append({"mode": mode, "controller": c, "normalized_lateral_score":
                                         {"iqm": pt, "ci_low": lo, "ci_high": hi},
                                         "success_rate": float(np.mean([r["success"] for r in mrows
                                                                        if r["controller"] == c]))})
    return out


# --- report -------------------------------------------------------------------------------------
def _ci(e: dict[str, float], fmt: str) -> str:
    return f"{e['iqm']:{fmt}} [{e['ci_low']:{fmt}}, {e['ci_high']:{fmt}}]"


def summary_table(stats: dict[str, Any], mode: str) -> str:
    """Controllers x scenarios: IQM lateral score [m] and success rate; then the normalized
    aggregate. The table ``agv bench`` prints."""
    entries = [e for e in stats["per_scenario"] if e["mode"] == mode]
    scenarios = list(dict.fromkeys(e["scenario"] for e in entries))
    controllers = list(dict.fromkeys(e["controller"] for e in entries))
    agg = {a["controller"]: a for a in stats["aggregate"] if a["mode"] == mode}
    lines = [f"| {mode} | " + " | ".join(scenarios) + f" | aggregate (/{REFERENCE}) |",
             "|---|" + "---|" * (len(scenarios) + 1)]
    for c in controllers:
        cells = []
        for s in scenarios:
            e = next(x for x in entries if x["controller"] == c and x["scenario"] == s)
            cells.append(f"{e['lateral_score']['iqm']:.3f} ({100 * e['success']['rate']:.0f} %)")
        a = agg.get(c)
        cells.append(_ci(a["normalized_lateral_score"], ".2f") if a else "-")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


GOAL_PARAMS = ("thesis", "thesis_perturbed")
GOAL_SCENARIOS = SCENARIOS[:5]  # the five named ones


def ppo_goal(rows: list[dict[str, Any]], mode: str = "voltage") -> list[dict[str, Any]]:
    """PPO against the scripted controllers per named scenario, on the ``thesis`` and
    ``thesis_perturbed`` episodes: episodes kept on the path, median lateral score of PPO and of
    the best scripted controller there (lowest median; a failed episode scores the corridor), of
    PID (``pid-pso``, the tuned PID), and the median steering total variation against STSMC
    ``default``'s."""
    out = []
    for scenario in GOAL_SCENARIOS:
        sel = [r for r in rows if r["mode"] == mode and r["scenario"] == scenario and r["params"] in GOAL_PARAMS]
        by: dict[str, list[dict[str, Any]]] = {}
        for r in sel:
            by.setdefault(r["controller"], []).append(r)
        if "ppo" not in by or len(by) < 2:  # nothing to compare with
            continue

        def med(c: str, key: str, by: dict[str, list[dict[str, Any]]] = by) -> float:
            return float(np.median([r[key] for r in by[c]]))

        scripted = {c: med(c, "lateral_score") for c in by if c != "ppo"}
        best = min(scripted, key=scripted.__getitem__) if scripted else None
        entry = {"scenario": scenario, "episodes": len(by["ppo"]), "kept": sum(r["success"] for r in by["ppo"]),
                 "ppo_lateral_rms": med("ppo", "lateral_score"), "best_scripted": best,
                 "best_lateral_rms": scripted.get(best, float("nan")) if best else float("nan"),
                 "pid_lateral_rms": scripted.get("pid-pso", float("nan")),
                 "ppo_steer_tv": med("ppo", "steer_tv"),
                 "stsmc_default_steer_tv": med("stsmc-default", "steer_tv") if "stsmc-default" in by else float("nan")}
        entry["ratio_to_best"] = entry["ppo_lateral_rms"] / entry["best_lateral_rms"]
        entry["tv_ratio"] = entry["ppo_steer_tv"] / entry["stsmc_default_steer_tv"]
        out.append(entry)
    return out


def ppo_goal_overall(rows: list[dict[str, Any]], mode: str = "voltage") -> dict[str, Any]:
    """Over all five named scenarios and both vehicles: PPO's episodes kept, and its median
    steering total variation against STSMC ``default``'s."""
    sel = [r for r in rows if r["mode"] == mode and r["scenario"] in GOAL_SCENARIOS and r["params"] in GOAL_PARAMS]
    ppo = [r for r in sel if r["controller"] == "ppo"]
    ref = [r["steer_tv"] for r in sel if r["controller"] == "stsmc-default"]
    if not ppo or not ref:
        return {}
    tv = float(np.median([r["steer_tv"] for r in ppo]))
    return {"episodes": len(ppo), "kept": sum(r["success"] for r in ppo), "ppo_steer_tv": tv,
            "stsmc_default_steer_tv": float(np.median(ref)), "tv_ratio": tv / float(np.median(ref))}


def goal_table(goal: list[dict[str, Any]], overall: dict[str, Any] | None = None) -> str:
    lines = ["| scenario | PPO kept on path | PPO lateral RMS [m] | best scripted | its lateral RMS [m] | ratio "
             "(goal <= 1.25) | pid-pso [m] | PPO better than PID | steering TV PPO / STSMC default |",
             "|---|---|---|---|---|---|---|---|---|"]
    def f(x: float, fmt: str) -> str:
        return f"{x:{fmt}}" if math.isfinite(x) else "-"

    for g in goal:
        pid = "-" if not math.isfinite(g["pid_lateral_rms"]) else \
            ("yes" if g["ppo_lateral_rms"] < g["pid_lateral_rms"] else "no")
        lines.append(f"| {g['scenario']} | {g['kept']}/{g['episodes']} | {g['ppo_lateral_rms']:.3f} | "
                     f"{g['best_scripted']} | {f(g['best_lateral_rms'], '.3f')} | {f(g['ratio_to_best'], '.2f')} | "
                     f"{f(g['pid_lateral_rms'], '.3f')} | {pid} | {f(g['ppo_steer_tv'], '.0f')} / "
                     f"{f(g['stsmc_default_steer_tv'], '.0f')} = {f(g['tv_ratio'], '.2f')}x |")
    if overall:
        within = sum(g["ratio_to_best"] <= 1.25 for g in goal)
        better = sum(g["ppo_lateral_rms"] < g["pid_lateral_rms"] for g in goal)
        lines.append(f"| all five | {overall['kept']}/{overall['episodes']} | - | - | - | {within} of {len(goal)} "
                     f"within 1.25x | - | {better} of {len(goal)} | {overall['ppo_steer_tv']:.0f} / "
                     f"{overall['stsmc_default_steer_tv']:.0f} = {overall['tv_ratio']:.2f}x |")
    return "\n".join(lines)


def report(args: BenchArgs, stats: dict[str, Any], notes: list[str], wall_s: float,
           goal: list[dict[str, Any]] | None = None, overall: dict[str, Any] | None = None) -> str:
    """``report.md``: the summary, per-scenario tables with CIs, PPO's probability of improvement."""
    lines = ["# agv bench", "",
             f"{len(args.controllers)} controllers, scenarios {', '.join(args.scenarios)}; parameter sets "
             f"{', '.join(args.params)}; {args.seeds} seeds each; {args.horizon:g} s episodes; modes "
             f"{', '.join(args.modes)}; {wall_s:.0f} s wall time.", "",
             "Lateral score: the episode's lateral-error RMS [m], or the corridor half-width if it left the "
             "corridor. Cells: IQM over seeds and parameter sets (success rate); aggregate: IQM of the lateral "
             f"score normalized per scenario and parameter set by {REFERENCE}'s median, with its 95 % "
             "stratified-bootstrap CI (rliable; lower is better).", ""]
    for mode in args.modes:
        if not any(e["mode"] == mode for e in stats["per_scenario"]):
            continue
        lines += [summary_table(stats, mode), ""]
        for scenario in args.scenarios:
            entries = [e for e in stats["per_scenario"] if e["mode"] == mode and e["scenario"] == scenario]
            if not entries:
                continue
            lines += [f"## {scenario} ({mode})", "",
                      "| controller | success [95 % CI] | lateral score [m] | heading RMS [rad] | speed RMS [m/s] "
                      "| steering TV [input unit] |", "|---|---|---|---|---|---|"]
            for e in entries:
                s = e["success"]
                lines.append(f"| {e['controller']} | {100 * s['rate']:.0f} % [{100 * s['ci_low']:.0f}, "
                             f"{100 * s['ci_high']:.0f}] | {_ci(e['lateral_score'], '.3f')} | "
                             f"{_ci(e['heading_rms'], '.4f')} | {_ci(e['speed_rms'], '.3f')} | "
                             f"{_ci(e['steer_tv'], '.1f')} |")
            imp = [i for i in stats["improvement"] if i["mode"] == mode and i["scenario"] == scenario]
            if imp:
                lines += ["", "P(PPO's lateral score is lower than the controller's) [95 % CI]: " + "; ".join(
                    f"{i['versus']} {i['probability']:.2f} [{i['ci_low']:.2f}, {i['ci_high']:.2f}]" for i in imp)]
            lines.append("")
    if goal:
        lines += ["## PPO against the scripted controllers (thesis and perturbed vehicles)", "",
                  "Medians over the episodes of both vehicles; lateral RMS of an episode that left the corridor "
                  "counts as the corridor half-width.", "", goal_table(goal, overall), ""]
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return "\n".join(lines)


def write_csv(rows: list[dict[str, Any]]) -> str:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


# --- plots --------------------------------------------------------------------------------------
TIME_SERIES_CONTROLLERS = ("stsmc-pso", "fopid-pso", "pid-pso", "ppo")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    from agv_env.files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    _plt().close(fig)


def _traces(args: BenchArgs, scenario: str, mode: str) -> dict[str, dict[str, Any]]:
    """Seed 0, thesis vehicle: the traces of the time-series controllers present in the run."""
    from agv_env.evaluation import rollout

    out = {}
    for name in TIME_SERIES_CONTROLLERS:
        if name in args.controllers and available(name, mode, args.ppo) is None:
            out[name] = rollout(make_controller(name, mode, args.ppo), [0],
                                **env_kwargs(scenario, "thesis", mode, args.horizon))
    return out


def plot_time_series(args: BenchArgs, scenario: str, mode: str, path: Path) -> dict[str, dict[str, Any]]:
    """Thesis-style figure: reference vs actual heading and speed, lateral and heading errors,
    and both control signals, for each time-series controller (seed 0, thesis vehicle)."""
    plt = _plt()
    traces = _traces(args, scenario, mode)
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    for k, (name, tr) in enumerate(traces.items()):
        t, c = tr["t"][:, 0], f"C{k}"
        if k == 0:
            axes[0].plot(t, tr["heading_ref"][:, 0], "k--", lw=1.2, label="reference")
            axes[1].plot(t, tr["speed_ref"][:, 0], "k--", lw=1.2, label="reference")
        axes[0].plot(t, tr["heading"][:, 0], c, lw=1, label=name)
        axes[1].plot(t, tr["speed"][:, 0], c, lw=1, label=name)
        axes[2].plot(t, tr["lateral_error"][:, 0], c, lw=1, label=name)
        axes[2].plot(t, tr["heading_error"][:, 0], c, lw=0.8, ls=":")
        axes[3].plot(t, tr["u_steer"][:, 0], c, lw=0.8, label=name)
        axes[4].plot(t, tr["u_drive"][:, 0], c, lw=0.8, label=name)
    unit = "V" if mode != "ideal" else "rad, m/s^2"
    for ax, label in zip(axes, ("heading [rad]", "speed [m/s]", "lateral error [m]\n(dotted: heading [rad])",
                                f"u_steer [{unit}]", f"u_drive [{unit}]")):
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}, thesis vehicle, {mode} mode, seed 0", fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    return traces


def plot_step_response(traces: dict[str, dict[str, Any]], path: Path) -> dict[str, dict[str, float]]:
    """Heading-step response (normalized heading) of each controller with its 10-90 % rise,
    2 % settling time and overshoot marked; returns those figures."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    marks: dict[str, dict[str, float]] = {}
    for k, (name, tr) in enumerate(traces.items()):
        n = int(tr["length"][0]) + 1
        t, y = tr["t"][:n, 0], tr["heading"][:n, 0]
        y0, yf = float(y[0]), float(tr["heading_ref"][0, 0])
        z = (y - y0) / (yf - y0)
        info = heading_step(tr, 0)
        marks[name] = {key: info[key] for key in STEP_KEYS}
        c = f"C{k}"
        ax.plot(t, z, c, lw=1.2, label=f"{name}: rise {info['rise_time']:.2f} s, settle {info['settling_time']:.2f} s, "
                f"overshoot {info['overshoot']:.1f} %")
        for level in (0.1, 0.9):
            j = int(np.argmax(z >= level))
            if z[j] >= level:
                ax.plot(t[j], z[j], "o", color=c, ms=4)
        if np.isfinite(info["settling_time"]):
            ax.axvline(t[0] + info["settling_time"], color=c, ls=":", lw=0.8)
        ax.plot(info["peak_time"], (info["peak"] - y0) / (yf - y0), "v", color=c, ms=5)
    ax.axhspan(0.98, 1.02, color="0.85", zorder=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heading / step [-]")
    ax.set_title("heading step (constant_heading, pi/8): dots 10 % / 90 %, triangle the peak, dotted settling",
                 fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    return marks


def plot_aggregate(stats: dict[str, Any], mode: str, path: Path) -> None:
    """IQM of the normalized lateral score per controller with its 95 % CI."""
    plt = _plt()
    agg = [a for a in stats["aggregate"] if a["mode"] == mode]
    agg.sort(key=lambda a: a["normalized_lateral_score"]["iqm"])
    fig, ax = plt.subplots(figsize=(7, 0.4 * len(agg) + 1.2))
    for k, a in enumerate(agg):
        e = a["normalized_lateral_score"]
        ax.errorbar(e["iqm"], k, xerr=[[e["iqm"] - e["ci_low"]], [e["ci_high"] - e["iqm"]]], fmt="o",
                    color="C3" if a["controller"] == "ppo" else "C0", capsize=3)
    ax.set_yticks(range(len(agg)), [a["controller"] for a in agg])
    ax.axvline(1.0, color="0.5", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"lateral score / {REFERENCE}'s median (IQM, 95 % CI; lower is better)")
    ax.set_title(f"aggregate over scenarios and parameter sets ({mode})", fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    _save(fig, path)


def robustness(args: BenchArgs, mode: str, masses: Sequence[float], stiffness: Sequence[float]) -> dict[str, Any]:
    """Success rate and median lateral RMS on :data:`HEATMAP_SCENARIO` over a grid of mass x
    cornering-stiffness scales of the thesis vehicle, for :data:`HEATMAP_CONTROLLERS`."""
    from agv_env.params import VehicleParams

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


def plot_heatmap(data: dict[str, Any], path: Path) -> None:
    plt = _plt()
    names = list(data["controllers"])
    if not names:
        return
    fig, axes = plt.subplots(2, len(names), figsize=(3.6 * len(names), 6.4), squeeze=False)
    for k, name in enumerate(names):
        for row, (key, label, cmap) in enumerate((("success", "success rate", "RdYlGn"),
                                                  ("lateral_rms", "lateral RMS [m]", "viridis_r"))):
            ax = axes[row, k]
            z = np.asarray(data["controllers"][name][key], dtype=float)
            im = ax.imshow(z, origin="lower", cmap=cmap, vmin=0 if key == "success" else None,
                           vmax=1 if key == "success" else None)
            for (i, j), v in np.ndenumerate(z):
                ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.2f}", ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(data["stiffness_scale"])), [f"{s:g}" for s in data["stiffness_scale"]])
            ax.set_yticks(range(len(data["mass_scale"])), [f"{s:g}" for s in data["mass_scale"]])
            ax.set_xlabel("cornering stiffness x", fontsize=8)
            ax.set_ylabel("mass x", fontsize=8)
            ax.set_title(f"{name}: {label}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(f"robustness on {data['scenario']} ({data['seeds']} seeds per cell)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)


# --- the run ------------------------------------------------------------------------------------
def finite_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (a settling time never reached) as None, so the JSON
    is strict (no NaN tokens)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.generic):
        return finite_json(obj.item())
    return obj


def check_out(out: Path, force: bool) -> None:
    """Refuse a non-empty output folder unless ``force`` (then it is replaced whole)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise ValueError(f"--out {str(out)!r} is not empty; choose another folder or pass --force to replace it")


def validate(args: BenchArgs) -> None:
    from agv_env import ACTION_MODES, HIGHWAY_IDS, SCENARIO_NAMES

    for what, given, valid in (("controller", args.controllers, CONTROLLER_NAMES),
                               ("scenario", args.scenarios, (*SCENARIO_NAMES, *HIGHWAY_IDS)),
                               ("parameter set", args.params, PARAM_SETS),
                               ("action mode", args.modes, ACTION_MODES)):
        for name in given:
            if name not in valid:
                raise ValueError(f"unknown {what} {name!r}; valid: {', '.join(valid)}")
    if args.seeds < 1 or not np.isfinite(args.horizon) or args.horizon <= 0 or args.reps < 100:
        raise ValueError(f"seeds must be >= 1, horizon > 0 s and reps >= 100, got {args.seeds}, {args.horizon} "
                         f"and {args.reps}")
    if not (args.controllers and args.scenarios and args.params and args.modes):
        raise ValueError("controllers, scenarios, params and modes must each name at least one")


def bench(args: BenchArgs, masses: Sequence[float] = MASS_SCALES,
          stiffness: Sequence[float] = STIFFNESS_SCALES) -> dict[str, Any]:
    """Run the benchmark and write its outputs into ``args.out`` (built in a temporary folder
    beside it, swapped in at the end). Returns the results."""
    validate(args)
    out = Path(args.out)
    check_out(out, args.force)
    start = time.perf_counter()
    bar = _progress(args)
    rows, notes = run_episodes(args, bar)
    stats = statistics(rows, args.reps)
    results: dict[str, Any] = {"args": dataclasses.asdict(args), "episodes": len(rows), "statistics": stats,
                               "notes": notes, "bootstrap_reps": args.reps, "reference": REFERENCE}
    with atomic_folder(out) as tmp:
        if args.plots:
            mode = args.modes[0]
            from agv_env import HIGHWAY_IDS

            # the thesis's two test cases (always, as the thesis plots them), and each highway-env id run
            cases = ("sine_heading", "constant_heading", *(s for s in args.scenarios if s in HIGHWAY_IDS))
            for case in cases:
                if bar:
                    bar(f"time series {case}")
                traces = plot_time_series(args, case, mode, tmp / f"timeseries_{case.split('/')[-1]}.png")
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
        results["ppo_goal"] = ppo_goal(rows, args.modes[0])
        results["ppo_goal_overall"] = ppo_goal_overall(rows, args.modes[0])
        text = report(args, stats, notes, wall, results["ppo_goal"], results["ppo_goal_overall"])
        (tmp / "report.md").write_text(text)
        (tmp / "results.csv").write_text(write_csv(rows))
        (tmp / "results.json").write_text(json.dumps(finite_json({**results, "rows": rows}), indent=1,
                                                     allow_nan=False))
    results["table"] = "\n\n".join(summary_table(stats, m) for m in args.modes
                                   if any(e["mode"] == m for e in stats["per_scenario"]))
    if results["ppo_goal"]:
        results["table"] += "\n\nPPO against the scripted controllers:\n\n" + goal_table(results["ppo_goal"],
                                                                                       results["ppo_goal_overall"])
    return results


def _progress(args: BenchArgs) -> Callable[[str], None] | None:
    if not args.progress:
        return None
    total = len(args.modes) * len(args.controllers) * len(args.scenarios)
    total += (2 + int(args.heatmap)) if args.plots else 0  # the two time series, the heatmap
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
                    help=f"controllers to run (default: {' '.join(d.controllers)}; "
                         f"also {' '.join(CONTROLLER_NAMES[10:])})")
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
    args = BenchArgs(controllers=ns.controllers, scenarios=ns.scenarios, params=ns.params, modes=ns.modes,
                     seeds=ns.seeds, horizon=ns.horizon, heatmap=not ns.no_heatmap, plots=not ns.no_plots, ppo=ns.ppo,
                     out=ns.out, force=ns.force, progress=not ns.no_progress)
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
