"""The benchmark's statistics, as RL evaluation now expects (rliable, Agarwal et al. 2021):
interquartile means (IQM), 95 % stratified-bootstrap confidence intervals and probabilities of
improvement, over (runs x tasks) score matrices whose tasks are the parameter sets (the
bootstrap's strata) and whose runs are a scripted controller's episodes or a learned
controller's training seeds (:func:`score_matrix`). Lower scores are better for every metric.

>>> import numpy as np
>>> iqm_ci(np.arange(1.0, 9.0).reshape(4, 2), reps=200)[0]  # drops 2 values at each end
4.5
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from train.registry import REFERENCE

__all__ = ["BOOTSTRAP_REPS", "STAT_METRICS", "improvement", "iqm_ci", "iqms", "is_learned",
           "probability_of_improvement", "score_matrix", "seeded_global_numpy", "statistics"]

BOOTSTRAP_REPS = 2000
STAT_METRICS = ("lateral_score", "heading_rms", "speed_rms", "steer_tv")


def is_learned(rows: list[dict[str, Any]]) -> bool:
    """Whether the rows are a learned controller's: their runs are training seeds."""
    return any(r.get("train_seed") is not None for r in rows)


def score_matrix(rows: list[dict[str, Any]], key: str, params: Sequence[str]) -> np.ndarray:
    """(runs, tasks) scores of ``key`` of one controller, tasks ``params`` in that order
    (rliable's layout). A scripted controller's runs are its episodes (seeds, sorted); a learned
    controller's runs are its training seeds (sorted), each scoring the mean of ``key`` over its
    episodes of the task: the variation rliable's intervals are about is between independent
    training runs, not between evaluation episodes of one run."""
    if is_learned(rows):
        seeds = sorted({r["train_seed"] for r in rows})
        cols = [[float(np.mean([r[key] for r in rows if r["params"] == p and r["train_seed"] == t])) for t in seeds]
                for p in params]
    else:
        cols = [[r[key] for r in sorted((r for r in rows if r["params"] == p), key=lambda r: r["seed"])]
                for p in params]
    return np.asarray(cols, dtype=float).T


@contextlib.contextmanager
def seeded_global_numpy(seed: int) -> Iterator[None]:
    """numpy's legacy global generator seeded with ``seed`` inside the block and put back after.

    rliable's stratified bootstraps draw their resampling indices from the global
    ``np.random.choice``, not from the ``random_state`` they are given, so without this every CI
    would change from run to run (and with whatever drew from the global state before)."""
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _bootstrap(scores: Any, func: Callable[..., np.ndarray], reps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """rliable's stratified bootstrap (runs resampled within each task): point estimates and the
    95 % percentile CI, (2, k); the same for the same inputs and ``seed``."""
    import warnings

    from rliable import library as rly

    with warnings.catch_warnings(), seeded_global_numpy(seed):
        warnings.simplefilter("ignore", FutureWarning)  # arch deprecates the RandomState rliable passes
        point, ci = rly.get_interval_estimates({"x": scores}, func, reps=reps,
                                               random_state=np.random.RandomState(seed))
    return np.asarray(point["x"], dtype=float), np.asarray(ci["x"], dtype=float).reshape(2, -1)


def iqms(scores: np.ndarray) -> np.ndarray:
    """IQM over runs and tasks of each metric of a (runs, tasks, metrics) array: rliable's
    ``aggregate_iqm``, i.e. scipy's ``trim_mean(x, 0.25)``, by the same arithmetic (cut
    int(n / 4) values at each end, average the rest) without scipy's per-call overhead, which
    would dominate the bootstrap."""
    flat = np.sort(scores.reshape(-1, scores.shape[-1]), axis=0)
    cut = int(0.25 * flat.shape[0])
    return flat[cut:flat.shape[0] - cut].mean(axis=0)


def iqm_ci(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float, float]:
    """IQM of a (runs, tasks) score matrix and its 95 % stratified-bootstrap CI (rliable)."""
    point, ci = _bootstrap(scores[..., None], iqms, reps, seed)
    return float(point[0]), float(ci[0, 0]), float(ci[1, 0])


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X < Y) + P(X = Y) / 2 per task, averaged over tasks, for lower-is-better (runs, tasks)
    scores: rliable's ``probability_of_improvement`` (the Mann-Whitney U statistic over the number
    of pairs) on negated scores, in closed form over all pairs so a bootstrap replicate is cheap."""
    less = (x[:, None, :] < y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return np.array([float(np.mean(less + 0.5 * ties))])


def improvement(x: np.ndarray, y: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float, float]:
    """P(X better than Y) for lower-is-better (runs, tasks) scores, averaged over tasks, with its
    95 % stratified-bootstrap CI (rliable, X's and Y's runs resampled independently)."""
    point, ci = _bootstrap([x, y], probability_of_improvement, reps, seed)
    return float(point[0]), float(ci[0, 0]), float(ci[1, 0])


def _mean_metrics(scores: np.ndarray) -> np.ndarray:
    """IQM of every metric but the last; the last (success, 0/1) is a plain mean, the rate."""
    return np.append(iqms(scores[..., :-1]), np.mean(scores[..., -1]))


def statistics(rows: list[dict[str, Any]], reps: int = BOOTSTRAP_REPS, reference: str = REFERENCE,
               groups: dict[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """The benchmark's statistics from its tidy episode rows (keys ``mode``, ``scenario``,
    ``controller``, ``params``, ``seed``, ``train_seed`` (None for a scripted controller), the
    metrics of :data:`STAT_METRICS` and ``success``).

    :param groups: scenario groups that get an aggregate of their own besides ``all`` (e.g.
        ``{"seen": [...], "unseen": [...]}``: the scenarios learned controllers trained on and not)
    :return: ``per_scenario``: per mode, scenario and controller the IQM and 95 % CI of every
        metric of :data:`STAT_METRICS` and the success rate with its CI (one stratified bootstrap
        for all; a learned controller's over its training seeds); ``improvement``: each learned
        controller's probability of improvement on each other controller (lateral score) with
        its CI; ``aggregate``: per scenario group (``all`` first) and controller the IQM and CI
        over the group's scenarios of the lateral score normalized per (scenario, parameter set)
        by ``reference``'s median there, and its success rate
    """
    out: dict[str, Any] = {"per_scenario": [], "improvement": [], "aggregate": []}
    for mode in sorted({r["mode"] for r in rows}):
        mrows = [r for r in rows if r["mode"] == mode]
        controllers = list(dict.fromkeys(r["controller"] for r in mrows))
        learned = [c for c in controllers if is_learned([r for r in mrows if r["controller"] == c])]
        scenarios = list(dict.fromkeys(r["scenario"] for r in mrows))
        params = list(dict.fromkeys(r["params"] for r in mrows))
        normalized: dict[str, dict[str, np.ndarray]] = {c: {} for c in controllers}
        for scenario in scenarios:
            srows = [r for r in mrows if r["scenario"] == scenario]
            mats = {c: np.stack([score_matrix([r for r in srows if r["controller"] == c], k, params)
                                 for k in (*STAT_METRICS, "success")], axis=-1) for c in controllers}
            for c in controllers:
                point, ci = _bootstrap(mats[c], _mean_metrics, reps, 0)
                entry: dict[str, Any] = {"mode": mode, "scenario": scenario, "controller": c,
                                         "episodes": sum(r["controller"] == c for r in srows),
                                         "runs": int(mats[c].shape[0])}
                for k, key in enumerate(STAT_METRICS):
                    entry[key] = {"iqm": point[k], "ci_low": ci[0, k], "ci_high": ci[1, k]}
                entry["success"] = {"rate": point[-1], "ci_low": ci[0, -1], "ci_high": ci[1, -1]}
                out["per_scenario"].append(entry)
            lateral = {c: mats[c][..., 0] for c in controllers}
            if reference in lateral:
                ref = np.median(lateral[reference], axis=0)  # per task
                for c in controllers:
                    normalized[c][scenario] = lateral[c] / np.maximum(ref, 1e-9)
            for learner in learned:
                for c in controllers:
                    if c != learner:
                        pt, lo, hi = improvement(lateral[learner], lateral[c], reps)
                        out["improvement"].append({"mode": mode, "scenario": scenario, "controller": learner,
                                                   "versus": c, "probability": pt, "ci_low": lo, "ci_high": hi})
        for group, members in {"all": scenarios, **(groups or {})}.items():
            names = [s for s in scenarios if s in members]
            for c in controllers:
                parts = [normalized[c][s] for s in names if s in normalized[c]]
                if not parts:
                    continue
                scores = np.concatenate(parts, axis=1)
                pt, lo, hi = iqm_ci(scores, reps)
                entry = {"mode": mode, "group": group, "scenarios": names, "controller": c,
                         "normalized_lateral_score": {"iqm": pt, "ci_low": lo, "ci_high": hi},
                         "success_rate": float(np.mean([r["success"] for r in mrows
                                                        if r["controller"] == c and r["scenario"] in names]))}
                if c in learned:  # each training seed's own aggregate: the points beside the CI
                    seeds = sorted({r["train_seed"] for r in mrows if r["controller"] == c})
                    entry["per_seed"] = {int(t): float(iqms(scores[k][:, None])[0]) for k, t in enumerate(seeds)}
                out["aggregate"].append(entry)
    return out
