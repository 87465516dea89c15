"""GA/PSO tuning, the ITAE rollout and the ``agv tune`` command (small populations)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers import PID, STSMC
from controllers.tuning import BOUNDS, population_costs, rollout_costs, tune
from train.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_rollout_costs_rank_good_and_unstable_gains() -> None:
    good = STSMC.presets()["default"]["gains"]
    gains = np.array([[good[k] for k in STSMC.GAIN_NAMES], [0.5, 0.5, 50.0, 50.0]])  # positive K: destabilizing
    res = rollout_costs(STSMC(gains))
    assert np.isinf(res["terminated_at"][0]) and np.isfinite(res["terminated_at"][1])
    assert np.all(np.isfinite(res["cost"])) and res["cost"][1] > 100 * res["cost"][0]
    # the batched population equals candidates run one by one
    single = [rollout_costs(STSMC(g))["cost"][0] for g in gains]
    np.testing.assert_allclose(res["cost"], single, rtol=1e-12)


def test_population_costs_validates_the_controller_name() -> None:
    with pytest.raises(ValueError, match="valid choices: stsmc, fopid, pid, pure-pursuit, stanley, lqr"):
        population_costs("spline", np.zeros((2, 3)))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ga", "pso"])
def test_tune_small_population_improves_and_respects_bounds(method: str) -> None:
    seen = []
    res = tune("pid", method, pop=6, gens=3, seed=1, progress=seen.append, horizon=4.0)
    assert [r["gen"] for r in seen] == [1, 2, 3] and res["history"] == seen
    # tuning improves on its start: the best of the last generation beats the first generation's best
    # (best_so_far alone never rises, so comparing it cannot fail), and the result is that best
    assert res["history"][-1]["best_so_far"] < res["history"][0]["best"]
    assert res["best_cost"] == res["history"][-1]["best_so_far"]
    assert [r["best_so_far"] for r in res["history"]] == sorted((r["best_so_far"] for r in res["history"]),
                                                                reverse=True)
    lo, hi = BOUNDS["pid"]
    assert all(lo[i] <= v <= hi[i] for i, v in enumerate(res["gains"].values()))
    assert set(res["gains"]) == set(PID.GAIN_NAMES) and res["evaluations"] >= 18
    again = tune("pid", method, pop=6, gens=3, seed=1, horizon=4.0)
    assert again["gains"] == res["gains"]  # seeded


def test_tune_shared_gains_and_bad_arguments() -> None:
    res = tune("fopid", "ga", pop=4, gens=2, seed=0, shared_gains=True, horizon=2.0)
    assert list(res["gains"]) == ["Kp", "Ki", "Kd", "lam", "mu"]
    with pytest.raises(ValueError, match="valid choices: ga, pso"):
        tune("pid", "de")
    with pytest.raises(ValueError, match="pop must be an integer >= 2"):
        tune("pid", "ga", pop=1)
    with pytest.raises(ValueError, match="shared_gains applies to fopid, pid"):
        tune("stsmc", "ga", shared_gains=True)


@pytest.mark.slow
def test_agv_tune_cli_writes_json_with_history_command_and_seed(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "gains.json"
    argv = ["tune", "--controller", "stsmc", "--method", "pso", "--pop", "4", "--gens", "2", "--seed", "3",
            "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "gen   1/2  best" in printed and "gen   2/2" in printed
    data = json.loads(out.read_text())
    assert data["command"].startswith("agv tune --controller stsmc") and data["seed"] == 3
    assert len(data["history"]) == 2 and data["wall_time_s"] > 0 and set(data["gains"]) == {"C1", "C2", "K1", "K2"}
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporaries left


def test_agv_tune_cli_rejects_bad_input(tmp_path: Path) -> None:
    run = [sys.executable, "-m", "train.cli", "tune", "--method", "ga", "--out", str(tmp_path / "x.json")]
    res = subprocess.run([*run, "--controller", "spline"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and "invalid choice: 'spline'" in res.stderr
    res = subprocess.run([*run, "--controller", "pid", "--pop", "1"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and "must be >= 2" in res.stderr
    res = subprocess.run([*run, "--controller", "pid", "--action-mode", "torque"], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 2 and "invalid choice: 'torque'" in res.stderr and "ideal" in res.stderr
    assert not (tmp_path / "x.json").exists()


def test_bench_tuning_smoke(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_tuning.py"), "--pop", "4", "--gens", "2",
                          "--controllers", "pid", "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                         timeout=600, check=True)
    assert "| pid | ga | 4x2 |" in res.stdout
    rows = json.loads((tmp_path / "bench_tuning.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["ga", "pso"] and all(r["wall_time_s"] > 0 for r in rows)


def test_pso_is_the_standard_constriction_pso_and_every_setting_is_recorded() -> None:
    from controllers.tuning import optimizer

    algo, settings = optimizer("pso", 20)
    assert (algo.w, algo.c1, algo.c2, algo.adaptive, algo.pertube_best) == (0.7298, 1.49618, 1.49618, False, False)
    assert settings["w"] == 0.7298 and settings["c1"] == settings["c2"] == 1.49618 and settings["adaptive"] is False
    adaptive, rec = optimizer("pso-adaptive", 20)
    assert adaptive.adaptive and adaptive.pertube_best and rec["adaptive"] is True
    ga, rec = optimizer("ga", 20)
    assert rec["crossover"] == "SBX" and rec["crossover_eta"] == ga.mating.crossover.eta.value
    assert rec["mutation_eta"] == ga.mating.mutation.eta.value and rec["selection"] == "binary tournament"
    res = tune("fopid", "pso", pop=4, gens=2, seed=0, horizon=2.0, seeds=(0, 1))
    assert res["optimizer"]["w"] == 0.7298 and res["cost"]["start_seeds"] == [0, 1]
    # decades are searched on a log scale, the fractional orders linearly
    assert "lam_heading" not in res["bounds"]["log_scale"] and "mu_speed" not in res["bounds"]["log_scale"]
    assert "Kp_heading" in res["bounds"]["log_scale"] and isinstance(res["bounds"]["on_bound"], list)


def test_fractional_orders_are_drawn_linearly() -> None:
    res = tune("fopid", "ga", pop=40, gens=2, seed=0, horizon=0.5, seeds=(0,))
    assert res["bounds"]["log_scale"] == ["Kp_heading", "Ki_heading", "Kd_heading", "Kp_speed", "Ki_speed",
                                          "Kd_speed"]


def test_population_cost_is_the_mean_over_starts_and_parameter_sets() -> None:
    good = STSMC.presets()["default"]["gains"]
    x = np.array([[good[k] for k in STSMC.GAIN_NAMES], [1.0, 1.0, -1.0, -1.0]])
    both = population_costs("stsmc", x, seeds=(0, 3), param_sets=("thesis", "thesis_perturbed"), horizon=3.0)
    parts = [rollout_costs(STSMC(x), seeds=[s, s], params=p, horizon=3.0)["cost"]
             for s in (0, 3) for p in ("thesis", "thesis_perturbed")]
    np.testing.assert_allclose(both, np.mean(parts, axis=0), rtol=1e-12)
    # different starts really differ
    assert parts[0][0] != parts[2][0]


def test_save_preset_goes_to_the_user_folder_never_the_package(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from importlib import resources

    shipped = Path(str(resources.files("controllers").joinpath("presets", "pid.json")))
    before = shipped.read_bytes()
    monkeypatch.setenv("AGV_PRESETS_DIR", str(tmp_path / "user"))
    argv = ["tune", "--controller", "pid", "--method", "ga", "--pop", "4", "--gens", "2", "--seeds", "0",
            "--out", str(tmp_path / "g.json"), "--save-preset", "mine", "--quiet"]
    assert main(argv) == 0
    assert shipped.read_bytes() == before
    saved = json.loads((tmp_path / "user" / "pid.json").read_text())["mine"]
    assert saved["optimizer"]["algorithm"].startswith("GA") and saved["command"].startswith("agv tune")
    ctrl = PID.from_preset("mine")
    assert ctrl.gain_dict() == pytest.approx(saved["gains"])
    other = tmp_path / "other"
    assert main([*argv[:-3], "--save-preset", "ga", "--presets-dir", str(other), "--quiet"]) == 0
    with pytest.raises(ValueError, match="reuse shipped names"):
        PID.from_preset("ga", presets_dir=other)
