"""The project venv finds the design tool from any directory (make deps writes spo.pth)."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_venv_path_file_names_the_repository():
    pth = Path(sysconfig.get_paths()["purelib"]) / "spo.pth"
    lines = pth.read_text().splitlines()
    assert str(ROOT) in lines and str(ROOT / "harness") in lines


def test_design_tool_runs_outside_the_repository(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "host_design",
            "design",
            str(ROOT / "host_design/examples/paper.toml"),
            "--out",
            str(tmp_path / "out"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "design.json").is_file()
    assert (tmp_path / "out" / "firmware" / "spo_design.c").is_file()
