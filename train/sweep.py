"""``agv sweep``: training runs of (algorithm x seed x optional config grid) as Ray Tune trials.

    agv sweep --algos ppo sac td3 --seeds 0 1 2 3 4 --config train/configs/voltage.json --out runs/sweep
    agv sweep --algos ppo --seeds 0 1 --grid '{"learning_rate": [1e-4, 3e-4]}' --out runs/lr
    agv sweep --resume --out runs/sweep               # after a kill: every unfinished trial goes on
    agv sweep ... --address ray://head:10001          # join an existing Ray cluster instead

Every trial is an ordinary ``agv train`` run folder, ``<out>/runs/<algo>__s<seed>[__g<k>]/``,
with its checkpoints, ``training.json`` and ``--resume`` (:mod:`train.learn`). By default Ray
starts in-process on this machine (no set-up), with every CPU and trials of ``--cpus-per-trial``
CPUs each, as many at a time as fit; each trial sets torch's and numba's thread counts to its
CPUs, so trials never oversubscribe the cores. A trial that raises is reported (``sweep.json``,
the printed table) and the others go on. A killed sweep resumes with ``--resume``: Ray Tune
restores the experiment, and each unfinished trial continues its run folder from its last
checkpoint, so at most one checkpoint interval is lost per trial and every trial ends at exactly
its requested steps.

The fields of ``--config`` (a ``agv train`` JSON file) are each trial's, with ``algo`` and
``seed`` set per trial and the ``--grid`` values on top; a grid is a JSON object of field ->
list of values, and every combination is a configuration (``g0``, ``g1``, ...; the table in
``sweep.json`` says which is which).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from agv_env.files import write_json_atomic
from train.learn import ALGOS, TrainArgs, validate

__all__ = ["SweepArgs", "sweep", "trial_configs"]

TUNE_DIR = "tune"  # Ray Tune's experiment state under --out
EXPERIMENT = "sweep"


@dataclasses.dataclass
class SweepArgs:
    """One sweep (the flags of ``agv sweep``)."""

    algos: list[str] = dataclasses.field(default_factory=lambda: ["ppo"])
    seeds: list[int] = dataclasses.field(default_factory=lambda: [0])
    config: str | None = None  #: an ``agv train`` JSON file: every trial's fields
    grid: dict[str, list[Any]] = dataclasses.field(default_factory=dict)  #: field -> values
    out: str = "runs/sweep"
    address: str | None = None  #: an existing Ray cluster (None: start one in this process)
    cpus_per_trial: int = 1


def trial_configs(args: SweepArgs) -> list[dict[str, Any]]:
    """Every trial: its name, its ``TrainArgs`` fields and its grid point, validated (a bad field or
    value raises ValueError naming the trial)."""
    base: dict[str, Any] = {}
    if args.config:
        try:
            base = json.loads(Path(args.config).read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read config {args.config!r}: {exc}") from exc
    names = {f.name for f in dataclasses.fields(TrainArgs)}
    unknown = sorted((set(base) | set(args.grid)) - names)
    if unknown:
        raise ValueError(f"unknown TrainArgs field(s) {unknown}; valid: {', '.join(sorted(names))}")
    for key, values in args.grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"grid[{key!r}] must be a non-empty list of values, got {values!r}")
    if not args.algos or not args.seeds:
        raise ValueError("a sweep needs at least one algorithm and one seed")
    points = [dict(zip(args.grid, combo)) for combo in itertools.product(*args.grid.values())] or [{}]
    out = Path(args.out).resolve() / "runs"
    trials = []
    for algo in args.algos:
        if algo not in ALGOS:
            raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGOS)}")
        for k, point in enumerate(points):
            for seed in args.seeds:
                name = f"{algo}__s{seed}" + (f"__g{k}" if args.grid else "")
                fields = {**base, **point, "algo": algo, "seed": int(seed), "out": str(out), "progress_bar": False}
                try:
                    validate(TrainArgs(**fields))
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"trial {name}: {exc}") from exc
                trials.append({"name": name, "grid": k if args.grid else None, "point": point, "args": fields})
    return trials


def _trial(config: dict[str, Any]) -> None:
    """One Ray Tune trial: train (or resume, or find finished) its run folder, then report."""
    import numba
    import torch
    from ray import tune

    from train.learn import train

    threads = int(config["threads"])
    torch.set_num_threads(threads)
    numba.set_num_threads(max(1, min(threads, int(numba.config.NUMBA_NUM_THREADS))))  # type: ignore[attr-defined]
    trial = config["trial"]
    args = TrainArgs(**trial["args"])
    run_dir = Path(args.out) / trial["name"]
    if not (run_dir / "training.json").is_file():
        if (run_dir / "args.json").is_file():  # a restored trial: its run goes on from its checkpoint
            train(args, resume=run_dir, command=config["command"])
        else:
            train(args, command=config["command"], name=trial["name"])
    record = json.loads((run_dir / "training.json").read_text())
    tune.report({"num_timesteps": record["num_timesteps"], "wall_s": record["wall_s"], "run_dir": str(run_dir)})


def _init_ray(args: SweepArgs) -> None:
    import ray

    if ray.is_initialized():
        return
    # trials import the package from the driver's interpreter and paths, cluster or not
    env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
    if args.address:
        ray.init(address=args.address, runtime_env=env, log_to_driver=False)
    else:
        ray.init(num_cpus=os.cpu_count() or 1, include_dashboard=False, runtime_env=env, log_to_driver=False,
                 configure_logging=False)


def sweep(args: SweepArgs, resume: bool = False, command: str | None = None) -> dict[str, Any]:
    """Run (or with ``resume`` continue) a sweep; writes ``<out>/sweep.json`` and returns it.

    :return: ``trials``: per trial its name, algorithm, seed, grid point, status (``done`` or
        ``error``), run folder, timesteps, wall time and error; ``wall_s``: the sweep's wall time
        (this session)
    """
    from ray import tune

    out = Path(args.out).resolve()
    state = out / TUNE_DIR / EXPERIMENT
    if resume:
        try:
            saved = json.loads((out / "sweep_args.json").read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{str(out)!r} is not a sweep folder (no readable sweep_args.json): {exc}") from exc
        args = dataclasses.replace(SweepArgs(**saved), address=args.address)
        if not state.is_dir():
            raise ValueError(f"{str(out)!r} has no Ray Tune state to resume ({state})")
    elif (out / "sweep_args.json").exists():
        raise ValueError(f"{str(out)!r} already holds a sweep: resume it with --resume, or give another --out")
    trials = trial_configs(args)
    if args.cpus_per_trial < 1:
        raise ValueError(f"cpus_per_trial must be >= 1, got {args.cpus_per_trial}")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "sweep_args.json", dataclasses.asdict(args))
    start = time.perf_counter()
    _init_ray(args)
    trainable = tune.with_resources(_trial, {"cpu": args.cpus_per_trial})
    space = {"trial": tune.grid_search(trials), "threads": args.cpus_per_trial, "command": command}
    if resume:
        tuner = tune.Tuner.restore(str(state), trainable, resume_unfinished=True, resume_errored=False,
                                   restart_errored=False, param_space=space)
    else:
        tuner = tune.Tuner(trainable, param_space=space,
                           run_config=tune.RunConfig(name=EXPERIMENT, storage_path=str(out / TUNE_DIR),
                                                     failure_config=tune.FailureConfig(max_failures=0),
                                                     verbose=0))
    grid = tuner.fit()
    rows = []
    for result in (grid[i] for i in range(len(grid))):
        trial = (result.config or {})["trial"]
        metrics = result.metrics or {}
        error = None if result.error is None else f"{type(result.error).__name__}: {result.error}"
        rows.append({"name": trial["name"], "algo": trial["args"]["algo"], "seed": trial["args"]["seed"],
                     "grid": trial["grid"], "point": trial["point"], "status": "error" if error else "done",
                     "run_dir": str(Path(trial["args"]["out"]) / trial["name"]),
                     "num_timesteps": metrics.get("num_timesteps"), "wall_s": metrics.get("wall_s"),
                     "error": error and error.strip().splitlines()[-1][:500]})
    rows.sort(key=lambda r: r["name"])
    summary = {"trials": rows, "wall_s": round(time.perf_counter() - start, 1), "resumed": resume,
               "cpus_per_trial": args.cpus_per_trial, "address": args.address}
    write_json_atomic(out / "sweep.json", summary)
    return summary


def table(summary: dict[str, Any]) -> str:
    lines = ["| trial | status | steps | wall [s] | run folder / error |", "|---|---|---|---|---|"]
    for r in summary["trials"]:
        where = r["run_dir"] if r["status"] == "done" else r["error"]
        steps = f"{r['num_timesteps']:,}" if r["num_timesteps"] is not None else "-"
        wall = f"{r['wall_s']:.0f}" if r["wall_s"] is not None else "-"
        lines.append(f"| {r['name']} | {r['status']} | {steps} | {wall} | {where} |")
    return "\n".join(lines)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    d = SweepArgs()
    ap.add_argument("--algos", nargs="+", default=d.algos, metavar="ALGO", help=f"algorithms ({', '.join(ALGOS)})")
    ap.add_argument("--seeds", nargs="+", type=int, default=d.seeds, help="training seeds of every configuration")
    ap.add_argument("--config", default=None, help="an agv train JSON config: every trial's fields")
    ap.add_argument("--grid", type=json.loads, default={},
                    help='JSON object of TrainArgs field -> list of values, e.g. \'{"learning_rate": [1e-4, 3e-4]}\'')
    ap.add_argument("--out", default=d.out, help="sweep folder: runs/, tune/ (Ray Tune's state), sweep.json")
    ap.add_argument("--address", default=None, help="an existing Ray cluster to join (default: a local one)")
    ap.add_argument("--cpus-per-trial", type=int, default=d.cpus_per_trial,
                    help="CPUs (and torch / numba threads) of each trial")
    ap.add_argument("--resume", action="store_true", help="continue the sweep in --out after an interruption")


def args_from_namespace(ns: argparse.Namespace) -> SweepArgs:
    """The SweepArgs of a parsed ``agv sweep`` command line."""
    return SweepArgs(algos=ns.algos, seeds=ns.seeds, config=ns.config, grid=ns.grid, out=ns.out, address=ns.address,
                     cpus_per_trial=ns.cpus_per_trial)


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    import shlex

    command = None if argv is None else "agv " + shlex.join(argv)
    try:
        import ray  # noqa: F401
    except ImportError:
        print("agv sweep: error: Ray Tune is not installed: pip install 'agv-env[sweep]'", file=sys.stderr)
        return 2
    args = args_from_namespace(ns)
    try:
        summary = sweep(args, resume=ns.resume, command=command)
    except ValueError as exc:
        print(f"agv sweep: error: {exc}", file=sys.stderr)
        return 2
    print(table(summary))
    failed = sum(r["status"] == "error" for r in summary["trials"])
    print(f"\n{len(summary['trials'])} trials ({failed} failed) in {summary['wall_s']:.0f} s -> {args.out}/sweep.json")
    return 1 if failed else 0
