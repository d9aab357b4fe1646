"""Reading run.lcmlog with the lcm-gen Python types."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import lcm

from .paths import HarnessToolError, import_types

CHANNEL_TYPES = {
    "SPO_PACKET": "spo_packet_t",
    "SPO_TRUTH": "spo_truth_t",
    "SPO_ESTIMATE": "spo_estimate_t",
    "SPO_ERROR": "spo_error_t",
    "SPO_RUN": "spo_run_header_t",
}


def read_log(path: Path) -> dict[str, list[Any]]:
    """Every message of a run log, decoded, by channel, in log order."""
    import_types()
    import spo_lcm

    if not Path(path).exists():
        raise HarnessToolError(f"{path} does not exist")
    out: dict[str, list[Any]] = defaultdict(list)
    for event in lcm.EventLog(str(path), "r"):
        type_name = CHANNEL_TYPES.get(event.channel)
        if type_name is None:
            raise HarnessToolError(f"{path}: unknown channel {event.channel}")
        try:
            msg = getattr(spo_lcm, type_name).decode(event.data)
        except ValueError as e:
            raise HarnessToolError(f"{path}: event {event.eventnum} on {event.channel}: {e}") from e
        out[event.channel].append(msg)
    return dict(out)
