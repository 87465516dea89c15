"""Every shipped controller preset on every scenario, nominal and perturbed, over 10 seeds
(initial-state noise): the metrics of ``agv_env.metrics`` per episode (one batched
``agv_env.evaluation.rollout`` per case), aggregated into a Markdown table, plus the chattering
of the explicit and implicit super-twisting discretizations.

    python benchmarks/controller_report.py                    # voltage mode, 20 s episodes
    python benchmarks/controller_report.py --horizon 2 --presets default --seeds 2  # smoke run
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agv_env
from agv_env.evaluation import episode_table, rollout
from agv_env.files import write_json_atomic, write_text_atomic
from controllers import CONTROLLERS, STSMC
from controllers.base import ScriptedController

SCENARIOS = agv_env.NAMED_SCENARIOS
PARAMS = ("thesis", "thesis_perturbed")


def run_case(ctrl: ScriptedController, scenario: str, params: str, mode: str, horizon: float,
             seeds: int) -> list[dict[str, Any]]:
    """Episode metrics of ``ctrl`` on one scenario and parameter set, one episode per seed."""
    ctrl.reset()
    traces = rollout(ctrl, list(range(seeds)), scenario=scenario, params=params, action_mode=mode, horizon=horizon)
    return episode_table(traces)


def chattering(horizon: float) -> dict[str, float]:
    """Total variation of the steering demand [rad] of STSMC on the sine heading (ideal mode,
    strong switching gains) after the first 2 s, for both discretizations."""
    out = {}
    for implicit in (False, True):
        ctrl = STSMC({"C1": 2.0, "C2": 1.0, "K1": -20.0, "K2": -60.0}, implicit=implicit, action_mode="ideal")
        env = gym.make("agv_env/SineHeading-v0", action_mode="ideal", initial_noise=0.0, horizon=horizon,
                       max_episode_steps=10**9)
        obs, _ = env.reset(seed=0)
        dem = []
        for k in range(env.unwrapped.core.horizon_steps):
            a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
            dem.append(ctrl.last_demands[0, 0])
            obs, *_ = env.step(a)
        skip = min(200, len(dem) // 2)
        out["implicit" if implicit else "explicit"] = float(np.abs(np.diff(dem[skip:])).sum())
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", default="voltage", help="action mode of every run")
    ap.add_argument("--horizon", type=float, default=20.0, help="episode length [s]")
    ap.add_argument("--presets", nargs="+", default=None, help="only these preset names")
    ap.add_argument("--seeds", type=int, default=10, help="episodes (seeds 0..N-1) per scenario and parameter set")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    results: list[dict[str, Any]] = []
    for name, cls in CONTROLLERS.items():
        for preset in cls.presets():
            if args.presets and preset not in args.presets:
                continue
            ctrl = cls.from_preset(preset, action_mode=args.mode)
            cases = {f"{s}/{p}": run_case(ctrl, s, p, args.mode, args.horizon, args.seeds)
                     for s in SCENARIOS for p in PARAMS}
            runs = [m for case in cases.values() for m in case]
            ok = [m for m in runs if m["success"]]
            results.append({
                "controller": name, "preset": preset, "cases": cases,
                "success": f"{len(ok)}/{len(runs)}",
                "failed": {k: sum(not m["success"] for m in v) for k, v in cases.items()
                           if any(not m["success"] for m in v)},
                "lateral_rms": float(np.median([m["lateral_rms"] for m in ok])) if ok else float("nan"),
                "heading_rms": float(np.median([m["heading"]["rms"] for m in ok])) if ok else float("nan"),
                "speed_rms": float(np.median([m["speed"]["rms"] for m in ok])) if ok else float("nan"),
                "steer_tv": float(np.median([m["total_variation"][0] for m in runs])),
                "steer_saturation": float(np.mean([m["saturation_fraction"][0] for m in runs])),
                "compute_p50_us": 1e6 * float(np.median([m["compute_p50_s"] for m in runs])),
                "compute_p99_us": 1e6 * float(np.median([m["compute_p99_s"] for m in runs])),
            })
            print(f"{name} {preset}: {results[-1]['success']} episodes kept on the path", flush=True)
    chat = chattering(args.horizon)
    lines = [f"mode {args.mode}, {args.horizon:g} s episodes, {len(SCENARIOS)} scenarios x {len(PARAMS)} "
             f"parameter sets x {args.seeds} seeds; RMS errors are medians over the episodes kept on the path; "
             "predict time per env in a batch of the seeds", "",
             "| controller | preset | kept on path | lateral RMS [m] | heading RMS [rad] | speed RMS [m/s] "
             "| steering TV [V] | steering saturated | predict p50 / p99 [us] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['controller']} | {r['preset']} | {r['success']} | {r['lateral_rms']:.3f} | "
                     f"{r['heading_rms']:.4f} | {r['speed_rms']:.3f} | {r['steer_tv']:.1f} | "
                     f"{100 * r['steer_saturation']:.1f} % | {r['compute_p50_us']:.1f} / {r['compute_p99_us']:.1f} |")
    failed = [f"{r['controller']} {r['preset']}: " + ", ".join(f"{k} ({v})" for k, v in r["failed"].items())
              for r in results if r["failed"]]
    if failed:
        lines += ["", "left the corridor: " + "; ".join(failed)]
    lines += ["", f"STSMC chattering (total variation of the steering demand, rad, after 2 s): explicit "
              f"{chat['explicit']:.3f}, implicit {chat['implicit']:.3f}"]
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    write_text_atomic(out / "controllers.md", table + "\n")
    write_json_atomic(out / "controllers.json", {"results": results, "chattering": chat})
    return {"results": results, "chattering": chat}


if __name__ == "__main__":
    main(sys.argv[1:])
