"""Wall time of GA and PSO tuning (population 20, generations 20) against the thesis's.

Thesis Table 4.2: GA 2352.36 s and PSO 4063.89 s (MATLAB/Simulink) for the STSMC, one
simulation per candidate. Here every candidate is scored from the four starts of
``controllers.tuning.START_SEEDS`` (1,600 20-s episodes per search). Target: <= 10 s each on this
project's 2-core machine. Prints a table with every optimizer setting and writes JSON under
``--out``.

    python benchmarks/bench_tuning.py
    python benchmarks/bench_tuning.py --pop 4 --gens 2 --controllers stsmc   # smoke run
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from agv_env.files import write_json_atomic
from controllers.tuning import tune

THESIS_WALL_S = {"ga": 2352.36, "pso": 4063.89}
THESIS_COST = {"ga": 0.808924, "pso": 0.171914}
TARGET_S = 10.0


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pop", type=int, default=20)
    p.add_argument("--gens", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--controllers", nargs="+", default=["stsmc", "fopid", "pid"])
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    tune("stsmc", "ga", pop=4, gens=2, seed=0)  # compile the kernels first: caches are not the subject
    rows = []
    for controller in args.controllers:
        for method in ("ga", "pso"):
            res = tune(controller, method, pop=args.pop, gens=args.gens, seed=args.seed)
            rows.append({"controller": controller, "method": method, "wall_time_s": res["wall_time_s"],
                         "best_cost": res["best_cost"], "evaluations": res["evaluations"],
                         "thesis_wall_time_s": THESIS_WALL_S[method] if controller == "stsmc" else None,
                         "thesis_cost": THESIS_COST[method] if controller == "stsmc" else None,
                         "optimizer": res["optimizer"], "start_seeds": res["cost"]["start_seeds"],
                         "on_bound": res["bounds"]["on_bound"], "met": res["wall_time_s"] <= TARGET_S})
            print(f"{controller} {method}: {res['wall_time_s']:.2f} s, cost {res['best_cost']:.4g}", flush=True)
    result = {"pop": args.pop, "gens": args.gens, "seed": args.seed, "cpus": os.cpu_count(), "rows": rows}
    print("\n" + render_table(result))
    path = Path(args.out) / "bench_tuning.json"
    write_json_atomic(path, result)
    print(f"wrote {path}")
    return rows


def render_table(result: dict[str, Any]) -> str:
    """The wall time and best cost of each search beside the thesis's, then every optimizer setting."""
    lines = ["| controller | method | pop x gens | wall time [s] | thesis [s] | speed-up | best ITAE | thesis ITAE "
             f"| <= {TARGET_S:g} s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        thesis = r["thesis_wall_time_s"]
        up = f"{thesis / r['wall_time_s']:.0f}x" if thesis else "-"
        lines.append(f"| {r['controller']} | {r['method']} | {result['pop']}x{result['gens']} | "
                     f"{r['wall_time_s']:.2f} | {thesis if thesis else '-'} | {up} | {r['best_cost']:.4g} | "
                     f"{r['thesis_cost'] or '-'} | {'yes' if r['met'] else 'NO'} |")
    lines += ["", "optimizer settings:"]
    for method in ("ga", "pso"):
        settings = next((r["optimizer"] for r in result["rows"] if r["method"] == method), None)
        if settings:
            lines.append(f"- {method}: " + "; ".join(f"{k} = {v}" for k, v in settings.items()))
    return "\n".join(lines)


if __name__ == "__main__":
    main(sys.argv[1:])
