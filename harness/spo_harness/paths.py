"""Where the harness build lives, and access to the lcm-gen Python types."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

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


def import_types() -> ModuleType:
    """The lcm-gen generated package ``spo_lcm``, loaded from the build tree.

    The LCM types are generated code (``make -C harness lcmtypes`` writes them to
    ``build/harness/lcmgen/python/spo_lcm``), so they are not part of the installed
    project. This is the one place that finds them: it loads the package from that
    folder and registers it under its own name, after which ``import spo_lcm`` and
    ``from spo_lcm import spo_packet_t`` work as for any installed package. The
    import path (``sys.path``) is left as it is.

    Returns
    -------
    types.ModuleType
        The ``spo_lcm`` package.

    Raises
    ------
    HarnessToolError
        If the generated package is missing.
    """
    loaded = sys.modules.get("spo_lcm")
    if loaded is not None:
        return loaded
    init = GEN_PY / "spo_lcm" / "__init__.py"
    if not init.is_file():
        raise HarnessToolError(f"{init.parent} is missing; run `make -C harness lcmtypes`")
    spec = importlib.util.spec_from_file_location(
        "spo_lcm", init, submodule_search_locations=[str(init.parent)]
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["spo_lcm"] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules["spo_lcm"]
        raise
    return module
