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

__all__ = ["compute_times", "goal_table", "ppo_goal", "ppo_goal_overall", "report", "summary_table", "write_csv"]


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
GOAL_SCENARIOS = NAMED_SCENARIOS  # the five named ones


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


def compute_times(rows: list[dict[str, Any]], mode: str, scenario: str, controller: str) -> tuple[float, float]:
    """A controller's compute time per vehicle-step on a scenario [us]: the medians over its
    episodes of each episode's p50 and p99 (a batched ``predict`` call's time over its batch)."""
    sel = [r for r in rows if r["mode"] == mode and r["scenario"] == scenario and r["controller"] == controller]
    if not sel:
        return math.nan, math.nan
    return float(np.median([r["compute_p50_us"] for r in sel])), float(np.median([r["compute_p99_us"] for r in sel]))


def report(args: BenchArgs, stats: dict[str, Any], notes: list[str], wall_s: float,
           goal: list[dict[str, Any]] | None = None, overall: dict[str, Any] | None = None,
           rows: list[dict[str, Any]] | None = None) -> str:
    """``report.md``: the summary, per-scenario tables with CIs and compute times, PPO's
    probability of improvement."""
    n_controllers = len({e["controller"] for e in stats["per_scenario"]})
    lines = ["# agv bench", "",
             f"{n_controllers} controllers, scenarios {', '.join(args.scenarios)}; parameter sets "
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
                      "| steering TV [input unit] | compute p50 / p99 [us] |", "|---|---|---|---|---|---|---|"]
            for e in entries:
                s = e["success"]
                p50, p99 = compute_times(rows or [], mode, scenario, e["controller"])
                lines.append(f"| {e['controller']} | {100 * s['rate']:.0f} % [{100 * s['ci_low']:.0f}, "
                             f"{100 * s['ci_high']:.0f}] | {_ci(e['lateral_score'], '.3f')} | "
                             f"{_ci(e['heading_rms'], '.4f')} | {_ci(e['speed_rms'], '.3f')} | "
                             f"{_ci(e['steer_tv'], '.1f')} | {p50:.1f} / {p99:.1f} |")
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
