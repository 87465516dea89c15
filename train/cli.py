"""The ``agv`` command line: one verb per module of :mod:`train`, each with ``add_arguments(parser)``
and ``main(namespace, argv)``; the module's docstring is the verb's ``--help`` description.

    agv tune --controller stsmc --method pso --out gains.json     # train.tune
    agv train --config train/configs/voltage.json                 # train.learn
    agv sweep --algos ppo sac --seeds 0 1 2 --out runs/sweep      # train.sweep
    agv bench                                                     # train.bench
    agv reproduce                                                 # train.reproduce
    agv play --controller ppo --scenario circle --video c.gif     # train.play
    agv export RUN_DIR DEST                                       # train.export
    agv kernels                                                   # train.kernels
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: verb -> (its module, the one-line summary of ``agv --help``)
VERBS: dict[str, tuple[str, str]] = {
    "tune": ("train.tune", "tune a scripted controller by GA or PSO (thesis ITAE, Table 4.3 bounds)"),
    "train": ("train.learn", "train PPO, SAC or TD3 (stable-baselines3) on the envs, with checkpoints and --resume"),
    "sweep": ("train.sweep", "training runs of algorithms x seeds x a config grid as Ray Tune trials, resumable"),
    "bench": ("train.bench", "the benchmark: every controller on every scenario, with rliable statistics"),
    "reproduce": ("train.reproduce", "the thesis's Tables 4.4 and 4.5 beside the project's figures"),
    "play": ("train.play", "render a controller driving a scenario to a video (or a window)"),
    "export": ("train.export", "copy a finished run's policy files (e.g. to ship one: train/policies/ppo/voltage/s0)"),
    "kernels": ("train.kernels", "say which compiled kernels the envs run, and why"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="agv", description="agv-env command line")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, summary) in VERBS.items():
        mod = importlib.import_module(module)
        cmd = sub.add_parser(name, help=summary, description=mod.__doc__,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    return int(importlib.import_module(VERBS[args.command][0]).main(args, argv))


if __name__ == "__main__":
    sys.exit(main())
