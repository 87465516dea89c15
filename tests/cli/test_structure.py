"""The shared pieces of the structure: the immutable config, the validators' one error format,
resolve_env, the public core, the controller registry, --help from field metadata, agv kernels,
results.csv's missing values, the plots of what ran, publishing results into the docs, and the
layout that docs/development.md gives."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import agv_env
from agv_env import EnvConfig, make_config, resolve_env
from agv_env.validation import choice, integer, nonnegative, positive

ROOT = Path(__file__).resolve().parents[2]


def test_the_config_is_frozen_and_the_core_never_writes_into_it() -> None:
    env = gym.make("agv_env/ConstantHeading-v0")
    cfg = env.unwrapped.config
    assert isinstance(cfg, EnvConfig)
    before = dict(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.horizon = 5.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        cfg["horizon"] = 5.0  # type: ignore[index]
    # the corridor in force is the core's: the heading step's 25 m; the config keeps what was given
    assert cfg.max_lateral_error is None and env.unwrapped.core.max_lateral_error == 25.0
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    assert {k: v for k, v in cfg.items() if not isinstance(v, np.ndarray)} == \
        {k: v for k, v in before.items() if not isinstance(v, np.ndarray)}
    assert cfg.horizon == cfg["horizon"] == 20.0 and set(cfg) >= {"scenario", "params", "reward_weights"}


def test_highway_config_keeps_its_own_keys_as_extras() -> None:
    pytest.importorskip("highway_env")
    env = gym.make("agv_env/Highway-v0", speed=18)
    cfg = env.unwrapped.config
    assert cfg["speed"] == 18.0 and cfg.extras["traffic_frequency"] == 5.0 and cfg.external
    with pytest.raises(KeyError):
        cfg["no_such_key"]


@pytest.mark.parametrize(("check", "value", "message"), [
    (positive, 0, "x must be a finite number > 0, got 0"),
    (positive, float("nan"), "x must be a finite number > 0, got nan"),
    (positive, True, "x must be a finite number > 0, got True"),
    (positive, "3", "x must be a finite number > 0, got '3'"),
    (nonnegative, -1.0, "x must be a finite number >= 0, got -1.0"),
])
def test_validators_share_one_error_format(check, value, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError) as err:
        check("x", value)
    assert str(err.value) == message


def test_integer_and_choice_name_the_range_and_the_choices() -> None:
    with pytest.raises(ValueError, match=r"^n must be an integer in \[0, 2\], got 3$"):
        integer("n", 3, 0, 2)
    with pytest.raises(ValueError, match=r"^n must be an integer >= 1, got 1.5$"):
        integer("n", 1.5, 1)
    with pytest.raises(ValueError, match=r"^unknown mode 'x'; valid choices: a, b$"):
        choice("mode", "x", ("a", "b"))
    # the same format from every layer that checks a number
    for build, text in ((lambda: make_config({"control_frequency": -1}),
                         "control_frequency must be a finite number > 0"),
                        (lambda: agv_env.VehicleParams(mass=0), "VehicleParams.mass must be a finite number > 0"),
                        (lambda: gym.make("agv_env/Circle-v0", radius=-2), "radius must be a finite number > 0 m"),
                        (lambda: gym.make("agv_env/RandomRoad-v0", max_curvature=0),
                         "random_road max_curvature must be a finite number > 0")):
        with pytest.raises(ValueError, match=text):
            build()


def test_resolve_env_is_the_one_answer_for_names_lists_and_highway_ids() -> None:
    assert resolve_env("circle") == ("agv_env/Tracking-v0", {"scenario": "circle"}, False)
    assert resolve_env(["circle", "random_road"]).kwargs == {"scenario": ["circle", "random_road"]}
    assert resolve_env("agv_env/Highway-v0") == ("agv_env/Highway-v0", {}, True)
    with pytest.raises(ValueError, match="runs alone, not in a list"):
        resolve_env(["circle", "agv_env/Highway-v0"])
    with pytest.raises(ValueError, match="unknown scenario 'moon'; valid: sine_heading"):
        resolve_env("moon")
    with pytest.raises(ValueError, match="at least one"):
        resolve_env([])


def test_the_core_is_public_on_every_env() -> None:
    from agv_env.core import TrackingCore
    from agv_env.sb3 import TrackingVecEnv

    for env in (gym.make("agv_env/Circle-v0").unwrapped, gym.make_vec("agv_env/Circle-v0", num_envs=3),
                TrackingVecEnv(2, scenario="circle")):
        assert isinstance(env.core, TrackingCore)
    vec = TrackingVecEnv(2, scenario="circle")
    assert vec.rngs == []
    vec.reset()
    assert len(vec.rngs) == 2
    with pytest.raises(ValueError, match="one generator per sub-env"):
        vec.rngs = vec.rngs[:1]


def test_registry_names_build_their_controllers_and_refuse_unknown_ones() -> None:
    from train.registry import CONTROLLER_NAMES, DEFAULT_CONTROLLERS, EXTRA_CONTROLLERS, make_controller

    assert CONTROLLER_NAMES == (*DEFAULT_CONTROLLERS, *EXTRA_CONTROLLERS)
    assert make_controller("fopid-thesis-pso", "ideal").action_mode == "ideal"
    assert make_controller("lqr-ga", "setpoint").action_mode == "setpoint"  # any <law>-<preset>
    with pytest.raises(ValueError, match="unknown controller 'spline'; valid: stsmc-ga"):
        make_controller("spline", "voltage")


def test_train_help_comes_from_field_metadata_for_every_field() -> None:
    import argparse

    from train.learn import TrainArgs, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    text = parser.format_help()
    for f in dataclasses.fields(TrainArgs):
        assert f.metadata["help"], f.name
        assert "--" + f.name.replace("_", "-") in text
    assert "the late updates from undoing the policy" in " ".join(text.split())


def test_agv_kernels_says_which_kernels_run(capsys: pytest.CaptureFixture[str]) -> None:
    from train.cli import main

    assert main(["kernels", "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status == agv_env.kernel_status()
    assert status["single_env"] in ("aot", "jit", "python") and status["why"]
    assert main(["kernels"]) == 0
    assert "single env:" in capsys.readouterr().out


def test_results_csv_writes_missing_and_non_finite_values_as_empty_cells() -> None:
    from train.report import write_csv

    rows = [{"seed": 0, "rise_time": 1.5, "settling_time": float("nan")}, {"seed": 1, "lateral_rms": float("inf")}]
    parsed = list(csv.DictReader(io.StringIO(write_csv(rows))))
    assert parsed[0] == {"seed": "0", "rise_time": "1.5", "settling_time": "", "lateral_rms": ""}
    assert parsed[1] == {"seed": "1", "rise_time": "", "settling_time": "", "lateral_rms": ""}


def test_time_series_plots_are_only_of_scenarios_that_ran() -> None:
    from train.bench import BenchArgs, time_series_cases

    assert time_series_cases(BenchArgs(scenarios=("circle",))) == []
    assert time_series_cases(BenchArgs()) == ["sine_heading", "constant_heading"]
    assert time_series_cases(BenchArgs(scenarios=("agv_env/Racetrack-v0", "constant_heading"))) == \
        ["agv_env/Racetrack-v0", "constant_heading"]


def test_heatmap_uses_one_colour_scale_per_metric(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from train import plots

    grids = {"a": {"success": [[1.0, 0.5]], "lateral_rms": [[0.05, float("nan")]]},
             "b": {"success": [[1.0, 1.0]], "lateral_rms": [[2.6, 0.3]]}}
    data = {"scenario": "double_lane_change", "mass_scale": [1.0], "stiffness_scale": [0.5, 1.0], "seeds": 1,
            "controllers": grids}
    seen: list[tuple[str, float, float]] = []
    real = plots.save

    def spy(fig, path):  # type: ignore[no-untyped-def]
        for ax in fig.axes:
            for im in ax.get_images():
                seen.append((ax.get_title(), im.norm.vmin, im.norm.vmax))
        real(fig, path)

    monkeypatch.setattr(plots, "save", spy)
    plots.plot_heatmap(data, tmp_path / "robustness.png")
    assert (tmp_path / "robustness.png").stat().st_size > 1000
    lateral = {(lo, hi) for title, lo, hi in seen if "lateral" in title}
    success = {(lo, hi) for title, lo, hi in seen if "success" in title}
    assert lateral == {(0.05, 2.6)} and success == {(0.0, 1.0)}


def test_publish_rewrites_the_readme_table_between_its_markers(tmp_path: Path, publish: Any) -> None:
    summary = "| voltage | circle |\n|---|---|\n| ppo | 0.1 (100 %) |\n\nPPO against ...\n\n| other | table |\n"
    assert publish.headline(summary) == "| voltage | circle |\n|---|---|\n| ppo | 0.1 (100 %) |"
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{publish.START}\nold\n{publish.END}\nrest\n")
    publish.update_readme("| new |", readme)
    assert readme.read_text() == f"intro\n{publish.START}\n| new |\n{publish.END}\nrest\n"
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="markers"):
        publish.update_readme("| new |", readme)
    with pytest.raises(ValueError, match="no table"):
        publish.headline("text only\n")
    # the real README carries the markers and a table between them
    text = (ROOT / "README.md").read_text()
    inner = text.split(publish.START)[1].split(publish.END)[0]
    assert inner.strip().startswith("| voltage |") and inner.count("\n|") >= 10


def _layout_sections() -> dict[str, str]:
    """docs/development.md's layout block, split by its top-level folders (``agv_env/``: text)."""
    doc = (ROOT / "docs" / "development.md").read_text()
    block = doc.split("## Layout", 1)[1].split("```", 2)[1]
    sections: dict[str, str] = {}
    top = ""
    for line in block.splitlines():
        m = re.match(r"(\w+)/\s", line + " ")
        if m:
            top = m.group(1)
        sections[top] = sections.get(top, "") + line + "\n"
    return sections


@pytest.mark.parametrize("package", ["agv_env", "controllers", "train", "benchmarks"])
def test_the_layout_in_the_docs_names_every_module_and_only_modules_that_exist(package: str) -> None:
    text = _layout_sections()[package]
    here = ROOT / package
    modules = {f.name for f in here.glob("*.py") if not f.name.startswith("__")}
    folders = {f.name + "/" for f in here.iterdir() if f.is_dir() and not f.name.startswith(("__", "."))}
    missing = sorted(name for name in modules | folders if not re.search(rf"(?<![\w/]){re.escape(name)}", text))
    assert not missing, f"docs/development.md's layout does not name {missing} of {package}/"
    named = set(re.findall(r"(?<![\w/.])(\w+\.py)\b", text)) - {"setup.py"}
    stale = sorted(name for name in named if not (here / name).is_file())
    assert not stale, f"docs/development.md's layout names {stale} under {package}/, which do not exist"


def test_modules_are_under_500_lines_but_the_two_the_layout_names() -> None:
    long = sorted(str(f.relative_to(ROOT)) for package in ("agv_env", "controllers", "train")
                  for f in (ROOT / package).rglob("*.py") if len(f.read_text().splitlines()) >= 500)
    assert long == ["agv_env/_kernels.py", "train/learn.py"], long
