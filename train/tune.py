"""``agv tune``: GA or PSO tuning of a scripted controller's gains (the thesis's method: ITAE
cost, Table 4.3 bounds), written as a JSON record and optionally stored as a preset.

    agv tune --controller stsmc --method pso --pop 20 --gens 20 --seed 0 --out gains.json
    agv tune ... --save-preset mine                 # stored in the user preset folder
    agv tune ... --save-preset mine --presets-dir DIR
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from agv_env.files import write_json_atomic


def _at_least_two(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be >= 2, got {value}")
    return value


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError("give at least one seed")
    return seeds


def add_arguments(tune: argparse.ArgumentParser) -> None:
    from agv_env import ACTION_MODES, VehicleParams
    from controllers.base import user_presets_dir
    from controllers.tuning import BOUNDS, METHODS, START_SEEDS

    tune.add_argument("--controller", choices=list(BOUNDS), required=True, help="the law to tune")
    tune.add_argument("--method", choices=list(METHODS), required=True,
                      help="ga: elitist real-coded GA; pso: standard constriction PSO (Clerc and Kennedy 2002); "
                           "pso-adaptive: pymoo's adaptive PSO")
    tune.add_argument("--pop", type=_at_least_two, default=20, help="population size (thesis: 20)")
    tune.add_argument("--gens", type=_at_least_two, default=20, help="generations, the first included (thesis: 20)")
    tune.add_argument("--seed", type=int, default=0, help="optimizer seed")
    tune.add_argument("--scenario", nargs="+", default=["sine_heading"],
                      help="tuning scenario(s) (default: thesis Test Case 1); the cost is the mean over them")
    tune.add_argument("--action-mode", default="voltage", choices=list(ACTION_MODES), help="env action mode")
    tune.add_argument("--seeds", type=_seed_list, default=list(START_SEEDS),
                      help="comma-separated reset seeds of the starts every candidate is scored from (each draws "
                           "the env's default initial noise); the cost is the mean ITAE over them")
    tune.add_argument("--param-sets", nargs="+", choices=list(VehicleParams.PRESETS), default=["thesis"],
                      help="vehicle parameter sets every candidate is scored on")
    tune.add_argument("--lateral-gain", type=float, default=1.0, help="lateral guidance k_lat [1/s]; 0 = thesis")
    tune.add_argument("--shared-gains", action="store_true",
                      help="fopid/pid: the thesis's one gain set for both channels (default: one set per channel)")
    tune.add_argument("--out", required=True, help="JSON file for gains, cost history, wall time, command, seed")
    tune.add_argument("--save-preset", metavar="NAME",
                      help="also store the result as preset NAME in --presets-dir (loadable by from_preset)")
    tune.add_argument("--presets-dir", default=None,
                      help=f"folder of user presets (default: $AGV_PRESETS_DIR or {user_presets_dir()}); never "
                           "the installed package")
    tune.add_argument("--quiet", action="store_true", help="no per-generation progress")


def main(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    from controllers.tuning import tune

    def progress(rec: dict[str, Any]) -> None:
        if not args.quiet:
            print(f"gen {rec['gen']:3d}/{args.gens}  best {rec['best']:.6g}  mean {rec['mean']:.6g}  "
                  f"best so far {rec['best_so_far']:.6g}  ({rec['elapsed_s']:.2f} s)", flush=True)

    options = {"action_mode": args.action_mode, "lateral_gain": args.lateral_gain}
    try:
        result = tune(args.controller, args.method, pop=args.pop, gens=args.gens, seed=args.seed,
                      controller_options=options, progress=progress, shared_gains=args.shared_gains,
                      seeds=args.seeds, param_sets=args.param_sets,
                      scenario=args.scenario[0] if len(args.scenario) == 1 else args.scenario)
    except ValueError as exc:
        print(f"agv tune: error: {exc}", file=sys.stderr)
        return 2
    result["command"] = shlex.join(["agv", *(argv or [])])
    write_json_atomic(args.out, result)
    gains = ", ".join(f"{k}={v:.6g}" for k, v in result["gains"].items())
    print(f"best cost {result['best_cost']:.6g} with {gains}; {result['evaluations']} evaluations in "
          f"{result['wall_time_s']:.2f} s -> {args.out}")
    if args.save_preset:
        save_preset(args.controller, args.save_preset, result, args.presets_dir)
    return 0


def save_preset(controller: str, name: str, result: dict[str, Any], presets_dir: str | Path | None = None) -> Path:
    """Store a tuning result as preset ``name`` in ``presets_dir`` (default: the user preset
    folder), never in the installed package unless that folder is named explicitly."""
    from controllers import CONTROLLERS
    from controllers.base import user_presets_dir

    folder = Path(presets_dir) if presets_dir is not None else user_presets_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / CONTROLLERS[controller].PRESET_FILE
    table = json.loads(path.read_text()) if path.exists() else {}
    table[name] = {
        "gains": result["gains"],
        "options": result["controller_options"],
        "source": "agv tune",
        "command": result["command"],
        "seed": result["seed"],
        "cost": result["best_cost"],
        "optimizer": result["optimizer"],
        "cost_definition": result["cost"],
        "on_bound": result["bounds"]["on_bound"],
        "wall_time_s": round(result["wall_time_s"], 3),
        "env": result["env"],
    }
    write_json_atomic(path, table)
    print(f"saved preset {name!r} in {path}")
    return path
