"""The ``agv`` command line.

    agv tune --controller stsmc --method pso --pop 20 --gens 20 --seed 0 --out gains.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from agv_env.files import write_json_atomic


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be >= 2, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from controllers import CONTROLLERS
    from controllers.tuning import METHODS

    parser = argparse.ArgumentParser(prog="agv", description="agv-env command line")
    sub = parser.add_subparsers(dest="command", required=True)
    tune = sub.add_parser("tune", help="tune a scripted controller by GA or PSO (thesis ITAE, Table 4.3 bounds)")
    tune.add_argument("--controller", choices=list(CONTROLLERS), required=True, help="the law to tune")
    tune.add_argument("--method", choices=list(METHODS), required=True, help="genetic algorithm or particle swarm")
    tune.add_argument("--pop", type=_positive_int, default=20, help="population size (thesis: 20)")
    tune.add_argument("--gens", type=_positive_int, default=20, help="generations, the first included (thesis: 20)")
    tune.add_argument("--seed", type=int, default=0, help="optimizer seed")
    tune.add_argument("--scenario", default="sine_heading", help="tuning scenario (thesis Test Case 1)")
    tune.add_argument("--action-mode", default="voltage", help="env action mode: voltage, setpoint or ideal")
    tune.add_argument("--lateral-gain", type=float, default=1.0, help="lateral guidance k_lat [1/s]; 0 = thesis")
    tune.add_argument("--shared-gains", action="store_true",
                      help="fopid/pid: the thesis's one gain set for both channels (default: one set per channel)")
    tune.add_argument("--out", required=True, help="JSON file for gains, cost history, wall time, command, seed")
    tune.add_argument("--save-preset", metavar="NAME", help="also store the result as shipped preset NAME")
    tune.add_argument("--quiet", action="store_true", help="no per-generation progress")
    return parser


def cmd_tune(args: argparse.Namespace, argv: list[str]) -> int:
    from controllers.tuning import tune

    def progress(rec: dict[str, Any]) -> None:
        if not args.quiet:
            print(f"gen {rec['gen']:3d}/{args.gens}  best {rec['best']:.6g}  mean {rec['mean']:.6g}  "
                  f"best so far {rec['best_so_far']:.6g}  ({rec['elapsed_s']:.2f} s)", flush=True)

    options = {"action_mode": args.action_mode, "lateral_gain": args.lateral_gain}
    try:
        result = tune(args.controller, args.method, pop=args.pop, gens=args.gens, seed=args.seed,
                      controller_options=options, progress=progress, shared_gains=args.shared_gains,
                      scenario=args.scenario)
    except ValueError as exc:
        print(f"agv tune: error: {exc}", file=sys.stderr)
        return 2
    result["command"] = shlex.join(["agv", *argv])
    write_json_atomic(args.out, result)
    gains = ", ".join(f"{k}={v:.6g}" for k, v in result["gains"].items())
    print(f"best cost {result['best_cost']:.6g} with {gains}; {result['evaluations']} evaluations in "
          f"{result['wall_time_s']:.2f} s -> {args.out}")
    if args.save_preset:
        save_preset(args.controller, args.save_preset, result)
    return 0


def save_preset(controller: str, name: str, result: dict[str, Any]) -> Path:
    """Store a tuning result as a shipped preset (package data of ``controllers``)."""
    from controllers import CONTROLLERS

    path = Path(str(resources.files("controllers").joinpath("presets", CONTROLLERS[controller].PRESET_FILE)))
    table = json.loads(path.read_text()) if path.exists() else {}
    table[name] = {
        "gains": result["gains"],
        "options": result["controller_options"],
        "source": "agv tune",
        "command": result["command"],
        "seed": result["seed"],
        "cost": result["best_cost"],
        "wall_time_s": round(result["wall_time_s"], 3),
        "env": result["env"],
    }
    write_json_atomic(path, table)
    print(f"saved preset {name!r} in {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.command == "tune":
        return cmd_tune(args, argv)
    return 2  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
