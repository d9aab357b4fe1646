"""Reading run.lcmlog with the lcm-gen Python types."""

from __future__ import annotations

import struct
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


def decode_checked(cls: Any, data: bytes, where: str = "message") -> Any:
    """Decode with a generated type, rejecting a wrong fingerprint, a short or
    long payload and any count that disagrees with the bytes (the message
    must re-encode to exactly the same bytes)."""
    try:
        msg = cls.decode(data)
    except (ValueError, struct.error) as e:
        raise HarnessToolError(
            f"{where} ({len(data)} bytes) is not a valid {cls.__name__}: {e}"
        ) from e
    if msg.encode() != data:
        raise HarnessToolError(f"{where} has {len(data)} bytes, not those of one {cls.__name__}")
    return msg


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
        where = f"{path}: event {event.eventnum} on {event.channel}"
        out[event.channel].append(decode_checked(getattr(spo_lcm, type_name), event.data, where))
    return dict(out)
