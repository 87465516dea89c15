"""Result files are written whole or not at all."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agv_env.files import atomic_path, write_json_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "out" / "result.json"
    write_json_atomic(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text('{"a": ')  # half written, then the job dies
        raise RuntimeError("interrupted")
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in target.parent.iterdir()) == ["result.json"]
    write_json_atomic(target, {"a": 2})
    assert json.loads(target.read_text()) == {"a": 2}
