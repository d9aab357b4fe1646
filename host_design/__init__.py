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
import sys as _sys
import types as _types
from typing import TYPE_CHECKING as _TYPE_CHECKING
from typing import Any as _Any

__version__ = "0.1.0"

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
    from host_design.plant import FirmwareOptions, Node, Options, Plant
    from host_design.result import Certificate, Design
    from host_design.schema import DesignDocument, read_design_json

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
    "FirmwareOptions": "host_design.plant",
    "Node": "host_design.plant",
    "Options": "host_design.plant",
    "Plant": "host_design.plant",
    "Certificate": "host_design.result",
    "Design": "host_design.result",
    "DesignDocument": "host_design.schema",
    "read_design_json": "host_design.schema",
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


class _Package(_types.ModuleType):
    """The package's module type, for one name: ``host_design.design`` is the public
    function :func:`host_design.api.design`, also once the search module of the same
    name (host_design/design.py) is imported, which the import system would otherwise
    bind as the package's attribute ``design`` in place of the function."""

    @property
    def design(self) -> _Any:
        override = self.__dict__.get("_design_override")
        if override is not None:
            return override
        from host_design.api import design

        return design

    @design.setter
    def design(self, value: _Any) -> None:
        if isinstance(value, _types.ModuleType) and value.__name__ == f"{self.__name__}.design":
            return  # the search module being bound as a submodule: the function stays
        self.__dict__["_design_override"] = value  # e.g. a test's monkeypatch

    @design.deleter
    def design(self) -> None:
        self.__dict__.pop("_design_override", None)


_sys.modules[__name__].__class__ = _Package
