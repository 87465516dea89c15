"""The benchmark's statistics against rliable's own functions, on (runs x tasks) matrices built
by hand from a ``results.csv`` of known rows; and the report's tables read back against the CSV.

The rows give every parameter set (task) its own scale, so a transposed score matrix, a
bootstrap that ignores the strata, or a normalization by the wrong median changes the numbers.
"""

from __future__ import annotations

import csv
import io
import re
import warnings

import numpy as np
import pytest
from scipy import stats as sps

from train.report import summary_table, write_csv
from train.stats import STAT_METRICS, statistics

REPS = 300
SEEDS = 7
PARAMS = ("thesis", "thesis_perturbed", "randomized")
SCENARIOS = ("circle", "figure_eight")
CONTROLLERS = ("stsmc-pso", "pid-pso", "ppo")


TRAIN_SEEDS = 3  # ppo's training runs, each evaluated on every episode


def _rows() -> list[dict[str, object]]:
    """Known episodes: per (controller, scenario, task) a scale, times seeded noise; a few
    failures. ``ppo`` is a learned controller: every episode once per training seed, each seed
    with its own offset."""
    rng = np.random.default_rng(42)
    rows = []
    for c_i, c in enumerate(CONTROLLERS):
        for s_i, s in enumerate(SCENARIOS):
            for p_i, p in enumerate(PARAMS):
                scale = (1 + c_i) * (1 + 3 * p_i) * (1 + s_i)  # the tasks differ by up to 7x
                for train_seed in (range(TRAIN_SEEDS) if c == "ppo" else [None]):
                    offset = 1.0 if train_seed is None else 1.0 + 0.5 * train_seed
                    for seed in reversed(range(SEEDS)):  # out of order: the matrix must sort by seed
                        success = not (c == "pid-pso" and seed == 3 and p == "randomized") and \
                            not (train_seed == 2 and seed == 0)
                        row: dict[str, object] = {"controller": c, "mode": "voltage", "scenario": s, "params": p,
                                                  "train_seed": train_seed, "seed": seed, "success": success}
                        for k, key in enumerate(STAT_METRICS):
                            row[key] = float(offset * scale * (k + 1) * rng.uniform(0.5, 1.5))
                        rows.append(row)
    return rows


def _from_csv(rows: list[dict[str, object]]) -> list[dict[str, object]]:
    """The rows as the benchmark writes and a reader parses them (an empty ``train_seed``: a
    scripted controller)."""
    parsed = []
    for r in csv.DictReader(io.StringIO(write_csv(rows))):
        parsed.append({**r, "seed": int(r["seed"]), "success": r["success"] == "True",
                       "train_seed": int(r["train_seed"]) if r["train_seed"] else None,
                       **{k: float(r[k]) for k in STAT_METRICS}})
    return parsed


def _matrix(rows: list[dict[str, object]], controller: str, scenario: str, key: str) -> np.ndarray:
    """(runs, tasks = parameter sets), by hand: a scripted controller's runs are its seeds, ppo's
    its training seeds, each the mean over its episodes."""
    if controller == "ppo":
        m = np.zeros((TRAIN_SEEDS, len(PARAMS)))
        for t in range(TRAIN_SEEDS):
            for p_i, p in enumerate(PARAMS):
                m[t, p_i] = np.mean([float(r[key]) for r in rows  # type: ignore[arg-type]
                                     if r["controller"] == "ppo" and r["scenario"] == scenario and r["params"] == p
                                     and r["train_seed"] == t])
        return m
    m = np.zeros((SEEDS, len(PARAMS)))
    for r in rows:
        if r["controller"] == controller and r["scenario"] == scenario:
            m[int(r["seed"]), PARAMS.index(str(r["params"]))] = float(r[key])  # type: ignore[arg-type]
    return m


def _rliable_interval(scores: object, func: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rliable's point estimates and 95 % CIs, with its resampling drawn from the global numpy
    generator seeded as the benchmark seeds it (``np.random.seed(0)``)."""
    from rliable import library as rly

    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(0)  # noqa: NPY002
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            point, ci = rly.get_interval_estimates({"x": scores}, func, reps=REPS,
                                                   random_state=np.random.RandomState(0))
    finally:
        np.random.set_state(state)  # noqa: NPY002
    ci = np.asarray(ci["x"], dtype=float).reshape(2, -1)
    return np.ravel(point["x"]), ci[0], ci[1]


@pytest.fixture(scope="module")
def case() -> tuple[list[dict[str, object]], dict[str, object]]:
    rows = _from_csv(_rows())
    return rows, statistics(rows, reps=REPS)


def test_statistics_are_reproducible(case) -> None:  # type: ignore[no-untyped-def]
    rows, res = case
    np.random.seed(123)  # noqa: NPY002 - whatever drew from the global generator before
    again = statistics(rows, reps=REPS)
    assert again == res


def test_per_scenario_iqm_and_ci_equal_rliables(case) -> None:  # type: ignore[no-untyped-def]
    from rliable import metrics

    rows, res = case
    assert len(res["per_scenario"]) == len(CONTROLLERS) * len(SCENARIOS)
    flagged = [{**r, "ok": float(bool(r["success"]))} for r in rows]
    for entry in res["per_scenario"]:
        # the metrics side by side, (runs, tasks, metrics), then success: one bootstrap for all
        stacked = np.stack([_matrix(flagged, entry["controller"], entry["scenario"], key)
                            for key in (*STAT_METRICS, "ok")], axis=-1)

        def iqm_each(x: np.ndarray) -> np.ndarray:
            return np.array([*(metrics.aggregate_iqm(x[..., k]) for k in range(len(STAT_METRICS))),
                             np.mean(x[..., -1])])

        point, lo, hi = _rliable_interval(stacked, iqm_each)
        for k, key in enumerate(STAT_METRICS):
            got = entry[key]
            np.testing.assert_allclose([got["iqm"], got["ci_low"], got["ci_high"]], [point[k], lo[k], hi[k]],
                                       rtol=1e-12, err_msg=f"{entry['controller']} {entry['scenario']} {key}")
            assert point[k] == pytest.approx(sps.trim_mean(stacked[..., k].ravel(), 0.25))
        got = entry["success"]
        np.testing.assert_allclose([got["rate"], got["ci_low"], got["ci_high"]], [point[-1], lo[-1], hi[-1]],
                                   rtol=1e-12)
        learned = entry["controller"] == "ppo"
        assert entry["episodes"] == (TRAIN_SEEDS if learned else 1) * SEEDS * len(PARAMS)
        assert entry["runs"] == (TRAIN_SEEDS if learned else SEEDS)  # the CI is over training seeds


@pytest.mark.slow  # 3-6 s in a cold-cache run of the suite (pytest --durations)
def test_probability_of_improvement_equals_rliables(case) -> None:  # type: ignore[no-untyped-def]
    from rliable import metrics

    rows, res = case
    assert {i["controller"] for i in res["improvement"]} == {"ppo"}  # the learned one, against the others
    found = {(i["scenario"], i["versus"]): i for i in res["improvement"]}
    assert set(found) == {(s, c) for s in SCENARIOS for c in CONTROLLERS if c != "ppo"}
    for (scenario, versus), entry in found.items():
        x = _matrix(rows, "ppo", scenario, "lateral_score")
        y = _matrix(rows, versus, scenario, "lateral_score")
        point, lo, hi = _rliable_interval((x, y), lambda a, b: np.array([metrics.probability_of_improvement(-a, -b)]))
        np.testing.assert_allclose([entry["probability"], entry["ci_low"], entry["ci_high"]], [point[0], lo[0], hi[0]],
                                   rtol=1e-12)
    # ppo's scores are 3x stsmc-pso's on every task: it is worse nearly always
    assert found[("circle", "stsmc-pso")]["probability"] < 0.1


def test_aggregate_normalizes_by_the_reference_median_per_task(case) -> None:  # type: ignore[no-untyped-def]
    from rliable import metrics

    rows, res = case
    for entry in res["aggregate"]:
        assert entry["group"] == "all"
        blocks = []
        for s in SCENARIOS:
            ref = np.median(_matrix(rows, "stsmc-pso", s, "lateral_score"), axis=0)  # per task
            blocks.append(_matrix(rows, entry["controller"], s, "lateral_score") / ref)
        norm = np.concatenate(blocks, axis=1)
        point, lo, hi = _rliable_interval(norm[..., None], lambda x: np.array([metrics.aggregate_iqm(x[..., 0])]))
        got = entry["normalized_lateral_score"]
        np.testing.assert_allclose([got["iqm"], got["ci_low"], got["ci_high"]], [point[0], lo[0], hi[0]], rtol=1e-12)
        ok = [bool(r["success"]) for r in rows if r["controller"] == entry["controller"]]
        assert entry["success_rate"] == pytest.approx(np.mean(ok))
    by = {e["controller"]: e["normalized_lateral_score"]["iqm"] for e in res["aggregate"]}
    assert by["stsmc-pso"] == pytest.approx(1.0, rel=0.2) and by["ppo"] > by["pid-pso"] > by["stsmc-pso"]


def test_the_report_table_reads_back_from_results_csv(case) -> None:  # type: ignore[no-untyped-def]
    rows, res = case
    table = summary_table(res, "voltage")
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        controller, values = cells[0], cells[1:1 + len(SCENARIOS)]
        for scenario, cell in zip(SCENARIOS, values):
            m = re.fullmatch(r"([0-9.]+) \(([0-9]+) %\)", cell)
            assert m, cell
            # a learned controller's IQM is over its training seeds' means, a scripted one's over episodes
            lateral = _matrix(rows, controller, scenario, "lateral_score").ravel()
            kept = [bool(r["success"]) for r in rows if r["controller"] == controller and r["scenario"] == scenario]
            assert float(m.group(1)) == pytest.approx(sps.trim_mean(lateral, 0.25), abs=5e-4)
            assert int(m.group(2)) == round(100 * np.mean(kept))


def test_scenario_groups_get_their_own_aggregate_and_each_training_seed_its_point(case) -> None:  # type: ignore[no-untyped-def]
    from train.stats import iqms

    rows, res = case
    grouped = statistics(rows, reps=REPS, groups={"seen": ["circle"], "unseen": ["figure_eight"]})
    by = {(a["group"], a["controller"]): a for a in grouped["aggregate"]}
    assert {g for g, _ in by} == {"all", "seen", "unseen"}
    for group, scen in (("seen", "circle"), ("unseen", "figure_eight")):
        ref = np.median(_matrix(rows, "stsmc-pso", scen, "lateral_score"), axis=0)
        norm = _matrix(rows, "ppo", scen, "lateral_score") / ref
        entry = by[(group, "ppo")]
        assert entry["scenarios"] == [scen]
        assert entry["normalized_lateral_score"]["iqm"] == pytest.approx(float(iqms(norm[..., None])[0]))
        # one point per training seed: its own IQM over the group's tasks; seed 2 is 2x seed 0 on average
        pts = entry["per_seed"]
        assert sorted(pts) == list(range(TRAIN_SEEDS))
        for t in range(TRAIN_SEEDS):
            assert pts[t] == pytest.approx(float(sps.trim_mean(norm[t], 0.25)))
        assert pts[2] > pts[0]
        assert "per_seed" not in by[(group, "stsmc-pso")]
    # the ungrouped statistics are the "all" group of the grouped ones
    assert [a for a in grouped["aggregate"] if a["group"] == "all"] == res["aggregate"]


def test_each_training_seed_is_judged_against_the_goal_and_the_spread_table_names_its_seeds() -> None:
    from train.report import learned_goals, seed_table

    def row(c: str, s: str, lat: float, tv: float, ok: bool = True, t: int | None = None, seed: int = 0) -> dict:
        return {"controller": c, "mode": "voltage", "scenario": s, "params": "thesis", "seed": seed, "train_seed": t,
                "success": ok, "lateral_score": lat, "steer_tv": tv}

    named = ("sine_heading", "constant_heading", "circle", "double_lane_change", "figure_eight")
    rows = []
    for s in named:
        for seed in range(4):
            rows += [row("mpc", s, 0.1, 30.0, seed=seed), row("lqr", s, 0.2, 40.0, seed=seed),
                     row("stsmc-default", s, 0.3, 50.0, seed=seed)]
            rows += [row("ppo", s, 0.14, 60.0, t=0, seed=seed),  # 1.4x mpc, 1.2x TV: met
                     row("ppo", s, 0.16 if s == "circle" else 0.1, 60.0, t=1, seed=seed),  # 1.6x on the circle
                     row("ppo", s, 0.1, 110.0, t=2, seed=seed),  # TV 2.2x: bang-bang
                     row("ppo", s, 0.1, 50.0, ok=seed != 3 or s != "sine_heading", t=3, seed=seed)]  # one lost
    rows.append(row("ppo", "held_out_road", 4.0, 50.0, t=1))
    goals = {g["train_seed"]: g for g in learned_goals(rows)}
    assert [goals[t]["meets_goal"] for t in range(4)] == [True, False, False, False]
    assert goals[0]["ratio_to_best"]["circle"] == pytest.approx(1.4) and goals[0]["best_scripted"]["circle"] == "mpc"
    assert goals[1]["ratio_to_best"]["circle"] == pytest.approx(1.6)
    assert goals[2]["tv_ratio"] == pytest.approx(110.0 / 50.0)
    assert goals[3]["kept"] == goals[3]["episodes"] - 1
    # without STSMC default in the run the TV goal cannot be judged: said so, never NaN
    from train.report import goal_table

    unjudged = learned_goals([r for r in rows if r["controller"] != "stsmc-default"])
    assert all(g["tv_ratio"] is None and g["meets_goal"] is None for g in unjudged)
    assert "| n/a | n/a (stsmc-default did not run) | n/a |" in goal_table(unjudged)
    assert all(g["speed_ratio"] is None for g in goals.values())  # no speed_rms in these rows: not judged
    # the speed RMS against STSMC default's, beside the goal (not part of it)
    for r in rows:
        r["speed_rms"] = 0.02 if r["controller"] == "stsmc-default" else 2.0
    speed = {g["train_seed"]: g["speed_ratio"] for g in learned_goals(rows)}
    assert speed == {t: pytest.approx(100.0) for t in range(4)}
    assert goal_table(learned_goals(rows)).splitlines()[2].endswith("| met | 100x |")
    table = seed_table(rows, "voltage", seen={"constant_heading"})
    assert "| ppo | circle | unseen | 4 | 0.100 (s2) | 0.100 (s3) | 0.160 (s1) | 4/4 |" in table
    assert "| ppo | constant_heading | seen |" in table
    assert "| ppo | sine_heading | unseen | 4 | 0.100 (s1) | 0.100 (s2) | 0.140 (s0) | 4/4 |" in table


def test_no_goal_is_judged_where_no_named_scenario_ran() -> None:
    from train.report import goal_table, learned_goals

    rows = [{"controller": c, "mode": "voltage", "scenario": "agv_env/Highway-v0", "params": "thesis", "seed": 0,
             "train_seed": t, "success": True, "lateral_score": 0.1, "steer_tv": 10.0}
            for c, t in (("mpc", None), ("stsmc-default", None), ("ppo", 0))]
    assert learned_goals(rows) == [] and goal_table([]) == ""
