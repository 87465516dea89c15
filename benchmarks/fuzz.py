"""Fuzzing: random action sequences on every registered id and action mode, single and vector.

Each case is an env (every ``agv_env`` id, a scenario list, the highway-env ids), an action mode
and an action generator, run for long horizons (60 s episodes) in the single env or in a vector
env (the native one for the core ids, Gymnasium's sync vector env for the highway ids). At every
step it checks: the observation is finite and inside the declared bounds, the reward a finite
float, every numeric info value finite, and an episode that terminates says why
(``info["termination"]``). Prints what it ran and any finding; exits 1 on a finding.

Generators: ``uniform`` in [-1, 1]; ``out_of_range`` in [-5, 5]; ``extreme`` +-1e6 and +-1e300;
``sign_flip`` +-1 flipping every step; ``bang_bang`` +-1 held for random lengths.

    python benchmarks/fuzz.py                   # 1,000,000 steps or more (about 2 minutes)
    python benchmarks/fuzz.py --steps 30000     # a sample (the test suite runs one)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agv_env
from agv_env.core import TERMINATION_REASONS
from agv_env.files import write_json_atomic

HORIZON = 60.0  # episode length of every case [s]
MODES = ("voltage", "setpoint", "ideal")
REASONS = (*TERMINATION_REASONS, "collision")  # collision: the highway-env ids


def _uniform(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, k, 2))


def _out_of_range(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.uniform(-5.0, 5.0, (n, k, 2))


def _extreme(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    return rng.choice([-1e300, -1e6, 1e6, 1e300], size=(n, k, 2))


def _sign_flip(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None, None]
    return sign * rng.choice([-1.0, 1.0], size=(1, k, 2))


def _bang_bang(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    # +-1 switching with probability 1/100 per step: holds of geometric length, 100 steps on average
    switches = np.cumsum(rng.random((n, k, 2)) < 0.01, axis=0)
    return rng.choice([-1.0, 1.0], size=(1, k, 2)) * np.where(switches % 2 == 0, 1.0, -1.0)


GENERATORS: dict[str, Callable[[np.random.Generator, int, int], np.ndarray]] = {
    "uniform": _uniform, "out_of_range": _out_of_range, "extreme": _extreme, "sign_flip": _sign_flip,
    "bang_bang": _bang_bang,
}


def cases() -> list[dict[str, Any]]:
    """Every env x mode; the generator rotates with the case so all five meet every env."""
    envs: list[tuple[str, dict[str, Any]]] = [(env_id, {}) for env_id in agv_env.ENV_IDS]
    envs.append(("agv_env/Tracking-v0", {"scenario": ["random_road", "circle", "double_lane_change", "figure_eight"]}))
    envs.append(("agv_env/Tracking-v0", {"scenario": "waypoints",
                                         "points": [[0, 0], [40, 5], [80, -5], [120, 10], [160, 0]]}))
    envs += [(env_id, {}) for env_id in agv_env.HIGHWAY_IDS]
    out = []
    names = list(GENERATORS)
    for k, (env_id, kw) in enumerate(envs):
        for j, mode in enumerate(MODES):
            for kind in ("single", "vector"):
                gen = names[(k + j + (kind == "vector")) % len(names)]
                out.append({"id": env_id, "kwargs": kw, "mode": mode, "kind": kind, "generator": gen,
                            "highway": env_id in agv_env.HIGHWAY_IDS})
    return out


def _finite_info(info: dict[str, Any]) -> bool:
    for key, value in info.items():
        if isinstance(value, dict):
            if not _finite_info(value):
                return False
        elif isinstance(value, (float, int, np.floating)) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                return False
        elif isinstance(value, np.ndarray) and value.dtype.kind == "f" and not key.startswith("_"):
            if not np.all(np.isfinite(value)):
                return False
    return True


def run_case(case: dict[str, Any], steps: int, seed: int) -> dict[str, Any]:
    """Run ``case`` for about ``steps`` env-steps; its counts and findings."""
    rng = np.random.default_rng(seed)
    kw = {**case["kwargs"], "action_mode": case["mode"], "horizon": HORIZON}
    n_envs = 1
    if case["kind"] == "single":
        env: Any = gym.make(case["id"], **kw)
    elif case["highway"]:
        n_envs = 2
        env = gym.make_vec(case["id"], num_envs=n_envs, vectorization_mode="sync", vector_kwargs={}, **kw)
    else:
        n_envs = 32
        env = gym.make_vec(case["id"], num_envs=n_envs, **kw)
    space = env.single_observation_space if case["kind"] == "vector" else env.observation_space
    low, high = space.low, space.high
    n_steps = max(1, -(-steps // n_envs))  # at least ``steps``
    actions = GENERATORS[case["generator"]](rng, n_steps, n_envs)
    findings: list[str] = []
    episodes = n_envs
    terminations: dict[str, int] = {}
    obs, info = env.reset(seed=seed)
    for k in range(n_steps):
        a = actions[k] if case["kind"] == "vector" else actions[k, 0]  # float64: 1e300 stays finite
        obs, reward, terminated, truncated, info = env.step(a)
        ok_obs = np.all(np.isfinite(obs)) and np.all(obs >= low) and np.all(obs <= high)
        ok_rew = np.all(np.isfinite(reward)) and (case["kind"] == "vector" or type(reward) is float)
        if not ok_obs:
            findings.append(f"step {k}: observation not finite or outside its bounds")
        if not ok_rew:
            findings.append(f"step {k}: reward {reward!r} not a finite float")
        if not _finite_info(info):
            findings.append(f"step {k}: non-finite info value")
        ended = np.atleast_1d(np.asarray(terminated) | np.asarray(truncated))
        term = np.atleast_1d(np.asarray(terminated))
        if term.any():
            reasons = np.atleast_1d(info.get("termination", np.array([""] * n_envs)))
            for i in np.flatnonzero(term):
                why = str(reasons[i]) if case["kind"] == "vector" else str(info.get("termination", ""))
                terminations[why] = terminations.get(why, 0) + 1
                if why not in REASONS:
                    findings.append(f"step {k}: terminated without a reason ({why!r})")
        episodes += int(ended.sum())
        if case["kind"] == "single" and ended[0]:
            obs, info = env.reset()
        if len(findings) > 20:
            break
    env.close()
    return {**{k: v for k, v in case.items() if k != "kwargs"}, "kwargs": case["kwargs"], "steps": n_steps * n_envs,
            "sequences": episodes, "terminations": terminations, "findings": findings[:20]}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1_000_000, help="env-steps in all (at least)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results", help="folder for fuzz.json")
    ns = ap.parse_args(argv)
    if ns.steps < 1:
        ap.error("--steps must be >= 1")
    todo = cases()
    # highway-env cases cost 10-100x a core step: they get a fixed small share
    n_hw = sum(c["highway"] for c in todo)
    hw_steps = max(200, min(20_000, ns.steps // 50))
    core_steps = max(200, -(-(ns.steps - n_hw * hw_steps) // (len(todo) - n_hw)))
    t0 = time.perf_counter()
    results = []
    for k, case in enumerate(todo):
        results.append(run_case(case, hw_steps if case["highway"] else core_steps, ns.seed + k))
    wall = time.perf_counter() - t0
    total = sum(r["steps"] for r in results)
    found = [f"{r['id']} {r['kwargs'] or ''} {r['mode']} {r['kind']} {r['generator']}: {f}"
             for r in results for f in r["findings"]]
    summary = {"cases": len(results), "steps": total, "sequences": sum(r["sequences"] for r in results),
               "ids": sorted({r["id"] for r in results}), "modes": list(MODES), "generators": list(GENERATORS),
               "findings": found, "wall_s": wall}
    print(f"fuzzed {summary['steps']:,} env-steps in {summary['sequences']:,} sequences over {len(results)} cases "
          f"({len(summary['ids'])} ids x {len(MODES)} modes x single/vector, generators rotating) in {wall:.0f} s")
    by_reason: dict[str, int] = {}
    for r in results:
        for why, count in r["terminations"].items():
            by_reason[why] = by_reason.get(why, 0) + count
    print(f"terminations by reason: {json.dumps(by_reason)}")
    print(f"findings: {len(found)}")
    for line in found[:50]:
        print("  " + line)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "fuzz.json", {"summary": summary, "cases": results})
    if found:
        sys.exit(1)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
