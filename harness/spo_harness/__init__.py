"""Analysis side of the spo harness: traces, LCM logs, reference solution, figures.

design.json is read through host_design.outputs.schema (:func:`load_design`,
:func:`read_certificate`); the generated LCM types through :func:`import_types`.
The command-line tools are ``spo-harness-demo`` (``python -m spo_harness.demo``)
and ``spo-harness-live`` (``python -m spo_harness.live``).

The names below are imported on first use, so that a tool that needs none of
them (``spo_harness.live`` starts the harness binaries and must start fast) does
not load the design tool and its solvers.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Certificate": "certified",
    "case_coverage": "certified",
    "check_diss": "certified",
    "read_certificate": "certified",
    "Design": "design",
    "load_design": "design",
    "HarnessToolError": "paths",
    "import_types": "paths",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'spo_harness' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)
