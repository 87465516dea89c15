"""``agv reproduce``: the thesis's Tables 4.4 and 4.5 and its perturbed case beside the project's
figures for the same cases, in two settings.

    agv reproduce --out repro_out

- **thesis-faithful**: linear tyres, ``ideal`` actuators (the steering angle and acceleration
  applied as commanded, within their limits), the thesis's own gains (Table 4.2 presets
  ``thesis-ga``/``thesis-pso``) and its heading-only loop (no lateral guidance,
  ``lateral_gain=0``);
- **realistic**: the default atan tyres, ``voltage`` mode (both DC motors, their current and
  voltage limits), the project's re-tuned presets (``ga``/``pso``) with lateral guidance.

Table 4.4's metric is not defined in the thesis ("angle error", "velocity error", one number per
controller); this report uses the RMS of the error over the episode (time-weighted, as
:func:`agv_env.metrics.rms`) and also gives the mean absolute error. Table 4.5 is the heading step
of Test Case 2 (theta_d = pi/8 from psi(0) = 0), measured like MATLAB's ``stepinfo``.
Every episode starts without initial-state noise, so each number is one deterministic run.
Writes ``reproduction.md``, ``reproduction.json`` and two plots into ``--out`` (same rules as
``agv bench``: a non-empty folder only with ``--force``, swapped in whole at the end).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.evaluation import STEP_KEYS, heading_step
from agv_env.files import atomic_folder
from train.outputs import check_out, finite_json
from train.plots import pyplot, save

THESIS_TABLE_44 = {  # Table 4.4: angle error, velocity error (metric undefined)
    "stsmc-ga": (0.0026, 0.0212), "stsmc-pso": (0.0006, 0.0007),
    "fopid-ga": (0.0031, 0.0538), "fopid-pso": (0.0011, 0.0055),
}
THESIS_PERTURBED = {"stsmc-pso": (0.0004, 0.0008)}  # m = 1500 kg, C = 40000 N/rad (text below Table 4.4)
THESIS_TABLE_45 = {  # rise time [s], settling time [s], max. overshoot (the thesis gives "sec")
    "stsmc-pso": (0.0313, 0.21673, 0.00821), "stsmc-ga": (0.1653, 0.39025, 0.0295),
    "fopid-ga": (0.2001, 0.6821, 0.8645),
}
CONTROLLERS = ("stsmc-ga", "stsmc-pso", "fopid-ga", "fopid-pso")
SETTINGS: dict[str, dict[str, Any]] = {
    "thesis-faithful": {"env": {"tyre_model": "linear", "action_mode": "ideal"}, "preset": "thesis-{}",
                        "controller": {"lateral_gain": 0.0}},
    "realistic": {"env": {"tyre_model": "atan", "action_mode": "voltage"}, "preset": "{}", "controller": {}},
}
HORIZON = 20.0  # [s], Test Case 2's 0 <= t <= 20 s
STANDARD_GRAVITY = 9.80665  # [m/s^2]


def _controller(name: str, setting: str) -> Any:
    from controllers import CONTROLLERS as CLASSES

    kind, _, method = name.partition("-")
    spec = SETTINGS[setting]
    return CLASSES[kind].from_preset(spec["preset"].format(method), action_mode=spec["env"]["action_mode"],
                                     **spec["controller"])


def _run(name: str, setting: str, scenario: str, params: str, **options: Any) -> dict[str, Any]:
    from agv_env.evaluation import rollout

    return rollout(_controller(name, setting), [0], scenario=scenario, params=params, horizon=HORIZON,
                   initial_noise=0.0, **SETTINGS[setting]["env"], **options)


def _errors(tr: dict[str, Any]) -> dict[str, float]:
    from agv_env.metrics import rms

    n = int(tr["length"][0]) + 1
    t = tr["t"][:n, 0]
    he, se = tr["heading_error"][:n, 0], tr["speed_error"][:n, 0]
    return {"heading_rms": rms(t, he), "speed_rms": rms(t, se),
            "heading_mae": float(np.trapezoid(np.abs(he), t) / (t[-1] - t[0])),
            "speed_mae": float(np.trapezoid(np.abs(se), t) / (t[-1] - t[0])),
            "lateral_rms": rms(t, tr["lateral_error"][:n, 0]), "kept_on_path": not bool(tr["terminated"][0])}


def _step(tr: dict[str, Any]) -> dict[str, float]:
    info = heading_step(tr, 0)  # from psi(0) = 0: the episodes start without noise
    return {k: info[k] for k in STEP_KEYS}


def facts() -> dict[str, Any]:
    """The physical limits behind the largest differences (see the report)."""
    from controllers import STSMC

    c1 = STSMC.presets()["thesis-pso"]["gains"]["C1"]
    turn_rate = (math.pi / 8) / 0.2  # [rad/s]: pi/8 in Table 4.5's 0.2 s settling
    return {"thesis_pso_C1": c1, "rise_time_bound_s": math.log(9.0) / c1,
            "turn_lateral_accel_g": 30.0 * turn_rate / STANDARD_GRAVITY,
            "literal_amplitude_rad": 5.0, "literal_peak_lateral_accel_g": 30.0 * 5.0 / STANDARD_GRAVITY}


def reproduce() -> dict[str, Any]:
    """Every case in both settings; the traces of the plots under ``"traces"``."""
    out: dict[str, Any] = {"table_4_4": {}, "perturbed": {}, "table_4_5": {}, "literal": {}, "traces": {}}
    for setting in SETTINGS:
        for name in CONTROLLERS:
            tr = _run(name, setting, "sine_heading", "thesis")
            out["table_4_4"][f"{setting}/{name}"] = _errors(tr)
            out["traces"][f"sine/{setting}/{name}"] = tr
            out["perturbed"][f"{setting}/{name}"] = _errors(_run(name, setting, "sine_heading", "thesis_perturbed"))
            tr = _run(name, setting, "constant_heading", "thesis")
            out["table_4_5"][f"{setting}/{name}"] = {**_step(tr), **_errors(tr)}
            out["traces"][f"step/{setting}/{name}"] = tr
    tr = _run("stsmc-pso", "thesis-faithful", "sine_heading", "thesis", thesis_literal=True)
    out["literal"] = {**_errors(tr), "heading_ref_peak": float(np.max(np.abs(tr["heading_ref"][:, 0])))}
    out["facts"] = facts()
    return out


def _f(x: float, fmt: str = ".4f") -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:{fmt}}"


def markdown(res: dict[str, Any]) -> str:
    fa = res["facts"]
    t44, pert, t45 = res["table_4_4"], res["perturbed"], res["table_4_5"]
    lines = ["# Reproduction of the thesis's Tables 4.4 and 4.5", "", __doc__.split("\n\n", 2)[2].split("\nWrites")[0],
             "", "## Table 4.4: Test Case 1, theta_d = 5 deg sin(t), 30 m/s, thesis vehicle", "",
             "| controller | thesis angle / velocity error | faithful: heading RMS [rad] / speed RMS [m/s] "
             "(mean abs) | realistic: heading RMS / speed RMS (mean abs) |", "|---|---|---|---|"]
    for c in CONTROLLERS:
        th = THESIS_TABLE_44[c]
        cells = [f"{_f(t44[f'{s}/{c}']['heading_rms'])} / {_f(t44[f'{s}/{c}']['speed_rms'])} "
                 f"({_f(t44[f'{s}/{c}']['heading_mae'])} / {_f(t44[f'{s}/{c}']['speed_mae'])})" for s in SETTINGS]
        lines.append(f"| {c} | {th[0]} / {th[1]} | " + " | ".join(cells) + " |")
    lines += ["", "## Perturbed case: m = 1500 kg, C_af = C_ar = 40000 N/rad (`thesis_perturbed`), Test Case 1", "",
              "| controller | thesis | faithful: heading RMS / speed RMS | realistic: heading RMS / speed RMS |",
              "|---|---|---|---|"]
    for c in CONTROLLERS:
        tp = THESIS_PERTURBED.get(c)
        cells = [f"{_f(pert[f'{s}/{c}']['heading_rms'])} / {_f(pert[f'{s}/{c}']['speed_rms'])}" for s in SETTINGS]
        lines.append(f"| {c} | {f'{tp[0]} / {tp[1]}' if tp else '-'} | " + " | ".join(cells) + " |")
    lines += ["", "## Table 4.5: Test Case 2, heading step pi/8 at 30 m/s", "",
              "| controller | thesis rise / settling / overshoot | faithful: rise [s] / settling [s] / overshoot [%] "
              "| realistic: rise / settling / overshoot |", "|---|---|---|---|"]
    for c in CONTROLLERS:
        t5 = THESIS_TABLE_45.get(c)
        cells = [f"{_f(t45[f'{s}/{c}']['rise_time'], '.3f')} / {_f(t45[f'{s}/{c}']['settling_time'], '.3f')} / "
                 f"{_f(t45[f'{s}/{c}']['overshoot'], '.2f')}" for s in SETTINGS]
        lines.append(f"| {c} | {' / '.join(map(str, t5)) if t5 else '-'} | " + " | ".join(cells) + " |")
    lit = res["literal"]
    lines += ["", "## Why the numbers differ", "",
              f"- **Rise time.** On the surface s = C1 e + e' the heading error, once sliding, decays like "
              f"exp(-C1 t), so a 10-90 % rise takes at least ln 9 / C1 = {fa['rise_time_bound_s']:.2f} s for the "
              f"thesis's PSO gain C1 = {fa['thesis_pso_C1']:g}; Table 4.5 gives 0.0313 s. STSMC-PSO's rise "
              f"here: {_f(t45['thesis-faithful/stsmc-pso']['rise_time'], '.2f')} s thesis-faithful, "
              f"{_f(t45['realistic/stsmc-pso']['rise_time'], '.2f')} s realistic, as the bound says.",
              f"- **Settling in 0.2 s.** Turning pi/8 in 0.2 s at 30 m/s needs a yaw rate of 1.96 rad/s, a lateral "
              f"acceleration of {fa['turn_lateral_accel_g']:.1f} g; tyres give about 1 g and the steering stops "
              "limit the yaw rate long before that.",
              f"- **'5 sin(t)'.** Read literally, an amplitude of 5 rad (286 degrees): following it at 30 m/s "
              f"needs a peak lateral acceleration of {fa['literal_peak_lateral_accel_g']:.1f} g. With the literal "
              f"amplitude the thesis-faithful STSMC-PSO run {'stays on' if lit['kept_on_path'] else 'leaves'} the "
              f"path (heading RMS {_f(lit['heading_rms'])} rad before it ends). The tables above use 5 degrees.",
              f"- **Table 4.4's metric** is undefined; RMS and mean absolute errors are both given. Thesis-faithful, "
              f"STSMC-PSO's heading RMS is {_f(t44['thesis-faithful/stsmc-pso']['heading_rms'])} rad against the "
              f"thesis's 0.0006; realistic, {_f(t44['realistic/stsmc-pso']['heading_rms'])} rad: the steering "
              "motor's lag and the lateral guidance (which trades heading error for lateral error) cost an order "
              "of magnitude. The ideal actuators hold the constant speed exactly, so "
              "the faithful speed errors are zero where the thesis reports 0.0007-0.054 from its own drive model.",
              "- **Overshoot 'sec'.** Table 4.5 gives overshoot in seconds; it is a percentage here.",
              "- **Thesis-faithful vs realistic.** The ideal actuators apply the commanded angle instantly; "
              "the motors of the realistic setting add the servo lag and the current limit, which the re-tuned "
              "presets and the lateral guidance are designed for. The thesis's own gains were tuned for its "
              "Simulink model and do not transfer to the motor model (see benchmarks/results/controllers.md).", ""]
    return "\n".join(lines)


def plot(res: dict[str, Any], key: str, path: Path, title: str) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for col, setting in enumerate(SETTINGS):
        for k, c in enumerate(CONTROLLERS):
            tr = res["traces"][f"{key}/{setting}/{c}"]
            t = tr["t"][:, 0]
            if k == 0:
                axes[0, col].plot(t, tr["heading_ref"][:, 0], "k--", lw=1.2, label="reference")
                axes[1, col].plot(t, tr["speed_ref"][:, 0], "k--", lw=1.2, label="reference")
            axes[0, col].plot(t, tr["heading"][:, 0], f"C{k}", lw=1, label=c)
            axes[1, col].plot(t, tr["speed"][:, 0], f"C{k}", lw=1, label=c)
        axes[0, col].set_title(setting, fontsize=9)
        axes[1, col].set_xlabel("t [s]")
    axes[0, 0].set_ylabel("heading [rad]")
    axes[1, 0].set_ylabel("speed [m/s]")
    axes[0, 0].legend(fontsize=7)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save(fig, path)


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    out = Path(ns.out)
    try:
        check_out(out, ns.force)
    except ValueError as exc:
        print(f"agv reproduce: error: {exc}", file=sys.stderr)
        return 2
    res = reproduce()
    with atomic_folder(out) as tmp:
        text = markdown(res)
        (tmp / "reproduction.md").write_text(text)
        (tmp / "reproduction.json").write_text(json.dumps(finite_json({k: v for k, v in res.items() if k != "traces"}),
                                                           indent=1, allow_nan=False))
        if not ns.no_plots:
            plot(res, "sine", tmp / "reproduction_sine.png", "Test Case 1: theta_d = 5 deg sin(t), thesis vehicle")
            plot(res, "step", tmp / "reproduction_step.png", "Test Case 2: heading step pi/8")
    print(f"-> {out}/reproduction.md" if ns.quiet else text)
    return 0


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", default="repro_out", help="output folder (refused if not empty, unless --force)")
    ap.add_argument("--force", action="store_true", help="replace a non-empty --out")
    ap.add_argument("--no-plots", action="store_true", help="no PNG files")
    ap.add_argument("--quiet", action="store_true", help="print only where the report went")
