"""No lost work: ``agv bench``, ``agv tune`` and ``agv reproduce`` SIGKILLed at random moments
never leave a truncated JSON or CSV, and a rerun never mixes old and new results."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
AGV = [sys.executable, "-m", "train.cli"]
BENCH = ["bench", "--controllers", "stsmc-default", "pid-default", "--scenarios", "circle", "--params", "thesis",
         "--seeds", "2", "--horizon", "2", "--no-heatmap", "--no-plots", "--no-progress"]


def _kill_after(cmd: list[str], delay: float) -> int | None:
    """Run ``cmd``, SIGKILL it after ``delay`` s; its return code if it ended first."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def _bench_folder_is_whole(out: Path) -> str:
    """The results of one complete run (raises if anything is partial); their run stamp."""
    data = json.loads((out / "results.json").read_text())
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == data["episodes"] == 4
    assert data["torch_threads"] is None  # scripted controllers only: torch's threads left alone
    assert (out / "report.md").read_text().strip()
    return json.dumps(data["statistics"], sort_keys=True)


def _times(n: int, low: float, high: float, seed: int) -> list[float]:
    return sorted(np.random.default_rng(seed).uniform(low, high, n).tolist())


@pytest.mark.slow
def test_bench_killed_at_random_moments_keeps_old_or_new_results_whole(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    subprocess.run([*AGV, *BENCH, "--out", str(out)], cwd=ROOT, check=True, capture_output=True, timeout=300)
    before = _bench_folder_is_whole(out)
    for delay in _times(4, 0.5, 6.0, seed=1):
        old = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.iterdir()}
        code = _kill_after([*AGV, *BENCH, "--out", str(out), "--force"], delay)
        assert _bench_folder_is_whole(out) == before  # the same numbers: old or new, never a mix
        now = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.iterdir()}
        if code is None:  # killed: every file is the old one, or the swap had happened and every one is new
            assert now == old or not set(now.values()) & set(old.values()), (old, now)
    # the killed runs' hidden work folders go with the next run
    subprocess.run([*AGV, *BENCH, "--out", str(out), "--force"], cwd=ROOT, check=True, capture_output=True,
                   timeout=300)
    assert _bench_folder_is_whole(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["bench"]


@pytest.mark.slow
def test_tune_killed_at_random_moments_never_leaves_a_truncated_file(tmp_path: Path) -> None:
    out = tmp_path / "gains.json"
    cmd = [*AGV, "tune", "--controller", "pid", "--method", "ga", "--pop", "6", "--gens", "4", "--seed", "0",
           "--out", str(out)]
    for delay in _times(4, 0.5, 8.0, seed=2):
        code = _kill_after(cmd, delay)
        if out.exists():
            data = json.loads(out.read_text())  # whole, or not there
            assert data["seed"] == 0 and len(data["gains"]) > 0
        else:
            assert code is None


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One complete ``agv reproduce`` run, the old tables that each killed rerun must leave whole."""
    out = tmp_path_factory.mktemp("reproduced") / "repro"
    subprocess.run([*AGV, "reproduce", "--out", str(out), "--quiet"], cwd=ROOT, check=True, capture_output=True,
                   timeout=300)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("delay", _times(3, 1.0, 6.0, seed=3))
def test_reproduce_killed_keeps_the_old_tables_whole(tmp_path: Path, delay: float, reproduced: Path) -> None:
    out = tmp_path / "repro"
    shutil.copytree(reproduced, out)
    before = (out / "reproduction.json").read_bytes()
    _kill_after([*AGV, "reproduce", "--out", str(out), "--force", "--quiet"], delay)
    json.loads((out / "reproduction.json").read_text())
    assert (out / "reproduction.json").read_bytes() == before  # deterministic: old or new are the same
    assert "Table 4.4" in (out / "reproduction.md").read_text()
