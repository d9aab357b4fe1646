"""Exception hierarchy of the design tool.

Every error the tool raises on purpose derives from :class:`DesignError`
(itself a ``ValueError``), so the command line can turn it into one line on
stderr and exit code 2.
"""

from __future__ import annotations


class DesignError(ValueError):
    """Base class of every error the design tool raises on purpose."""


class PlantFileError(DesignError):
    """A field of the plant file is missing, malformed or inconsistent."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"plant file: {field}: {problem}")


class InfeasibleError(DesignError):
    """A design condition of the paper has no solution for the given data."""

    def __init__(self, condition: str, why: str) -> None:
        self.condition = condition
        self.why = why
        super().__init__(f"{condition} infeasible: {why}")


class SolverError(DesignError):
    """The SDP solvers failed (neither Clarabel nor SCS returned a solution)."""


class CertificateError(DesignError):
    """A solver result failed its independent numerical re-verification."""

    def __init__(self, name: str, lam_max: float, tol: float) -> None:
        self.name = name
        self.lam_max = lam_max
        super().__init__(
            f"certificate {name} failed re-verification: largest eigenvalue "
            f"{lam_max:.3e} > tolerance {tol:.1e}"
        )


class NumericalError(DesignError):
    """A computation on valid input overflowed, lost its meaning or did not converge.

    ``field`` names the input the failing computation depends on (a plant-file
    key such as ``epsilon``), or the stage of the design when no single input
    is the cause.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"numerical failure: {field}: {problem}")


class OutputError(DesignError):
    """The output directory cannot be written (or would not be written safely)."""


class DesignJsonError(DesignError):
    """A design.json does not follow the schema (host_design.outputs.schema)."""
