"""The layers of host_design and what spo_harness may import of it hold: ``lint-imports``
checks the contracts of pyproject.toml ([tool.importlinter]; docs/README.md, "Layout")."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_import_contracts_are_kept():
    exe = Path(sys.executable).with_name("lint-imports")
    cmd = str(exe) if exe.exists() else shutil.which("lint-imports")
    assert cmd, "lint-imports (import-linter, requirements.txt) is not installed"
    proc = subprocess.run([cmd, "--no-cache"], cwd=ROOT, capture_output=True, text=True,
                          check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout, proc.stdout
