"""Untrusted inputs: waypoint CSV files with junk give a clear error naming file and line; policies
load from outside the package only on request; configs are JSON (no code runs)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401
from agv_env.references import load_waypoints

GOOD = "x,y\n0,0\n30,2\n60,-1\n90,3\n120,0\n"


def _csv(tmp_path: Path, text: str | bytes, name: str = "w.csv") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def test_bom_blank_lines_and_comments_are_read(tmp_path: Path) -> None:
    plain = load_waypoints(_csv(tmp_path, GOOD))
    bom = load_waypoints(_csv(tmp_path, ("\ufeff" + GOOD).encode("utf-8"), "bom.csv"))
    np.testing.assert_array_equal(plain, bom)
    headerless_bom = load_waypoints(_csv(tmp_path, ("\ufeff" + GOOD.split("\n", 1)[1]).encode("utf-8"), "b2.csv"))
    np.testing.assert_array_equal(plain, headerless_bom)  # the first point is not taken for a header
    spaced = load_waypoints(_csv(tmp_path, "# track\n\nx,y\n0,0\n\n30,2\n  \n60,-1\n90,3\n120,0\n\n", "s.csv"))
    np.testing.assert_array_equal(plain, spaced)


@pytest.mark.parametrize(("text", "line", "what"), [
    ("x,y\n0,0\n30,abc\n60,1\n", 3, "not numbers"),
    ("x,y\n0,0\n30,nan\n60,1\n", 3, "finite"),
    ("x,y\n0,0\n30,2\n60,inf\n", 4, "finite"),
    ("x,y\n0,0\n30,2,5\n60,1\n", 3, "columns"),
    ("x,y\n0,0\n30;2\n", 3, "not numbers"),
])
def test_junk_rows_name_the_file_and_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    path = _csv(tmp_path, text)
    with pytest.raises(ValueError, match=f"{path}:{line}: .*{what}"):
        load_waypoints(path)
    with pytest.raises(ValueError, match=f"{path}:{line}"):
        gym.make("agv_env/Tracking-v0", scenario="waypoints", points=str(path))


def test_binary_or_empty_files_give_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not UTF-8"):
        load_waypoints(_csv(tmp_path, b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "img.csv"))
    with pytest.raises(ValueError, match="has no rows"):
        load_waypoints(_csv(tmp_path, "\n# nothing\n", "empty.csv"))
    with pytest.raises(ValueError, match="cannot read waypoint file"):
        load_waypoints(tmp_path / "missing.csv")


def test_policies_load_from_outside_the_package_only_on_request(monkeypatch: pytest.MonkeyPatch,
                                                                tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    from train import trained as P
    from train.registry import make_controller

    loaded: list[Path] = []
    real = PPO.load

    def spy(path, *args, **kwargs):  # type: ignore[no-untyped-def]
        loaded.append(Path(path).resolve())
        return real(path, *args, **kwargs)

    monkeypatch.setattr(PPO, "load", spy)
    make_controller("ppo", "voltage")  # no --ppo: the shipped policy
    assert loaded and all(P.POLICIES_DIR.resolve() in p.parents for p in loaded)
    with pytest.raises(ValueError, match=r"no model\.zip"):
        make_controller("ppo", "voltage", str(tmp_path))  # on request only, from the folder given


def test_train_configs_are_json_and_unknown_fields_are_refused(tmp_path: Path) -> None:
    from train.cli import main

    cfg = tmp_path / "run.yaml"
    cfg.write_text("!!python/object/apply:os.system ['echo pwned > " + str(tmp_path / "pwned") + "']\n")
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path)]) == 2  # not JSON: refused, nothing ran
    assert not (tmp_path / "pwned").exists()
    cfg.write_text(json.dumps({"__class__": "x"}))
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path)]) == 2
