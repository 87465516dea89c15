"""The README's quick start runs as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_examples_run() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    for k, block in enumerate(blocks):  # later blocks build on earlier ones, as a reader would run them
        exec(compile(block, f"README python block {k}", "exec"), namespace)
    info = namespace["info"]
    assert info["t"] > 1.0 and abs(info["lateral_error"]) < 4.0
    assert namespace["batch_obs"].shape == (4096, 19)
    assert namespace["mix_obs"].shape == (64, 19) and len(set(namespace["mix_info"]["scenario_id"])) == 3
    assert namespace["mean_reward"] > 0


def test_readme_is_short_and_starts_the_quick_start_early() -> None:
    lines = README.read_text().splitlines()
    assert len(lines) <= 200
    assert lines.index("## Quick start") < 80


def test_no_tracked_file_points_outside_the_repository() -> None:
    import subprocess

    root = README.parent
    files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True, check=True).stdout.split()
    outside = ["../" + "shared", "DESIGN" + " sec.", "DESIGN" + ".md"]
    hits = []
    for name in files:
        path = root / name
        if path.suffix in (".py", ".md", ".toml", ".yml", ".yaml", ".cfg", ".txt", ".json") or name == "Makefile":
            text = path.read_text(errors="replace")
            hits += [f"{name}: {word}" for word in outside if word in text]
    assert not hits

