"""make targets have real dependencies: a design is rebuilt only when its plant file or the
tool changed, and the build steps of make live / spy / demo hold one lock."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def _dry(target: str, build: Path, *extra: str) -> list[str]:
    """The commands `make -n` would run for target with BUILD=build."""
    proc = subprocess.run(
        ["make", "--no-print-directory", "-n", target, f"BUILD={build}", *extra],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return [line for line in proc.stdout.splitlines() if "host_design design" in line]


def test_designs_are_rebuilt_only_when_out_of_date(tmp_path):
    jsons = {d: tmp_path / "design" / d / "design.json" for d in ("paper", "multinode")}
    assert len(_dry("designs", tmp_path)) == 2  # nothing built yet: both
    for path in jsons.values():
        path.parent.mkdir(parents=True)
        path.write_text("{}")
    assert _dry("designs", tmp_path) == []  # newer than the plant files and the tool
    os.utime(jsons["multinode"], (0, 0))  # older than its inputs
    (cmd,) = _dry("designs", tmp_path)
    assert "examples/multinode.toml" in cmd and f"--out {tmp_path}/design/multinode" in cmd


def test_live_spy_and_demo_build_under_one_lock(tmp_path):
    for target in ("live", "spy", "demo"):
        proc = subprocess.run(
            ["make", "--no-print-directory", "-n", target, f"BUILD={tmp_path}"],
            cwd=ROOT, capture_output=True, text=True, check=False,
        )  # fmt: skip
        locked = [ln for ln in proc.stdout.splitlines() if "flock" in ln]
        assert locked and all(f"flock {tmp_path}/.build.lock" in ln for ln in locked), target
