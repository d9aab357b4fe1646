"""Reading run.lcmlog with the lcm-gen Python types."""

from __future__ import annotations

import struct
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


# LCM event log framing: marker, event number, timestamp, channel length,
# payload length (big-endian), then the channel name and the payload.
LOG_MAGIC = 0xEDA1DA01
_HEADER = struct.Struct(">Iqqii")


def iter_events(path: Path) -> Iterator[tuple[int, int, str, bytes]]:
    """(event number, timestamp, channel, payload) of every event of an LCM log.

    Unlike lcm.EventLog, which skips garbage to the next marker and stops
    quietly at a truncated event, this raises HarnessToolError naming the
    event and byte offset of a missing marker or a truncated event."""
    p = Path(path)
    if not p.is_file():
        raise HarnessToolError(f"{path} does not exist or is not a file")
    data = p.read_bytes()
    pos, k = 0, 0
    while pos < len(data):
        where = f"{path}: event {k} at byte {pos}"
        if len(data) - pos < _HEADER.size:
            raise HarnessToolError(
                f"{where}: truncated ({len(data) - pos} bytes left, an event header has "
                f"{_HEADER.size})"
            )
        magic, num, stamp, ch_len, data_len = _HEADER.unpack_from(data, pos)
        if magic != LOG_MAGIC:
            raise HarnessToolError(f"{where}: no LCM event marker (corrupt log)")
        if not 1 <= ch_len <= 256 or data_len < 0:
            raise HarnessToolError(f"{where}: impossible channel or payload length (corrupt log)")
        start = pos + _HEADER.size
        end = start + ch_len + data_len
        if end > len(data):
            raise HarnessToolError(
                f"{where}: truncated (channel and payload need {ch_len + data_len} bytes, "
                f"{len(data) - start} left)"
            )
        try:
            channel = data[start : start + ch_len].decode("ascii")
        except UnicodeDecodeError as e:
            raise HarnessToolError(f"{where}: channel name is not ASCII (corrupt log)") from e
        yield num, stamp, channel, data[start + ch_len : end]
        pos, k = end, k + 1


def read_log(path: Path) -> dict[str, list[Any]]:
    """Every message of a run log, decoded, by channel, in log order."""
    import_types()
    import spo_lcm

    out: dict[str, list[Any]] = defaultdict(list)
    for k, (_, _, channel, payload) in enumerate(iter_events(path)):
        type_name = CHANNEL_TYPES.get(channel)
        if type_name is None:
            raise HarnessToolError(f"{path}: event {k}: unknown channel {channel!r}")
        where = f"{path}: event {k} on {channel}"
        out[channel].append(decode_checked(getattr(spo_lcm, type_name), payload, where))
    if not out:
        raise HarnessToolError(f"{path} holds no LCM event")
    return dict(out)
