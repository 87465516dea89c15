"""The benchmark script runs end to end and writes its table (no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_bench_env_quick_writes_json_and_png(tmp_path: Path, publish: Any) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_env.py"), "--quick", "--out", str(tmp_path),
                          "--scaling", "1", "16"], capture_output=True, text=True, timeout=600, check=True)
    assert "| figure | value | anchor" in res.stdout
    data = json.loads((tmp_path / "bench_env.json").read_text())
    names = [f["figure"] for f in data["figures"]]
    assert len(names) == 14 and all(f["value"] > 0 for f in data["figures"])
    assert data["pieces"]["body"] > 0 and "| body (RK4, vectorized) |" in res.stdout
    assert any("RandomRoad-v0" in n for n in names) and any("reset [steps]" in n for n in names)
    assert any("ideal mode (no motors)" in n for n in names)
    assert [r["num_envs"] for r in data["scaling"]] == [1, 16]
    assert data["cold_start_jit"]["kernels"] == "jit" and data["cold_start_jit"]["numba_imported"]
    assert data["cold_start"]["kernels"] in ("aot", "jit")
    assert (tmp_path / "scaling.png").stat().st_size > 1000
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporaries left
    # publishing this one table alone: its markdown and the plot, nothing else
    publish.RESULTS, publish.DOCS = tmp_path, tmp_path / "docs"
    written = publish.publish_perf(only="bench_env")
    assert sorted(p.name for p in written) == ["bench_env.md", "scaling.png"]
    table = (tmp_path / "docs" / "perf" / "bench_env.md").read_text()
    assert table.startswith("Measured on ") and "ideal mode (no motors)" in table
    assert sorted(p.name for p in (tmp_path / "docs" / "perf").iterdir()) == ["bench_env.md", "scaling.png"]


def test_publish_one_perf_table_needs_its_result_and_is_for_perf_only(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], publish: Any) -> None:
    publish.RESULTS, publish.DOCS = tmp_path, tmp_path / "docs"
    assert publish.main(["perf", "--only", "bench_train"]) == 2
    err = capsys.readouterr().err
    assert "missing" in err and "bench_train.json" in err and not (tmp_path / "docs").exists()
    with pytest.raises(SystemExit):
        publish.main(["bench", "--only", "bench_env"])
    with pytest.raises(SystemExit):
        publish.main(["perf", "--only", "nonsense"])


def test_bench_env_rejects_bad_arguments() -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_env.py"), "--repeats", "0"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "must be >= 1" in res.stderr


def test_make_vec_sync_mode_wraps_single_envs_alike() -> None:
    import agv_env  # noqa: F401

    sync = gym.make_vec("agv_env/SineHeading-v0", num_envs=2, vectorization_mode="sync")
    native = gym.make_vec("agv_env/SineHeading-v0", num_envs=2)
    o1, _ = sync.reset(seed=3)
    o2, _ = native.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    a = np.full((2, 2), 0.1, np.float32)
    np.testing.assert_array_equal(sync.step(a)[0], native.step(a)[0])


@pytest.mark.slow
def test_controller_report_smoke(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "controller_report.py"), "--horizon", "1",
                          "--presets", "default", "--seeds", "2", "--out", str(tmp_path)], capture_output=True,
                         text=True, timeout=600, check=True, cwd=ROOT)
    assert "| stsmc | default | 20/20 |" in res.stdout and "explicit" in res.stdout
    data = json.loads((tmp_path / "controllers.json").read_text())
    assert [r["controller"] for r in data["results"]] == ["stsmc", "fopid", "pid", "pure-pursuit", "stanley", "lqr",
                                                          "mpc"]
    assert (tmp_path / "controllers.md").read_text().startswith("mode voltage")


def test_render_frames_writes_pngs(tmp_path: Path) -> None:
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "render_frames.py"), "--steps", "50", "--out",
                    str(tmp_path)], capture_output=True, text=True, timeout=600, check=True, cwd=ROOT,
                   env={**__import__("os").environ, "SDL_VIDEODRIVER": "dummy"})
    assert (tmp_path / "random_road.png").stat().st_size > 1000
    assert (tmp_path / "random_roads.png").stat().st_size > 1000


@pytest.mark.slow
def test_bench_highway_quick_prints_both_envs_of_every_row(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_highway.py"), "--quick", "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=600, check=True)
    assert "| scenario | driver | steps/s | sim s / wall s" in res.stdout
    data = json.loads((tmp_path / "bench_highway.json").read_text())
    assert [(r["env"], r["anchor"], r["driver"]) for r in data["rows"]] == [
        (ours, theirs, d) for ours, theirs in (("agv_env/Racetrack-v0", "racetrack-v1"),
                                               ("agv_env/Highway-v0", "highway-fast-v0"),
                                               ("agv_env/HighwayLaneKeeping-v0", "lane-keeping-v0"))
        for d in ("random", "hold")]
    assert all(r["sim_s_per_s"] > 0 and r["anchor_sim_s_per_s"] > 0 for r in data["rows"])


@pytest.mark.slow
def test_fuzz_sample_finds_nothing_on_every_id_and_mode(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fuzz.py"), "--steps", "40000", "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:]
    summary = json.loads((tmp_path / "fuzz.json").read_text())["summary"]
    assert summary["steps"] >= 40000 and summary["findings"] == []
    import agv_env

    assert set(summary["ids"]) == set(agv_env.ENV_IDS) | set(agv_env.HIGHWAY_IDS)
    assert summary["generators"] == ["uniform", "out_of_range", "extreme", "sign_flip", "bang_bang"]
    print(res.stdout.splitlines()[0])  # how many sequences and steps it ran


def test_policies_table_lists_every_stage_of_a_fine_tuned_policy(tmp_path: Path, publish: Any) -> None:
    """A policy trained from another (``init_from``) is listed with each stage's steps, wall time
    and command, first stage first; a recorded source that is missing is named."""
    first, second = tmp_path / "first", tmp_path / "second"
    for folder, rec in ((first, {"num_timesteps": 100, "wall_s": 10.0, "command": "agv train --seed 0"}),
                        (second, {"num_timesteps": 50, "wall_s": 5.0, "command": "agv train --init-from first",
                                  "init_from": {"path": str(first), "model_sha256": "0" * 64}})):
        folder.mkdir()
        (folder / "training.json").write_text(json.dumps(rec))
    stages = publish.training_stages(second)
    assert [s["num_timesteps"] for s in stages] == [100, 50]
    assert [s["command"] for s in stages] == ["agv train --seed 0", "agv train --init-from first"]
    (first / "training.json").unlink()
    with pytest.raises(FileNotFoundError, match="first"):
        publish.training_stages(second)
    # a shipped policy trained in one stage is one stage
    table = publish.policies_table()
    assert "| ppo | voltage | 0 | 12,001,280 | " in table and ", then `" not in table


def test_policies_table_names_the_command_that_started_a_resumed_run(publish: Any) -> None:
    """A resumed run is listed by the command that started it, then each ``--resume``; a run from
    before ``sessions`` was recorded keeps its one command."""
    start, resume = "agv train --config train/configs/sac_voltage.json --seed 1", "agv train --resume runs/r"
    assert publish._commands({"command": start, "sessions": [start, resume]}) == f"`{start}`, resumed by `{resume}`"
    assert publish._commands({"command": start}) == f"`{start}`"
    assert publish._commands({"command": None, "sessions": [None, resume]}) == f"(not recorded), resumed by `{resume}`"
