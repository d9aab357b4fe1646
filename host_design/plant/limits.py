"""The firmware's limits, read from its public header ``firmware/include/spo/spo.h``.

spo.h is the one definition of the capacities an observer instance is sized by
(``SPO_MAX_NX`` ...), of the largest flow step ``spo_init`` accepts
(``SPO_MAX_STEP_LIMIT_US``) and of the exact flow's table limits (``SPO_MAX_POW``,
``SPO_MAX_Q_TABLE``). The design tool needs the same numbers to refuse a
plant the firmware cannot hold, so it reads them from the header instead of
keeping a copy; the generated configuration repeats the check at compile time
(static assertions against the spo.h it is compiled with, which may override
the capacities with ``-D``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from host_design.errors import DesignError

SPO_H = Path(__file__).resolve().parents[2] / "firmware" / "include" / "spo" / "spo.h"

# The firmware's clock: microseconds in a wrapping uint32_t (spo.h), so a node's age
# and every interval the configuration holds in microseconds must fit in CLOCK_US_MAX.
CLOCK_US_MAX = 2**32 - 1
# The longest interval the design tool accepts, certifies or scans (MATIs, the
# conservatism scan), seconds: a round figure below CLOCK_US_MAX us (4294.97 s), so
# that every certified interval, in microseconds, fits the firmware's counters. (The
# harness's run-length limit, kMaxTimeS in harness/src/common.hpp, is another limit:
# how long a simulated run may last, across any number of timer wraps.)
TAU_LIMIT_S = 4000.0

# macro name in spo.h -> field of FirmwareLimits
MACROS = {
    "SPO_MAX_NX": "max_nx",
    "SPO_MAX_NZ": "max_nz",
    "SPO_MAX_NY": "max_ny",
    "SPO_MAX_NU": "max_nu",
    "SPO_MAX_NODES": "max_nodes",
    "SPO_MAX_NODE_LEN": "max_node_len",
    "SPO_MAX_STEP_LIMIT_US": "max_step_us",
    "SPO_MAX_POW": "max_pow",
    "SPO_MAX_Q_TABLE": "max_q_table",
}
_DEFINE = re.compile(
    r"^[ \t]*#[ \t]*define[ \t]+(SPO_MAX_\w+)[ \t]+"
    r"(?:UINT32_C\([ \t]*)?(\d+)[uUlL]*\)?[ \t]*(?:/\*|$)",
    re.MULTILINE,
)


@dataclass(frozen=True)
class FirmwareLimits:
    """Capacities and limits of the firmware (defaults of spo.h).

    Attributes
    ----------
    max_nx, max_nz : int
        Largest number of slow and fast states.
    max_ny : int
        Largest number of rows of one output channel.
    max_nu : int
        Largest number of inputs.
    max_nodes : int
        Largest number of network nodes over all channels.
    max_node_len : int
        Largest number of values one packet carries.
    max_step_us : int
        Largest flow step ``max_step_us`` spo_init accepts, microseconds.
    max_pow : int
        Largest number of power-of-two tables ``n_pow`` of the exact flow.
    max_q_table : int
        Largest fractional bits of an exact-flow table row (fixed point).
    """

    max_nx: int
    max_nz: int
    max_ny: int
    max_nu: int
    max_nodes: int
    max_node_len: int
    max_step_us: int
    max_pow: int
    max_q_table: int


def read_limits(header: Path = SPO_H) -> FirmwareLimits:
    """Read the firmware limits from spo.h.

    Parameters
    ----------
    header : pathlib.Path
        The header to read (default: the repository's ``firmware/include/spo/spo.h``).

    Returns
    -------
    FirmwareLimits
        The value of each macro of :data:`MACROS` (its default, the value that holds
        when no ``-D`` overrides it).

    Raises
    ------
    DesignError
        If the header cannot be read or a macro is missing or defined twice.
    """
    try:
        text = header.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignError(f"firmware header {header}: cannot read it ({exc.strerror})") from None
    found: dict[str, int] = {}
    for name, value in _DEFINE.findall(text):
        if name in MACROS:
            if name in found:
                raise DesignError(f"firmware header {header}: {name} is defined twice")
            found[name] = int(value)
    missing = [m for m in MACROS if m not in found]
    if missing:
        raise DesignError(f"firmware header {header}: no integer #define of {', '.join(missing)}")
    return FirmwareLimits(**{MACROS[m]: v for m, v in found.items()})
