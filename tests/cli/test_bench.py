"""`agv bench`, `agv reproduce` and `agv play`: end-to-end smoke runs and the statistics on cases
checked by hand."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from train.bench import SCENARIOS, BenchArgs, bench, quick
from train.cli import main
from train.registry import LEARNED, learned_seeds
from train.stats import improvement, iqm_ci


def test_iqm_and_confidence_interval_on_hand_checked_cases() -> None:
    scores = np.arange(1.0, 9.0).reshape(4, 2)  # 8 runs: the IQM drops 2 at each end -> mean(3, 4, 5, 6)
    point, lo, hi = iqm_ci(scores, reps=500)
    assert point == pytest.approx(4.5)
    # a stratified bootstrap of runs within each task (column): 4 runs x 2 tasks; the CI is that of
    # the IQM over resamples, computed here by the same resampling (rliable draws its indices from
    # numpy's global generator, which the benchmark seeds)
    from train.stats import seeded_global_numpy

    with seeded_global_numpy(0):
        means = []
        for _ in range(500):
            idx = np.random.choice(4, scores.shape, replace=True)  # noqa: NPY002
            sample = np.sort(scores[idx, np.arange(2)].ravel())
            means.append(sample[2:6].mean())
    assert (lo, hi) == pytest.approx(tuple(np.percentile(means, [2.5, 97.5])), abs=1e-12)
    assert 2.0 < lo < point < hi < 7.0
    const = np.full((10, 3), 0.25)
    assert iqm_ci(const, reps=200) == pytest.approx((0.25, 0.25, 0.25))
    # ten runs per task: x is lower than y in every pair -> P(x better) = 1; equal -> 0.5
    x, y = np.arange(10.0).reshape(10, 1) * 0.01, 1.0 + np.arange(10.0).reshape(10, 1)
    assert improvement(x, y, reps=200)[0] == pytest.approx(1.0)
    assert improvement(y, x, reps=200)[0] == pytest.approx(0.0)
    assert improvement(x, x, reps=200)[0] == pytest.approx(0.5)
    # one overlap: x = (0, 2), y = (1, 3): x beats y in 3 of 4 pairs
    assert improvement(np.array([[0.0], [2.0]]), np.array([[1.0], [3.0]]), reps=200)[0] == pytest.approx(0.75)
    # the fast forms equal rliable's own functions
    from rliable import metrics as rm

    from train.stats import iqms, probability_of_improvement

    rng = np.random.default_rng(0)
    for runs in (3, 7, 10, 30):
        m = rng.random((runs, 3, 4))
        np.testing.assert_allclose(iqms(m), [rm.aggregate_iqm(m[..., k]) for k in range(4)], rtol=1e-12)
        a, b = rng.random((runs, 3)), rng.random((runs, 3))
        b[0] = a[0]  # ties count one half
        assert probability_of_improvement(a, b)[0] == pytest.approx(rm.probability_of_improvement(-a, -b))


@pytest.mark.slow
def test_bench_quick_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    # the reference, STSMC default (the learned goal's steering yardstick), a path-tracking
    # baseline and every learned algorithm (the whole default list is make bench's: 2 minutes here)
    # (--quick's run, shorter: 2 seeds of 4 s episodes)
    args = dataclasses.replace(quick(BenchArgs(out=str(out), controllers=("stsmc-pso", "stsmc-default", "lqr",
                                                                          *LEARNED), progress=False)),
                               seeds=2, horizon=4.0)
    results = bench(args, masses=(0.8, 1.3), stiffness=(0.6, 1.0))
    files = {p.name for p in out.iterdir()}
    assert {"results.json", "results.csv", "report.md", "timeseries_sine_heading.png",
            "timeseries_constant_heading.png", "step_response.png", "aggregate.png", "robustness.png"} <= files
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left
    rows = list(csv.DictReader((out / "results.csv").open()))
    # a learned controller runs once per shipped training seed; one with none shipped is skipped, saying so
    seeds = {c: learned_seeds(c, "voltage") for c in LEARNED}
    ran = [c for c in args.controllers if c not in LEARNED or seeds[c]]
    for c in set(args.controllers) - set(ran):
        assert any(n.startswith(f"{c} (voltage) skipped: no shipped {c} policy") for n in results["notes"])
    per = {c: len(seeds[c]) if c in LEARNED else 1 for c in ran}
    assert len(rows) == sum(per.values()) * len(SCENARIOS) * 3 * args.seeds == results["episodes"]
    for c in ran:  # every controller on every scenario and parameter set
        assert {(r["scenario"], r["params"]) for r in rows if r["controller"] == c} == {
            (s, p) for s in SCENARIOS for p in ("thesis", "thesis_perturbed", "randomized")}
        want = {str(t) for t in seeds[c]} if c in LEARNED else {""}
        assert {r["train_seed"] for r in rows if r["controller"] == c} == want
    for r in rows:
        for key in ("lateral_score", "heading_rms", "speed_rms", "steer_tv"):
            assert math.isfinite(float(r[key])), (r["controller"], key)
    data = json.loads((out / "results.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    stats = data["statistics"]
    assert len(stats["per_scenario"]) == len(ran) * len(SCENARIOS)
    for e in stats["per_scenario"]:
        for key in ("lateral_score", "heading_rms", "speed_rms", "steer_tv"):
            assert e[key]["ci_low"] <= e[key]["iqm"] + 1e-12 and e[key]["iqm"] <= e[key]["ci_high"] + 1e-12
            assert all(math.isfinite(e[key][k]) for k in ("iqm", "ci_low", "ci_high"))
    learned = [c for c in ran if c in LEARNED]
    assert len(stats["improvement"]) == len(learned) * (len(ran) - 1) * len(SCENARIOS)
    # seen / unseen: the shipped recipes train on these; the held-aside roads and the circle never
    assert {"constant_heading", "random_road"} <= set(data["seen_in_training"])
    assert not {"held_out_road", "circle", "sine_heading"} & set(data["seen_in_training"])
    for group in ("all", "seen", "unseen"):
        assert {a["controller"] for a in stats["aggregate"] if a["group"] == group} == set(ran)
    for a in stats["aggregate"]:
        assert ("per_seed" in a) == (a["controller"] in LEARNED)
    assert "| ppo |" in results["table"] and "| stsmc-pso |" in results["table"]
    report = (out / "report.md").read_text()
    assert "P(ppo's lateral score is lower" in report and "nan" not in report.lower()
    assert "## Learned controllers over their training seeds" in report and "| ppo | held_out_road | unseen |" in report
    assert data["torch_threads"] == 1 and "(torch: 1 intra-op thread)" in report
    goals = data["learned_goals"]
    assert sorted(g["train_seed"] for g in goals if g["controller"] == "ppo") == list(seeds["ppo"])
    # a second run into the same folder refuses, and loses nothing
    before = (out / "results.json").read_bytes()
    with pytest.raises(ValueError, match="not empty"):
        bench(args)
    assert (out / "results.json").read_bytes() == before
    assert main(["bench", "--quick", "--out", str(out), "--no-progress"]) == 2


def test_inference_threads_sets_torchs_threads_for_the_block_and_restores_them() -> None:
    torch = pytest.importorskip("torch")
    from train.trained import inference_threads

    before = torch.get_num_threads()
    with inference_threads(1) as n:
        assert n == 1 == torch.get_num_threads()
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError, match="inside"), inference_threads(1):
        raise RuntimeError("inside")
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads must be >= 1, got 0"), inference_threads(0):
        pass
    assert torch.get_num_threads() == before


def test_bench_rejects_bad_choices(tmp_path: Path) -> None:
    for flags in (["--controllers", "spline"], ["--scenarios", "moon"], ["--modes", "torque"], ["--seeds", "0"]):
        assert main(["bench", *flags, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_reproduce_smoke(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out)]) == 0
    text = (out / "reproduction.md").read_text()
    assert "Table 4.4" in text and "Table 4.5" in text and "ln 9 / C1 = 2.20 s" in text
    assert {p.name for p in out.iterdir()} == {"reproduction.md", "reproduction.json", "reproduction_sine.png",
                                               "reproduction_step.png"}
    data = json.loads((out / "reproduction.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    # the bound holds: STSMC-PSO (C1 = 1) rises no faster than ln 9 / C1 in the faithful setting
    assert data["table_4_5"]["thesis-faithful/stsmc-pso"]["rise_time"] >= 0.95 * data["facts"]["rise_time_bound_s"]
    assert main(["reproduce", "--out", str(out)]) == 2  # refuses a non-empty folder


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_play_writes_a_video_with_frames(tmp_path: Path, suffix: str) -> None:
    video = tmp_path / f"clip{suffix}"
    assert main(["play", "--controller", "ppo", "--scenario", "double_lane_change", "--horizon", "1",
                 "--video", str(video)]) == 0
    if suffix == ".gif":
        from PIL import Image

        with Image.open(video) as im:
            assert im.n_frames > 20
    else:
        import imageio.v3 as iio

        frames = iio.imread(video)
        assert frames.shape[0] > 20 and frames.shape[-1] == 3
    assert main(["play", "--controller", "stsmc-pso", "--scenario", "circle", "--video", str(tmp_path / "a.avi")]) == 2
