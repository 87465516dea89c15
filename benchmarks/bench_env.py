"""Environment speed and memory benchmark: every figure against its anchor, in one run.

Defaults are the shipped ones (100 Hz control, full motor dynamics in voltage mode, random
actions). Each rate is the median of ``--repeats`` runs; ratios compare figures measured in the
same process, since shared machines are noisy. Prints a table and writes JSON (and a log-log PNG
of env-steps/s against num_envs) under ``--out``.

    python benchmarks/bench_env.py            # full run (about 2 minutes on 2 cores)
    python benchmarks/bench_env.py --quick    # a smoke run with tiny step counts
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agv_env  # noqa: F401  (registers the ids)
from agv_env.files import atomic_path, write_json_atomic

ENV_ID = "agv_env/SineHeading-v0"
ROAD_ID = "agv_env/RandomRoad-v0"


@dataclass
class Args:
    repeats: int = 5
    """repeats of each rate measurement (the median is reported)"""
    single_steps: int = 20000
    """steps per repeat for single envs"""
    vector_seconds: float = 1.0
    """approximate seconds per repeat for vector envs"""
    out: str = "benchmarks/results"
    """folder for bench_env.json and scaling.png"""
    quick: bool = False
    """tiny step counts: checks that the script runs, the figures mean little"""
    scaling: tuple[int, ...] = (1, 16, 256, 4096, 65536)
    """num_envs values of the scaling table"""


def parse_args(argv: list[str] | None = None) -> Args:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=Args.repeats)
    p.add_argument("--single-steps", type=int, default=Args.single_steps)
    p.add_argument("--vector-seconds", type=float, default=Args.vector_seconds)
    p.add_argument("--out", default=Args.out)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--scaling", type=int, nargs="+", default=list(Args.scaling))
    ns = p.parse_args(argv)
    if ns.repeats < 1 or ns.single_steps < 1 or ns.vector_seconds <= 0 or any(n < 1 for n in ns.scaling):
        p.error("--repeats, --single-steps, --scaling must be >= 1 and --vector-seconds > 0")
    args = Args(ns.repeats, ns.single_steps, ns.vector_seconds, ns.out, ns.quick, tuple(ns.scaling))
    if args.quick:
        args.repeats, args.single_steps, args.vector_seconds = 1, 300, 0.05
        args.scaling = tuple(n for n in args.scaling if n <= 4096)
    return args


# --- measurements ----------------------------------------------------------------------------
class _Single:
    """A single env under random actions, resetting when an episode ends."""

    def __init__(self, make: Callable[[], gym.Env], steps: int) -> None:
        self.env = make()
        self.env.reset(seed=0)
        self.env.action_space.seed(0)
        self.actions = [self.env.action_space.sample() for _ in range(min(steps, 5000))]
        self.steps = steps
        self.run(200)  # warm up (JIT caches, the first-step checks of the wrappers)

    def run(self, steps: int | None = None) -> float:
        env, actions, n = self.env, self.actions, steps or self.steps
        env.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(n):
            _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
            if terminated or truncated:
                env.reset()
        return n / (time.perf_counter() - t0)


class _Vector:
    """A vector env under random actions (autoreset inside), sized to ``seconds`` per run."""

    def __init__(self, make: Callable[[], Any], seconds: float, min_steps: int = 3) -> None:
        self.envs = make()
        self.envs.reset(seed=0)
        self.envs.action_space.seed(0)
        self.actions = [self.envs.action_space.sample() for _ in range(8)]
        t0 = time.perf_counter()
        self.envs.step(self.actions[0])  # warm up and size the run
        self.steps = max(min_steps, int(seconds / max(time.perf_counter() - t0, 1e-6)))

    def run(self) -> float:
        t0 = time.perf_counter()
        for k in range(self.steps):
            self.envs.step(self.actions[k % len(self.actions)])
        return self.steps * self.envs.num_envs / (time.perf_counter() - t0)


def interleaved(runners: dict[str, Any], repeats: int) -> dict[str, float]:
    """Median rate of each runner over ``repeats`` rounds, the runners taking turns in every
    round so that a figure and its anchor see the same machine load."""
    rates: dict[str, list[float]] = {k: [] for k in runners}
    for _ in range(repeats):
        for name, runner in runners.items():
            rates[name].append(runner.run())
    return {k: statistics.median(v) for k, v in rates.items()}


def v020_kernel_vector(num_envs: int) -> Any:
    """The same vector env stepped by the kernel of agv-env 0.2.0, before it was restructured for
    speed (kept verbatim for the tests in ``tests/physics/kernels_v020``): the anchor of the
    kernel's speed-up, measured in the same run."""
    import importlib

    root = str(Path(__file__).resolve().parents[1] / "tests" / "physics")
    if root not in sys.path:
        sys.path.insert(0, root)
    ref = importlib.import_module("kernels_v020._kernels")
    envs = gym.make_vec(ENV_ID, num_envs=num_envs)
    core = envs.unwrapped.core
    core.kernels = core.kernels._replace(step=ref.step_parallel, init=ref.init_rows)
    return envs


def cartpole_vector(num_envs: int) -> Any:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    return CartPoleVectorEnv(num_envs=num_envs)


def lane_keeping() -> gym.Env:
    import highway_env

    gym.register_envs(highway_env)
    return gym.make("lane-keeping-v0")


_COLD_START = """
import json, sys, time
t0 = time.perf_counter()
import gymnasium as gym
if sys.argv[1].startswith("agv_env/"):
    import agv_env
env = gym.make(sys.argv[1])
env.reset(seed=0)
env.step(env.action_space.sample())
elapsed = time.perf_counter() - t0
core = getattr(env.unwrapped, "core", None)
print(json.dumps({"s": elapsed, "kernels": core.kernels.origin if core else None, "numba": "numba" in sys.modules}))
"""

_MEMORY = """
import json, resource, sys, tracemalloc
import numpy as np
import gymnasium as gym
import agv_env
n, env_id = int(sys.argv[1]), sys.argv[2]
# load the compiled kernels first: the parallel ones (up to SERIAL_MAX_ENVS sub-envs run the
# serial ones, and a warm-up that small would leave numba's import in the figure)
warm = gym.make_vec(env_id, num_envs=agv_env.SERIAL_MAX_ENVS + 1)
warm.reset(seed=0); warm.step(warm.action_space.sample()); warm.close()
def rss_mb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
before = rss_mb()
tracemalloc.start()
envs = gym.make_vec(env_id, num_envs=n)
envs.reset(seed=0)
a = envs.action_space.sample()
for _ in range(100):
    envs.step(a)
_, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
print(json.dumps({"rss_before_mb": before, "rss_after_mb": rss_mb(), "tracemalloc_peak_mb": peak / 2**20,
                  "process_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def cold_start(repeats: int, env_id: str = ENV_ID, kernels: str = "auto") -> dict[str, Any]:
    """Seconds from ``import`` to the first step in a fresh interpreter (caches warm: one
    discarded run first), the whole process wall time, which kernels ran (``AGV_ENV_KERNELS`` set
    to ``kernels``: ``auto`` takes the ahead-of-time ones, ``jit`` numba's) and whether numba was
    imported."""
    run = [sys.executable, "-c", _COLD_START, env_id]
    env = dict(os.environ, AGV_ENV_KERNELS=kernels)
    subprocess.run(run, check=True, capture_output=True, env=env)
    inside, wall, last = [], [], {}
    for _ in range(max(3, repeats)):
        t0 = time.perf_counter()
        res = subprocess.run(run, check=True, capture_output=True, text=True, env=env)
        wall.append(time.perf_counter() - t0)
        last = json.loads(res.stdout.strip().splitlines()[-1])
        inside.append(last["s"])
    return {"import_make_step_s": statistics.median(inside), "process_wall_s": statistics.median(wall),
            "kernels": last["kernels"], "numba_imported": last["numba"]}


def memory(num_envs: int, env_id: str = ENV_ID) -> dict[str, float]:
    res = subprocess.run([sys.executable, "-c", _MEMORY, str(num_envs), env_id], check=True, capture_output=True,
                         text=True)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["vector_env_mb"] = out["rss_after_mb"] - out["rss_before_mb"]
    return out


def reset_cost(env_id: str, n: int) -> dict[str, float]:
    """Single-env reset time over step time (pre-sampled actions, gym.make wrappers included);
    each the best of 5 runs of ``n`` calls. Steps are timed only inside episodes (an episode that
    ends is reset outside the clock), so no step runs on a finished episode."""
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(n)]
    steps, resets = [], []
    for _ in range(5):
        env.reset(seed=0)
        elapsed, k = 0.0, 0
        while k < n:
            t0 = time.perf_counter()
            while k < n:
                _, _, terminated, truncated, _ = env.step(actions[k])
                k += 1
                if terminated or truncated:
                    break
            elapsed += time.perf_counter() - t0
            env.reset()
        steps.append(elapsed / n)
        t0 = time.perf_counter()
        for _ in range(n):
            env.reset()
        resets.append((time.perf_counter() - t0) / n)
    return {"step_us": 1e6 * min(steps), "reset_us": 1e6 * min(resets), "ratio": min(resets) / min(steps)}


def machine() -> dict[str, Any]:
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "gymnasium": gym.__version__, "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "platform": platform.platform()}


def plot_scaling(rows: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
    n = [r["num_envs"] for r in rows]
    ax.loglog(n, [r["env_steps_per_s"] for r in rows], "o-", label=ENV_ID)
    ax.set_xlabel("num_envs")
    ax.set_ylabel("env-steps/s")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("gym.make_vec throughput (voltage mode, 100 Hz)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    out = Path(args.out)
    reps = args.repeats
    print(f"benchmarking {ENV_ID} (repeats={reps}, single steps={args.single_steps})", flush=True)
    single = interleaved({"agv": _Single(lambda: gym.make(ENV_ID), args.single_steps),
                          "pendulum": _Single(lambda: gym.make("Pendulum-v1"), args.single_steps),
                          "lane": _Single(lane_keeping, max(50, args.single_steps // 20))}, reps)
    agv, pendulum, lane = single["agv"], single["pendulum"], single["lane"]
    vector = interleaved({"agv": _Vector(lambda: gym.make_vec(ENV_ID, num_envs=4096), args.vector_seconds),
                          "v020": _Vector(lambda: v020_kernel_vector(4096), args.vector_seconds),
                          "cartpole": _Vector(lambda: cartpole_vector(4096), args.vector_seconds),
                          "ideal": _Vector(lambda: gym.make_vec(ENV_ID, num_envs=4096, action_mode="ideal"),
                                           args.vector_seconds)}, reps)
    vec, cart, v020, ideal = vector["agv"], vector["cartpole"], vector["v020"], vector["ideal"]
    from kernel_pieces import kernel_pieces

    pieces = kernel_pieces(repeats=1 if args.quick else 5, reps=2 if args.quick else 20)
    # every run spans a whole episode (2000 steps), so each includes its share of resets: all 4096
    # episodes end together, and a shorter run would leave that reset burst out of the median
    span = 3 if args.quick else 2001
    roads = interleaved({"road": _Vector(lambda: gym.make_vec(ROAD_ID, num_envs=4096), args.vector_seconds, span),
                         "sine": _Vector(lambda: gym.make_vec(ENV_ID, num_envs=4096), args.vector_seconds, span)},
                        min(reps, 3))
    cold = cold_start(reps)
    cold_pendulum = cold_start(reps, "Pendulum-v1")
    cold_jit = cold_start(reps, kernels="jit")
    mem = memory(4096)
    mem_road = memory(4096, ROAD_ID)
    resets = {env_id: reset_cost(env_id, 200 if args.quick else 2000) for env_id in (ENV_ID, ROAD_ID)}
    scaling = []
    for n in args.scaling:
        rate = interleaved({"agv": _Vector(lambda n=n: gym.make_vec(ENV_ID, num_envs=n), args.vector_seconds)},
                           reps)["agv"]
        scaling.append({"num_envs": n, "env_steps_per_s": rate})
    figures = [
        {"figure": "single env steps/s (gym.make)", "value": agv, "anchor": "Pendulum-v1 (gym.make)",
         "anchor_value": pendulum, "ratio": agv / pendulum, "target": ">= 1.5x", "met": agv / pendulum >= 1.5},
        {"figure": "4096-vector env-steps/s (gym.make_vec)", "value": vec, "anchor": "CartPoleVectorEnv 4096",
         "anchor_value": cart, "ratio": vec / cart, "target": ">= 0.1x", "met": vec / cart >= 0.1},
        {"figure": "4096-vector env-steps/s, against CartPoleVectorEnv (issue #21's target)", "value": vec,
         "anchor": "CartPoleVectorEnv 4096", "anchor_value": cart, "ratio": vec / cart, "target": ">= 0.25x",
         "met": vec / cart >= 0.25},
        {"figure": "4096-vector env-steps/s, this kernel against 0.2.0's", "value": vec,
         "anchor": "the 0.2.0 kernel, same env and run", "anchor_value": v020, "ratio": vec / v020, "target": ">= 3x",
         "met": vec / v020 >= 3},
        # the same env without motors (ideal actuators): what the vector rate would be if the
        # motors cost nothing, so the most that any speed-up of the motors alone could give
        {"figure": "4096-vector env-steps/s in ideal mode (no motors), against the 0.2.0 kernel (voltage)",
         "value": ideal, "anchor": "the 0.2.0 kernel, same env and run", "anchor_value": v020,
         "ratio": ideal / v020, "target": "-", "met": True},
        {"figure": "single env steps/s", "value": agv, "anchor": "highway-env lane-keeping-v0",
         "anchor_value": lane, "ratio": agv / lane, "target": ">= 5x", "met": agv / lane >= 5},
        {"figure": "4096-vector env-steps/s", "value": vec, "anchor": "highway-env lane-keeping-v0",
         "anchor_value": lane, "ratio": vec / lane, "target": ">= 300x", "met": vec / lane >= 300},
        {"figure": "4096-vector RandomRoad-v0 env-steps/s (autoreset, a new road per reset)", "value": roads["road"],
         "anchor": "4096-vector SineHeading-v0", "anchor_value": roads["sine"], "ratio": roads["road"] / roads["sine"],
         "target": ">= 0.5x", "met": roads["road"] / roads["sine"] >= 0.5},
        {"figure": f"import + make + reset + step, fresh process [s] ({cold['kernels']} kernels"
                   f"{', numba imported' if cold['numba_imported'] else ', no numba import'})",
         "value": cold["import_make_step_s"], "anchor": "Pendulum-v1, same sequence",
         "anchor_value": cold_pendulum["import_make_step_s"],
         "ratio": cold["import_make_step_s"] / cold_pendulum["import_make_step_s"], "target": "<= 3x",
         "met": cold["import_make_step_s"] <= 3 * cold_pendulum["import_make_step_s"]},
        {"figure": "the same with AGV_ENV_KERNELS=jit (numba import + JIT cache load) [s]",
         "value": cold_jit["import_make_step_s"], "anchor": "Pendulum-v1, same sequence",
         "anchor_value": cold_pendulum["import_make_step_s"],
         "ratio": cold_jit["import_make_step_s"] / cold_pendulum["import_make_step_s"], "target": "-",
         "met": True},
        {"figure": "single-env reset [steps], SineHeading-v0", "value": resets[ENV_ID]["ratio"], "anchor": "-",
         "anchor_value": None, "ratio": None, "target": "<= 2 steps", "met": resets[ENV_ID]["ratio"] <= 2},
        {"figure": "single-env reset [steps], RandomRoad-v0 (draws and builds a road)",
         "value": resets[ROAD_ID]["ratio"], "anchor": "-", "anchor_value": None, "ratio": None, "target": "-",
         "met": True},
        {"figure": "memory of the 4096-env vector env [MB]", "value": mem["vector_env_mb"], "anchor": "-",
         "anchor_value": None, "ratio": None, "target": "<= 200 MB", "met": mem["vector_env_mb"] <= 200},
        {"figure": "memory of the 4096-env RandomRoad-v0 vector env [MB]", "value": mem_road["vector_env_mb"],
         "anchor": "-", "anchor_value": None, "ratio": None, "target": "<= 300 MB",
         "met": mem_road["vector_env_mb"] <= 300},
    ]
    result = {"machine": machine(), "args": {k: getattr(args, k) for k in Args.__dataclass_fields__},
              "figures": figures, "cold_start": cold, "cold_start_pendulum": cold_pendulum,
              "cold_start_jit": cold_jit, "memory": mem,
              "memory_random_road": mem_road, "reset_cost": resets, "scaling": scaling, "pieces": pieces}
    print(render_table(result))
    write_json_atomic(out / "bench_env.json", result)
    plot_scaling(scaling, out / "scaling.png")
    print(f"wrote {out / 'bench_env.json'} and {out / 'scaling.png'}")
    return result


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    return f"{v:.3g}"


def render_table(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numba {m['numba']}", "",
             "| figure | value | anchor | anchor value | ratio | target | met |",
             "|---|---|---|---|---|---|---|"]
    for f in result["figures"]:
        ratio = "-" if f["ratio"] is None else f"{f['ratio']:.2f}x"
        lines.append(f"| {f['figure']} | {_fmt(f['value'])} | {f['anchor']} | {_fmt(f['anchor_value'])} | {ratio} "
                     f"| {f['target']} | {'yes' if f['met'] else 'NO'} |")
    mem = result["memory"]
    lines += ["", f"memory detail: process peak RSS {mem['process_peak_rss_mb']:.0f} MB (interpreter, numba, "
              f"scipy included), tracemalloc peak {mem['tracemalloc_peak_mb']:.1f} MB",
              f"cold start: whole process {result['cold_start']['process_wall_s']:.2f} s", "",
              "| num_envs | env-steps/s |", "|---|---|"]
    lines += [f"| {r['num_envs']} | {_fmt(r['env_steps_per_s'])} |" for r in result["scaling"]]
    if "pieces" in result:
        from kernel_pieces import render_pieces

        lines += ["", render_pieces(result["pieces"])]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
