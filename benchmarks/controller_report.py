"""Every shipped controller preset on every scenario, nominal and perturbed: the metrics of
``agv_env.metrics`` per episode, aggregated into a Markdown table, plus the chattering of the
explicit and implicit super-twisting discretizations.

    python benchmarks/controller_report.py                    # voltage mode, 20 s episodes
    python benchmarks/controller_report.py --horizon 2 --presets default   # smoke run
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agv_env  # noqa: F401
from agv_env.files import write_json_atomic, write_text_atomic
from agv_env.metrics import episode_metrics
from controllers import CONTROLLERS, STSMC
from controllers.base import ScriptedController

SCENARIOS = ("sine_heading", "constant_heading", "circle", "double_lane_change", "figure_eight")
PARAMS = ("thesis", "thesis_perturbed")


def run_episode(ctrl: ScriptedController, scenario: str, params: str, mode: str, horizon: float,
                seed: int = 0) -> dict[str, Any]:
    env = gym.make("agv_env/Tracking-v0", scenario=scenario, params=params, action_mode=mode, horizon=horizon,
                   max_episode_steps=10**9)
    obs, info = env.reset(seed=seed)
    ctrl.reset()
    rows, u, times = [], [], []
    terminated = False
    for k in range(env.unwrapped._core.horizon_steps):
        t0 = time.perf_counter()
        action, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        times.append(time.perf_counter() - t0)
        obs, _, terminated, truncated, info = env.step(action)
        rows.append((info["t"], info["heading_error"], info["speed_error"], info["lateral_error"]))
        u.append((info["u_steer"], info["u_drive"]))
        if terminated or truncated:
            break
    arr = np.array(rows)
    p = env.unwrapped.params
    limits = (p.steering.max_voltage, p.drive.max_voltage) if mode != "ideal" else (p.max_steer_angle, p.max_accel)
    return episode_metrics(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], np.array(u), limits, bool(terminated),
                           np.array(times))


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
        for k in range(env.unwrapped._core.horizon_steps):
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
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    results: list[dict[str, Any]] = []
    for name, cls in CONTROLLERS.items():
        for preset in cls.presets():
            if args.presets and preset not in args.presets:
                continue
            ctrl = cls.from_preset(preset, action_mode=args.mode)
            runs = {f"{s}/{p}": run_episode(ctrl, s, p, args.mode, args.horizon) for s in SCENARIOS for p in PARAMS}
            ok = [m for m in runs.values() if m["success"]]
            results.append({
                "controller": name, "preset": preset, "runs": runs,
                "success": f"{len(ok)}/{len(runs)}",
                "failed": [k for k, m in runs.items() if not m["success"]],
                "lateral_rms": float(np.median([m["lateral_rms"] for m in ok])) if ok else float("nan"),
                "heading_rms": float(np.median([m["heading"]["rms"] for m in ok])) if ok else float("nan"),
                "speed_rms": float(np.median([m["speed"]["rms"] for m in ok])) if ok else float("nan"),
                "steer_tv": float(np.median([m["total_variation"][0] for m in runs.values()])),
                "steer_saturation": float(np.mean([m["saturation_fraction"][0] for m in runs.values()])),
                "compute_p50_us": 1e6 * float(np.median([m["compute_p50_s"] for m in runs.values()])),
                "compute_p99_us": 1e6 * float(np.median([m["compute_p99_s"] for m in runs.values()])),
            })
            print(f"{name} {preset}: {results[-1]['success']} episodes kept on the path", flush=True)
    chat = chattering(args.horizon)
    lines = [f"mode {args.mode}, {args.horizon:g} s episodes, {len(SCENARIOS)} scenarios x {len(PARAMS)} "
             "parameter sets; RMS errors are medians over the episodes kept on the path", "",
             "| controller | preset | kept on path | lateral RMS [m] | heading RMS [rad] | speed RMS [m/s] "
             "| steering TV [V] | steering saturated | predict p50 / p99 [us] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['controller']} | {r['preset']} | {r['success']} | {r['lateral_rms']:.3f} | "
                     f"{r['heading_rms']:.4f} | {r['speed_rms']:.3f} | {r['steer_tv']:.1f} | "
                     f"{100 * r['steer_saturation']:.1f} % | {r['compute_p50_us']:.1f} / {r['compute_p99_us']:.1f} |")
    failed = [f"{r['controller']} {r['preset']}: {', '.join(r['failed'])}" for r in results if r["failed"]]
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
