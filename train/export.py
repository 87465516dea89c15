"""``agv export``: copy a finished run's policy files (``model.zip``, ``vecnormalize.pkl``,
``args.json``, ``training.json``, ``curve.png``) into a folder, e.g. ``train/policies/ppo/voltage/s0`` to
ship it as the default policy of its action mode.

    agv export runs/<run> train/policies/ppo/voltage/s0
    agv export runs/<run> policies/sym --symmetrize   # the same policy, acting symmetrized
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("run_dir", help="a finished agv train run folder")
    ap.add_argument("dest", help="folder to copy model.zip, vecnormalize.pkl, args.json, training.json and "
                    "curve.png to")
    ap.add_argument("--symmetrize", action=argparse.BooleanOptionalAction, default=None,
                    help="the copy acts symmetrized left for right (its args.json's symmetrize set; "
                    "train/trained.py), or not (--no-symmetrize); default: as the run")


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    from train.trained import export_policy

    try:
        print(f"exported -> {export_policy(ns.run_dir, ns.dest, ns.symmetrize)}")
    except ValueError as exc:
        print(f"agv export: error: {exc}", file=sys.stderr)
        return 2
    return 0
