"""Rendered frames for README: one env frame per scenario named on the command line.

    python benchmarks/render_frames.py     # docs/img/random_road.png (a frame) and docs/img/random_roads.png
    python benchmarks/render_frames.py --scenario circle --steps 300 --out docs/img
    python benchmarks/render_frames.py --scenario agv_env/Highway-v0 agv_env/Racetrack-v0 \
        agv_env/HighwayLaneKeeping-v0 --steps 600     # highway-env's viewer: docs/img/Highway-v0.png, ...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import agv_env
from agv_env.files import atomic_path
from controllers import STSMC


def frame(scenario: str, steps: int, seed: int) -> np.ndarray:
    """The rgb_array frame of STSMC ``default`` in the first tight bend after ``steps`` control
    steps (or at the end of the episode); for a highway-env id, after ``steps``."""
    from agv_env.evaluation import make_env

    env = make_env(scenario, render_mode="rgb_array")
    road = scenario in agv_env.HIGHWAY_IDS
    ctrl = STSMC.for_env(env, preset="default")
    obs, _ = env.reset(seed=seed)
    k = 0
    while True:
        a, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, _ = env.step(a)
        k += 1
        bend = road or abs(obs[agv_env.OBS_INDEX["curvature_preview_0"]]) > 0.02
        if terminated or truncated or (k >= steps and bend):
            break
    img = env.render()
    env.close()
    return img


def road_overview(path: Path, seeds: range) -> None:
    """Top view of random roads drawn from ``seeds``, coloured by curvature."""
    import matplotlib.pyplot as plt

    from agv_env import layout as L

    env = gym.make("agv_env/RandomRoad-v0")
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    for seed in seeds:
        env.reset(seed=seed)
        t = env.unwrapped.reference.table
        sc = ax.scatter(t[:, L.R_X], t[:, L.R_Y], c=t[:, L.R_KAPPA], s=1.5, cmap="coolwarm", vmin=-0.04, vmax=0.04)
    fig.colorbar(sc, ax=ax, label="curvature [1/m]")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"RandomRoad-v0, seeds {seeds.start}-{seeds.stop - 1}")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", nargs="+", default=["random_road"])
    ap.add_argument("--steps", type=int, default=900, help="control steps before the frame")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", default="docs/img")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for scenario in args.scenario:
        path = Path(args.out) / f"{scenario.split('/')[-1]}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            plt.imsave(tmp, frame(scenario, args.steps, args.seed), format="png")
        print(f"wrote {path}")
    if "random_road" in args.scenario:
        road_overview(Path(args.out) / "random_roads.png", range(6))
        print(f"wrote {Path(args.out) / 'random_roads.png'}")


if __name__ == "__main__":
    main(sys.argv[1:])
