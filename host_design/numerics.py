"""The numerical policy of the design tool, the same for the library and the command line.

A warning of numpy or scipy (overflow, invalid value, a quadrature that does
not converge) means a number of the design cannot be trusted, so it is an
error, and every numerical failure becomes a :class:`NumericalError` that
names what it depends on. No number of a design that produced one is used.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from host_design.errors import DesignError, NumericalError


@functools.cache
def _integration_warning() -> type[Warning]:
    # scipy.integrate takes most of a second to import; reading a plant file or a
    # design.json (every harness tool, every Dask worker) never needs it.
    from scipy.integrate import IntegrationWarning

    return IntegrationWarning


def failures() -> tuple[type[BaseException], ...]:
    """What numpy, scipy and the standard library raise when a computation on finite
    input breaks down (with warnings turned into errors by strict())."""
    return (
        np.linalg.LinAlgError,
        ArithmeticError,
        ValueError,
        RuntimeWarning,
        _integration_warning(),
    )


@contextmanager
def strict() -> Iterator[None]:
    """Turn numpy's and scipy's numerical warnings into exceptions inside the block."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("error", _integration_warning())
        yield


@contextmanager
def named(field: str) -> Iterator[None]:
    """Report a numerical failure inside the block as :class:`NumericalError` naming ``field``.

    Errors the tool raises on purpose (:class:`DesignError`, which already name their
    field) pass through unchanged.
    """
    try:
        yield
    except DesignError:
        raise
    except failures() as exc:
        msg = " ".join(str(exc).split()) or "no message"
        raise NumericalError(field, f"{type(exc).__name__}: {msg}") from None
