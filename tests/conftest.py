"""Shared fixtures and collection rules of the test suite.

Layout: ``env/`` the environments (API, scenarios, references, rendering, highway-env, metrics,
files), ``physics/`` the plant against independent references and the compiled kernels,
``control/`` the scripted controllers and their tuning, ``cli/`` the ``agv`` verbs, the benchmark
scripts and the README, ``reliability/`` properties, determinism, kills and untrusted inputs.

``make test-fast`` deselects the ``slow`` tests (each over about 2 s here: training runs, kill
tests, end-to-end benchmark runs); ``make test`` runs everything.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
HIGHWAY_MARKERS = ("agv_env/Highway", "agv_env/Racetrack", "HighwayLaneKeeping")


@pytest.fixture
def root() -> Path:
    """The repository root."""
    return ROOT


@pytest.fixture
def agv() -> list[str]:
    """The ``agv`` command line as a subprocess argument list (this interpreter, ``train.cli``)."""
    return [sys.executable, "-m", "train.cli"]


@pytest.fixture
def publish() -> Any:
    """``benchmarks/publish.py`` as a fresh module (a test may point its RESULTS and DOCS at a
    temporary folder without touching another test's copy)."""
    spec = importlib.util.spec_from_file_location("publish", ROOT / "benchmarks" / "publish.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip every test of a highway-env id when highway-env is not installed (the ``highway``
    extra), wherever it is parametrized."""
    if importlib.util.find_spec("highway_env") is not None:
        return
    skip = pytest.mark.skip(reason="needs highway-env (the highway extra)")
    for item in items:
        if any(m in item.nodeid for m in HIGHWAY_MARKERS):
            item.add_marker(skip)
