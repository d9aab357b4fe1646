"""spo design tool: certified observer gains, MATI bounds and firmware configuration.

Implements the design procedure of *Observer Design for Networked Linear Systems
with Fast and Slow Dynamics under Measurement Noise* (arXiv 2511.16469); see
docs/design.md. The library API::

    from host_design import Plant, design

    plant = Plant.from_toml("host_design/examples/paper.toml")
    result = design(plant)
    result.write("build/design/paper")

The command line is ``spo-design`` (or ``python -m host_design``).
"""

__version__ = "0.1.0"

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
