"""Training throughput: our env against Pendulum-v1 with the same PPO configuration, in the
same run, plus where a training iteration spends its time; then SAC and TD3 the same way
(``--off-policy-steps``; 0 skips them).

Both train stable-baselines3 PPO (MlpPolicy 64x64, CPU) for ``--rollouts`` rollouts of
``n_envs * n_steps`` transitions: ours through the batched ``TrackingVecEnv`` inside VecNormalize,
Pendulum through SB3's ``make_vec_env`` (a DummyVecEnv, a Python loop over its sub-envs) inside
VecNormalize. Target: ours >= 1.2x Pendulum's env-steps/s (the env is never the bottleneck).

    python benchmarks/bench_train.py
    python benchmarks/bench_train.py --rollouts 1 --n-envs 8 --n-steps 32 --batch-size 128 --epochs 1  # smoke

SAC and TD3 run the settings of their shipped voltage recipes (the configs that
``train.trained.shipped_config`` names), read as ``agv train`` reads them (sub-envs, network,
batch, gradient steps and training frequency, action noise, and the smoothness terms of
train/smooth.py where the config sets them, and our env at the config's policy rate,
``env_options.control_frequency``; only ``learning_starts`` is 1,000 and the buffer 100k here)
for ``--off-policy-steps`` env steps after the warm-up on both envs, so the ratio says what the
env costs beside the updates, which dominate.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from agv_env.files import write_json_atomic


class _Timed:
    """Wraps a VecEnv's step_wait to add up the env's own time."""

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self.seconds = 0.0
        inner = venv.step_wait

        def step_wait() -> Any:
            t0 = time.perf_counter()
            out = inner()
            self.seconds += time.perf_counter() - t0
            return out

        venv.step_wait = step_wait


def measure(make_env: Any, args: argparse.Namespace) -> dict[str, float]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(os.cpu_count() or 1)
    raw = make_env()
    timer = _Timed(raw)
    env = VecNormalize(raw)
    marks: dict[str, float] = {"collect": 0.0, "update": 0.0}

    class Split(BaseCallback):  # type: ignore[misc]
        t_start = 0.0
        t_end = 0.0

        def _on_rollout_start(self) -> None:
            now = time.perf_counter()
            if self.t_end:
                marks["update"] += now - self.t_end
            self.t_start = now

        def _on_rollout_end(self) -> None:
            self.t_end = time.perf_counter()
            marks["collect"] += self.t_end - self.t_start

        def _on_step(self) -> bool:
            return True

    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
                seed=0, device="cpu", verbose=0)
    model.learn(args.n_envs * args.n_steps, callback=Split())  # warm up: JIT caches, torch kernels
    timer.seconds = 0.0
    marks["collect"] = marks["update"] = 0.0
    steps = args.rollouts * args.n_envs * args.n_steps
    split = Split()
    t0 = time.perf_counter()
    model.learn(steps, callback=split, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    marks["update"] += time.perf_counter() - split.t_end  # the last update
    return {"env_steps_per_s": steps / wall, "wall_s": wall, "collect_s": marks["collect"],
            "update_s": marks["update"], "env_s": timer.seconds,
            "policy_and_buffer_s": marks["collect"] - timer.seconds}


WARM_UP = 1000  # learning_starts here: random steps before the first update, not timed


def shipped_args(algo: str) -> Any:
    """``algo``'s shipped voltage config (:func:`train.trained.shipped_config`) as agv train reads it."""
    from train.learn import args_from_namespace  # defaults included
    from train.trained import shipped_config

    return args_from_namespace(argparse.Namespace(config=str(shipped_config(algo, "voltage"))))


def smoothness(args: Any) -> tuple[float, float, float] | None:
    """The smoothness terms (temporal, spatial, sigma) of a run's fields, or None without them."""
    terms = (args.smooth_temporal, args.smooth_spatial, args.smooth_sigma)
    return terms if terms[0] or terms[1] else None


def settings(args: Any) -> dict[str, Any]:
    """What sets an off-policy run's update cost: recorded with its figures."""
    from train.trained import policy_rate

    return {"n_envs": args.n_envs, "net_arch": list(args.net_arch), "batch_size": args.batch_size,
            "train_freq": args.train_freq, "gradient_steps": args.gradient_steps,
            "control_frequency": policy_rate(args.env_options)}


def measure_off_policy(args: Any, make_env: Any, steps: int) -> dict[str, Any]:
    """env-steps/s of a run's algorithm (SAC or TD3) with its constructor arguments (``args``: a
    config as agv train reads it) over ``steps`` env steps after a warm-up of :data:`WARM_UP`
    random steps; ``make_env(n_envs)`` builds the env."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from train.learn import algorithm_kwargs

    torch.set_num_threads(os.cpu_count() or 1)
    raw = make_env(args.n_envs)
    timer = _Timed(raw)
    env = VecNormalize(raw, norm_reward=False)
    kwargs = {**algorithm_kwargs(args, raw.action_space), "learning_starts": WARM_UP, "buffer_size": 100_000}
    model = getattr(stable_baselines3, args.algo.upper())("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kwargs)
    smooth = smoothness(args)
    if smooth:
        from train.smooth import add_smoothness

        add_smoothness(model, *smooth)
    model.learn(WARM_UP + args.n_envs * 8)  # warm up past learning_starts
    timer.seconds = 0.0
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    return {"env_steps_per_s": steps / wall, "wall_s": wall, "env_s": timer.seconds}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-envs", type=int, default=64)
    p.add_argument("--n-steps", type=int, default=128)
    p.add_argument("--batch-size", type=int, default=2048)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--rollouts", type=int, default=3)
    # 24,000: two 4,000-step runs gave SAC 559 and 744 env-steps/s on one machine in one day
    p.add_argument("--off-policy-steps", type=int, default=24000, help="SAC and TD3 env steps timed (0: skip)")
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    import agv_env  # noqa: F401
    from agv_env.sb3 import TrackingVecEnv

    ours = measure(lambda: TrackingVecEnv(args.n_envs, full_info=False, scenario="random_road", randomize=True), args)
    pend = measure(lambda: make_vec_env(lambda: gym.make("Pendulum-v1"), n_envs=args.n_envs, seed=0), args)
    ratio = ours["env_steps_per_s"] / pend["env_steps_per_s"]
    result: dict[str, Any] = {"args": vars(args), "agv_env": ours, "pendulum": pend, "ratio": ratio,
                              "met": ratio >= 1.2, "cpus": os.cpu_count(), "off_policy": {}}
    if args.off_policy_steps > 0:
        for algo in ("sac", "td3"):
            run = shipped_args(algo)
            conf = settings(run)
            rate = conf["control_frequency"]  # a step of our env is one decision at the recipe's rate
            a = measure_off_policy(run, lambda n, hz=rate: TrackingVecEnv(n, full_info=False, scenario="random_road",
                                                                          randomize=True, control_frequency=hz),
                                   args.off_policy_steps)
            b = measure_off_policy(run, lambda n: make_vec_env(lambda: gym.make("Pendulum-v1"), n_envs=n, seed=0),
                                   args.off_policy_steps)
            result["off_policy"][algo] = {"agv_env": a, "pendulum": b, "smoothness": smoothness(run),
                                          "settings": conf,
                                          "ratio": a["env_steps_per_s"] / b["env_steps_per_s"]}
    print(render_table(result))
    path = Path(args.out) / "bench_train.json"
    write_json_atomic(path, result)
    print(f"wrote {path}")
    return result


def render_table(result: dict[str, Any]) -> str:
    """Both envs' training throughput, the split of an iteration, and the ratio."""
    a = result["args"]
    lines = [f"PPO n_envs={a['n_envs']} n_steps={a['n_steps']} batch={a['batch_size']} epochs={a['epochs']}, "
             f"{a['rollouts']} rollouts of {a['n_envs'] * a['n_steps']} transitions", "",
             "| env | env-steps/s | wall [s] | env step [s] | policy + buffer [s] | update [s] |",
             "|---|---|---|---|---|---|"]
    for name, r in (("agv_env RandomRoad (TrackingVecEnv)", result["agv_env"]),
                    ("Pendulum-v1 (make_vec_env)", result["pendulum"])):
        lines.append(f"| {name} | {r['env_steps_per_s']:,.0f} | {r['wall_s']:.2f} | {r['env_s']:.2f} | "
                     f"{r['policy_and_buffer_s']:.2f} | {r['update_s']:.2f} |")
    ratio = result["ratio"]
    lines += ["", f"ratio {ratio:.2f}x (target >= 1.2x: {'yes' if ratio >= 1.2 else 'NO'})"]
    off = result.get("off_policy") or {}
    if off:
        lines += ["", f"SAC and TD3: the shipped voltage configs' settings, {a['off_policy_steps']} env steps timed "
                  "after the warm-up", "",
                  "| algorithm | agv_env env-steps/s | Pendulum-v1 env-steps/s | ratio | agv_env env step [s] |",
                  "|---|---|---|---|---|"]
        for algo, r in off.items():
            terms, c = r.get("smoothness"), r.get("settings")  # settings: absent from results before f6771cc
            notes = [] if not c else [f"{c['n_envs']} sub-envs, {'x'.join(map(str, c['net_arch']))}, batch "
                                      f"{c['batch_size']}, {c['gradient_steps']} gradient step per {c['train_freq']} "
                                      f"vector step{'s' * (c['train_freq'] > 1)}"
                                      + (f", {c['control_frequency']:g} Hz" if "control_frequency" in c else "")]
            notes += [f"smoothness {terms[0]:g} / {terms[1]:g}"] if terms else []
            name = f"{algo} ({', '.join(notes)})" if notes else algo
            lines.append(f"| {name} | {r['agv_env']['env_steps_per_s']:,.0f} | {r['pendulum']['env_steps_per_s']:,.0f} "
                         f"| {r['ratio']:.2f}x | {r['agv_env']['env_s']:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main(sys.argv[1:])
