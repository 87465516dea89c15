"""Your own controller in the benchmark: a factory of a module outside the package
(``NAME=module:factory``), a saved SB3 SAC model (``--policy NAME=PATH``), an entry point, and
``bench(controllers=...)`` from Python, each through the same rollout, statistics, report and plot
as a shipped controller; and the errors that name a factory that fails or returns no predictor."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from train.bench import BenchArgs, bench
from train.cli import main

SMALL = ["--scenarios", "circle", "double_lane_change", "--params", "thesis", "--seeds", "2", "--horizon", "2",
         "--no-heatmap", "--no-progress", "--force"]


@pytest.fixture(scope="module")
def sac_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small SAC model trained briefly on the env and saved, as a user would bring one."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    env = gym.make("agv_env/Circle-v0", horizon=2.0)
    model = SAC("MlpPolicy", env, learning_starts=50, buffer_size=500, batch_size=32, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})
    model.learn(120)
    path = tmp_path_factory.mktemp("sac") / "sac_agent.zip"
    model.save(path)
    return path


def test_a_module_factory_and_a_saved_sac_model_run_like_shipped_controllers(tmp_path: Path, sac_model: Path) -> None:
    out = tmp_path / "bench"
    assert main(["bench", "--controllers", "stsmc-pso", "mine=tests.cli.user_controller:make_policy",
                 "--policy", f"sac={sac_model}", "--out", str(out), *SMALL]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    by = {r["controller"] for r in rows}
    assert by == {"stsmc-pso", "mine", "sac"}
    assert sum(r["controller"] == "mine" for r in rows) == sum(r["controller"] == "sac" for r in rows) == 4
    report = (out / "report.md").read_text()
    assert "| mine |" in report and "| sac |" in report
    results = json.loads((out / "results.json").read_text())
    assert {a["controller"] for a in results["statistics"]["aggregate"]} == {"stsmc-pso", "mine", "sac"}
    assert (out / "aggregate.png").stat().st_size > 1000


def test_bench_takes_controllers_from_python(tmp_path: Path) -> None:
    from tests.cli.user_controller import ProportionalSteering, make_policy

    args = BenchArgs(controllers=("pid-pso",), scenarios=("circle",), params=("thesis",), seeds=2, horizon=2.0,
                     heatmap=False, plots=False, progress=False, out=str(tmp_path / "b"), reps=100)
    results = bench(args, controllers={"object": ProportionalSteering("voltage"), "factory": make_policy})
    names = {e["controller"] for e in results["statistics"]["per_scenario"]}
    assert names == {"pid-pso", "object", "factory"}


def test_an_entry_point_adds_a_name(monkeypatch: pytest.MonkeyPatch) -> None:
    from importlib.metadata import EntryPoint

    from train import registry

    ep = EntryPoint(name="installed-law", value="tests.cli.user_controller:make_policy",
                    group=registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "entry_point_controllers", lambda: {ep.name: ep})
    assert registry.is_known("installed-law")
    policy = registry.make_controller("installed-law", "setpoint")
    assert policy.action_mode == "setpoint"


@pytest.mark.parametrize(("spec", "needle"), [
    ("bad=tests.cli.user_controller:broken", "controller 'bad': its factory raised RuntimeError: this factory fails"),
    ("bad=tests.cli.user_controller:no_predict", "controller 'bad': object has no predict"),
    ("bad=tests.cli.user_controller:nothing", "module 'tests.cli.user_controller' has no 'nothing'"),
    ("bad=no_such_module_x:f", "cannot import 'no_such_module_x'"),
    ("bad=tests.cli.user_controller", "is not module:factory"),
    ("lqr-nonesuch", "unknown LQR preset 'lqr-nonesuch'|unknown LQR preset 'nonesuch'"),
    ("spline-fancy", "unknown controller 'spline-fancy'; valid: stsmc-ga"),
])
def test_bad_user_controllers_get_an_error_naming_them(spec: str, needle: str, capsys: pytest.CaptureFixture[str],
                                                        tmp_path: Path) -> None:
    assert main(["bench", "--controllers", spec, "--out", str(tmp_path / "b"), *SMALL]) == 2
    err = capsys.readouterr().err
    assert any(n in err for n in needle.split("|")), err
    assert not (tmp_path / "b").exists()  # nothing was written


def test_policy_errors_name_the_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--controllers", "pid-pso", "--policy", f"x={tmp_path / 'none.zip'}", "--out",
                 str(tmp_path / "b"), *SMALL]) == 2
    assert "policy 'x': no none.zip" in capsys.readouterr().err
    assert main(["bench", "--controllers", "pid-pso", "--policy", "x", "--out", str(tmp_path / "b"), *SMALL]) == 2
    assert "--policy takes NAME=PATH" in capsys.readouterr().err
