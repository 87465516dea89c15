"""Speed of the highway-env scenarios against highway-env's own envs, in one run.

Control rates differ (the AGV acts at 100 Hz; racetrack-v1 at 5 Hz, highway-fast-v0 at 1 Hz),
so the figure is simulated seconds per wall second; steps/s are printed too. Both envs of a row
run through ``gym.make``, taking turns in every repeat (the median is reported), so they see the
same machine load, under two drivers:

- ``random``: pre-sampled uniform actions, resets included. Random voltages leave the AGV's lane
  within about a second, so this row is about one reset per simulated second for the AGV envs.
- ``hold``: a constant action that keeps the car in its lane: zero for the AGV (no voltage: it
  coasts straight), highway-env's ``IDLE`` (or zero for its continuous actions).

    python benchmarks/bench_highway.py           # about 1 minute on 2 cores
    python benchmarks/bench_highway.py --quick   # a smoke run
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_env import machine

import agv_env  # noqa: F401  (registers the ids)
from agv_env.files import write_json_atomic

#: (ours, kwargs, highway-env's, its kwargs, target ratio of simulated seconds per wall second)
ROWS: tuple[tuple[str, dict[str, Any], str, dict[str, Any], float], ...] = (
    ("agv_env/Racetrack-v0", {}, "racetrack-v1", {}, 20.0),
    ("agv_env/Highway-v0", {"vehicles_count": 20}, "highway-fast-v0", {"config": {"vehicles_count": 20}}, 1.0),
    ("agv_env/HighwayLaneKeeping-v0", {}, "lane-keeping-v0", {}, 0.0),
)
DRIVERS = ("random", "hold")


@dataclass
class Args:
    seconds: float = 30.0
    """simulated seconds per env and repeat"""
    repeats: int = 3
    """repeats (the median is reported)"""
    out: str = "benchmarks/results"
    """folder for bench_highway.json"""
    quick: bool = False
    """a smoke run: 2 simulated seconds, 1 repeat"""


def parse_args(argv: list[str] | None = None) -> Args:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=Args.seconds, help=Args.__doc__)
    p.add_argument("--repeats", type=int, default=Args.repeats)
    p.add_argument("--out", default=Args.out)
    p.add_argument("--quick", action="store_true")
    ns = p.parse_args(argv)
    if ns.repeats < 1 or not ns.seconds > 0:
        p.error("--repeats must be >= 1 and --seconds > 0")
    args = Args(ns.seconds, ns.repeats, ns.out, ns.quick)
    if args.quick:
        args.seconds, args.repeats = 2.0, 1
    return args


def policy_period(env: gym.Env) -> float:
    """Simulated seconds per step [s]."""
    u = env.unwrapped
    if hasattr(u, "dt") and str(getattr(env.spec, "id", "")).startswith("agv_env/"):
        return float(u.dt)
    return 1.0 / float(u.config["policy_frequency"])


def hold_action(env: gym.Env) -> Any:
    """The action that keeps the car in its lane with no policy: ``IDLE`` for highway-env's
    meta-actions, else zeros."""
    u = env.unwrapped
    actions = getattr(getattr(u, "action_type", None), "actions_indexes", None)
    if actions and "IDLE" in actions:
        return actions["IDLE"]
    return np.zeros(env.action_space.shape, dtype=env.action_space.dtype)


class _Runner:
    def __init__(self, env_id: str, kwargs: dict[str, Any], seconds: float, driver: str) -> None:
        self.env = gym.make(env_id, **kwargs)
        self.env.reset(seed=0)
        self.env.action_space.seed(0)
        self.dt = policy_period(self.env)
        self.steps = max(2, round(seconds / self.dt))
        if driver == "random":
            self.actions = [self.env.action_space.sample() for _ in range(min(self.steps, 5000))]
        else:
            self.actions = [hold_action(self.env)]
        self.env.step(self.actions[0])  # warm up (compiled kernels, the checker's first step)
        self.resets = 0

    def run(self) -> float:
        env, actions = self.env, self.actions
        env.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(self.steps):
            _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
            if terminated or truncated:
                env.reset()
                self.resets += 1
        return self.steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    import highway_env

    gym.register_envs(highway_env)
    rows = []
    for ours, kw, theirs, their_kw, target in ROWS:
        for driver in DRIVERS:
            a, b = _Runner(ours, kw, args.seconds, driver), _Runner(theirs, their_kw, args.seconds, driver)
            rates: dict[str, list[float]] = {"ours": [], "theirs": []}
            for _ in range(args.repeats):
                rates["ours"].append(a.run())
                rates["theirs"].append(b.run())
            ra, rb = statistics.median(rates["ours"]), statistics.median(rates["theirs"])
            sa, sb = ra * a.dt, rb * b.dt
            sim = args.repeats * args.seconds
            rows.append({"env": ours, "anchor": theirs, "driver": driver, "steps_per_s": ra,
                         "anchor_steps_per_s": rb, "sim_s_per_s": sa, "anchor_sim_s_per_s": sb, "ratio": sa / sb,
                         "target": target, "met": bool(sa / sb >= target), "control_hz": 1 / a.dt,
                         "anchor_policy_hz": 1 / b.dt, "resets_per_sim_s": a.resets / sim,
                         "anchor_resets_per_sim_s": b.resets / sim, "kwargs": kw, "anchor_kwargs": their_kw})
            a.env.close()
            b.env.close()
    result = {"machine": {**machine(), "highway_env": highway_env.__version__}, "args": vars(args), "rows": rows}
    print(render_table(result))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "bench_highway.json", result)
    print(f"wrote {out / 'bench_highway.json'}")
    return result


def render_table(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, highway-env {m['highway_env']}", "",
             "| scenario | driver | steps/s | sim s / wall s | resets / sim s | highway-env anchor | steps/s "
             "| sim s / wall s | resets / sim s | ratio | target | met |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        target = f">= {r['target']:g}x" if r["target"] > 0 else "-"
        met = ("yes" if r["met"] else "NO") if r["target"] > 0 else "-"
        lines.append(f"| {r['env']} ({r['control_hz']:.0f} Hz) | {r['driver']} | {r['steps_per_s']:,.0f} "
                     f"| {r['sim_s_per_s']:,.1f} | {r['resets_per_sim_s']:.2f} | {r['anchor']} "
                     f"({r['anchor_policy_hz']:g} Hz) | {r['anchor_steps_per_s']:,.0f} "
                     f"| {r['anchor_sim_s_per_s']:,.1f} "
                     f"| {r['anchor_resets_per_sim_s']:.2f} | {r['ratio']:.2f}x | {target} | {met} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main(sys.argv[1:])
