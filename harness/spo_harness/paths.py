"""Where the harness build lives, and access to the lcm-gen Python types."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(os.environ.get("ROOT", Path(__file__).resolve().parents[2]))
BUILD = Path(os.environ.get("BUILD", ROOT / "build"))
BIN_DIR = BUILD / "harness" / "bin"
GEN_PY = BUILD / "harness" / "lcmgen" / "python"
SCENARIOS = ROOT / "harness" / "scenarios"


class HarnessToolError(RuntimeError):
    """A harness tool was used wrongly or its inputs are missing or invalid."""


def binary(design: str, build: str = "f32", bin_dir: Path | None = None) -> Path:
    """Path of the harness binary for a design and firmware build ("f32" or "q")."""
    path = (bin_dir or BIN_DIR) / f"spo-harness-{design}-{build}"
    if not path.exists():
        raise HarnessToolError(
            f"{path} does not exist; build it with `make designs` then `make -C harness all`"
        )
    return path


def import_types() -> None:
    """Make the lcm-gen generated package `spo_lcm` importable."""
    if not (GEN_PY / "spo_lcm").is_dir():
        raise HarnessToolError(f"{GEN_PY / 'spo_lcm'} is missing; run `make -C harness lcmtypes`")
    if str(GEN_PY) not in sys.path:
        sys.path.insert(0, str(GEN_PY))
