"""spo design tool: certified observer gains, MATI bounds and firmware configuration.

Implements the design procedure of *Observer Design for Networked Linear Systems
with Fast and Slow Dynamics under Measurement Noise* (arXiv 2511.16469); see
docs/design.md. The library API::

    from host_design import Plant, design

    plant = Plant.from_toml("host_design/examples/paper.toml")
    result = design(plant)
    result.write("build/design/paper")

The command line is ``spo-design`` (or ``python -m host_design``).

The names below are imported on first use (PEP 562), so that ``import host_design``
and reading a design.json (:func:`read_design_json`, e.g. by the harness) do not
load the SDP solvers (cvxpy) and the search: only :func:`design` needs them.
"""

import importlib as _importlib
from typing import TYPE_CHECKING as _TYPE_CHECKING
from typing import Any as _Any

from host_design.version import __version__

if _TYPE_CHECKING:  # pragma: no cover (for type checkers only)
    from host_design.api import design
    from host_design.errors import (
        CertificateError,
        DesignError,
        DesignJsonError,
        InfeasibleError,
        NumericalError,
        OutputError,
        PlantFileError,
        SolverError,
    )
    from host_design.outputs.result import Certificate, Design
    from host_design.outputs.schema import DesignDocument, read_design_json
    from host_design.plant.plant import FirmwareOptions, Node, Options, Plant

# public name -> the module that defines it
_EXPORTS = {
    "design": "host_design.api",
    "CertificateError": "host_design.errors",
    "DesignError": "host_design.errors",
    "DesignJsonError": "host_design.errors",
    "InfeasibleError": "host_design.errors",
    "NumericalError": "host_design.errors",
    "OutputError": "host_design.errors",
    "PlantFileError": "host_design.errors",
    "SolverError": "host_design.errors",
    "FirmwareOptions": "host_design.plant.plant",
    "Node": "host_design.plant.plant",
    "Options": "host_design.plant.plant",
    "Plant": "host_design.plant.plant",
    "Certificate": "host_design.outputs.result",
    "Design": "host_design.outputs.result",
    "DesignDocument": "host_design.outputs.schema",
    "read_design_json": "host_design.outputs.schema",
}

__all__ = [
    "Certificate",
    "CertificateError",
    "Design",
    "DesignDocument",
    "DesignError",
    "DesignJsonError",
    "FirmwareOptions",
    "InfeasibleError",
    "Node",
    "NumericalError",
    "Options",
    "OutputError",
    "Plant",
    "PlantFileError",
    "SolverError",
    "__version__",
    "design",
    "read_design_json",
]


def __getattr__(name: str) -> _Any:
    """The public name ``name``, imported from its module on first use (then cached)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
