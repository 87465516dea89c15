"""The figures of ``agv bench``, ``agv reproduce`` and ``agv train`` (matplotlib, Agg, written
atomically): time series, the heading-step response, the aggregate with its CIs, the
robustness heatmap and the learning curve. Each takes what it draws; none runs an episode.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agv_env.evaluation import STEP_KEYS, heading_step
from train.registry import REFERENCE
from train.trained import run_args

__all__ = ["plot_aggregate", "plot_curve", "plot_heatmap", "plot_step_response", "plot_time_series", "pyplot",
           "save"]


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, path: Path) -> None:
    from agv_env.files import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    pyplot().close(fig)


def plot_time_series(traces: dict[str, dict[str, Any]], scenario: str, mode: str, path: Path) -> None:
    """Thesis-style figure: reference vs actual heading and speed, lateral and heading errors,
    and both control signals, of one episode per controller (``traces``: a one-episode
    :func:`agv_env.evaluation.rollout` per name; seed 0, thesis vehicle)."""
    plt = pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    for k, (name, tr) in enumerate(traces.items()):
        t, c = tr["t"][:, 0], f"C{k}"
        if k == 0:
            axes[0].plot(t, tr["heading_ref"][:, 0], "k--", lw=1.2, label="reference")
            axes[1].plot(t, tr["speed_ref"][:, 0], "k--", lw=1.2, label="reference")
        axes[0].plot(t, tr["heading"][:, 0], c, lw=1, label=name)
        axes[1].plot(t, tr["speed"][:, 0], c, lw=1, label=name)
        axes[2].plot(t, tr["lateral_error"][:, 0], c, lw=1, label=name)
        axes[2].plot(t, tr["heading_error"][:, 0], c, lw=0.8, ls=":")
        axes[3].plot(t, tr["u_steer"][:, 0], c, lw=0.8, label=name)
        axes[4].plot(t, tr["u_drive"][:, 0], c, lw=0.8, label=name)
    unit = "V" if mode != "ideal" else "rad, m/s^2"
    for ax, label in zip(axes, ("heading [rad]", "speed [m/s]", "lateral error [m]\n(dotted: heading [rad])",
                                f"u_steer [{unit}]", f"u_drive [{unit}]")):
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{scenario}, thesis vehicle, {mode} mode, seed 0", fontsize=10)
    fig.tight_layout()
    save(fig, path)


def plot_step_response(traces: dict[str, dict[str, Any]], path: Path) -> dict[str, dict[str, float]]:
    """Heading-step response (normalized heading) of each controller with its 10-90 % rise,
    2 % settling time and overshoot marked; returns those figures."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    marks: dict[str, dict[str, float]] = {}
    for k, (name, tr) in enumerate(traces.items()):
        n = int(tr["length"][0]) + 1
        t, y = tr["t"][:n, 0], tr["heading"][:n, 0]
        y0, yf = float(y[0]), float(tr["heading_ref"][0, 0])
        z = (y - y0) / (yf - y0)
        info = heading_step(tr, 0)
        marks[name] = {key: info[key] for key in STEP_KEYS}
        c = f"C{k}"
        ax.plot(t, z, c, lw=1.2, label=f"{name}: rise {info['rise_time']:.2f} s, settle {info['settling_time']:.2f} s, "
                f"overshoot {info['overshoot']:.1f} %")
        for level in (0.1, 0.9):
            j = int(np.argmax(z >= level))
            if z[j] >= level:
                ax.plot(t[j], z[j], "o", color=c, ms=4)
        if np.isfinite(info["settling_time"]):
            ax.axvline(t[0] + info["settling_time"], color=c, ls=":", lw=0.8)
        ax.plot(info["peak_time"], (info["peak"] - y0) / (yf - y0), "v", color=c, ms=5)
    ax.axhspan(0.98, 1.02, color="0.85", zorder=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heading / step [-]")
    ax.set_title("heading step (constant_heading, pi/8): dots 10 % / 90 %, triangle the peak, dotted settling",
                 fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)
    return marks


def plot_aggregate(stats: dict[str, Any], mode: str, path: Path) -> None:
    """IQM of the normalized lateral score per controller with its 95 % CI, one panel per
    scenario group (all; seen and unseen in training); a learned controller's CI is over its
    training seeds, and each seed's own aggregate is a point beside it."""
    plt = pyplot()
    groups = list(dict.fromkeys(a.get("group", "all") for a in stats["aggregate"] if a["mode"] == mode))
    order = sorted((a for a in stats["aggregate"] if a["mode"] == mode and a.get("group", "all") == "all"),
                   key=lambda a: a["normalized_lateral_score"]["iqm"])
    names = [a["controller"] for a in order]
    fig, axes = plt.subplots(1, len(groups), figsize=(5.2 * len(groups) + 1.5, 0.4 * len(names) + 1.4),
                             squeeze=False, sharey=True)
    for ax, group in zip(axes[0], groups):
        by = {a["controller"]: a for a in stats["aggregate"] if a["mode"] == mode and a.get("group", "all") == group}
        for k, name in enumerate(names):
            if name not in by:
                continue
            a, e = by[name], by[name]["normalized_lateral_score"]
            learned = "per_seed" in a
            ax.errorbar(e["iqm"], k, xerr=[[e["iqm"] - e["ci_low"]], [e["ci_high"] - e["iqm"]]], fmt="o",
                        color="C3" if learned else "C0", capsize=3)
            if learned:
                pts = list(a["per_seed"].values())
                ax.scatter(pts, [k + 0.25] * len(pts), s=10, color="C3", alpha=0.6, marker="|")
        ax.axvline(1.0, color="0.5", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.grid(alpha=0.3, axis="x")
        scen: list[str] = next((a["scenarios"] for a in by.values()), [])
        ax.set_title(f"{group}: {', '.join(scen)}" if group != "all" else "all scenarios", fontsize=8, wrap=True)
    axes[0, 0].set_yticks(range(len(names)), names)
    fig.supxlabel(f"lateral score / {REFERENCE}'s median (IQM, 95 % CI; learned: over training seeds, "
                  "ticks the seeds; lower is better)", fontsize=8)
    fig.suptitle(f"aggregate over scenarios and parameter sets ({mode})", fontsize=9)
    fig.tight_layout()
    save(fig, path)


def plot_heatmap(data: dict[str, Any], path: Path) -> None:
    """Robustness grid (:func:`train.bench.robustness`): per controller a panel of the success
    rate and one of the median lateral RMS over mass x cornering stiffness. Each metric has one
    colour scale for every controller (the lateral RMS a log scale over all of them), and the
    cell text is black or white by the cell's brightness."""
    import matplotlib
    from matplotlib.colors import LogNorm, Normalize

    plt = pyplot()
    names = list(data["controllers"])
    if not names:
        return
    lateral = np.array([data["controllers"][n]["lateral_rms"] for n in names], dtype=float)
    ok = lateral[np.isfinite(lateral) & (lateral > 0)]
    lo, hi = (float(ok.min()), float(ok.max())) if ok.size else (1e-3, 1.0)
    norms = {"success": Normalize(0.0, 1.0), "lateral_rms": LogNorm(lo, max(hi, lo * 1.01))}
    fig, axes = plt.subplots(2, len(names), figsize=(3.4 * len(names) + 1.5, 6.6), squeeze=False, layout="constrained")
    for row, (key, label, cmap) in enumerate((("success", "success rate", "RdYlGn"),
                                              ("lateral_rms", "lateral RMS [m]", "viridis_r"))):
        cm = matplotlib.colormaps[cmap]
        im = None
        for k, name in enumerate(names):
            ax = axes[row, k]
            z = np.asarray(data["controllers"][name][key], dtype=float)
            im = ax.imshow(np.ma.masked_invalid(z), origin="lower", cmap=cm, norm=norms[key])
            for (i, j), v in np.ndenumerate(z):
                if np.isfinite(v):
                    r, g, b, _ = cm(norms[key](v))
                    ink = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
                    ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color=ink)
                else:
                    ax.text(j, i, "-", ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(data["stiffness_scale"])), [f"{s:g}" for s in data["stiffness_scale"]])
            ax.set_yticks(range(len(data["mass_scale"])), [f"{s:g}" for s in data["mass_scale"]])
            ax.set_xlabel("cornering stiffness x", fontsize=8)
            if k == 0:
                ax.set_ylabel("mass x", fontsize=8)
            ax.set_title(f"{name}: {label}", fontsize=9)
        fig.colorbar(im, ax=list(axes[row]), shrink=0.9, label=label)
    fig.suptitle(f"robustness on {data['scenario']} ({data['seeds']} seeds per cell; one colour scale per row)",
                 fontsize=10)
    save(fig, path)


def plot_curve(run_dir: Path) -> Path | None:
    """``curve.png``: the evaluation return and episode length on held-aside roads against
    timesteps (from the evaluation callback's ``eval/evaluations.npz``); None without matplotlib
    or evaluations."""
    try:
        plt = pyplot()
    except ImportError:
        return None
    path = run_dir / "eval" / "evaluations.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    steps, ret, length = data["timesteps"], data["results"], data["ep_lengths"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ax1.plot(steps, ret.mean(axis=1), color="C0")
    ax1.fill_between(steps, ret.min(axis=1), ret.max(axis=1), color="C0", alpha=0.2)
    ax1.set_ylabel("evaluation return")
    algo = str(run_args(run_dir).get("algo", "ppo")).upper()
    ax1.set_title(f"{algo} on held-aside episodes ({ret.shape[1]} per point: mean, min-max)", fontsize=9)
    ax2.plot(steps, length.mean(axis=1), color="C1")
    ax2.set_ylabel("episode length [steps]")
    ax2.set_xlabel("env steps")
    fig.tight_layout()
    out = run_dir / "curve.png"
    save(fig, out)
    return out
