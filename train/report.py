"""What ``agv bench`` writes and prints: the summary table, the per-scenario tables with their
CIs, the PPO goal table, ``report.md`` and ``results.csv``. Every number comes from the
statistics of :mod:`train.stats` or from the episode rows.
"""

from __future__ import annotations

import csv
import io
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from agv_env.references import NAMED_SCENARIOS
from train.registry import REFERENCE

if TYPE_CHECKING:
    from train.bench import BenchArgs

__all__ = ["GOAL_RATIO", "GOAL_TV_RATIO", "compute_times", "goal_table", "learned_goals", "report", "seed_table",
           "summary_table", "write_csv"]


def _ci(e: dict[str, float], fmt: str) -> str:
    return f"{e['iqm']:{fmt}} [{e['ci_low']:{fmt}}, {e['ci_high']:{fmt}}]"


def summary_table(stats: dict[str, Any], mode: str) -> str:
    """Controllers x scenarios: IQM lateral score [m] and success rate; then the normalized
    aggregate over all scenarios and over each scenario group (seen and unseen in training). The
    table ``agv bench`` prints. A learned controller's cells are over its training seeds."""
    entries = [e for e in stats["per_scenario"] if e["mode"] == mode]
    scenarios = list(dict.fromkeys(e["scenario"] for e in entries))
    controllers = list(dict.fromkeys(e["controller"] for e in entries))
    aggs = [a for a in stats["aggregate"] if a["mode"] == mode]
    groups = list(dict.fromkeys(a.get("group", "all") for a in aggs))
    agg = {(a.get("group", "all"), a["controller"]): a for a in aggs}
    heads = [f"aggregate (/{REFERENCE})" if g == "all" else f"{g}" for g in groups] or [f"aggregate (/{REFERENCE})"]
    lines = [f"| {mode} | " + " | ".join(scenarios) + " | " + " | ".join(heads) + " |",
             "|---|" + "---|" * (len(scenarios) + len(heads))]
    for c in controllers:
        cells = []
        for s in scenarios:
            e = next(x for x in entries if x["controller"] == c and x["scenario"] == s)
            cells.append(f"{e['lateral_score']['iqm']:.3f} ({100 * e['success']['rate']:.0f} %)")
        for g in groups or ["all"]:
            a = agg.get((g, c))
            cells.append(_ci(a["normalized_lateral_score"], ".2f") if a else "-")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


GOAL_SCENARIOS = NAMED_SCENARIOS  # the five named ones
GOAL_RATIO = 1.5  # a learned seed's lateral IQM within this factor of the best scripted controller's
GOAL_TV_RATIO = 2.0  # its mean steering total variation within this factor of STSMC default's


def _iqm(values: list[float]) -> float:
    from train.stats import iqms

    return float(iqms(np.asarray(values, dtype=float)[:, None])[0]) if values else math.nan


def learned_goals(rows: list[dict[str, Any]], mode: str = "voltage") -> list[dict[str, Any]]:
    """Each training seed of each learned controller against the goal: every benchmark episode
    (all scenarios and parameter sets) kept on the path; on each named scenario its lateral IQM
    within :data:`GOAL_RATIO` of the best scripted controller's (the lowest IQM there, all
    parameter sets); its mean steering total variation over all its episodes within
    :data:`GOAL_TV_RATIO` of STSMC ``default``'s (so the gain does not come from bang-bang
    steering). Without STSMC ``default`` in the rows, ``tv_ratio`` and ``meets_goal`` are None.
    ``speed_ratio`` (not part of the goal) is its mean speed RMS over the same episodes against
    STSMC ``default``'s, None where either is missing."""
    mrows = [r for r in rows if r["mode"] == mode]
    scripted = sorted({r["controller"] for r in mrows if r.get("train_seed") is None})
    best: dict[str, tuple[str, float]] = {}
    for scenario in GOAL_SCENARIOS:
        by = {c: _iqm([r["lateral_score"] for r in mrows if r["controller"] == c and r["scenario"] == scenario])
              for c in scripted}
        by = {c: v for c, v in by.items() if math.isfinite(v)}
        if by:
            name = min(by, key=by.__getitem__)
            best[scenario] = (name, by[name])
    if not best:  # none of the named scenarios ran (e.g. only highway-env ids): no goal to judge
        return []
    ref = [r for r in mrows if r["controller"] == "stsmc-default"]
    ref_tv, ref_speed = _mean(ref, "steer_tv"), _mean(ref, "speed_rms")  # NaN if not run: not judged
    out = []
    for c in dict.fromkeys(r["controller"] for r in mrows if r.get("train_seed") is not None):
        for seed in sorted({r["train_seed"] for r in mrows if r["controller"] == c}):
            mine = [r for r in mrows if r["controller"] == c and r["train_seed"] == seed]
            ratios = {s: _iqm([r["lateral_score"] for r in mine if r["scenario"] == s]) / best[s][1]
                      for s in GOAL_SCENARIOS if s in best and any(r["scenario"] == s for r in mine)}
            tv = _mean(mine, "steer_tv")
            entry = {"controller": c, "train_seed": int(seed), "episodes": len(mine),
                     "kept": int(sum(r["success"] for r in mine)), "ratio_to_best": ratios,
                     "steer_tv": tv, "tv_ratio": _ratio(tv, ref_tv),
                     "speed_ratio": _ratio(_mean(mine, "speed_rms"), ref_speed),
                     "best_scripted": {s: b[0] for s, b in best.items()}}
            entry["meets_goal"] = None if entry["tv_ratio"] is None else bool(
                entry["kept"] == entry["episodes"] and ratios and all(v <= GOAL_RATIO for v in ratios.values())
                and entry["tv_ratio"] <= GOAL_TV_RATIO)
            out.append(entry)
    return out


def _mean(rows: list[dict[str, Any]], metric: str) -> float:
    """The mean of ``metric`` over the rows that have it; NaN where none has."""
    values = [float(r[metric]) for r in rows if r.get(metric) is not None]
    return float(np.mean(values)) if values else math.nan


def _ratio(value: float, ref: float) -> float | None:
    return value / ref if math.isfinite(value) and math.isfinite(ref) and ref > 0 else None


def goal_table(goals: list[dict[str, Any]]) -> str:
    """:func:`learned_goals` as a table: one row per training seed."""
    if not goals:
        return ""
    scen = list(goals[0]["ratio_to_best"])
    best = goals[0]["best_scripted"]
    lines = ["| learned | seed | episodes kept | " + " | ".join(f"{s} / {best[s]}" for s in scen)
             + f" | steering TV / stsmc-default | goal (all kept, <= {GOAL_RATIO:g}x, TV <= {GOAL_TV_RATIO:g}x) "
             "| speed RMS / stsmc-default (not in the goal) |",
             "|---|---|---|" + "---|" * len(scen) + "---|---|---|"]
    for g in goals:
        cells = [f"{g['ratio_to_best'][s]:.2f}x" for s in scen]
        if g["tv_ratio"] is None:
            tv, verdict = "n/a", "n/a (stsmc-default did not run)"
        else:
            tv, verdict = f"{g['tv_ratio']:.2f}x", "met" if g["meets_goal"] else "missed"
        speed = "n/a" if g.get("speed_ratio") is None else f"{g['speed_ratio']:.0f}x"
        lines.append(f"| {g['controller']} | {g['train_seed']} | {g['kept']}/{g['episodes']} | " + " | ".join(cells)
                     + f" | {tv} | {verdict} | {speed} |")
    return "\n".join(lines)


def seed_table(rows: list[dict[str, Any]], mode: str, seen: set[str]) -> str:
    """Per learned controller and scenario: the best, median and worst training seed's lateral
    IQM (all parameter sets) with its seed, and the episodes the worst seed kept."""
    mrows = [r for r in rows if r["mode"] == mode and r.get("train_seed") is not None]
    if not mrows:
        return ""
    lines = ["| learned | scenario | in training | seeds | best seed [m] | median seed [m] | worst seed [m] "
             "| worst seed kept |", "|---|---|---|---|---|---|---|---|"]
    for c in dict.fromkeys(r["controller"] for r in mrows):
        for scenario in dict.fromkeys(r["scenario"] for r in mrows if r["controller"] == c):
            sel = [r for r in mrows if r["controller"] == c and r["scenario"] == scenario]
            per = sorted((_iqm([r["lateral_score"] for r in sel if r["train_seed"] == t]), int(t))
                          for t in {r["train_seed"] for r in sel})
            med = per[(len(per) - 1) // 2]
            worst = per[-1]
            kept = [r["success"] for r in sel if r["train_seed"] == worst[1]]
            lines.append(f"| {c} | {scenario} | {'seen' if scenario in seen else 'unseen'} | {len(per)} | "
                         f"{per[0][0]:.3f} (s{per[0][1]}) | {med[0]:.3f} (s{med[1]}) | {worst[0]:.3f} (s{worst[1]}) | "
                         f"{sum(kept)}/{len(kept)} |")
    return "\n".join(lines)


def compute_times(rows: list[dict[str, Any]], mode: str, scenario: str, controller: str) -> tuple[float, float]:
    """A controller's compute time per vehicle-step on a scenario [us]: the medians over its
    episodes of each episode's p50 and p99 (a batched ``predict`` call's time over its batch)."""
    sel = [r for r in rows if r["mode"] == mode and r["scenario"] == scenario and r["controller"] == controller]
    if not sel:
        return math.nan, math.nan
    return float(np.median([r["compute_p50_us"] for r in sel])), float(np.median([r["compute_p99_us"] for r in sel]))


def report(args: BenchArgs, stats: dict[str, Any], notes: list[str], wall_s: float,
           goals: list[dict[str, Any]] | None = None, rows: list[dict[str, Any]] | None = None,
           seen: set[str] | None = None, torch_threads: int | None = None) -> str:
    """``report.md``: the summary, the learned controllers' seed spread and goal per seed,
    per-scenario tables with CIs and compute times, each learned controller's probability of
    improvement."""
    n_controllers = len({e["controller"] for e in stats["per_scenario"]})
    threads = "" if torch_threads is None else f" (torch: {torch_threads} intra-op thread{'s' * (torch_threads > 1)})"
    lines = ["# agv bench", "",
             f"{n_controllers} controllers, scenarios {', '.join(args.scenarios)}; parameter sets "
             f"{', '.join(args.params)}; {args.seeds} seeds each; {args.horizon:g} s episodes; modes "
             f"{', '.join(args.modes)}; {wall_s:.0f} s wall time{threads}.", "",
             "Lateral score: the episode's lateral-error RMS [m], or the corridor half-width if it left the "
             "corridor or lost control. Cells: IQM over runs and parameter sets (success rate); a scripted "
             "controller's runs are its episodes, a learned controller's its training seeds (each the mean over "
             "its episodes). Aggregate: IQM of the lateral score normalized per scenario and parameter set by "
             f"{REFERENCE}'s median, with its 95 % stratified-bootstrap CI (rliable; lower is better); "
             "seen / unseen: the same over the scenarios the learned controllers trained on / did not.", ""]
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
                      "| steering TV [input unit] | compute p50 / p99 [us] |", "|---|---|---|---|---|---|---|"]
            for e in entries:
                s = e["success"]
                p50, p99 = compute_times(rows or [], mode, scenario, e["controller"])
                lines.append(f"| {e['controller']} | {100 * s['rate']:.0f} % [{100 * s['ci_low']:.0f}, "
                             f"{100 * s['ci_high']:.0f}] | {_ci(e['lateral_score'], '.3f')} | "
                             f"{_ci(e['heading_rms'], '.4f')} | {_ci(e['speed_rms'], '.3f')} | "
                             f"{_ci(e['steer_tv'], '.1f')} | {p50:.1f} / {p99:.1f} |")
            imp = [i for i in stats["improvement"] if i["mode"] == mode and i["scenario"] == scenario]
            for learner in dict.fromkeys(i.get("controller", "ppo") for i in imp):
                mine = [i for i in imp if i.get("controller", "ppo") == learner]
                lines += ["", f"P({learner}'s lateral score is lower than the controller's; its training seeds "
                          "against the controller's runs) [95 % CI]: " + "; ".join(
                              f"{i['versus']} {i['probability']:.2f} [{i['ci_low']:.2f}, {i['ci_high']:.2f}]"
                              for i in mine)]
            lines.append("")
        spread = seed_table(rows or [], mode, seen or set())
        if spread:
            lines += [f"## Learned controllers over their training seeds ({mode})", "",
                      "Each training seed's lateral IQM over its episodes of the scenario (all parameter sets); "
                      "seen: the scenario is in the recipe's training mix.", "", spread, ""]
    if goals:
        lines += ["## Each training seed against the goal", "",
                  "Lateral IQM of the seed on each named scenario over the best scripted controller's there (named "
                  "in the header); steering total variation: the mean over all the seed's episodes over STSMC "
                  "default's.", "", goal_table(goals), ""]
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return "\n".join(lines)


def write_csv(rows: list[dict[str, Any]]) -> str:
    """``results.csv``: one row per episode, the union of the rows' keys as columns. A value
    missing from a row (a step metric off the heading step) and a non-finite one (a settling time
    never reached) are both an empty cell."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if isinstance(v, float) and not math.isfinite(v) else v for k, v in r.items()}
                     for r in rows)
    return buf.getvalue()
